py.install_sources(
  [
    '__init__.py',
    '_threads.py',
    'arrest.py',
    'bench.py',
    'config.py',
    'ensemble.py',
    'geometry.py',
    'params.py',
    'simulation.py',
    'store.py',
    'task.py',
  ],
  subdir: 'pyflow',
)
