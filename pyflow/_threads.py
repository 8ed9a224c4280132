"""One core per process: pin BLAS/OpenMP thread pools before numpy is imported.

Imported first by the command-line entry points (ensemble, bench). Idle OpenBLAS
threads spin and took 8% from the other rank's core in a measurement with two ranks on
two cores (docs/benchmarks.md). A value the user set is kept.
"""
import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
