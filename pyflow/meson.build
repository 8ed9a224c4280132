# every Python source, by package (meson has no glob: tests/test_layout.py checks this list)
py.install_sources(
  [
    '__init__.py',
    '_threads.py',
    'accuracy.py',
    'bench.py',
    'export.py',
    'results.py',
    'stability.py',
  ],
  subdir: 'pyflow',
)
py.install_sources(
  [
    'analysis/__init__.py',
    'analysis/_geometry.py',
    'analysis/d2min.py',
    'analysis/displacement.py',
    'analysis/ensemble.py',
    'analysis/flow.py',
    'analysis/neighbors.py',
    'analysis/rdf.py',
    'analysis/steady.py',
  ],
  subdir: 'pyflow/analysis',
)
py.install_sources(
  [
    'engine/__init__.py',
    'engine/geometry.py',
    'engine/kernels.py',
    'engine/observables.py',
    'engine/params.py',
    'engine/simulation.py',
    'engine/stability.py',
  ],
  subdir: 'pyflow/engine',
)
py.install_sources(
  [
    'ensemble/__init__.py',
    'ensemble/__main__.py',
    'ensemble/arrest.py',
    'ensemble/config.py',
    'ensemble/driver.py',
    'ensemble/launch.py',
    'ensemble/progress.py',
    'ensemble/provenance.py',
    'ensemble/summary.py',
    'ensemble/task.py',
  ],
  subdir: 'pyflow/ensemble',
)
py.install_sources(
  [
    'plot/__init__.py',
    'plot/__main__.py',
    'plot/cli.py',
    'plot/draw.py',
    'plot/ensemble_figs.py',
    'plot/errors.py',
    'plot/particles.py',
  ],
  subdir: 'pyflow/plot',
)
py.install_sources(
  [
    'store/__init__.py',
    'store/layout.py',
    'store/lock.py',
    'store/reader.py',
    'store/writer.py',
  ],
  subdir: 'pyflow/store',
)
py.install_sources(
  [
    'studies/__init__.py',
    'studies/accuracy.py',
    'studies/bench.py',
    'studies/bench_store.py',
    'studies/results.py',
    'studies/stability.py',
    'studies/wake.py',
  ],
  subdir: 'pyflow/studies',
)
