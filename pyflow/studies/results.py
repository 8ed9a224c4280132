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
import math
import sys
from pathlib import Path

from .. import _threads  # noqa: F401  (before numpy: one core per process)

import numpy as np

from .. import store
from ..analysis import ensemble as red
from ..analysis.flow import fc_text
from ..plot.draw import line_label
from .errors import ResultsError
from .wake import format_wake, wake_checks, wake_density, wake_report  # noqa: F401

__all__ = ["PAPER", "yield_drag_report", "line_report", "yield_drag_fit", "anisotropy_report",
           "wake_report", "main"]

#: what the paper states (section "Results: Effect of External Driving" and
#: "Anisotropy of plastic rearrangements"); None where it gives no number
PAPER = {
    "f_c": {1.15: 5e-5, 1.2: 1e-4, 1.3: 2e-4},
    "all_flow_phi": (0.9, 1.0),             # every run flows down to f_ext = 1e-5
    "abar_short_lag_delta0": 0.35,
    "abar_plateau_delta": 0.1,
}

STUDIES = ("yield-drag", "seed-code", "anisotropy", "drive-maps")


# ---- yield drag ----------------------------------------------------------------------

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


def _store_cells(paths) -> list:
    """The CellSummaries of every store (pyflow.analysis.ensemble), pooled; the same
    cell in two stores is an error (pool stores of different drives only)."""
    cells, seen = [], set()
    for path in paths:
        with store.open(path) as ens:
            for c in red.cells_of(ens):
                key = red.cell_key(c.params, c.method)
                if key in seen:
                    raise ResultsError(f"the stores hold the same cell twice (f_ext = "
                                       f"{c.params.f_ext:g}, phi = {c.params.phi:g}): pool "
                                       "stores of different drives only")
                seen.add(key)
                cells.append(c)
    if not cells:
        raise ResultsError(f"{', '.join(map(str, paths))}: no parameter cell")
    return cells


def line_report(cs) -> dict:
    """f_c (also strict), the paper's value, drag bounds and the drag fit of a line."""
    phi = cs[0].params.phi
    flowing = [c for c in cs if c.counts["arrested"] == 0 and c.counts["flowing"] > 0]
    fit = yield_drag_fit([c.velocity[0] for c in flowing], [c.drag[0] for c in flowing])
    # model-free bounds: an arrested run holds F_x = N f_ext statically (force
    # balance), so the static yield drag is at least the largest such drag; the
    # smallest drag of a cell where every run moves bounds the dynamic one (the
    # v -> 0 end of the flowing branch) from above if the branch rises with v
    held = [c.params.N * c.params.f_ext for c in cs if c.counts["arrested"] > 0]
    moving = [c.drag[0] for c in flowing if c.flowing > 0]
    return {"cells": cs, "f_c": red.line_critical_force(cs),
            # undecided runs (not arrested, v < flow_vfrac f_ext / zeta) counted as not
            # flowing: the two bracket what a binary criterion could give
            "f_c_strict": red.line_critical_force(cs, strict=True),
            "paper_f_c": PAPER["f_c"].get(phi), "paper_all_flow": phi in PAPER["all_flow_phi"],
            "drag_fit": fit, "static_drag_max": max(held) if held else 0.0,
            "flowing_drag_min": min(moving) if moving else math.nan}


def yield_drag_report(path) -> dict:
    """{line key: report} per phi (and any other parameter but f_ext that differs
    between the cells, scanned or fixed, in any of the pooled stores: models are never
    mixed).  `path` may be a list of stores of one model at different drives."""
    paths = list(path) if isinstance(path, (list, tuple)) else [path]
    return {key: line_report(cs)
            for key, cs in red.lines(_store_cells(paths), "f_ext").items()}


def _cells_at(rep, phi, f_ext) -> list:
    """Every cell (one per line of the store) at this phi and f_ext; an error if none."""
    out = [c for line in rep.values() for c in line["cells"]
           if math.isclose(c.params.phi, phi) and
           math.isclose(c.params.f_ext, f_ext, rel_tol=1e-9)]
    if not out:
        raise ResultsError(f"no cell phi = {phi:g}, f_ext = {f_ext:g} in the store: the "
                           "check needs it")
    return out


def _counts_text(c) -> str:
    n = c.counts
    return (f"{n['flowing']} flowing, {n['undecided']} undecided, {n['arrested']} arrested, "
            f"{n['failed'] + n['unstable']} failed or unstable")


def _all_runs(c, want: str) -> bool:
    """Every run of the cell has the verdict `want` (a failed or unstable run fails)."""
    return c.finished > 0 and c.counts[want] == c.finished


def yield_drag_checks(rep) -> list[tuple[str, bool, str]]:
    """The paper's facts at phi = 1.2 that hold whatever f_c is exactly: every run at
    f_ext = 1e-3 flows (v >= flow_vfrac f_ext / zeta: undecided does not count), every
    run at f_ext = 1e-5 arrests; a failed or unstable run fails the check."""
    out = []
    for f, want in ((1e-3, "flowing"), (1e-5, "arrested")):
        cells = _cells_at(rep, 1.2, f)
        other = red.varying_keys([c.params for c in cells])
        for c in cells:
            where = ", ".join(f"{k} = {getattr(c.params, k)}" for k in other)
            out.append((f"phi = 1.2, f_ext = {f:g}{', ' + where if where else ''}: all "
                        f"{c.finished} runs {want}", _all_runs(c, want), _counts_text(c)))
    return out


def seed_code_checks(rep) -> list[tuple[str, bool, str]]:
    """At phi = 1.2, f_ext = 3e-4: the paper's model arrests every run (its f_c is
    above), the seed-code scene flows every run (its f_c is below, as the paper's)."""
    cells: dict = {}
    for c in _cells_at(rep, 1.2, 3e-4):
        cells.setdefault(c.params.scene, []).append(c)
    missing = [s for s in ("paper", "seed_code") if s not in cells]
    if missing:
        raise ResultsError(f"the seed-code check needs both scenes at phi = 1.2, f_ext = "
                           f"3e-4 ([model] scene = [\"paper\", \"seed_code\"]); missing "
                           f"{missing}")
    out = []
    for scene, want in (("paper", "arrested"), ("seed_code", "flowing")):
        for c in cells[scene]:                       # every cell of the scene
            p = c.params
            where = "" if len(cells[scene]) == 1 else f" (delta = {p.delta:g}, N = {p.N})"
            out.append((f"phi = 1.2, f_ext = 3e-4, scene {scene}{where}: all {c.finished} "
                        f"runs {want}", _all_runs(c, want), _counts_text(c)))
    return out


def _fmt_fc(fc) -> str:
    return fc_text(fc, digits=2, brackets=True, scan="scanned range")


def _row(c) -> str:
    p = c.params
    ta = "" if c.mean_arrest_time is None else f"{c.mean_arrest_time:.3g}"
    return (f"| {p.f_ext:g} | {c.decided} | {c.counts['flowing']} | {c.counts['undecided']} | "
            f"{c.counts['arrested']} | {c.flow_fraction:.2f} [{c.ff_low:.2f}, {c.ff_high:.2f}]"
            f" | {ta} | {c.drag[0]:.4g} | {c.drag[0] / (p.N * p.f_ext):.3f} | "
            f"{c.velocity[0] / p.f_ext:.3f} | {c.energy[0]:.3g} |")


def format_yield_drag(rep) -> str:
    out = []
    for key, line in rep.items():
        label = line_label(key, tex=False) or "every cell"
        out.append(f"### {label}")
        out.append("| f_ext | runs | flowing | undecided | arrested | flow fraction [95%] | "
                   "<t_arrest> | drag F_x | F_x / (N f_ext) | <v_x> / f_ext | E/N |")
        out.append("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        out.extend(_row(c) for c in line["cells"])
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

def anisotropy_report(path, lags=red.PAPER_LAGS, local_bins=None) -> dict:
    """{line: {delta: {lag: (A-bar, error over runs, pairs, runs, runs left out)}}}, one
    line per combination of the parameters other than delta that the store varies
    (usually one line, key ()); pyflow.analysis.ensemble.abar_table; local_bins: see
    analysis.mean_anisotropy."""
    out = {}
    with store.open(path) as ens:
        try:
            lines = red.abar_lines(list(ens), lags, "delta", local_bins)
        except ValueError as exc:
            raise ResultsError(str(exc)) from None
        for combo, table in lines.items():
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
    few = [d for d in (lo, hi) if table[d][lag][3] < 2]
    if few:
        raise ResultsError(f"the anisotropy check needs at least 2 flowing runs per delta "
                           f"(its error is over runs); delta = {few} has fewer")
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
    parts = []
    for combo, table in rep.items():
        if combo:
            parts.append(f"### {line_label(combo, tex=False)}")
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
        cells = [("" if lag not in per else f"{per[lag][0]:.3f} +- {per[lag][1]:.3f}"
                  if math.isfinite(per[lag][1]) else f"{per[lag][0]:.3f} (1 run: no error)")
                 for lag in lags]
        runs = max([per[lag][3] for lag in lags if lag in per] or [0])
        left = str(per["left"]) + (f" (+ {per['failed']} failed)" if per["failed"] else "")
        out.append(f"| {d:g} | " + " | ".join(cells) + f" | {runs} | {left} |")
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
