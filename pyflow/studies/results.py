"""The paper's headline results, side by side with pyflow's runs (docs/results.md).

    [mpirun -n P] python -m pyflow.results STUDY [STORE.h5] [--quick] [--check]

STUDY is one of
  yield-drag   flow fraction and f_c per phi, drag on the obstacle and its v -> 0 limit
  seed-code    the same table for a store that scans scene = ["paper", "seed_code"]
               (docs/model.md); the check: at phi = 1.2, f_ext = 3e-4 the paper's model
               arrests every run and the seed-code scene flows every run
  anisotropy   A-bar against delta per lag (paper: ~0.35 near delta = 0 at short lag,
               falling to a plateau for delta >~ 0.1, lower at longer lags)
  drive-maps   the wake behind the obstacle: density downstream relative to the mean
               (paper: an empty region at f_ext = 1e-1)
With STORE.h5 (an ensemble file) it prints the comparison; --check also tests the
paper's qualitative facts that the study can decide and exits 1 if one fails.
--quick runs the study's CI-sized config (runs/quick/results_STUDY.toml, or --config)
through the ensemble driver into STORE.h5 (default results_STUDY_quick.h5; resumed if
it exists) and then checks.  Every fact a check needs must be present in the store: a
missing cell is an error, never a pass.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .. import _threads  # noqa: F401  (before numpy: one core per process)

import numpy as np

from .. import store

__all__ = ["PAPER", "yield_drag_report", "anisotropy_report", "wake_report", "main"]

#: what the paper states (section "Results: Effect of External Driving" and
#: "Anisotropy of plastic rearrangements"); None where it gives no number
PAPER = {
    "f_c": {1.15: 5e-5, 1.2: 1e-4, 1.3: 2e-4},
    "all_flow_phi": (0.9, 1.0),             # every run flows down to f_ext = 1e-5
    "abar_short_lag_delta0": 0.35,
    "abar_plateau_delta": 0.1,
}

STUDIES = ("yield-drag", "seed-code", "anisotropy", "drive-maps")


class ResultsError(ValueError):
    """The store lacks what a report or check needs (the message says what)."""


# ---- yield drag ----------------------------------------------------------------------

def _rows(path) -> list[dict]:
    from ..ensemble import summary_table
    rows = summary_table(path)
    if not rows:
        raise ResultsError(f"{path}: no parameter cell")
    return rows


def _mean_energy(ens, c, realizations, N) -> float:
    """Mean over the cell's runs of E/N: the second-half mean of a run that did not
    arrest, the arrested state's value for one that did."""
    vals = []
    for r in range(realizations):
        g = ens.tasks.get(f"c{c:04d}_r{r:04d}")
        if g is None or store._str(g.attrs["status"]) in ("failed", "unstable"):
            continue
        tr = g["traces"]
        e = tr["e_pair"][()] + tr["e_wall"][()] + tr["e_obs"][()]
        if len(e) == 0:
            continue
        h = len(e) - 1 if store._str(g.attrs["status"]) == "arrested" else len(e) // 2
        vals.append(float(e[h:].mean()) / N)
    return float(np.mean(vals)) if vals else math.nan


def yield_drag_fit(v, drag, drag_err=None) -> dict:
    """Herschel-Bulkley form of the drag-velocity curve, drag = D_0 + a v^n, fitted to
    flowing cells (v > 0) by weighted least squares (scipy.optimize.curve_fit), with
    the given errors or, by default, equal relative errors (the cells span decades).
    D_0 is the yield drag, the v -> 0 limit that foam experiments extrapolate to."""
    from scipy.optimize import curve_fit
    v = np.asarray(v, dtype=np.float64)
    d = np.asarray(drag, dtype=np.float64)
    keep = (v > 0) & np.isfinite(d)
    v, d = v[keep], d[keep]
    if len(v) < 4:
        return {"D_0": math.nan, "D_0_err": math.nan, "a": math.nan, "n": math.nan,
                "points": int(len(v))}
    sig = np.abs(d) if np.all(d > 0) else None
    if drag_err is not None:
        e = np.asarray(drag_err, dtype=np.float64)[keep]
        if np.all(np.isfinite(e) & (e > 0)):     # weights only when every error is known
            sig = e
    p0 = (max(0.0, d.min() * 0.5), (d.max() - d.min()) / max(v.max() ** 0.5, 1e-12), 0.5)
    try:
        popt, pcov = curve_fit(lambda x, d0, a, n: d0 + a * x**n, v, d, p0=p0, sigma=sig,
                               bounds=([0.0, 0.0, 0.05], [np.inf, np.inf, 3.0]),
                               maxfev=20000)
        err = np.sqrt(np.diag(pcov))
    except (RuntimeError, ValueError):
        return {"D_0": math.nan, "D_0_err": math.nan, "a": math.nan, "n": math.nan,
                "points": int(len(v))}
    return {"D_0": float(popt[0]), "D_0_err": float(err[0]), "a": float(popt[1]),
            "n": float(popt[2]), "points": int(len(v))}


def _store_rows(path) -> list[dict]:
    from ..ensemble.config import parse_config
    rows = _rows(path)
    cfg = parse_config(store.stored_config(path))
    with store.open_ensemble(path) as ens:
        for c, (r, p) in enumerate(zip(rows, cfg.cells)):
            r.pop("cell", None)
            r.setdefault("f_ext", p.f_ext)    # a store at one drive
            r["N"] = p.N
            r["params"] = p                  # the cell's full parameters (scanned or not)
            r["energy"] = _mean_energy(ens, c, cfg.realizations, p.N)
    return rows


def yield_drag_report(path) -> dict:
    """Per phi (and any other scanned key but f_ext): the flow-fraction rows, f_c with
    its interval, the paper's value, and the drag fit.  Rows are those of
    `pyflow.ensemble summary` (drag and velocity: second half of each run).  `path`
    may be a list of stores of one model scanned at different drives: their cells are
    pooled (a cell present in two of them is an error)."""
    from ..analysis.flow import critical_force
    paths = list(path) if isinstance(path, (list, tuple)) else [path]
    rows = [r for p in paths for r in _store_rows(p)]
    seen = {}
    for r in rows:
        ident = json.dumps(r["params"].identity(), sort_keys=True)
        if ident in seen:
            raise ResultsError(f"the stores hold the same cell twice (f_ext = {r['f_ext']:g}"
                               f", phi = {r['params'].phi:g}): pool stores of different "
                               "drives only")
        seen[ident] = r
    # one line per combination of every parameter but f_ext that differs between the
    # cells (scanned or fixed, in any of the pooled stores): models are never mixed
    from ..plot import varying_keys
    other = sorted(varying_keys([r["params"].to_dict() for r in rows], "f_ext"),
                   key=lambda k: (k != "phi", k))
    lines: dict = {}
    for r in rows:
        lines.setdefault(tuple((k, getattr(r["params"], k)) for k in other), []).append(r)
    out = {}
    for key, rs in lines.items():
        rs.sort(key=lambda r: r["f_ext"])
        k = [r["flowing"] + r["undecided"] for r in rs]
        n = [r["flowing"] + r["undecided"] + r["arrested"] for r in rs]
        fc = critical_force([r["f_ext"] for r in rs], k, n)
        # the same with undecided runs (not arrested, but v < flow_vfrac f_ext / zeta)
        # counted as not flowing: the two bracket what a binary criterion could give
        fc_strict = critical_force([r["f_ext"] for r in rs], [r["flowing"] for r in rs], n)
        phi = rs[0]["params"].phi
        flowing = [r for r in rs if r["arrested"] == 0 and r["flowing"] > 0]
        fit = yield_drag_fit([r["mean_velocity"] for r in flowing],
                             [r["mean_drag"] for r in flowing])
        # model-free bounds: an arrested run holds F_x = N f_ext statically (force
        # balance), so the static yield drag is at least the largest such drag; the
        # smallest drag of a cell where every run moves bounds the dynamic one (the
        # v -> 0 end of the flowing branch) from above if the branch rises with v
        held = [r["N"] * r["f_ext"] for r in rs if r["arrested"] > 0]
        moving = [r["mean_drag"] for r in flowing if r["flowing"] + r["undecided"] > 0]
        out[key] = {"rows": rs, "f_c": fc, "f_c_strict": fc_strict,
                    "paper_f_c": PAPER["f_c"].get(phi),
                    "paper_all_flow": phi in PAPER["all_flow_phi"], "drag_fit": fit,
                    "static_drag_max": max(held) if held else 0.0,
                    "flowing_drag_min": min(moving) if moving else math.nan}
    return out


def _cells_at(rep, phi, f_ext) -> list[dict]:
    """Every cell (one per line of the store) at this phi and f_ext; an error if none."""
    out = [r for line in rep.values() for r in line["rows"]
           if math.isclose(r["params"].phi, phi) and
           math.isclose(r["f_ext"], f_ext, rel_tol=1e-9)]
    if not out:
        raise ResultsError(f"no cell phi = {phi:g}, f_ext = {f_ext:g} in the store: the "
                           "check needs it")
    return out


def yield_drag_checks(rep) -> list[tuple[str, bool, str]]:
    """The paper's facts at phi = 1.2 that hold whatever f_c is exactly: every run at
    f_ext = 1e-3 flows (v >= flow_vfrac f_ext / zeta: undecided does not count), every
    run at f_ext = 1e-5 arrests; a failed or unstable run fails the check."""
    out = []
    for f, want in ((1e-3, "flowing"), (1e-5, "arrested")):
        for r in _cells_at(rep, 1.2, f):
            n = r["finished"]
            bad = r["failed"] + r["unstable"]
            ok = n > 0 and bad == 0 and r[want] == n
            where = ", ".join(f"{k} = {v}" for k, v in r["params"].identity().items()
                              if k not in ("phi", "f_ext", "N") and k in r)
            out.append((f"phi = 1.2, f_ext = {f:g}{', ' + where if where else ''}: all "
                        f"{n} runs {want}", ok,
                        f"{r['flowing']} flowing, {r['undecided']} undecided, "
                        f"{r['arrested']} arrested, {bad} failed or unstable"))
    return out


def seed_code_checks(rep) -> list[tuple[str, bool, str]]:
    """At phi = 1.2, f_ext = 3e-4: the paper's model arrests every run (its f_c is
    above), the seed-code scene flows every run (its f_c is below, as the paper's)."""
    cells: dict = {}
    for r in _cells_at(rep, 1.2, 3e-4):
        cells.setdefault(r["params"].scene, []).append(r)
    missing = [s for s in ("paper", "seed_code") if s not in cells]
    if missing:
        raise ResultsError(f"the seed-code check needs both scenes at phi = 1.2, f_ext = "
                           f"3e-4 ([model] scene = [\"paper\", \"seed_code\"]); missing "
                           f"{missing}")
    out = []
    for scene, want in (("paper", "arrested"), ("seed_code", "flowing")):
        for r in cells[scene]:                       # every cell of the scene
            n, bad = r["finished"], r["failed"] + r["unstable"]
            p = r["params"]
            where = "" if len(cells[scene]) == 1 else f" (delta = {p.delta:g}, N = {p.N})"
            out.append((f"phi = 1.2, f_ext = 3e-4, scene {scene}{where}: all {n} runs "
                        f"{want}", n > 0 and bad == 0 and r[want] == n,
                        f"{r['flowing']} flowing, {r['undecided']} undecided, "
                        f"{r['arrested']} arrested, {bad} failed or unstable"))
    return out


def _fmt_fc(fc) -> str:
    if fc.get("below_range"):
        return "below the scanned range"
    if math.isnan(fc["f_c"]):
        return "above the scanned range"
    lo = "?" if math.isnan(fc["low"]) else f"{fc['low']:.2g}"
    hi = "?" if math.isnan(fc["high"]) else f"{fc['high']:.2g}"
    return f"{fc['f_c']:.2g} [{lo}, {hi}]"


def format_yield_drag(rep) -> str:
    out = []
    for key, line in rep.items():
        from ..plot import _line_label
        label = _line_label(key).replace(r"$\phi$", "phi").replace(r"$\delta$", "delta") \
            or "every cell"
        out.append(f"### {label}")
        out.append("| f_ext | runs | flowing | undecided | arrested | flow fraction [95%] | "
                   "<t_arrest> | drag F_x | F_x / (N f_ext) | <v_x> / f_ext | E/N |")
        out.append("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        for r in line["rows"]:
            nf = r["flowing"] + r["undecided"] + r["arrested"]
            ta = "" if math.isnan(r["mean_arrest_time"]) else f"{r['mean_arrest_time']:.3g}"
            N = r["N"]
            out.append(f"| {r['f_ext']:g} | {nf} | {r['flowing']} | {r['undecided']} | "
                       f"{r['arrested']} | {r['flow_fraction']:.2f} [{r['ff_low']:.2f}, "
                       f"{r['ff_high']:.2f}] | {ta} | {r['mean_drag']:.4g} | "
                       f"{r['mean_drag'] / (N * r['f_ext']):.3f} | "
                       f"{r['mean_velocity'] / r['f_ext']:.3f} | {r['energy']:.3g} |")
        pf = line["paper_f_c"]
        paper = (f"paper: f_c ~ {pf:g}" if pf else
                 "paper: every run flows down to 1e-5" if line["paper_all_flow"] else
                 "paper: no number")
        fit = line["drag_fit"]
        dfit = ("too few flowing cells for a fit" if math.isnan(fit["D_0"]) else
                f"D_0 = {fit['D_0']:.3g} +- {fit['D_0_err']:.2g} (n = {fit['n']:.2f}, "
                f"{fit['points']} cells)")
        out.append(f"\nf_c = {_fmt_fc(line['f_c'])} ({paper}; undecided runs counted as "
                   f"not flowing: {_fmt_fc(line['f_c_strict'])}). Drag: largest held by an "
                   f"arrested run {line['static_drag_max']:.3g}; smallest of a cell where "
                   f"every run moves {line['flowing_drag_min']:.3g}; drag-velocity fit "
                   f"F_x = D_0 + a v^n over those cells: {dfit}\n")
    return "\n".join(out)


# ---- anisotropy ----------------------------------------------------------------------

def anisotropy_report(path, lags=(100.0, 300.0, 1200.0), local_bins=None) -> dict:
    """{line: {delta: {lag: (A-bar, standard error, pairs, runs, runs left out)}}}, one
    line per combination of the parameters other than delta that the store varies
    (usually one line, key ()); pyflow.plot.anisotropy_table; local_bins: see
    analysis.mean_anisotropy."""
    from ..plot import PlotError, _params, anisotropy_table, varying_keys
    out = {}
    with store.open_ensemble(path) as ens:
        params = [_params(g) for g in ens.tasks.values()]
        vary = varying_keys(params, "delta")
        combos = sorted({tuple((k, p[k]) for k in vary) for p in params}, key=str)
        for combo in combos:
            try:
                table = anisotropy_table(ens, lags, select={k: [v] for k, v in combo},
                                         local_bins=local_bins)
            except PlotError as exc:
                raise ResultsError(str(exc)) from None
            if any(isinstance(k, float) for per in table.values() for k in per):
                out[combo] = table
    if not out:
        raise ResultsError(f"{path}: no snapshot pairs at lags {lags} in any steady window "
                           "of a flowing run (set [run] snapshot_every)")
    return out


def anisotropy_checks(rep) -> list[tuple[str, bool, str]]:
    if len(rep) != 1:
        raise ResultsError("the anisotropy check reads a store that scans delta only")
    (table,) = rep.values()
    deltas = sorted(table)
    empty = [d for d in deltas if not any(isinstance(k, float) for k in table[d])]
    if empty:
        raise ResultsError(f"no flowing run at delta = {empty} (all arrested, undecided or "
                           "failed): the anisotropy check cannot compare them")
    lo, hi = deltas[0], deltas[-1]
    if not (lo <= 0.01 and hi >= 0.1):
        raise ResultsError(f"the anisotropy check needs delta <= 0.01 and delta >= 0.1; the "
                           f"store has {deltas}")
    lags = sorted(k for k in set(table[lo]) & set(table[hi]) if isinstance(k, float))
    if not lags:
        raise ResultsError(f"no lag common to delta = {lo} and {hi}")
    lag = lags[0]
    a, ea = table[lo][lag][:2]
    b, eb = table[hi][lag][:2]
    # (the paper's other statements, the value ~0.35 and the fall with the lag near
    # delta = 0, are compared in docs/results.md, not checked: pyflow does not
    # reproduce them, see there)
    margin = 2.0 * math.hypot(ea, eb)            # the difference must be significant
    return [(f"A-bar(delta = {lo:g}) > A-bar(delta = {hi:g}) at the shortest lag {lag:g} "
             "by more than 2 standard errors", math.isfinite(margin) and a - b > margin,
             f"{a:.3f} +- {ea:.3f} against {b:.3f} +- {eb:.3f}")]


def format_anisotropy(rep) -> str:
    from ..plot import _line_label
    parts = []
    for combo, table in rep.items():
        if combo:
            parts.append(f"### {_line_label(combo)}")
        parts.append(_format_abar(table))
    parts.append(f"\npaper: A-bar ~ {PAPER['abar_short_lag_delta0']} near delta = 0 at short "
                 f"lag, decreasing to a plateau for delta >~ {PAPER['abar_plateau_delta']}, "
                 "lower at longer lags")
    return "\n".join(parts)


def _format_abar(table) -> str:
    lags = sorted({k for per in table.values() for k in per if isinstance(k, float)})
    out = ["| delta | " + " | ".join(f"A-bar, lag {lag:g}" for lag in lags) +
           " | flowing runs | runs left out (not flowing) |",
           "| --- | " + " | ".join("---" for _ in lags) + " | --- | --- |"]
    for d in sorted(table):
        per = table[d]
        cells = [f"{per[lag][0]:.3f} +- {per[lag][1]:.3f}" if lag in per else ""
                 for lag in lags]
        runs = max([per[lag][3] for lag in lags if lag in per] or [0])
        left = str(per["left"]) + (f" (+ {per['failed']} failed)" if per["failed"] else "")
        out.append(f"| {d:g} | " + " | ".join(cells) + f" | {runs} | {left} |")
    return "\n".join(out)


# ---- the wake behind the obstacle ----------------------------------------------------

def wake_density(positions, box, sigma_obs, depth=2.0) -> tuple[float, float, int]:
    """Number densities of centres (wake, upstream) in two boxes of height R (|y - c_y|
    < R/2) and length `depth`, just downstream (x in [c_x + R, c_x + R + depth]) and
    just upstream of the obstacle, averaged over the snapshots, and N.
    positions: (S, N, 2) wrapped snapshots; box (L_x, L_y)."""
    L_x, L_y = box
    R = sigma_obs / 2
    cx, cy = L_x / 2, L_y / 2
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, np.shape(positions)[-2], 2)
    n = pos.shape[1]
    dx = (pos[..., 0] - cx + L_x / 2) % L_x - L_x / 2
    band = np.abs(pos[..., 1] - cy) < R / 2
    area = depth * R
    return (float(np.mean(np.sum(band & (dx > R) & (dx < R + depth), axis=1))) / area,
            float(np.mean(np.sum(band & (dx < -R) & (dx > -R - depth), axis=1))) / area,
            n)


def wake_report(path, depth=2.0) -> dict:
    """{f_ext: (wake / mean density, upstream / mean density, snapshots)} over the
    snapshots in each run's steady window, runs pooled."""
    from ..analysis import steady_window
    from ..engine.geometry import accessible_area
    from ..engine.params import Params
    from ..plot import PlotError, _one_line_but
    out: dict = {}
    with store.open_ensemble(path) as ens:
        try:
            _one_line_but(ens, "f_ext", "the wake table")
        except PlotError as exc:
            raise ResultsError(str(exc)) from None
        for name in sorted(ens.tasks):
            g = ens.tasks[name]
            t = g["snapshots/t"][()]
            if len(t) < 1:
                continue
            p = Params.from_dict(json.loads(store._str(g.attrs["params"])))
            tr = g["traces"]
            w = steady_window(tr["t"][()], tr["e_pair"][()] + tr["e_wall"][()] +
                              tr["e_obs"][()])
            keep = np.flatnonzero(t >= w["t_start"])
            if len(keep) == 0:
                continue
            box = tuple(g["final/box"][()])
            wake, up, n = wake_density(g["snapshots/positions"][keep[0]:], box,
                                       p.sigma_obs_eff, depth)
            # the area the forces leave open (sigma_obs_force in the seed-code scene)
            mean = n / accessible_area(p.replace(sigma_obs=p.sigma_obs_eff,
                                                 sigma_obs_force=None), *box)
            out.setdefault(p.f_ext, []).append((wake / mean, up / mean, len(keep)))
    if not out:
        raise ResultsError(f"{path}: no task with snapshots in its steady window "
                           "(set [run] snapshot_every)")
    return {f: (float(np.mean([a for a, _, _ in v])), float(np.mean([b for _, b, _ in v])),
                int(sum(c for _, _, c in v))) for f, v in sorted(out.items())}


def wake_checks(rep) -> list[tuple[str, bool, str]]:
    fs = sorted(rep)
    if not (fs[0] <= 1e-3 and fs[-1] >= 1e-1):
        raise ResultsError(f"the wake check needs f_ext <= 1e-3 and >= 1e-1; the store has "
                           f"{fs}")
    lo, hi = rep[fs[0]], rep[fs[-1]]
    return [(f"an empty region downstream of the obstacle at f_ext = {fs[-1]:g} (wake "
             "density below half the mean)", hi[0] < 0.5, f"wake/mean = {hi[0]:.2f}"),
            (f"no such region at f_ext = {fs[0]:g} (wake density above half the mean)",
             lo[0] > 0.5, f"wake/mean = {lo[0]:.2f}")]


def format_wake(rep) -> str:
    out = ["| f_ext | wake density / mean | upstream density / mean | snapshots |",
           "| --- | --- | --- | --- |"]
    for f, (a, b, c) in rep.items():
        out.append(f"| {f:g} | {a:.2f} | {b:.2f} | {c} |")
    return "\n".join(out)


# ---- command line --------------------------------------------------------------------

def _quick_config(study: str) -> Path:
    path = Path(__file__).resolve().parents[2] / "runs" / "quick" / f"results_{study}.toml"
    if not path.exists():
        raise ResultsError(f"the quick config {path} is not there (run from a clone of "
                           "pyflow, or pass --config)")
    return path


def report(study: str, path, check: bool, local_bins=None) -> tuple[str, list]:
    if study in ("yield-drag", "seed-code"):
        rep = yield_drag_report(path)
        checks = yield_drag_checks if study == "yield-drag" else seed_code_checks
        return format_yield_drag(rep), (checks(rep) if check else [])
    if study == "anisotropy":
        rep = anisotropy_report(path, local_bins=local_bins)
        return format_anisotropy(rep), (anisotropy_checks(rep) if check else [])
    rep = wake_report(path)
    return format_wake(rep), (wake_checks(rep) if check else [])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyflow.results", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("study", choices=STUDIES)
    ap.add_argument("store", nargs="*", help="ensemble file (with --quick: the output); "
                    "yield-drag and seed-code pool several stores of one model")
    ap.add_argument("--quick", action="store_true",
                    help="run the CI-sized config first, then --check")
    ap.add_argument("--config", help="config for --quick (default runs/quick/...)")
    ap.add_argument("--check", action="store_true",
                    help="test the paper's qualitative facts; exit 1 if one fails")
    ap.add_argument("--local-bins", type=int, nargs=2, metavar=("NX", "NY"),
                    help="anisotropy: subtract the mean displacement per cell of an NX x "
                         "NY grid instead of the global mean (a diagnostic, not the "
                         "paper's A)")
    a = ap.parse_intermixed_args(argv)
    rank = 0
    if a.config and not a.quick:
        ap.error("--config goes with --quick (the config of the run to make)")
    if a.local_bins and (a.study != "anisotropy" or a.check or a.quick):
        ap.error("--local-bins is an anisotropy diagnostic, without --check/--quick")
    try:
        if a.quick:
            from ..ensemble import mpi_world, run_ensemble
            comm, _ = mpi_world()
            rank = comm.Get_rank()
            cfg = a.config or str(_quick_config(a.study))
            if len(a.store) > 1:
                ap.error("--quick writes one store")
            out = a.store[0] if a.store else f"results_{a.study}_quick.h5"
            code = run_ensemble(cfg, out, quiet=True)
            if code != 0 or rank != 0:
                return code
            a.store, a.check = [out], True
        if not a.store:
            ap.error("give STORE.h5, or --quick")
        if len(a.store) > 1 and a.study not in ("yield-drag", "seed-code"):
            ap.error(f"{a.study} reads one store")
        text, checks = report(a.study, a.store if len(a.store) > 1 else a.store[0],
                              a.check, a.local_bins)
    except (ResultsError, store.StoreError, OSError, ValueError) as exc:
        print(f"pyflow.results: error: {exc}", file=sys.stderr)
        return 2
    print(text)
    bad = 0
    for name, ok, detail in checks:
        print(f"{'PASS' if ok else 'FAIL'}  {name}: {detail}")
        bad += not ok
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
