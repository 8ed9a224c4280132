"""The flow around the obstacle against the foam experiments (docs/results.md, "The
flow as the experiments see it"): the features of pyflow.analysis.flow_features for
every cell of the given stores (runs/fields_paper_*.toml, runs/fields_experiment_*.toml).

    python -m pyflow.studies.fields_comparison STORE.h5 ... [--json OUT.json]
        [--figure OUT.png] [--spacing 1.0]

Prints one row per cell (geometry, f_ext, delta, b, flowing runs, each feature with
its standard error, the cell's core-hours: the wall time its tasks' kernels took on
this machine); the figure draws every feature against f_ext, one line per
(geometry, delta, b), from the same rows."""
from __future__ import annotations

import argparse
import json
import math
import sys
import warnings

import numpy as np

from .. import store
from ..analysis import fields as fl
from ..analysis import flow_features as ff

__all__ = ["comparison_rows", "format_rows", "draw_comparison", "main"]

_KEYS = ("N", "sigma_obs", "f_ext", "delta", "b")


def _geometry_name(p) -> str:
    return f"N = {p.N}, sigma_obs = {p.sigma_obs:g}"


def comparison_rows(paths, spacing: float = 1.0) -> list[dict]:
    """One row per cell of the stores: its parameters, runs, features, core-hours."""
    rows = []
    for path in paths:
        with store.open(path) as ens:
            recs = list(ens)
            for cell in sorted({r.cell for r in recs}):
                rr = [r for r in recs if r.cell == cell]
                p = rr[0].params
                row = {k: getattr(p, k) for k in _KEYS}
                row.update(store=str(path), geometry=_geometry_name(p), tasks=len(rr),
                           core_hours=sum(r.wall_seconds for r in rr) / 3600.0)
                try:
                    F = fl.cell_fields(rr, spacing=spacing)
                except ValueError:
                    row.update(runs=0, features={k: (math.nan, math.nan) for k in ff.FEATURES})
                    rows.append(row)
                    continue
                row.update(runs=F.runs, features=ff.features(F, rr[0].geometry))
                rows.append(row)
    return rows


def format_rows(rows) -> str:
    head = ["geometry", "f_ext", "delta", "b", "runs"] + list(ff.FEATURES) + ["core-h"]
    lines = [" | ".join(head), " | ".join("---" for _ in head)]
    for r in rows:
        cells = [r["geometry"], f"{r['f_ext']:g}", f"{r['delta']:g}", f"{r['b']:g}",
                 f"{r['runs']}/{r['tasks']}"]
        for k in ff.FEATURES:
            v, e = r["features"][k]
            cells.append("-" if not math.isfinite(v) else
                         f"{v:.3g}" if not math.isfinite(e) else f"{v:.3g} +- {e:.2g}")
        cells.append(f"{r['core_hours']:.3f}")
        lines.append(" | ".join(cells))
    return "\n".join("| " + ln + " |" for ln in lines)


def _lines(rows) -> dict:
    out: dict = {}
    for r in rows:
        out.setdefault((r["geometry"], r["delta"], r["b"]), []).append(r)
    return {k: sorted(v, key=lambda r: r["f_ext"]) for k, v in out.items()}


def draw_comparison(rows, fig=None):
    """Every feature against f_ext, one line per (geometry, delta, b); returns the
    Figure (matplotlib, no pyplot)."""
    from matplotlib.figure import Figure
    cols = 4
    rows_n = -(-len(ff.FEATURES) // cols)
    fig = fig or Figure(figsize=(16, 3.2 * rows_n), dpi=110)
    axs = fig.subplots(rows_n, cols).ravel()
    for ax in axs[len(ff.FEATURES):]:
        ax.set_visible(False)
    for key, rr in _lines(rows).items():
        f = [r["f_ext"] for r in rr]
        label = f"{key[0]}, delta = {key[1]:g}, b = {key[2]:g}"
        for ax, name in zip(axs, ff.FEATURES):
            v = np.array([r["features"][name][0] for r in rr])
            e = np.array([r["features"][name][1] for r in rr])
            ax.errorbar(f, v, yerr=np.where(np.isfinite(e), e, 0), marker="o", ms=3,
                        capsize=2, label=label)
            ax.set_xscale("log")
            ax.set_title(name, fontsize=9)
            ax.set_xlabel("f_ext")
    axs[0].legend(fontsize=6)
    return fig


def centre_lines(paths, select: dict, spacing: float = 1.0) -> dict:
    """{geometry: [(f_ext, x - x_obs, v / v_far, its error, U_xx)]} of the cells that
    match select ({parameter: value}), from the same fields as comparison_rows."""
    out: dict = {}
    for path in paths:
        with store.open(path) as ens:
            recs = [r for r in ens if r.matches(**select)] if select else list(ens)
            for cell in sorted({r.cell for r in recs}):
                rr = [r for r in recs if r.cell == cell]
                try:
                    F = fl.cell_fields(rr, spacing=spacing)
                except ValueError:
                    continue
                geo = rr[0].geometry
                p = ff.centre_profile(F, geo)
                rows = ff.centre_rows(F, geo)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)   # closed boxes
                    uxx = np.nanmean(F.strain[rows, :, 0, 0], axis=0)
                out.setdefault(_geometry_name(rr[0].params), []).append(
                    (rr[0].params.f_ext, p["x"], p["v"], p["v_err"], uxx))
    return {k: sorted(v, key=lambda t: t[0]) for k, v in out.items()}


def draw_centre_lines(lines: dict, fig=None):
    """v_x / v_far and U_xx along the centre line, one column per geometry, one line
    per drive."""
    from matplotlib.figure import Figure
    fig = fig or Figure(figsize=(6 * len(lines), 6.5), dpi=120)
    axs = fig.subplots(2, len(lines), squeeze=False)
    for c, (geom, ll) in enumerate(lines.items()):
        for f, x, v, e, u in ll:
            axs[0, c].errorbar(x, v, yerr=np.where(np.isfinite(e), e, 0), marker=".",
                               ms=3, label=f"f_ext = {f:g}")
            axs[1, c].plot(x, u, marker=".", ms=3)
        axs[0, c].axhline(1.0, color="k", lw=0.5, ls=":")
        axs[1, c].axhline(0.0, color="k", lw=0.5, ls=":")
        axs[0, c].set_title(geom, fontsize=9)
        axs[0, c].set_ylabel("v_x / v_far (centre line)")
        axs[1, c].set_ylabel("U_xx (centre line)")
        axs[1, c].set_xlabel("x - x_obs (flow to the right)")
        axs[0, c].legend(fontsize=7)
    return fig


def _jsonable(rows):
    return [{**r, "features": {k: list(v) for k, v in r["features"].items()}} for r in rows]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyflow.studies.fields_comparison",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stores", nargs="+")
    ap.add_argument("--json")
    ap.add_argument("--figure")
    ap.add_argument("--spacing", type=float, default=1.0)
    ap.add_argument("--profiles", metavar="OUT.png", help="the centre-line profiles of "
                    "the cells --select leaves (e.g. --select delta=0.15 --select b=0)")
    ap.add_argument("--select", action="append", metavar="KEY=V", default=[])
    a = ap.parse_args(argv)
    try:
        rows = comparison_rows(a.stores, a.spacing)
    except (OSError, store.StoreError, ValueError) as exc:
        print(f"fields_comparison: error: {exc}", file=sys.stderr)
        return 2
    print(format_rows(rows))
    print(f"\ncore-hours in all: {sum(r['core_hours'] for r in rows):.3f}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(_jsonable(rows), fh, indent=1)
    if a.figure:
        fig = draw_comparison(rows)
        fig.tight_layout()
        fig.savefig(a.figure)
    if a.profiles:
        sel = {k: float(v) for k, _, v in (x.partition("=") for x in a.select)}
        fig = draw_centre_lines(centre_lines(a.stores, sel, a.spacing))
        fig.tight_layout()
        fig.savefig(a.profiles)
    return 0


if __name__ == "__main__":
    sys.exit(main())
