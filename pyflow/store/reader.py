"""Reading an ensemble store: the only code that knows its HDF5 paths.

    with pyflow.store.open("OUT.h5") as ens:
        for rec in ens:                      # TaskRecords, in task-id order
            rec.params, rec.status, rec.traces["drag_x"], rec.energy, rec.snapshots.t
        ens.select(phi=[1.2], f_ext=[1e-3])

A TaskRecord reads its attributes when made and its arrays when first asked for, so
opening a store of thousands of tasks reads only the index, and a reduction over all
of them holds one task's arrays at a time.
"""
from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from ..engine.geometry import Geometry
from ..engine.observables import total_energy
from ..engine.params import SCENE_DEFAULTS, Params
from .layout import (READABLE_VERSIONS, SCHEMA, DamagedFile, StoreError, parts_dir,
                     search_file, text, verify_attrs)

__all__ = ["Ensemble", "TaskRecord", "Snapshots", "FinalState", "SearchLine", "SearchProbe",
           "open"]

#: the per-sample traces of every task (t, the energy parts, drag, mean velocity, the
#: largest displacement since the previous sample, the largest force, contacts, the
#: friction solve's iterations per step; stores made before friction lack cg_iters and
#: read it as zeros: no solve ran)
TRACE_NAMES = ("t", "e_pair", "e_wall", "e_obs", "drag_x", "drag_y", "v_x", "v_y",
               "max_disp", "f_max", "contacts", "cg_iters")


class _Source:
    """Where one task's group lives: a task file, or (schema 1) a group of the index."""

    def __init__(self, index: h5py.File | None, name: str, file: Path | None):
        self.index, self.name, self.file = index, name, file

    def read(self, fn):
        """fn(group) with the task's group open; DamagedFile naming the task when its
        file is truncated, fails a checksum or lacks its group."""
        if self.file is None:
            return fn(self.index["tasks"][self.name])
        try:
            with h5py.File(self.file, "r") as fh:
                if "task" not in fh:
                    raise DamagedFile(self.file, f"task {self.name}: no /task group")
                return fn(fh["task"])
        except OSError as exc:
            raise DamagedFile(self.file, f"task {self.name}: {exc}") from None


@dataclass(frozen=True)
class Snapshots:
    t: np.ndarray            # (S,)
    positions: np.ndarray    # (S, N, 2), x wrapped (and y in the bulk box)
    image: np.ndarray        # (S, N) periods crossed in x
    image_y: np.ndarray      # (S, N) periods crossed in y (bulk box only; else 0)

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True)
class FinalState:
    positions: np.ndarray
    image: np.ndarray
    image_y: np.ndarray
    diameters: np.ndarray
    box: np.ndarray


@dataclass(frozen=True)
class SearchProbe:
    """One completed probe of a drive search and the decision taken after it: its
    drive, realizations r0 .. r0 + runs - 1, the counts (flowing counts undecided
    runs, as the fixed scan does; decided leaves failed and unstable runs out), the
    estimate and 95% interval of f_c after it (NaN: not yet estimable or open), and
    the next drive (NaN when the search stopped after this probe)."""

    f_ext: float
    r0: int
    runs: int
    flowing: int
    decided: int
    f_c: float
    low: float
    high: float
    next_f_ext: float


@dataclass(frozen=True)
class SearchLine:
    """The drive search of one line of a searched store (pyflow/ensemble/search.py):
    the line's parameters (f_ext: the bracket's low end, a placeholder) and method,
    its completed probes, `stopped` ('converged', 'budget', 'below', 'above'; '' while
    it goes on), the f_c estimate and interval of its last decision, and the
    core-seconds its finished tasks took (wall time of their kernel calls: a figure of
    this machine, not of the physics)."""

    line: int
    params: Params
    method: str
    probes: tuple
    stopped: str
    f_c: float
    low: float
    high: float
    core_seconds: float

    @property
    def runs(self) -> int:
        return sum(p.runs for p in self.probes)


def _nan(v) -> float:
    return math.nan if v is None else float(v)


class TaskRecord:
    """One finished task of a store (see the module docstring).  default_method is the
    method of records written before tasks recorded theirs (the store's [run] method)."""

    def __init__(self, source: _Source, default_method: str = "euler"):
        self._src = source
        self._traces = None
        def head(g):
            verify_attrs(g, source.file or "the index")
            return dict(g.attrs), "state" in g
        a, self.has_state = source.read(head)
        self.task_id = source.name
        self.status = text(a["status"])
        self.error = text(a["error"])
        self.method = text(a["method"]) if "method" in a else default_method
        for k in ("arrest_time", "detect_time", "t_end", "wall_seconds"):
            setattr(self, k, float(a[k]))
        for k in ("steps", "n_builds", "cell", "realization", "task_index", "seed_entropy"):
            setattr(self, k, int(a[k]))
        self.seed_spawn_key = tuple(int(v) for v in np.asarray(a["seed_spawn_key"]))
        # stores leave the seed-code switches out at their defaults (Params.identity)
        self.params = Params.from_dict({**SCENE_DEFAULTS, **json.loads(text(a["params"]))})

    def __repr__(self) -> str:
        return f"TaskRecord({self.task_id}, {self.status})"

    @property
    def traces(self) -> dict[str, np.ndarray]:
        """{name: per-sample array} (TRACE_NAMES), read once."""
        if self._traces is None:
            tr = self._src.read(lambda g: {k: v[()] for k, v in g["traces"].items()})
            if "cg_iters" not in tr and "t" in tr:
                tr["cg_iters"] = np.zeros(len(tr["t"]))
            self._traces = tr
        return self._traces

    @property
    def energy(self) -> np.ndarray:
        """The total potential energy per sample, e_pair + e_wall + e_obs."""
        return total_energy(self.traces)

    @property
    def snapshots(self) -> Snapshots:
        return self._src.read(lambda g: Snapshots(
            *(g["snapshots"][k][()] for k in ("t", "positions", "image", "image_y"))))

    def snapshot_chunks(self, start: int = 0, stop: int | None = None, chunk: int = 64):
        """The snapshots start .. stop - 1 as Snapshots of at most `chunk` each, read
        one chunk at a time (memory bounded by the chunk, for movies of long runs)."""
        n = len(self.snapshot_times)
        stop = n if stop is None else min(int(stop), n)
        if chunk < 1:
            raise ValueError(f"chunk = {chunk!r}: allowed range chunk >= 1")
        for a in range(int(start), stop, chunk):
            b = min(a + chunk, stop)
            yield self._src.read(lambda g: Snapshots(
                *(g["snapshots"][k][a:b] for k in ("t", "positions", "image", "image_y"))))

    @property
    def snapshot_times(self) -> np.ndarray:
        return self._src.read(lambda g: g["snapshots/t"][()])

    @property
    def final(self) -> FinalState:
        return self._src.read(lambda g: FinalState(
            *(g["final"][k][()] for k in ("positions", "image", "image_y", "diameters",
                                          "box"))))

    @property
    def state(self) -> dict[str, np.ndarray] | None:
        """The full Simulation state at t_end (get_state: x, img, xref, xs, ctr, est,
        diameters, v), or None for a record written before finished tasks kept it."""
        if not self.has_state:
            return None
        return self._src.read(lambda g: {k: v[()] for k, v in g["state"].items()})

    @property
    def box(self) -> tuple[float, float]:
        return tuple(float(v) for v in self._src.read(lambda g: g["final/box"][()]))

    @property
    def geometry(self) -> Geometry:
        return Geometry.of(self.params, self.box)

    def arrays(self) -> dict[str, np.ndarray]:
        """Every array of the task by its path ('traces/t', 'final/box', 'state/x'
        where the record has its state, ...), for comparisons bit for bit."""
        def read(g):
            return {f"{part}/{k}": v[()] for part in ("traces", "snapshots", "final", "state")
                    if part in g for k, v in g[part].items()}
        return self._src.read(read)

    def matches(self, **criteria) -> bool:
        """True when every criterion parameter=values holds (floats to 1e-9)."""
        for k, vals in criteria.items():
            if not hasattr(self.params, k):
                raise StoreError(f"select {k}: no such parameter (one of "
                                 f"{', '.join(sorted(self.params.to_dict()))})")
            v = getattr(self.params, k)
            vals = vals if isinstance(vals, (list, tuple, set)) else [vals]
            if not any(_same(v, u) for u in vals):
                return False
        return True


def _config_method(config_text: str) -> str:
    """[run] method of a stored config when it is one string (records written before
    tasks recorded their method ran with it), else 'euler' (the default)."""
    try:
        m = tomllib.loads(config_text).get("run", {}).get("method", "euler")
    except tomllib.TOMLDecodeError:
        return "euler"
    return m if isinstance(m, str) else "euler"


def _same(v, u) -> bool:
    if isinstance(v, bool) or isinstance(u, bool) or not isinstance(v, (int, float)):
        return v == u
    return isinstance(u, (int, float)) and math.isclose(v, u, rel_tol=1e-9, abs_tol=0.0)


class Ensemble:
    """A store opened for reading: the index plus every finished task file (also
    those a killed run wrote but did not link yet).  Use as a context manager."""

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.exists():
            raise StoreError(f"{self.path}: no such file")
        try:
            self._fh = h5py.File(self.path, "r")
        except OSError as exc:
            raise StoreError(f"{self.path} is not an HDF5 file ({exc})") from None
        try:
            self._read_index()
        except Exception:
            self.close()
            raise

    def _read_index(self) -> None:
        fh = self._fh
        if text(fh.attrs.get("schema", "")) != SCHEMA:
            raise StoreError(f"{self.path} is not a pyflow ensemble file (schema "
                             f"{text(fh.attrs.get('schema', 'missing'))!r})")
        v = fh.attrs.get("schema_version")
        if v is None or int(v) not in READABLE_VERSIONS:
            raise StoreError(f"{self.path}: schema_version {v if v is None else int(v)} is not one this pyflow "
                             f"reads ({', '.join(map(str, READABLE_VERSIONS))}); use the "
                             "pyflow version that wrote it")
        self.schema_version = int(v)
        self.provenance = {k: (text(x) if isinstance(x, (bytes, str)) else x)
                           for k, x in fh.attrs.items()}
        verify_attrs(fh, self.path)
        verify_attrs(fh["config"], self.path)
        self.config_text = text(fh["config"][()])
        self._method = _config_method(self.config_text)
        self._sources: dict[str, _Source] = {}
        for name in fh["tasks"]:
            if isinstance(fh["tasks"].get(name, getlink=True), h5py.HardLink):
                self._sources[name] = _Source(fh, name, None)
        d = parts_dir(self.path)
        for f in (sorted(d.glob("task_*.h5")) if d.exists() else []):
            name = f.name[len("task_"):-len(".h5")]
            self._sources[name] = _Source(None, name, f)
        missing = [n for n in fh["tasks"] if n not in self._sources]
        if missing:
            raise StoreError(f"{self.path}: the index links {len(missing)} task file(s) that "
                             f"are not in {d} (e.g. {missing[0]}); keep OUT.h5 and "
                             "OUT.h5.parts/ together")

    @property
    def searches(self) -> list[SearchLine] | None:
        """The drive search's lines (SearchLine), or None for a fixed scan's store."""
        f = search_file(self.path)
        if not f.exists():
            return None
        try:
            with h5py.File(f, "r") as fh:
                verify_attrs(fh["lines"], f)
                lines = json.loads(text(fh["lines"][()]))
        except (OSError, KeyError, ValueError) as exc:
            raise DamagedFile(f, f"the search record is not readable: {exc}") from None
        return [SearchLine(
            line=int(d["line"]),
            params=Params.from_dict({**SCENE_DEFAULTS, **d["params"]}),
            method=str(d["method"]),
            probes=tuple(SearchProbe(float(p["f_ext"]), int(p["r0"]), int(p["runs"]),
                                     int(p["flowing"]), int(p["decided"]), _nan(p["f_c"]),
                                     _nan(p["low"]), _nan(p["high"]), _nan(p["next_f_ext"]))
                         for p in d["probes"]),
            stopped=str(d["stopped"]), f_c=_nan(d["f_c"]), low=_nan(d["low"]),
            high=_nan(d["high"]), core_seconds=float(d["core_seconds"])) for d in lines]

    @property
    def task_ids(self) -> list[str]:
        return sorted(self._sources)

    @property
    def checkpoints(self) -> list[str]:
        """Ids of the tasks in flight (checkpointed, not finished)."""
        d = parts_dir(self.path)
        ids = {f.name[len("ckpt_"):].split(".")[0] for f in d.glob("ckpt_*.h5")} \
            if d.exists() else set()
        return sorted(ids - set(self._sources))

    def __len__(self) -> int:
        return len(self._sources)

    def __contains__(self, tid) -> bool:
        return tid in self._sources

    def __getitem__(self, tid: str) -> TaskRecord:
        if tid not in self._sources:
            raise KeyError(f"task {tid!r} is not in {self.path} ({len(self)} tasks, e.g. "
                           f"{self.task_ids[:3]})")
        # not cached: a record holds its arrays
        return TaskRecord(self._sources[tid], self._method)

    def get(self, tid: str):
        return self[tid] if tid in self else None

    def __iter__(self):
        for tid in self.task_ids:
            yield self[tid]

    def select(self, **criteria) -> list[TaskRecord]:
        """The records whose parameters match (parameter=value or list of values)."""
        return [r for r in self if r.matches(**criteria)]

    def close(self) -> None:
        if getattr(self, "_fh", None) is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def open(path) -> Ensemble:  # noqa: A001 - the reader's verb, as the issue names it
    """Open a store for reading (StoreError if it is not one this pyflow reads)."""
    return Ensemble(path)
