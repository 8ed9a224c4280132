"""The yield drag against obstacle size, channel width and packing fraction
(``python -m pyflow.studies.yield_drag_scaling STORE.h5 ... [--select KEY=V1,V2] [--json]
[--figure OUT.png --along sigma_obs|L_y|phi]``; docs/results.md, "Yield drag against obstacle size and
channel width" and "Towards jamming").

For every line of every store (searched or fixed): the channel (L_y from phi, N and
sigma_obs: pyflow.engine.geometry.channel_box; the gap (L_y - 2 w - sigma_obs) / 2
between obstacle and wall), f_c with its 95% interval and the cost (one definition:
pyflow.studies.search_cost.cost_rows), the yield drag F_y = N f_c (at an arrested state
the obstacle carries the whole drive N f_ext: the walls push along y only), f_c read
strictly (undecided runs as not flowing), and what tells whether t_max resolves the
verdict near f_c: the runs at the drives near f_c (inside its interval or within a factor
1.2 of it, NEAR_FACTOR) that are undecided (neither
arrested nor flowing at 5% of the free speed by t_max), the latest arrest time there
against t_max, and the distance the packing travelled before arresting (the mean of
v_x over time, integrated) against the free travel f_c t_max / zeta.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from .. import store
from ..analysis.ensemble import cells_of, line_critical_force, lines
from ..engine.geometry import channel_box
from ..ensemble.config import parse_config
from .search_cost import cost_rows, line_key

__all__ = ["channel", "travel", "scaling_rows", "main"]


def channel(p) -> tuple[float, float]:
    """(L_y, gap) of parameters p: the width from phi (sum sigma^2 = N (1 + delta^2) for
    every sample) and the free distance between obstacle and each wall."""
    L_y = channel_box(p, np.full(p.N, math.sqrt(1.0 + p.delta**2)))[1]
    w = p.w if p.walls else 0.0
    return L_y, 0.5 * (L_y - 2.0 * w - p.sigma_obs)


def travel(rec, since: float = 0.0) -> float:
    """The distance the packing travelled along the drive from t = since to the end of
    the run: the trapezoid integral of the sampled mean velocity v_x over t.  (The
    relaxation of the Poisson start within the first sample interval is not resolved:
    a few hundredths of a diameter, against the 1 to 20 diameters of a run near f_c.)"""
    t, v = rec.traces["t"], rec.traces["v_x"]
    keep = t >= since
    t, v = t[keep], v[keep]
    return float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t)))


#: the drives whose runs tell whether t_max resolves the verdict: within this factor of
#: f_c, or inside its interval (a clean step leaves no probed drive inside it)
NEAR_FACTOR = 1.2


def _near(rec_f, low, high, f_c) -> bool:
    """A drive inside the interval or within NEAR_FACTOR of f_c."""
    lo = min(f_c / NEAR_FACTOR, f_c if math.isnan(low) else low)
    hi = max(f_c * NEAR_FACTOR, f_c if math.isnan(high) else high)
    return lo * (1 - 1e-12) <= rec_f <= hi * (1 + 1e-12)


def scaling_rows(path) -> list[dict]:
    """One row per line of the store: cost_rows' numbers plus sigma_obs, L_y, gap,
    F_y = N f_c (and its interval), the strict f_c, and the resolution diagnostics."""
    rows = cost_rows(path)
    with store.open(path) as ens:
        t_max = parse_config(ens.config_text).t_max
        cells = cells_of(ens)
        recs: dict = {}
        for rec in ens:
            recs.setdefault(line_key(rec.params), []).append(rec)
    by_key = {line_key(cs[0].params): cs for cs in lines(cells, "f_ext").values()}
    out = []
    for row in rows:
        cs = by_key[row["key"]]
        p = cs[0].params
        L_y, gap = channel(p)
        strict = line_critical_force(cs, strict=True, estimator="likelihood")
        fc, lo, hi = row["f_c"], row["low"], row["high"]
        near = [] if math.isnan(fc) else [r for r in recs[line_key(p)]
                                          if _near(r.params.f_ext, lo, hi, fc)]
        arrested = [r for r in near if r.status == "arrested"]
        dist = [travel(r) for r in arrested]
        out.append({**row, "phi": p.phi, "sigma_obs": p.sigma_obs, "L_y": L_y, "gap": gap,
                    "F_y": p.N * fc, "F_y_low": p.N * lo, "F_y_high": p.N * hi,
                    "f_c_strict": strict["f_c"], "strict": strict["resolved"],
                    "near_runs": len(near),
                    "near_undecided": sum(r.status == "undecided" for r in near),
                    "latest_arrest": max((r.arrest_time for r in arrested), default=math.nan),
                    "t_max": t_max,
                    "travel_to_arrest_median": float(np.median(dist)) if dist else math.nan,
                    "travel_to_arrest_max": max(dist, default=math.nan),
                    "free_travel": fc * t_max / p.zeta})
    return out


def _strict(r) -> str:
    """The strict f_c, or what the strict reading resolves of it."""
    return _fmt(r["f_c_strict"]) if not math.isnan(r["f_c_strict"]) else r["strict"]


def _fmt(v, spec=".3g") -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyflow.studies.yield_drag_scaling",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("stores", nargs="+", help="searched (or fixed-grid) stores")
    ap.add_argument("--json", action="store_true", help="the rows as JSON")
    ap.add_argument("--figure", metavar="PNG", help="draw F_y against --along")
    ap.add_argument("--along", choices=("sigma_obs", "L_y", "phi"), default="sigma_obs")
    ap.add_argument("--select", metavar="KEY=V1,V2",
                    help="only the lines whose KEY (N, sigma_obs, phi, ...) is one of these")
    a = ap.parse_args(argv)
    try:
        rows = [r for path in a.stores for r in scaling_rows(path)]
    except (OSError, store.StoreError) as exc:
        print(f"yield_drag_scaling: error: {exc}", file=sys.stderr)
        return 2
    if a.select:
        key, _, vals = a.select.partition("=")
        try:
            want = [float(v) for v in vals.split(",")]
        except ValueError:
            want = []
        if not want or not rows or key not in rows[0]:
            print(f"yield_drag_scaling: error: --select {a.select}: expected KEY=V1,V2 "
                  f"with KEY one of {sorted(k for k in (rows[0] if rows else {}))} and "
                  "numbers", file=sys.stderr)
            return 2
        rows = [r for r in rows if any(math.isclose(float(r[key]), v, rel_tol=1e-9)
                                       for v in want)]
    if a.json:
        print(json.dumps([{k: v for k, v in r.items() if k != "key"} for r in rows],
                         indent=1, default=lambda v: None))
    else:
        print("| line | N | sigma_obs | L_y | gap | f_c (95% interval) | F_y = N f_c | "
              "strict f_c | undecided near f_c | latest arrest / t_max | travel to arrest "
              "(median, max) | f_c t_max / zeta | runs | core-hours |")
        print("|" + " --- |" * 14)
        for r in rows:
            print(f"| {r['line']} | {r['N']} | {r['sigma_obs']:g} | {r['L_y']:.2f} | "
                  f"{r['gap']:.2f} | {r['resolved']} | {_fmt(r['F_y'])} ({_fmt(r['F_y_low'])}"
                  f" to {_fmt(r['F_y_high'])}) | {_strict(r)} | "
                  f"{r['near_undecided']} of {r['near_runs']} | "
                  f"{_fmt(r['latest_arrest'] / r['t_max'], '.2f')} | "
                  f"{_fmt(r['travel_to_arrest_median'], '.2f')}, "
                  f"{_fmt(r['travel_to_arrest_max'], '.2f')} | {_fmt(r['free_travel'], '.1f')}"
                  f" | {r['runs']} | {r['core_hours']:.3f} |")
        print(f"\ntotal: {sum(r['runs'] for r in rows)} runs, "
              f"{sum(r['core_hours'] for r in rows):.3f} core-hours")
    if a.figure:
        _figure(rows, a.along, a.figure)
    return 0


def _figure(rows, along, out) -> None:
    import matplotlib
    import matplotlib.pyplot as plt
    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "ps", "cairo"):
        plt.switch_backend("agg")
    ok = [r for r in rows if not math.isnan(r["F_y"])]
    ok.sort(key=lambda r: r[along])
    x = np.array([r[along] for r in ok])
    y = np.array([r["F_y"] for r in ok])
    lo = np.array([r["F_y"] - (r["F_y_low"] if not math.isnan(r["F_y_low"]) else r["F_y"])
                   for r in ok])
    hi = np.array([(r["F_y_high"] if not math.isnan(r["F_y_high"]) else r["F_y"]) - r["F_y"]
                   for r in ok])
    fig, ax = plt.subplots(figsize=(4.5, 3.4))
    ax.errorbar(x, y, yerr=[lo, hi], fmt="o", capsize=3)
    ax.set_xlabel({"sigma_obs": r"obstacle diameter $\sigma_{\rm obs}$",
                   "L_y": r"channel width $L_y$", "phi": r"$\phi$"}[along])
    ax.set_ylabel(r"yield drag $F_y = N f_c$")
    fig.tight_layout()
    fig.savefig(out, dpi=150)


if __name__ == "__main__":
    sys.exit(main())
