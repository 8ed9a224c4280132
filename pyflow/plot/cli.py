"""The command line of the figures: ``python -m pyflow.plot FIGURE STORE.h5 -o OUT``."""
from __future__ import annotations

import argparse
import sys

from . import FIGURES, MULTI, PlotError, render

__all__ = ["main"]


def parse_select(items):
    if not items:
        return None
    out = {}
    for it in items:
        key, sep, vals = it.partition("=")
        if not sep or not key or not vals:
            raise SystemExit(f"pyflow.plot: error: --select {it!r}: expected KEY=V1,V2")
        parsed = []
        for v in vals.split(","):
            low = v.strip().lower()
            if low in ("true", "false"):
                parsed.append(low == "true")
            else:
                try:
                    parsed.append(float(v))
                except ValueError:
                    parsed.append(v.strip())
        out[key.strip()] = parsed
    return out


def _movie(ap, a) -> int:
    from .movie import movie
    if len(a.store) == 1 and a.task:
        a.store.append(a.task)
    if len(a.store) != 2 or not a.output:
        ap.error("movie STORE.h5 TASK -o OUT.mp4|OUT.gif is required")
    import shutil
    if shutil.which("ffmpeg") is None and str(a.output).lower().endswith(".gif"):
        print("pyflow.plot: ffmpeg was not found: writing the .gif through Pillow, which "
              "keeps every frame in memory until the end (apt-get install ffmpeg streams "
              "them)", file=sys.stderr)
    try:
        r = movie(a.store[0], a.store[1], a.output, color=a.color, fps=a.fps,
                  dpi=100.0 if a.dpi is None else a.dpi, every=a.every, r_cut=a.r_cut,
                  dr=a.dr, progress=not a.quiet)
    except (PlotError, ValueError) as exc:
        print(f"pyflow.plot: error: {exc}", file=sys.stderr)
        return 2
    print(f"{r['path']}: {r['frames']} frames at {r['fps']:g} a second ({r['duration']:g} s), "
          f"encoded by {r['encoder']}")
    return 0


def main(argv=None) -> int:
    ap = _parser()
    a = ap.parse_intermixed_args(argv)
    if a.list:
        _print_list()
        return 0
    if a.figure == "movie":
        return _movie(ap, a)
    if a.dpi is None:
        a.dpi = 150.0
    if not (a.figure and a.store and a.output):
        ap.error("FIGURE STORE.h5 -o OUT.png|pdf are required (or --list)")
    try:
        out = render(a.figure, a.store, a.output, task=a.task, t0=a.t0, lag=a.lag,
                     scale=a.scale, r_cut=a.r_cut, dr=a.dr,
                     lags=tuple(a.lags) if a.lags else None, title=a.title,
                     labels=tuple(x.strip() for x in a.labels.split(",")) if a.labels
                     else None,
                     select=parse_select(a.select), pool=a.pool, dpi=a.dpi,
                     cell=a.cell, spacing=a.spacing)
    except (PlotError, ValueError) as exc:      # data or options out of range
        print(f"pyflow.plot: error: {exc}", file=sys.stderr)
        return 2
    print(out)
    return 0


def _print_list() -> None:
    for k, fn in FIGURES.items():         # the docstring's first paragraph, whole
        first = " ".join(fn.__doc__.strip().split("\n\n")[0].split())
        print(f"{k:16s} {first}")
    print(f"{'movie':16s} A movie of one task from its snapshots: movie STORE.h5 TASK "
          "-o OUT.mp4|OUT.gif [--color speed|d2min|neighbor-change] [--fps F] [--every n]")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m pyflow.plot", description=sys.modules["pyflow.plot"].__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("figure", nargs="?", help="figure name (--list)")
    ap.add_argument("store", nargs="*", help="ensemble file OUT.h5 (several for "
                    f"{', '.join(sorted(MULTI))})")
    ap.add_argument("-o", "--output", help="OUT.png or OUT.pdf")
    ap.add_argument("--list", action="store_true", help="name the figures")
    ap.add_argument("--task", help="task id, e.g. c0000_r0003 (default: the first that fits)")
    ap.add_argument("--t0", type=float, help="start snapshot time (default: the first in "
                    "the steady window of the energy)")
    ap.add_argument("--lag", type=float, help="lag in t0 (default: the next snapshot)")
    ap.add_argument("--scale", type=float, default=1.0, help="arrow scale factor")
    ap.add_argument("--r-cut", type=float, dest="r_cut",
                    help="neighbour cutoff of D2min / r_min of neighbour change (default: "
                         "first minimum of g(r))")
    ap.add_argument("--dr", type=float, default=0.2, help="neighbour-change margin")
    ap.add_argument("--lags", type=float, nargs="+", help="lags of the anisotropy figure")
    ap.add_argument("--title")
    ap.add_argument("--labels", help="legend prefix per store, comma-separated (several "
                    "stores)")
    ap.add_argument("--select", action="append", metavar="KEY=V1,V2",
                    help="ensemble figures: only cells with these parameter values")
    ap.add_argument("--dpi", type=float, help="PNG resolution (default 150; movies 100)")
    ap.add_argument("--pool", action="store_true",
                    help="ensemble figures: merge the cells of several stores of one model")
    ap.add_argument("--cell", type=int, help="fields: the store's cell number (default: "
                    "the cell with the most flowing runs)")
    ap.add_argument("--spacing", type=float, default=1.0,
                    help="fields: box side in mean diameters (default 1)")
    ap.add_argument("--color", default="speed", help="movie: speed, d2min or "
                    "neighbor-change (default speed)")
    ap.add_argument("--fps", type=float, default=25.0, help="movie: frames a second (25)")
    ap.add_argument("--every", type=int, default=1, help="movie: every n-th snapshot (1)")
    ap.add_argument("--quiet", action="store_true", help="movie: no progress bar")
    return ap

