"""Reductions of a whole ensemble: the one definition of every number that a table,
a figure or a report shows (docs/analysis.md, "Ensemble reductions").

- Verdicts: 'flowing' and 'undecided' runs count as not arrested (FLOWING) in the flow
  fraction; failed and unstable runs are left out of it (and counted apart).
- Per-run means (run_means): a run that arrested is represented by its arrested state,
  its last sample (a fixed point: force balance, v = 0, the drag it holds statically);
  any other run by the mean over the second half of its samples (the first half holds
  the transient from the Poisson start; docs/analysis.md says why half).
- Per-cell values (cell_summary): counts, the flow fraction with its 95% Wilson
  interval, and the means over the cell's runs of the per-run means, with their
  standard errors over runs.
- A-bar (abar_table): per flowing run, A of each of its snapshot pairs inside the
  energy's steady window; per cell, the mean over all those pairs and the standard
  error of the per-run means over runs (NaN
  with a single run: the pairs of one run are correlated, their scatter is no error).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from .displacement import mean_anisotropy
from .flow import critical_force, likelihood_critical_force, wilson_interval
from .steady import steady_window

__all__ = ["STATUSES", "FLOWING", "DECIDED", "RunMeans", "CellSummary", "run_means",
           "cell_summary", "cell_key", "ESTIMATORS", "PAPER_LAGS", "default_lags", "duplicate_realization", "group_cells", "cells_of", "other_varying", "varying_keys", "line_order", "lines", "line_critical_force",
           "abar_table", "steady_snapshots", "fmt_value", "line_label"]

STATUSES = ("flowing", "arrested", "undecided", "unstable", "failed")
FLOWING = ("flowing", "undecided")              # not arrested: counted as flow
DECIDED = FLOWING + ("arrested",)               # the denominator of the flow fraction


@dataclass(frozen=True)
class RunMeans:
    status: str
    drag_x: float
    v_x: float
    energy_per_particle: float


def run_means(rec) -> RunMeans | None:
    """The per-run means of one TaskRecord (the policy of the module docstring), or
    None for a failed run or one without samples."""
    if rec.status == "failed":
        return None
    tr = rec.traces
    n = len(tr["t"])
    if n == 0:
        return None
    h = n - 1 if rec.status == "arrested" else n // 2
    e = rec.energy
    return RunMeans(rec.status, float(tr["drag_x"][h:].mean()), float(tr["v_x"][h:].mean()),
                    float(e[h:].mean()) / rec.params.N)


def _mean_err(vals) -> tuple[float, float]:
    if not vals:
        return math.nan, math.nan
    a = np.asarray(vals, dtype=np.float64)
    return float(a.mean()), (float(a.std(ddof=1) / math.sqrt(len(a))) if len(a) > 1
                             else math.nan)


@dataclass
class CellSummary:
    """One parameter cell: counts by verdict, flow fraction, means over its runs."""

    params: object                              # the cell's Params
    counts: dict = field(default_factory=dict)  # {status: runs}
    flowing: int = 0                            # FLOWING runs (the flow-fraction numerator)
    decided: int = 0                            # DECIDED runs (its denominator)
    flow_fraction: float = math.nan
    ff_low: float = math.nan
    ff_high: float = math.nan
    mean_arrest_time: float | None = None       # None: no run arrested
    drag: tuple = (math.nan, math.nan)          # (mean, standard error over runs)
    velocity: tuple = (math.nan, math.nan)
    energy: tuple = (math.nan, math.nan)        # E/N
    runs: list = field(default_factory=list)    # the RunMeans of the cell
    method: str = "euler"                       # the integrator of the cell's runs

    @property
    def finished(self) -> int:
        return sum(self.counts.values())

    @property
    def all_flowing(self) -> bool:
        """Every run of the cell moves (none arrested, failed or unstable)."""
        return self.finished > 0 and self.flowing == self.finished


def cell_summary(params, records, method: str | None = None) -> CellSummary:
    """The summary of one cell from its TaskRecords (read one at a time); method: the
    cell's integrator (default: that of its first record, else 'euler')."""
    cs = CellSummary(params, counts={s: 0 for s in STATUSES})
    cs.method = method or "euler"
    arrest = []
    for i, rec in enumerate(records):
        if method is None and i == 0:
            cs.method = getattr(rec, "method", "euler")
        cs.counts[rec.status] = cs.counts.get(rec.status, 0) + 1
        if rec.status == "arrested":
            arrest.append(rec.arrest_time)
        m = run_means(rec)
        if m is not None:
            cs.runs.append(m)
    cs.flowing = sum(cs.counts[s] for s in FLOWING)
    cs.decided = sum(cs.counts[s] for s in DECIDED)
    if cs.decided:
        cs.flow_fraction = cs.flowing / cs.decided
        cs.ff_low, cs.ff_high = wilson_interval(cs.flowing, cs.decided)
    cs.mean_arrest_time = float(np.mean(arrest)) if arrest else None
    cs.drag = _mean_err([m.drag_x for m in cs.runs])
    cs.velocity = _mean_err([m.v_x for m in cs.runs])
    cs.energy = _mean_err([m.energy_per_particle for m in cs.runs])
    return cs


def cell_key(p, method: str = "euler") -> str:
    """The identity of a parameter cell (its full parameters and, unless it is the
    default 'euler', its method) as a string."""
    ident = p.identity() if method == "euler" else {**p.identity(), "method": method}
    return json.dumps(ident, sort_keys=True)


def duplicate_realization(sources) -> str | None:
    """Why a pool of stores must be refused, or None: sources is [(store name, records)];
    two records of the same cell (parameters and method) with the same seed (entropy and
    spawn key) are one realization run twice (two stores made with the same [run] seed),
    not two independent runs, and would overstate every interval."""
    seen: dict = {}
    for name, records in sources:
        for rec in records:
            key = (cell_key(rec.params, getattr(rec, "method", "euler")), rec.seed_entropy,
                   tuple(rec.seed_spawn_key))
            if key in seen and seen[key][0] != name:
                other, tid = seen[key]
                return (f"the stores hold the same realization twice ({other} task {tid} and "
                        f"{name} task {rec.task_id}: same parameters and seed); pool stores "
                        "made with different [run] seed values, or different cells")
            seen.setdefault(key, (name, rec.task_id))
    return None


def group_cells(records) -> list[tuple[object, list]]:
    """[(Params, [task ids])] of the records grouped by their full parameters and
    method, in the order of first appearance (iterating a store: task-id order, i.e.
    cell order); a group's method is that of its records."""
    cells: dict = {}
    for rec in records:
        key = cell_key(rec.params, getattr(rec, "method", "euler"))
        cells.setdefault(key, (rec.params, []))[1].append(rec.task_id)
    return list(cells.values())


def cells_of(ens, select: dict | None = None) -> list[CellSummary]:
    """The CellSummary of every parameter cell of a store (records grouped by their
    full parameters; select: {parameter: allowed values})."""
    recs = ens.select(**select) if select else list(ens)
    return [cell_summary(p, (ens[t] for t in ids)) for p, ids in group_cells(recs)]


def other_varying(records, key: str) -> list[str]:
    """The parameters other than `key` in which the records differ (a reduction that
    pools the runs of one `key` value must refuse them)."""
    return varying_keys([r.params for r in records], key)


def varying_keys(params, but: str = "") -> list[str]:
    """Sorted parameter names other than `but` whose values differ between the Params
    of `params` (a parameter held fixed in one store and scanned in another counts)."""
    dicts = [p.to_dict() for p in params]
    return sorted(k for k in (dicts[0] if dicts else {}) if k != but and
                  len({json.dumps(d[k]) for d in dicts}) > 1)


def line_order(keys) -> list[str]:
    """The order in which a line's label names its keys: phi first, then by name (one
    order for the f_c lines, the search lines and the figures' legends)."""
    return sorted(keys, key=lambda k: (k != "phi", k))


def lines(cells: list[CellSummary], along: str = "f_ext") -> dict[tuple, list]:
    """{((key, value), ...): [CellSummary sorted by `along`]}: one line per combination
    of every parameter but `along` that differs between the cells (phi first), and of
    the method when it differs."""
    other = varying_keys([c.params for c in cells], along)
    if len({c.method for c in cells}) > 1:
        other.append("method")
    other = line_order(other)

    def value(c, k):
        return c.method if k == "method" else getattr(c.params, k)
    out: dict = {}
    for c in cells:
        out.setdefault(tuple((k, value(c, k)) for k in other), []).append(c)
    for cs in out.values():
        cs.sort(key=lambda c: getattr(c.params, along))
    return out


#: the f_c estimators: a fixed scan's (the Wilson bands' crossings) and a searched
#: line's (the probit's likelihood-ratio interval, pyflow/ensemble/search.py)
ESTIMATORS = ("interpolation", "likelihood")


def line_critical_force(cells: list[CellSummary], strict: bool = False,
                        estimator: str = "interpolation") -> dict:
    """f_c of one line from its counts; strict: undecided runs counted as not flowing.
    estimator 'interpolation' (a fixed scan's: analysis.flow.critical_force) or
    'likelihood' (a searched line's: analysis.flow.likelihood_critical_force).  Adds
    'resolved': what the drives do resolve when an end of the interval is open."""
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator = {estimator!r}: allowed {ESTIMATORS}")
    cells = [c for c in cells if c.decided > 0]    # a drive whose runs all failed says nothing
    f = [c.params.f_ext for c in cells]
    k = [c.counts["flowing"] if strict else c.flowing for c in cells]
    n = [c.decided for c in cells]
    if not f:
        return {"f_c": math.nan, "low": math.nan, "high": math.nan, "below_range": False,
                "resolved": "no decided run yet"}
    fc = (likelihood_critical_force if estimator == "likelihood" else critical_force)(f, k, n)
    lo_open, hi_open = math.isnan(fc["low"]), math.isnan(fc["high"])
    if fc["below_range"]:
        fc["resolved"] = f"f_c < {min(f):.3g} (flow fraction >= 1/2 at the smallest drive)"
    elif math.isnan(fc["f_c"]):
        fc["resolved"] = f"f_c > {max(f):.3g} (the flow fraction stays below 1/2)"
    elif lo_open or hi_open:
        lo = "below the scan" if lo_open else f"{fc['low']:.3g}"
        hi = "above the scan" if hi_open else f"{fc['high']:.3g}"
        fc["resolved"] = (f"{fc['f_c']:.3g}; 95% interval from {lo} to {hi} (widen the "
                          "scan or add realizations to close it)")
        if estimator == "likelihood":
            fc["resolved"] = fc["resolved"].replace("widen the scan", "widen the bracket")
    else:
        fc["resolved"] = f"{fc['f_c']:.3g} (95% interval {fc['low']:.3g} to {fc['high']:.3g})"
    return fc


#: the lags of A-bar in the paper's anisotropy figure (t0): the default of every A-bar
#: table and figure (pyflow.plot anisotropy, pyflow.results anisotropy)
PAPER_LAGS = (100.0, 300.0, 1200.0)


def default_lags(snapshot_times) -> tuple[tuple, bool]:
    """(lags, fallback): the paper's lags that are whole numbers of the snapshot
    spacing and shorter than the series; if none is, 1, 4 and 16 spacings (fallback
    True: the caller says so)."""
    t = np.asarray(snapshot_times, np.float64)
    if len(t) < 2:
        return (), True
    spacing = float(np.median(np.diff(t)))
    span = float(t[-1] - t[0])
    fit = tuple(lag for lag in PAPER_LAGS if lag < span and
                math.isclose(lag / spacing, round(lag / spacing), rel_tol=1e-9))
    if fit:
        return fit, False
    return tuple(spacing * m for m in (1, 4, 16) if m < len(t)), True


def steady_snapshots(rec) -> tuple[np.ndarray, object]:
    """(indices of the snapshots inside the energy's steady window, Snapshots)."""
    snaps = rec.snapshots
    if len(snaps) < 1 or len(rec.traces["t"]) < 8:
        return np.zeros(0, np.int64), snaps
    w = steady_window(rec.traces["t"], rec.energy)
    return np.flatnonzero(snaps.t >= w["t_start"]), snaps


def _run_abar(rec, lags, local_bins) -> dict:
    """{lag: mean A over the run's steady snapshot pairs} for one flowing run."""
    keep, snaps = steady_snapshots(rec)
    if len(keep) < 2:
        return {}
    t = snaps.t
    spacing = float(np.median(np.diff(t)))
    if not np.allclose(np.diff(t[keep]), spacing, rtol=1e-9, atol=1e-9):
        raise ValueError(f"task {rec.task_id}: A-bar needs equally spaced snapshots "
                         "(snapshot_every); this task's are irregular")
    geo = rec.geometry
    s = slice(keep[0], None)
    out = {}
    for lag in lags:
        m = int(round(lag / spacing))
        if m < 1 or m >= len(t[s]) or not math.isclose(m * spacing, lag, rel_tol=1e-6):
            continue
        _, _, A = mean_anisotropy(snaps.positions[s], geo, m, image=snaps.image[s],
                                  image_y=snaps.image_y[s] if geo.periodic_y else None,
                                  local_bins=local_bins)
        out[lag] = A
    return out


def abar_table(records, lags, along: str = "delta", local_bins=None) -> dict:
    """{value of `along`: {lag: (A-bar, error over runs, pairs, runs, runs left out),
    'left': runs left out (arrested or undecided), 'failed': failed or unstable}}.
    Only flowing runs enter: A of a state that does not move is that of round-off."""
    per: dict = {}
    for rec in records:
        v = getattr(rec.params, along)
        row = per.setdefault(v, {"left": 0, "failed": 0, "A": {}})
        if rec.status != "flowing":
            row["failed" if rec.status in ("failed", "unstable") else "left"] += 1
            continue
        for lag, A in _run_abar(rec, lags, local_bins).items():
            row["A"].setdefault(lag, []).append(A)
    table = {}
    for v in sorted(per):
        row = per[v]
        table[v] = {"left": row["left"], "failed": row["failed"]}
        for lag, arrs in row["A"].items():
            runs = np.array([a.mean() for a in arrs])
            err = runs.std(ddof=1) / math.sqrt(len(runs)) if len(runs) > 1 else math.nan
            pooled = np.concatenate(arrs)         # every pair of every run, equally
            table[v][lag] = (float(pooled.mean()), float(err), int(len(pooled)), len(runs),
                             row["left"])
    return table


def abar_lines(records, lags, along: str = "delta", local_bins=None) -> dict:
    """{line: abar_table of its records}, one line per combination of the parameters
    other than `along` that the records vary (key: ((name, value), ...); () when
    only `along` varies), in a stable order."""
    vary = other_varying(records, along)
    combos: dict = {}
    for r in records:
        combos.setdefault(tuple((k, getattr(r.params, k)) for k in vary), []).append(r)
    return {combo: abar_table(rs, lags, along, local_bins)
            for combo, rs in sorted(combos.items(), key=lambda kv: str(kv[0]))}


def fmt_value(v) -> str:
    """A parameter or table value as printed: booleans as true/false, strings as they
    are, numbers with 4 significant digits, None (does not apply) as '-'."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def line_label(line, tex: bool = True) -> str:
    """'phi = 1.2, delta = 0.1, ...' of a line key ((name, value), ...); seed-code
    switches that match a named scene (pyflow.engine.params.SCENES) show as its name."""
    from ..engine.params import SCENE_DEFAULTS, SCENES
    names = {"phi": r"$\phi$", "delta": r"$\delta$"} if tex else {}
    items = list(line)
    sw = {k: v for k, v in items if k in SCENE_DEFAULTS}
    if set(sw) == set(SCENE_DEFAULTS):          # a name only when all three are known
        scene = next((n for n, s in SCENES.items() if s == sw), None)
        if scene is not None:
            items = [(k, v) for k, v in items if k not in SCENE_DEFAULTS]
            items.append(("scene", scene.replace("_", "-")))

    def fmt(k, v):
        if isinstance(v, bool) or v is None or not isinstance(v, (int, float)):
            return f"{k} = {fmt_value(v)}"
        return f"{names.get(k, k)} = {v:g}"
    return ", ".join(fmt(k, v) for k, v in items)
