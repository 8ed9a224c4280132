"""Writing an ensemble store (layout: pyflow.store.layout, docs/store.md).

Costs are linear in the run: a finished task is one file written once; a checkpoint
writes only what was sampled since the previous one (plus the O(N) state); a merge
rewrites only the small index OUT.h5 (attributes, config, one link per task), never
a task's data.
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import h5py
import numpy as np

from .layout import (DIGEST, SCHEMA, SCHEMA_VERSION, DamagedFile, StoreError, StoreFull,
                     atomic, checksum_options, no_space, parts_dir, running_file, seal,
                     search_file, segment_file, task_file, text, verify_attrs)

__all__ = ["create", "write_task", "write_search", "write_checkpoint", "read_checkpoint", "drop_checkpoint",
           "merge", "remove", "write_running", "read_running", "clear_running"]


def _write_header(fh, config_text: str, attrs: dict) -> None:
    for k, v in attrs.items():
        if k != DIGEST:
            fh.attrs[k] = v
    fh.attrs["schema"] = SCHEMA
    fh.attrs["schema_version"] = SCHEMA_VERSION
    seal(fh.create_dataset("config", data=config_text, dtype=h5py.string_dtype()))
    seal(fh)


def _write_arrays(parent, name: str, arrays: dict) -> None:
    """A group `name` of `parent` with one dataset per entry of `arrays`."""
    g = parent.create_group(name)
    for k, v in arrays.items():
        g.create_dataset(k, data=v, **checksum_options(v))


def create(path, config_text: str, provenance: dict) -> None:
    """A new, empty store (atomically)."""
    with atomic(path) as fh:
        _write_header(fh, config_text, provenance)
        fh.create_group("tasks")
    parts_dir(path).mkdir(exist_ok=True)


def _nbytes(tree) -> int:
    """The bytes of the arrays in a (nested) dict or list: what a file of them holds."""
    if isinstance(tree, dict):
        return sum(_nbytes(v) for v in tree.values())
    if isinstance(tree, (list, tuple)):
        return sum(_nbytes(v) for v in tree)
    return int(getattr(tree, "nbytes", 0))


def _identity(task) -> str:
    return json.dumps(task.params.identity(), sort_keys=True)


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
    a["params"] = _identity(task)
    a["method"] = getattr(task, "method", "euler")
    for part in ("traces", "snapshots", "final"):
        _write_arrays(g, part, result[part])
    if result.get("state") is not None:          # the full state, to extend t_max from
        _write_arrays(g, "state", result["state"])
    seal(g)


def write_task(path, task, result) -> None:
    """Record a finished task as its own file (atomically, fsynced); its checkpoint
    segments are then dropped."""
    parts_dir(path).mkdir(exist_ok=True)
    with atomic(task_file(path, task.task_id), _nbytes(result)) as fh:
        _write_task_group(fh.create_group("task"), task, result)
    drop_checkpoint(path, task)


def write_search(path, lines: list[dict]) -> None:
    """The drive search's record (pyflow.ensemble.searching.search_record), rewritten
    whole and atomically: it is small (one entry per probe)."""
    parts_dir(path).mkdir(exist_ok=True)
    with atomic(search_file(path)) as fh:
        seal(fh.create_dataset("lines", data=json.dumps(lines), dtype=h5py.string_dtype()))


def write_checkpoint(path, task, ck: dict) -> None:
    """One checkpoint segment: the samples and snapshots since the previous segment
    (ck['traces'] from index ck['trace_start'], ck['snap_*'] from ck['snap_start'])
    and the state to continue from (pyflow.ensemble.task.TaskRun.checkpoint)."""
    parts_dir(path).mkdir(exist_ok=True)
    n = task.params.N
    with atomic(segment_file(path, task.task_id, int(ck["seq"])), _nbytes(ck)) as fh:
        _write_arrays(fh, "state", ck["state"])
        _write_arrays(fh, "traces", ck["traces"])
        for k, a in (("snap_t", np.asarray(ck["snap_t"], dtype=np.float64)),
                     ("snap_pos", np.asarray(ck["snap_pos"], np.float64).reshape(-1, n, 2)),
                     ("snap_img", np.asarray(ck["snap_img"], np.int32).reshape(-1, n)),
                     ("snap_img_y", np.asarray(ck["snap_img_y"], np.int32).reshape(-1, n))):
            fh.create_dataset(k, data=a, **checksum_options(a))
        for k in ("seq", "trace_start", "snap_start", "checked"):
            fh.attrs[k] = int(ck[k])
        fh.attrs["wall_seconds"] = float(ck["wall_seconds"])
        fh.attrs["params"] = _identity(task)
        seal(fh)


def _segments(path, tid: str) -> list[Path]:
    d = parts_dir(path)
    legacy = d / f"ckpt_{tid}.h5"                   # schema 1: one whole-history file
    segs = sorted(d.glob(f"ckpt_{tid}.[0-9]*.h5"))
    return ([legacy] if legacy.exists() else []) + segs


def read_checkpoint(path, task) -> dict | None:
    """The task's checkpoint segments joined into one record (the state of the last),
    or None; a segment of other parameters or a gap between segments is an error."""
    segs = _segments(path, task.task_id)
    if not segs:
        return None
    ident = _identity(task)
    traces: dict = {}
    snaps = {"snap_t": [], "snap_pos": [], "snap_img": [], "snap_img_y": []}
    for f in segs:
        try:
            out = _read_segment(f, ident, traces, snaps)
        except OSError as exc:
            raise DamagedFile(f, str(exc)) from None
    out["traces"] = {k: np.concatenate(v) for k, v in traces.items()}
    out.update(snaps)
    return out


def _read_segment(f, ident, traces, snaps) -> dict:
    """One segment appended to traces and snaps (only once all of it was read); its
    state and counters."""
    with h5py.File(f, "r") as fh:
        verify_attrs(fh, f)
        if text(fh.attrs["params"]) != ident:
            raise StoreError(f"checkpoint {f} belongs to other parameters")
        have = sum(len(a) for a in traces.get("t", ()))
        start = int(fh.attrs.get("trace_start", 0))
        if start != have or int(fh.attrs.get("snap_start", 0)) != len(snaps["snap_t"]):
            raise StoreError(f"checkpoint {f} starts at sample {start}, the segments "
                             f"before it end at {have}: the checkpoint is incomplete")
        tr = {k: v[()] for k, v in fh["traces"].items()}
        sn = {k: fh[k][()] for k in snaps}
        out = {"state": {k: v[()] for k, v in fh["state"].items()},
               "checked": int(fh.attrs["checked"]),
               "wall_seconds": float(fh.attrs["wall_seconds"]),
               "seq": int(fh.attrs.get("seq", -1)) + 1}
    for k, v in tr.items():
        traces.setdefault(k, []).append(v)
    for k, v in sn.items():
        snaps[k].extend(v)
    return out


def drop_checkpoint(path, task) -> None:
    for f in _segments(path, task.task_id):
        f.unlink()


def _finished_files(path) -> dict[str, Path]:
    d = parts_dir(path)
    if not d.exists():
        return {}
    return {f.name[len("task_"):-len(".h5")]: f for f in sorted(d.glob("task_*.h5"))}


def merge(path, provenance_update: dict | None = None, config_text: str | None = None,
          rewrite: bool = False) -> int:
    """Rewrite the index OUT.h5 (atomically) so that it links every finished task;
    returns the number of tasks newly linked.  Task data is never copied, except the
    embedded groups of a schema-1 index, which are carried over once as they are.
    config_text replaces the stored config (an extension of t_max: --extend); rewrite:
    even when nothing is new (a task file was set aside: its link goes)."""
    path = Path(path)
    files = _finished_files(path)
    with h5py.File(path, "r") as src:
        linked = set(src["tasks"])
        new = [t for t in files if t not in linked]
        if not new and not provenance_update and config_text is None and not rewrite:
            return 0
        with atomic(path) as dst:
            _write_header(dst, text(src["config"][()]) if config_text is None else config_text,
                          {**dict(src.attrs), **(provenance_update or {})})
            tasks = dst.create_group("tasks")
            for name in src["tasks"]:
                link = src["tasks"].get(name, getlink=True)
                if name not in files and isinstance(link, h5py.HardLink):
                    src.copy(src["tasks"][name], tasks, name)     # schema 1, embedded
            for name, f in files.items():
                tasks[name] = h5py.ExternalLink(os.path.relpath(f, path.parent), "/task")
    return len(new)


def write_running(path, record: dict) -> None:
    """The run's in-flight record (which rank holds which task), replaced atomically:
    if the run dies without a clean stop, the next one says what was lost."""
    f = running_file(path)
    tmp = f.with_name(f.name + f".tmp{os.getpid()}")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(record, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, f)
    except OSError as exc:
        if tmp.exists():
            tmp.unlink()
        if no_space(exc):
            raise StoreFull(f) from None
        raise


def read_running(path) -> dict | None:
    """The in-flight record a run left (None: none, or not readable)."""
    try:
        return json.loads(running_file(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def clear_running(path) -> None:
    f = running_file(path)
    if f.exists():
        f.unlink()


def remove(path) -> None:
    """Delete a store: the index and its parts (for --force)."""
    if Path(path).exists():
        Path(path).unlink()
    d = parts_dir(path)
    if d.exists():
        shutil.rmtree(d)
