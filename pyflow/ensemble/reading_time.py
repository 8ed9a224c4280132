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

Another arrest rule (check_rule): the verdicts a run with that rule would have recorded,
from the same traces.  A rule is readable when it is no stricter than the store's
(window <= the stored one, energy_rtol and disp_tol >= the stored ones; flow_vfrac any):
over a shorter window both the energy spread and the summed displacement are at most
those over the longer one, so such a rule fires at or before the stored rule did, inside
the trace of a run the stored rule stopped.  A stricter rule could need samples after
that stop, and is refused.

The per-run means then follow pyflow.analysis.ensemble.run_means on the samples up to T:
arrested, the last sample at or before T; otherwise the second half of [0, T].

This lives in the ensemble layer because the verdict is the arrest rule's
(pyflow/ensemble/arrest.py), which pyflow.analysis does not import.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .arrest import ArrestRule, final_status, first_arrest
from .config import ConfigError, EnsembleConfig
from .extend import pending
from .task import chunk_end
from ..analysis.ensemble import cell_summary, group_cells
from ..engine.observables import total_energy

__all__ = ["RecordAt", "check_reading_time", "check_rule", "record_at", "records_at",
           "cells_at"]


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


def check_rule(rule, cfg: EnsembleConfig) -> ArrestRule:
    """`rule` (an ArrestRule, or a mapping of some of its fields: the others are the
    store's) checked readable from the traces of a store made with `cfg`, or
    ConfigError naming the field and its allowed range (see the module docstring)."""
    stored = cfg.arrest
    if rule is None:
        return stored
    if not isinstance(rule, ArrestRule):
        unknown = sorted(set(rule) - set(ArrestRule.__dataclass_fields__))
        if unknown:
            raise ConfigError(f"arrest rule: unknown field(s) {unknown}: allowed "
                              f"{sorted(ArrestRule.__dataclass_fields__)}")
        try:
            rule = ArrestRule(**{**stored.__dict__, **rule})
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"arrest rule: {exc}") from None
    ev = cfg.energy_every
    n = rule.window / ev
    if not 2 * ev <= rule.window <= stored.window * (1 + 1e-12) or abs(n - round(n)) > 1e-9 * n:
        raise ConfigError(f"arrest rule window = {rule.window!r}: allowed a whole number of "
                          f"energy_every = {ev:g} in the range {2 * ev:g} <= window <= the "
                          f"store's {stored.window:g} (a longer window is stricter: its "
                          "verdicts are not in the traces of runs the stored rule stopped)")
    for name in ("energy_rtol", "disp_tol"):
        if getattr(rule, name) < getattr(stored, name) * (1 - 1e-12):
            raise ConfigError(f"arrest rule {name} = {getattr(rule, name)!r}: allowed range "
                              f">= the store's {getattr(stored, name)!r} (a smaller tolerance "
                              "is stricter: its verdicts are not in the traces of runs the "
                              "stored rule stopped)")
    return rule


def record_at(rec, at: float, cfg: EnsembleConfig, rule: ArrestRule | None = None
              ) -> RecordAt | None:
    """`rec` (a TaskRecord of a store made with `cfg`) read at time `at` (checked by
    check_reading_time) under `rule` (checked by check_rule; None: the store's), or
    None when it has no verdict at `at` yet (see the module docstring)."""
    p, rule = rec.params, (cfg.arrest if rule is None else rule)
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
            # a run stopped at t_max = at, under `rule`, ends at the end of the chunk in
            # which the rule fired (or at `at`): its samples are those up to that stop
            # (all of them when the stored run ended sooner: it sat arrested to round-off)
            detect = float(t[k])
            stop = chunk_end(cfg, p, cfg.steps(p, detect) - 1, cfg.steps(p, at), rule)
            cut = {key: v[:min(n, k + (stop - cfg.steps(p, detect)) // every + 1)]
                   for key, v in cut.items()}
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


def records_at(records, cfg: EnsembleConfig, at: float | None = None,
               rule: ArrestRule | None = None):
    """The records of a store made with `cfg` as they stood at `at` (None: as stored,
    leaving out flowing or undecided ones whose extension to t_max is pending), under
    `rule` (checked by check_rule; None: the store's; with a rule, at = None is t_max)."""
    if rule is not None and at is None:
        at = cfg.t_max
    for rec in records:
        if at is None:
            if not pending(rec, cfg):
                yield rec
            continue
        r = record_at(rec, at, cfg, rule)
        if r is not None:
            yield r


def cells_at(ens, at: float | None, select: dict | None = None, rule=None) -> list:
    """pyflow.analysis.ensemble.cells_of read at time `at` (None: as stored) under the
    arrest `rule` (an ArrestRule or a mapping of some of its fields; None: the
    store's): the CellSummary of every parameter cell (and method) of an open store,
    from its stored traces."""
    from .config import parse_config
    cfg = parse_config(ens.config_text)
    if at is not None:
        at = check_reading_time(at, cfg)
    rule = None if rule is None else check_rule(rule, cfg)
    recs = ens.select(**select) if select else list(ens)
    return [cell_summary(p, records_at((ens[t] for t in ids), cfg, at, rule),
                         ens[ids[0]].method)
            for p, ids in group_cells(recs)]
