"""One realization of an ensemble, run in chunks with checkpoints (no MPI here).

A chunk is one kernel call of many steps.  Chunk ends fall on absolute step numbers
(multiples of the chunk length, snapshot and checkpoint steps, t_max), so a run
resumed from a checkpoint meets the same chunk ends, takes the same decisions and
produces the same bits as one never interrupted.
"""
from __future__ import annotations

import math
import time
import traceback
from dataclasses import dataclass, field

import numpy as np

from .arrest import final_status, first_arrest
from .config import EnsembleConfig, Task
from ..engine.observables import total_energy
from ..store import TRACE_NAMES
from ..engine.simulation import Simulation, SimulationError

__all__ = ["TRACE_KEYS", "TaskRun", "Stopped", "chunk_steps", "chunk_end"]

#: per-sample traces kept for every task (named once, by the store's layout)
TRACE_KEYS = TRACE_NAMES


class TraceBuffer:
    """Per-sample traces in arrays that grow by doubling: appending a chunk costs its
    own length (amortised), so a run's traces cost O(run length) in all."""

    def __init__(self, capacity: int = 64):
        self.n = 0
        self._a = {k: np.zeros(max(1, capacity), np.int64 if k == "contacts" else np.float64)
                   for k in TRACE_KEYS}

    def append(self, new: dict) -> None:
        m = len(new["t"])
        cap = len(self._a["t"])
        if self.n + m > cap:
            cap = max(2 * cap, self.n + m)
            for k, a in self._a.items():
                b = np.zeros(cap, a.dtype)
                b[:self.n] = a[:self.n]
                self._a[k] = b
        for k in TRACE_KEYS:
            self._a[k][self.n:self.n + m] = new[k]
        self.n += m

    def view(self, start: int = 0) -> dict:
        """{name: samples start .. n} (views, no copy)."""
        return {k: a[start:self.n] for k, a in self._a.items()}

    def __len__(self) -> int:
        return self.n


class Stopped(Exception):
    """Raised inside a run when the driver asked it to stop (signal)."""


def chunk_steps(cfg: EnsembleConfig, p, rule=None) -> int:
    """Steps per kernel call: about 2 million particle-steps (tens of ms), at most half
    an arrest window (of `rule`, default the config's), at least one sample interval."""
    k = cfg.steps(p, cfg.energy_every)
    w = cfg.steps(p, (cfg.arrest if rule is None else rule).window)
    return max(k, min(w // 2, 2_000_000 // p.N))


def chunk_end(cfg: EnsembleConfig, p, step: int, end: int, rule=None) -> int:
    """The first chunk end after `step` of a run of `p` ending at step `end`, under the
    arrest `rule` (default the config's): the next multiple of the chunk length or of
    the checkpoint interval, snapshot step or `end`.  A run stops at the end of the
    chunk in which its rule fired (pyflow/ensemble/reading_time.py reads that stop)."""
    chunk = chunk_steps(cfg, p, rule)
    ckpt = cfg.steps(p, cfg.checkpoint_every)
    cands = [end, (step // chunk + 1) * chunk, (step // ckpt + 1) * ckpt]
    cands += [cfg.steps(p, t) for t in cfg.snapshot_times]
    return min(c for c in cands if c > step)


@dataclass
class TaskRun:
    """The evolving record of one task; `advance` runs it to its next chunk end."""

    cfg: EnsembleConfig
    task: Task
    sim: Simulation = field(init=False)
    buffer: TraceBuffer = field(init=False)
    snap_t: list = field(default_factory=list)
    snap_pos: list = field(default_factory=list)
    snap_img: list = field(default_factory=list)
    snap_img_y: list = field(default_factory=list)
    status: str = "running"
    error: str = ""
    arrest_time: float = float("nan")
    detect_time: float = float("nan")
    wall_seconds: float = 0.0
    _checked: int = 0
    _seq: int = 0              # next checkpoint segment
    _ck_samples: int = 0       # samples and snapshots already in earlier segments
    _ck_snaps: int = 0

    def __post_init__(self):
        p = self.task.params
        self.buffer = TraceBuffer(int(self.cfg.t_max / self.cfg.energy_every) + 2)
        try:
            self.sim = Simulation(p, seed=self.task.seed_sequence(),
                                  numerics=self.cfg.numerics(self.task.method))
        except ValueError as exc:      # e.g. this seed's diameters: recorded, never fatal
            self.sim, self.status, self.error = None, "failed", str(exc)
            return
        self._good = self.sim.get_state()
        self._k = self.cfg.steps(p, self.cfg.energy_every)
        self._m = self.cfg.steps(p, self.cfg.arrest.window) // self._k
        self._end = self.cfg.steps(p, self.cfg.t_max)
        self._snaps = [self.cfg.steps(p, t) for t in self.cfg.snapshot_times]
        self._ckpt = self.cfg.steps(p, self.cfg.checkpoint_every)

    # ---- state -------------------------------------------------------------------
    @property
    def step(self) -> int:
        return self.sim.step if self.sim is not None else 0

    @property
    def traces(self) -> dict:
        """{name: sampled values so far} (views into the buffer)."""
        return self.buffer.view()

    @property
    def done(self) -> bool:
        return self.status != "running"

    def checkpoint(self) -> dict:
        """The next checkpoint segment: the samples and snapshots since the previous
        segment and everything needed to continue exactly (Simulation.get_state);
        store.read_checkpoint joins the segments again.  Each call starts a new
        segment, so the checkpoints of a run cost O(run length) in all."""
        i, j = self._ck_samples, self._ck_snaps
        ck = {"state": self.sim.get_state(),
              "traces": {k: v.copy() for k, v in self.buffer.view(i).items()},
              "trace_start": i, "snap_start": j, "seq": self._seq,
              "snap_t": self.snap_t[j:], "snap_pos": self.snap_pos[j:],
              "snap_img": self.snap_img[j:], "snap_img_y": self.snap_img_y[j:],
              "checked": self._checked, "wall_seconds": self.wall_seconds}
        self._seq += 1
        self._ck_samples, self._ck_snaps = len(self.buffer), len(self.snap_t)
        return ck

    def restore(self, ck: dict) -> None:
        """Continue from store.read_checkpoint's joined record, or from a finished
        record being extended to a longer t_max (ck['from_record'], built by
        pyflow.ensemble.extend.resume_point: its samples are in no checkpoint segment
        yet, so the first segment written from here holds the whole history)."""
        self.sim.set_state(ck["state"])
        self.buffer = TraceBuffer(len(ck["traces"]["t"]) + self._end // self._k + 2)
        self.buffer.append({k: np.asarray(v) for k, v in ck["traces"].items()})
        self.snap_t, self.snap_pos, self.snap_img = (list(ck["snap_t"]), list(ck["snap_pos"]),
                                                     list(ck["snap_img"]))
        self.snap_img_y = list(ck["snap_img_y"])
        self._checked = int(ck["checked"])
        self.wall_seconds = float(ck["wall_seconds"])
        self._seq = int(ck["seq"])
        self._ck_samples, self._ck_snaps = len(self.buffer), len(self.snap_t)
        if ck.get("from_record"):
            self._ck_samples = self._ck_snaps = 0
        self._good = self.sim.get_state()

    # ---- running -----------------------------------------------------------------
    def next_stop(self) -> int:
        return chunk_end(self.cfg, self.task.params, self.step, self._end)

    def at_checkpoint(self) -> bool:
        return not self.done and self.step % self._ckpt == 0

    def advance(self) -> None:
        """Run to the next chunk end and update the record; never raises for the
        physics (an unstable run becomes status 'unstable' with its last good state)."""
        if self.done:
            return
        t0 = time.perf_counter()
        try:
            if self.step == 0 and 0 in self._snaps and not self.snap_t:
                self._snapshot()
            self._good = self.sim.get_state()
            s = self.sim.run(self.next_stop() - self.step, sample_every=self._k)
            self._append(s)
            if self.step in self._snaps:
                self._snapshot()
            self._classify()
        except SimulationError as exc:
            self.status, self.error = "unstable", str(exc)
            self.sim.set_state(self._good)
        except Exception:                         # noqa: BLE001 - recorded, never lost
            self.status, self.error = "failed", traceback.format_exc()
        finally:
            self.wall_seconds += time.perf_counter() - t0

    def _append(self, s) -> None:
        new = {"t": s.t, "e_pair": s.e_pair, "e_wall": s.e_wall, "e_obs": s.e_obs,
               "drag_x": s.drag_x, "drag_y": s.drag_y, "v_x": s.v_x, "v_y": s.v_y,
               "max_disp": s.max_disp, "f_max": s.f_max, "contacts": s.contacts,
               "cg_iters": s.cg_iters}
        self.buffer.append(new)

    def _snapshot(self) -> None:
        pos, img = self.sim.wrapped_with_images()
        self.snap_t.append(self.sim.time)
        self.snap_pos.append(pos)
        self.snap_img.append(img[:, 0])                    # periods crossed in x
        self.snap_img_y.append(img[:, 1])                  # in y (bulk box only)

    def energy(self) -> np.ndarray:
        return total_energy(self.traces)

    def _classify(self) -> None:
        rule, p = self.cfg.arrest, self.task.params
        k = first_arrest(self.energy(), self.traces["max_disp"], self._m, rule,
                         start=self._checked)
        self._checked = max(self._checked, len(self.traces["t"]))
        if k is not None:
            self.status = "arrested"
            self.detect_time = float(self.traces["t"][k])
            self.arrest_time = self.detect_time - self._m * self._k * p.dt
        elif self.step >= self._end:
            v = self.traces["v_x"] * (1.0 if p.f_ext >= 0 else -1.0)
            self.status = final_status(v, self._m, p.f_ext, p.zeta, rule)

    def run_to_end(self, should_stop=lambda: False, on_checkpoint=lambda run: None) -> None:
        """Advance until done; checkpoints go to on_checkpoint; should_stop() -> True
        raises Stopped at the next chunk end (after a checkpoint was offered)."""
        while not self.done:
            self.advance()
            if self.at_checkpoint():
                on_checkpoint(self)
            if not self.done and should_stop():
                raise Stopped(self.task.task_id)

    def result(self) -> dict:
        """The finished record, as plain arrays and scalars (see docs/store.md)."""
        n = self.task.params.N
        if self.sim is None:                       # failed before the first step
            return {"task_id": self.task.task_id, "status": self.status, "error": self.error,
                    "arrest_time": math.nan, "detect_time": math.nan, "t_end": 0.0,
                    "steps": 0, "n_builds": 0, "wall_seconds": self.wall_seconds,
                    "traces": dict(self.traces),
                    "snapshots": {"t": np.zeros(0), "positions": np.zeros((0, n, 2)),
                                  "image": np.zeros((0, n), np.int32),
                                  "image_y": np.zeros((0, n), np.int32)},
                    "final": {"positions": np.zeros((0, 2)), "image": np.zeros(0, np.int32),
                              "image_y": np.zeros(0, np.int32), "diameters": np.zeros(0),
                              "box": np.zeros(2)}}
        pos, img = self.sim.wrapped_with_images()
        return {
            "task_id": self.task.task_id, "status": self.status, "error": self.error,
            "arrest_time": self.arrest_time, "detect_time": self.detect_time,
            "t_end": self.sim.time, "steps": self.step, "n_builds": self.sim.n_builds,
            "wall_seconds": self.wall_seconds,
            "traces": {k: v.copy() for k, v in self.traces.items()},
            "snapshots": {"t": np.asarray(self.snap_t, dtype=np.float64),
                          "positions": np.asarray(self.snap_pos, dtype=np.float64).reshape(
                              -1, self.task.params.N, 2),
                          "image": np.asarray(self.snap_img, dtype=np.int32).reshape(
                              -1, self.task.params.N),
                          "image_y": np.asarray(self.snap_img_y, dtype=np.int32).reshape(
                              -1, self.task.params.N)},
            "final": {"positions": pos, "image": img[:, 0], "image_y": img[:, 1],
                      "diameters": self.sim.diameters, "box": np.asarray(self.sim.box)},
            # the full state (Simulation.get_state): a longer t_max continues from it
            "state": self.sim.get_state(),
        }
