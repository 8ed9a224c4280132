py.install_sources(
  [
    '__init__.py',
    'params.py',
    'geometry.py',
    'simulation.py',
    'bench.py',
  ],
  subdir: 'pyflow',
)
