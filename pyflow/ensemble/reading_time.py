"""Verdicts and means as they stood at a reading time T, from the stored traces only
(``python -m pyflow.ensemble summary OUT.h5 --at T``; docs/analysis.md, "Reading time").

A task read at T is what the same task run with t_max = T would have recorded: its
trajectory does not depend on t_max (chunk ends sit on absolute step numbers and
sampling does not change the bits), so its samples up to T are those of the shorter run.

- **arrested at T**: the store's arrest rule (its config's [arrest], arrest.first_arrest)
  fires on the samples up to T, i.e. its detect time is <= T; the arrest time is the
  detect time minus the window.
- otherwise, if the samples reach T: the verdict arrest.final_status gives on the samples
  up to T (flowing or undecided), as a run stopped at t_max = T is classified; this holds
  for a run stored as arrested later, or as unstable or failed after T.
- otherwise the task ended before T: an unstable or failed task keeps its status and its
  samples; a flowing or undecided one short of T (an extension of t_max in progress,
  pyflow.ensemble.extend) has no verdict at T yet and is left out, like an unfinished task.

The per-run means then follow pyflow.analysis.ensemble.run_means on the samples up to T:
arrested, the last sample at or before T; otherwise the second half of [0, T].

This lives in the ensemble layer because the verdict is the arrest rule's
(pyflow/ensemble/arrest.py), which pyflow.analysis does not import.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .arrest import final_status, first_arrest
from .config import ConfigError, EnsembleConfig
from .extend import pending
from ..analysis.ensemble import cell_summary, group_cells
from ..engine.observables import total_energy

__all__ = ["RecordAt", "check_reading_time", "record_at", "records_at", "cells_at"]


@dataclass(frozen=True)
class RecordAt:
    """A TaskRecord as it stood at time `at`: the attributes the reductions read."""

    task_id: str
    cell: int
    realization: int
    params: object
    method: str
    status: str
    error: str
    arrest_time: float
    detect_time: float
    t_end: float                 # the time of the last sample kept
    traces: dict                 # every trace up to `at`
    at: float

    @property
    def energy(self) -> np.ndarray:
        return total_energy(self.traces)


def check_reading_time(at, cfg: EnsembleConfig) -> float:
    """`at` as a float, or ConfigError naming --at and the allowed range: a whole
    number of [run] energy_every (a sampled time) in 0 < at <= the config's t_max."""
    ev, t_max = cfg.energy_every, cfg.t_max
    where = (f"--at {at!r}: the reading time must be a whole number of [run] energy_every "
             f"= {ev:g} in the range 0 < T <= t_max = {t_max:g}")
    if isinstance(at, bool) or not isinstance(at, (int, float)) or not math.isfinite(at):
        raise ConfigError(where)
    n = at / ev
    if not 0 < at <= t_max * (1 + 1e-12) or abs(n - round(n)) > 1e-9 * max(1.0, n):
        raise ConfigError(where)
    return float(at)


def record_at(rec, at: float, cfg: EnsembleConfig) -> RecordAt | None:
    """`rec` (a TaskRecord of a store made with `cfg`) read at time `at` (checked by
    check_reading_time), or None when it has no verdict at `at` yet (see the module
    docstring)."""
    p, rule = rec.params, cfg.arrest
    tr = rec.traces
    t = tr["t"]
    n = int(np.searchsorted(t, at + 1e-9 * max(1.0, at), side="right"))   # samples <= at
    cut = {k: v[:n] for k, v in tr.items()}
    keep = dict(task_id=rec.task_id, cell=rec.cell, realization=rec.realization, params=p,
                method=getattr(rec, "method", "euler"), at=at)
    if n > 0:
        every = cfg.steps(p, cfg.energy_every)
        m = cfg.steps(p, rule.window) // every                   # as TaskRun counts them
        k = first_arrest(total_energy(cut), cut["max_disp"], m, rule)
        if k is not None:
            # a run stopped at t_max = at ends at the end of the chunk that detected the
            # arrest, or at `at`: its samples are `cut`
            detect = float(t[k])
            return RecordAt(**keep, status="arrested", error="", detect_time=detect,
                            arrest_time=detect - m * every * p.dt, t_end=float(cut["t"][-1]),
                            traces=cut)
    if n > 0 and t[n - 1] >= at - 1e-9 * max(1.0, at):                   # reached `at`
        v = cut["v_x"] * (1.0 if p.f_ext >= 0 else -1.0)
        status = final_status(v, m, p.f_ext, p.zeta, rule)
        return RecordAt(**keep, status=status, error="", detect_time=math.nan,
                        arrest_time=math.nan, t_end=float(t[n - 1]), traces=cut)
    if pending(rec, cfg) or rec.status not in ("unstable", "failed"):
        return None
    return RecordAt(**keep, status=rec.status, error=rec.error, detect_time=rec.detect_time,
                    arrest_time=rec.arrest_time, t_end=rec.t_end, traces=dict(tr))


def records_at(records, cfg: EnsembleConfig, at: float | None = None):
    """The records of a store made with `cfg` as they stood at `at` (None: as stored,
    leaving out flowing or undecided ones whose extension to t_max is pending)."""
    for rec in records:
        if at is None:
            if not pending(rec, cfg):
                yield rec
            continue
        r = record_at(rec, at, cfg)
        if r is not None:
            yield r


def cells_at(ens, at: float | None, select: dict | None = None) -> list:
    """pyflow.analysis.ensemble.cells_of read at time `at`: the CellSummary of every
    parameter cell (and method) of an open store, from its stored traces."""
    from .config import parse_config
    cfg = parse_config(ens.config_text)
    if at is not None:
        at = check_reading_time(at, cfg)
    recs = ens.select(**select) if select else list(ens)
    return [cell_summary(p, records_at((ens[t] for t in ids), cfg, at), ens[ids[0]].method)
            for p, ids in group_cells(recs)]
