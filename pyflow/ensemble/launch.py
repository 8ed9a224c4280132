"""What the launcher promised against what MPI delivered (issue 11: no silent singletons).

A batch system or mpirun that starts P processes tells them so in the environment; if
COMM_WORLD nevertheless has one rank, each process would run the whole study on its
own and all of them would write the same store.  check_world refuses that case before
any file is touched.
"""
from __future__ import annotations

import os

__all__ = ["expected_ranks", "check_world"]


def expected_ranks(environ=None) -> int | None:
    """The number of processes the launcher says it started, or None if it says nothing."""
    env = os.environ if environ is None else environ
    for key in ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "PMIX_SIZE", "SLURM_STEP_NUM_TASKS"):
        v = env.get(key, "")
        if v.strip().isdigit():
            return int(v)
    return None


def check_world(size: int, environ=None) -> str | None:
    """None when COMM_WORLD's size agrees with the launcher, else the error to print."""
    want = expected_ranks(environ)
    if want is not None and want > 1 and size == 1:
        return (f"the launcher started {want} processes but MPI gives each a world of 1 "
                "rank: every process would run the whole study into the same file. Use "
                "srun --mpi=pmi2 (MPICH wheel), or mpirun inside the job, or build mpi4py "
                "against the site MPI (pip install --no-binary mpi4py mpi4py)")
    return None
