"""What the launcher promised against what MPI delivered: no silent singletons (a
one-rank world under a launcher of several processes is refused).

A launcher that starts P processes tells each of them so in its environment.  If
COMM_WORLD nevertheless has one rank (mpi4py built against another MPI than the
launcher's, or srun without the MPI plugin the library speaks), every process would run
the whole study on its own into the same store.  check_world refuses that case; the
driver calls it before it reads the config or touches any file.

The launchers are read innermost first: an MPI launcher's own variables (Open MPI,
PMI-1/2 as set by MPICH's and Intel MPI's mpiexec and by srun --mpi=pmi2, MVAPICH,
PMIx) describe the process's MPI job; the SLURM step (srun) comes after them because
an mpiexec inside a batch job starts its proxies as a one-task step per node (then
PMI_SIZE, not SLURM_STEP_NUM_TASKS, is the number of ranks).  Allocation-wide variables
are deliberately not read: the batch script itself is one process with SLURM_NTASKS=64
or PBS_NP=64 and may well run `srun` or `mpiexec -n 64` next.
"""
from __future__ import annotations

import os
import sys
from typing import NamedTuple

__all__ = ["Launcher", "LAUNCHERS", "detect", "expected_ranks", "check_world"]


class Launcher(NamedTuple):
    name: str          # for the message
    size_var: str      # "" when the launcher exports no size
    rank_var: str      # a rank r > 0 proves at least r + 1 processes
    advice: str        # what to do when the world is a singleton under it
    requires: str = ""  # read only when this variable is set too


_SITE = ("or build mpi4py against the site MPI (pip install --no-binary mpi4py mpi4py "
         "with that MPI's mpicc first on PATH)")

LAUNCHERS = (
    Launcher("Open MPI's mpirun", "OMPI_COMM_WORLD_SIZE", "OMPI_COMM_WORLD_RANK",
             "mpi4py here is not built against Open MPI: start it with the mpiexec of the "
             "MPI it is built with " + _SITE),
    Launcher("a PMI launcher (MPICH or Intel MPI mpiexec, srun --mpi=pmi2)", "PMI_SIZE",
             "PMI_RANK", "the MPI library of mpi4py did not join the launcher's PMI job "
             "(an Open MPI build, or PMI_SIZE inherited from an outer job without its "
             "PMI_FD/PMI_PORT): start it with its own mpiexec, or srun --mpi=pmix for Open "
             "MPI, " + _SITE),
    Launcher("MVAPICH's launcher", "MV2_COMM_WORLD_SIZE", "MV2_COMM_WORLD_RANK",
             "start mpi4py with the mpiexec of the MPI it is built with " + _SITE),
    Launcher("a PMIx launcher (prterun, srun --mpi=pmix)", "", "PMIX_RANK",
             "the MPI library of mpi4py does not speak PMIx (the MPICH wheel?): use "
             "srun --mpi=pmi2 or its own mpiexec " + _SITE),
    Launcher("the SLURM job step (srun)", "SLURM_STEP_NUM_TASKS", "SLURM_PROCID",
             "srun started the tasks without an MPI plugin this mpi4py understands: use "
             "srun --mpi=pmi2 for the MPICH wheel of the README's venv (--mpi=pmix for "
             "an Open MPI with PMIx; srun --mpi=list shows the plugins), or mpiexec "
             "inside the job, " + _SITE, requires="SLURM_STEP_ID"),
    Launcher("pbsdsh (PBS/Torque)", "", "PBS_VNODENUM",
             "pbsdsh starts independent processes: run mpiexec -n P inside the job "
             "instead (runs/pbs_ensemble.sh)"),
)


def _int(env, key) -> int | None:
    v = env.get(key, "").strip() if key else ""
    return int(v) if v.isdigit() else None


def detect(environ=None):
    """(launcher, processes, evidence) of the innermost launcher in the environment, or
    None.  processes is the size the launcher states, or rank + 1 when it states only a
    rank (a lower bound); evidence names the variable and its value."""
    env = os.environ if environ is None else environ
    for la in LAUNCHERS:
        if la.requires and la.requires not in env:
            continue                     # SLURM_PROCID=0 is set in the batch shell too
        size, rank = _int(env, la.size_var), _int(env, la.rank_var)
        if size is not None:
            return la, size, f"{la.size_var}={size}"
        if rank is not None:
            return la, rank + 1, f"{la.rank_var}={rank}"
    return None


def expected_ranks(environ=None) -> int | None:
    """The number of processes the innermost launcher says it started (at least), or
    None when no launcher says anything."""
    found = detect(environ)
    return None if found is None else found[1]


def _library() -> str:
    mod = sys.modules.get("mpi4py.MPI")         # only if the driver already loaded it
    if mod is None:
        return "unknown"
    try:
        return mod.Get_library_version().strip().splitlines()[0]
    except Exception:                           # a broken MPI: the message still helps
        return "unknown"


def check_world(size: int, environ=None) -> str | None:
    """None when COMM_WORLD's size agrees with the launcher, else the error to print."""
    found = detect(environ)
    if found is None or size != 1 or found[1] <= 1:
        return None
    la, want, evidence = found
    return (f"{la.name} started {'at least ' if evidence.split('=')[0] == la.rank_var else ''}"
            f"{want} processes ({evidence}) but MPI gives this one a world of 1 rank "
            f"(MPI library: {_library()}): every process would run the whole study into "
            f"the same file. Fix: {la.advice}. See runs/README.md.")
