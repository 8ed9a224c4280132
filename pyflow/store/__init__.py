"""The HDF5 layout of an ensemble: the one place that reads and writes it.

Layout (schema "pyflow.ensemble", version 1; docs/store.md):

    OUT.h5                    attrs: provenance (package, git commit, compiler, MPI...)
      config                  the TOML text of the run (string dataset)
      tasks/<task_id>/        attrs: status, error, seed, params, arrest time, ...
        traces/<name>         per-sample traces (t, energy parts, drag, velocity, ...)
        snapshots/t, positions, image, image_y
        final/positions, image, image_y, diameters, box
    OUT.h5.parts/             while a run is in flight (or after a hard kill):
      task_<id>.h5            finished tasks not yet merged into OUT.h5
      ckpt_<id>.h5            the last checkpoint of each unfinished task

Every file is written to a temporary name, fsynced and renamed into place, so a kill
at any moment leaves each file either as it was or complete: OUT.h5 always opens and
no finished task is lost.  Finished tasks are merged into OUT.h5 when the run ends or
is interrupted cleanly, and on the next run of the same command.
"""
from __future__ import annotations

import json
import os
import shutil
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np

SCHEMA = "pyflow.ensemble"
SCHEMA_VERSION = 1

__all__ = ["SCHEMA", "SCHEMA_VERSION", "StoreError", "Ensemble", "parts_dir", "create",
           "write_task", "write_checkpoint", "read_checkpoint", "merge", "open_ensemble",
           "stored_config"]


class StoreError(RuntimeError):
    pass


def parts_dir(path: Path) -> Path:
    return Path(str(path) + ".parts")


@contextmanager
def _atomic(path: Path):
    """Open an HDF5 file for writing under a temporary name; rename on success."""
    path = Path(path)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    try:
        with h5py.File(tmp, "w") as fh:
            yield fh
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
        dfd = os.open(path.parent, os.O_RDONLY)   # make the rename itself durable
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    finally:
        if tmp.exists():
            tmp.unlink()


def _str(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


# ---- writing ------------------------------------------------------------------------

def create(path: Path, config_text: str, provenance: dict) -> None:
    """A new, empty ensemble file (atomically)."""
    with _atomic(path) as fh:
        _write_header(fh, config_text, provenance)
        fh.create_group("tasks")
    parts_dir(path).mkdir(exist_ok=True)


def _write_header(fh, config_text, provenance):
    fh.attrs["schema"] = SCHEMA
    fh.attrs["schema_version"] = SCHEMA_VERSION
    for k, v in provenance.items():
        fh.attrs[k] = v
    fh.create_dataset("config", data=config_text, dtype=h5py.string_dtype())


def _write_arrays(parent, name: str, arrays: dict) -> None:
    """A group `name` of `parent` with one dataset per entry of `arrays`."""
    g = parent.create_group(name)
    for k, v in arrays.items():
        g.create_dataset(k, data=v)


def _write_task_group(g, task, result) -> None:
    a = g.attrs
    for k in ("status", "error"):
        a[k] = result[k]
    for k in ("arrest_time", "detect_time", "t_end", "wall_seconds"):
        a[k] = float(result[k])
    for k in ("steps", "n_builds"):
        a[k] = int(result[k])
    a["task_index"] = task.index
    a["cell"] = task.cell
    a["realization"] = task.realization
    a["seed_entropy"] = task.seed_entropy
    a["seed_spawn_key"] = np.asarray(task.seed_key, dtype=np.int64)
    a["params"] = json.dumps(task.params.identity(), sort_keys=True)
    for k, v in task.params.identity().items():
        a["param_" + k] = v
    for part in ("traces", "snapshots", "final"):
        _write_arrays(g, part, result[part])


def write_task(path: Path, task, result) -> None:
    """Record a finished task in the parts folder (atomically, fsynced)."""
    d = parts_dir(path)
    d.mkdir(exist_ok=True)
    with _atomic(d / f"task_{task.task_id}.h5") as fh:
        _write_task_group(fh.create_group("task"), task, result)
    ck = d / f"ckpt_{task.task_id}.h5"
    if ck.exists():
        ck.unlink()


def write_checkpoint(path: Path, task, ck: dict) -> None:
    d = parts_dir(path)
    d.mkdir(exist_ok=True)
    with _atomic(d / f"ckpt_{task.task_id}.h5") as fh:
        _write_arrays(fh, "state", ck["state"])
        _write_arrays(fh, "traces", ck["traces"])
        n = task.params.N
        fh.create_dataset("snap_t", data=np.asarray(ck["snap_t"], dtype=np.float64))
        fh.create_dataset("snap_pos", data=np.asarray(ck["snap_pos"], np.float64).reshape(-1, n, 2))
        fh.create_dataset("snap_img", data=np.asarray(ck["snap_img"], np.int32).reshape(-1, n))
        fh.create_dataset("snap_img_y",
                          data=np.asarray(ck["snap_img_y"], np.int32).reshape(-1, n))
        fh.attrs["checked"] = ck["checked"]
        fh.attrs["wall_seconds"] = ck["wall_seconds"]
        fh.attrs["params"] = json.dumps(task.params.identity(), sort_keys=True)


def read_checkpoint(path: Path, task) -> dict | None:
    f = parts_dir(path) / f"ckpt_{task.task_id}.h5"
    if not f.exists():
        return None
    with h5py.File(f, "r") as fh:
        if _str(fh.attrs["params"]) != json.dumps(task.params.identity(), sort_keys=True):
            raise StoreError(f"checkpoint {f} belongs to other parameters")
        return {"state": {k: v[()] for k, v in fh["state"].items()},
                "traces": {k: v[()] for k, v in fh["traces"].items()},
                "snap_t": list(fh["snap_t"][()]), "snap_pos": list(fh["snap_pos"][()]),
                "snap_img": list(fh["snap_img"][()]), "snap_img_y": list(fh["snap_img_y"][()]),
                "checked": int(fh.attrs["checked"]),
                "wall_seconds": float(fh.attrs["wall_seconds"])}


def merge(path: Path, provenance_update: dict | None = None) -> int:
    """Merge finished tasks from the parts folder into OUT.h5 (rewritten atomically),
    remove what was merged; returns the number of tasks merged."""
    d = parts_dir(path)
    parts = sorted(d.glob("task_*.h5")) if d.exists() else []
    if not parts and not provenance_update:
        return 0
    with h5py.File(path, "r") as src, _atomic(path) as dst:
        for k, v in src.attrs.items():
            dst.attrs[k] = v
        for k, v in (provenance_update or {}).items():
            dst.attrs[k] = v
        src.copy(src["config"], dst, "config")
        tasks = dst.create_group("tasks")
        for name in src["tasks"]:
            src.copy(src["tasks"][name], tasks, name)
        for f in parts:
            name = f.stem[len("task_"):]
            with h5py.File(f, "r") as pf:
                if name in tasks:
                    del tasks[name]
                pf.copy(pf["task"], tasks, name)
    for f in parts:
        f.unlink()
    if d.exists() and not any(d.iterdir()):
        d.rmdir()
    return len(parts)


def stored_config(path: Path) -> str:
    with h5py.File(path, "r") as fh:
        if _str(fh.attrs.get("schema", "")) != SCHEMA:
            raise StoreError(f"{path} is not a pyflow ensemble file")
        return _str(fh["config"][()])


def remove(path: Path) -> None:
    """Delete an ensemble file and its parts (for --force)."""
    if Path(path).exists():
        Path(path).unlink()
    d = parts_dir(path)
    if d.exists():
        shutil.rmtree(d)


# ---- reading ------------------------------------------------------------------------

class Ensemble:
    """Read access to an ensemble: OUT.h5 plus any finished parts not merged yet.

    tasks: {task_id: h5py.Group} (open while the Ensemble is open: use `with`).
    """

    def __init__(self, path):
        self.path = Path(path)
        self._files = []
        fh = h5py.File(self.path, "r")
        self._files.append(fh)
        if _str(fh.attrs.get("schema", "")) != SCHEMA:
            self.close()
            raise StoreError(f"{path} is not a pyflow ensemble file")
        self.attrs = dict(fh.attrs)
        self.config_text = _str(fh["config"][()])
        self.tasks = {name: fh["tasks"][name] for name in fh["tasks"]}
        d = parts_dir(self.path)
        if d.exists():
            for f in sorted(d.glob("task_*.h5")):
                pf = h5py.File(f, "r")
                self._files.append(pf)
                self.tasks[f.stem[len("task_"):]] = pf["task"]
        self.checkpoints = sorted(p.stem[len("ckpt_"):] for p in d.glob("ckpt_*.h5")) \
            if d.exists() else []

    def close(self):
        for f in self._files:
            f.close()
        self._files = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def open_ensemble(path) -> Ensemble:
    return Ensemble(path)
