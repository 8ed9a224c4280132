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
from ..schema import rules
from .config import EnsembleConfig
from .tables import RunTable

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
    """The config's meaning (not its comments or layout), for resume checks: the cells'
    identities and every [run] key its rule reads (canon 'always'; 'changed': only
    where it differs from the default, so stores made before the key existed keep their
    meaning), with the snapshot times resolved, and [arrest], [monitor], [search]."""
    out = {"cells": [p.identity() for p in cfg.cells]}
    for f, r in rules(RunTable):
        if r.canon == "never":
            continue
        value = getattr(cfg, f.name)
        if r.canon == "always" or value != f.default:
            out[f.name] = value
    out.update(snapshot_times=list(cfg.snapshot_times),
               # a single method as itself (stores made before method scans); a scan as
               # its list (the cells then repeat per method)
               method=list(cfg.methods) if cfg.method_scan else cfg.method,
               arrest=vars(cfg.arrest), monitor=cfg.monitor)
    if cfg.search is not None:
        out["search"] = vars(cfg.search)
    return json.dumps(out, sort_keys=True)


# ---- the run ------------------------------------------------------------------------
