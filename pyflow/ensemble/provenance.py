"""What every store records about how it was made (its header attributes), and the
config's meaning for resume checks."""
from __future__ import annotations

import datetime as _dt
import json
import platform
import subprocess
from pathlib import Path

import numpy as np

from .. import __version__, _buildinfo, store
from ..engine.simulation import CG_MAXITER
from .config import EnsembleConfig

__all__ = ["provenance", "canonical", "now", "git_commit"]


def _mpi_library(MPI) -> str:
    if MPI is None:
        return "none (serial)"
    return MPI.Get_library_version().strip().splitlines()[0]


def git_commit() -> str:
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"],
                             capture_output=True, text=True, timeout=5)
        if out.returncode == 0:
            dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain",
                                    "--untracked-files=no"], capture_output=True,
                                   text=True, timeout=5).stdout.strip()
            return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return "unknown"


def now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def provenance(MPI, size: int) -> dict:
    return {"package": "pyflow", "package_version": __version__, "git_commit": git_commit(),
            "compiler": _buildinfo.FC, "buildtype": _buildinfo.BUILDTYPE,
            "compiler_flags": f"-O{_buildinfo.OPTIMIZATION} {_buildinfo.FFLAGS}".strip(),
            "march_native": _buildinfo.NATIVE, "mpi_library": _mpi_library(MPI),
            "mpi_size": size, "host": platform.node(), "python": platform.python_version(),
            "numpy": np.__version__, "h5py": store.H5PY_VERSION, "started": now(),
            "finished": ""}


def canonical(cfg: EnsembleConfig) -> str:
    """The config's meaning (not its comments or layout), for resume checks."""
    return json.dumps({"cells": [p.identity() for p in cfg.cells],
                       "realizations": cfg.realizations, "t_max": cfg.t_max,
                       "seed": cfg.seed, "energy_every": cfg.energy_every,
                       "snapshot_times": list(cfg.snapshot_times),
                       "checkpoint_every": cfg.checkpoint_every, "skin": cfg.skin,
                       "arrest": vars(cfg.arrest),
                       # a single method as before (stores made before resume); a scan
                       # as its list (the cells then repeat per method)
                       "method": list(cfg.methods) if cfg.method_scan else cfg.method,
                       "stability": cfg.stability, "monitor": cfg.monitor,
                       # only where it differs from the default: stores made before it
                       # existed keep their meaning
                       **({"cg_maxiter": cfg.cg_maxiter}
                          if cfg.cg_maxiter != CG_MAXITER else {}),
                       **({"search": vars(cfg.search)} if cfg.search is not None else {})},
                      sort_keys=True)


# ---- the run ------------------------------------------------------------------------
