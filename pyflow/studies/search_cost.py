"""What f_c costs: a drive search against a fixed grid of drives
(``python -m pyflow.studies.search_cost SEARCHED.h5 [GRID.h5 ...]``; docs/benchmarks.md,
"Drive search").

For every line of every store: the runs, the kernel steps and core-hours its finished
tasks took (the sum of their kernel wall times, on the machine that ran them), and f_c
with its 95% interval by the one likelihood estimator (pyflow.analysis.flow.
likelihood_critical_force) whatever the store: a grid's interval is then as honest as the
search's, and the two compare at the same definition.  The interval's half-widths are
given relative to f_c, as [search] rel_width states its target.
"""
from __future__ import annotations

import argparse
import math
import sys

from .. import store
from ..analysis.ensemble import cells_of, line_critical_force, line_label, lines

__all__ = ["cost_rows", "line_key", "main"]


def cost_rows(path) -> list[dict]:
    """One row per line of the store (phi first): drives, runs, steps, core-hours,
    f_c, low, high (NaN where open or not estimable), and how a search stopped."""
    with store.open(path) as ens:
        cells = cells_of(ens)
        stopped = {line_key(s.params): s.stopped for s in (ens.searches or [])}
        cost: dict = {}
        for rec in ens:
            c = cost.setdefault(line_key(rec.params), [0.0, 0, 0])
            c[0] += rec.wall_seconds
            c[1] += rec.steps
            c[2] += 1
    rows = []
    for key, cs in lines(cells, "f_ext").items():
        fc = line_critical_force(cs, estimator="likelihood")
        p = cs[0].params
        ident = line_key(p)
        secs, steps, runs = cost.get(ident, (math.nan, 0, 0))
        rows.append({"store": str(path), "key": ident, "line": line_label(key, tex=False) or
                     f"phi = {p.phi:g}", "N": p.N, "drives": len(cs), "runs": runs,
                     "particle_steps": steps * p.N, "core_hours": secs / 3600.0,
                     "f_c": fc["f_c"], "low": fc["low"], "high": fc["high"],
                     "resolved": fc["resolved"], "stopped": stopped.get(ident, "")})
    return rows


def line_key(p) -> tuple:
    """A line's parameters: every identity key but the drive."""
    return tuple(sorted((k, v) for k, v in p.identity().items() if k != "f_ext"))


def _pct(fc, end) -> str:
    if math.isnan(fc) or math.isnan(end):
        return "open"
    return f"{100 * (end / fc - 1):+.1f}%"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyflow.studies.search_cost",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("stores", nargs="+", help="searched or fixed-grid stores")
    a = ap.parse_args(argv)
    try:
        rows = [r for path in a.stores for r in cost_rows(path)]
    except (OSError, store.StoreError) as exc:
        print(f"search_cost: error: {exc}", file=sys.stderr)
        return 2
    print("| store | line | drives | runs | particle-steps | core-hours | f_c (95% interval) "
          "| interval against f_c | search |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['store']} | {r['line']} | {r['drives']} | {r['runs']} | "
              f"{r['particle_steps']:.3g} | {r['core_hours']:.3f} | {r['resolved']} | "
              f"{_pct(r['f_c'], r['low'])} / {_pct(r['f_c'], r['high'])} | "
              f"{r['stopped'] or '-'} |")
    total = sum(r["core_hours"] for r in rows)
    print(f"\ntotal: {sum(r['runs'] for r in rows)} runs, {total:.3f} core-hours")
    return 0


if __name__ == "__main__":
    sys.exit(main())
