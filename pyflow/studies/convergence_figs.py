"""The figures of the convergence study (python -m pyflow.studies.convergence
--figures DIR): f_c against dt, the flow fractions, f_c against the reading time;
each returns the numbers it draws, which are the tables' (pyflow.studies.convergence)."""
from __future__ import annotations

import math

from matplotlib.figure import Figure

from ..analysis.convergence import critical_force_of, verdict_counts
from ..analysis.flow import flow_curve
from .convergence import DEFAULT_RULE, READ_TIMES, reading_rows

__all__ = ["fc_points", "draw_fc_dt", "flow_points", "draw_flow_fraction",
           "draw_reading_time"]


def fc_points(sets: dict) -> dict:
    """{method: [(dt, f_c, low, high)]}: what draw_fc_dt plots (dt_table's numbers)."""
    out: dict = {}
    for (m, dt), s in sorted(sets.items()):
        fc = critical_force_of(s["verdicts"])
        out.setdefault(m, []).append((dt, fc["f_c"], fc["low"], fc["high"]))
    return out


def draw_fc_dt(sets: dict, path) -> dict:
    pts = fc_points(sets)
    fig = Figure(figsize=(5, 3.6))
    ax = fig.subplots()
    for i, (m, rows) in enumerate(sorted(pts.items())):
        dt = [r[0] * (1.0 + 0.03 * i) for r in rows]       # offset: the bars do not hide
        fc = [r[1] for r in rows]
        lo = [r[1] - r[2] if math.isfinite(r[2]) else 0.0 for r in rows]
        hi = [r[3] - r[1] if math.isfinite(r[3]) else 0.0 for r in rows]
        ax.errorbar(dt, fc, yerr=[lo, hi], marker="os"[i % 2], capsize=3, label=m)
    ax.set_xscale("log")
    ax.set_xlabel(r"$\Delta t$")
    ax.set_ylabel(r"$f_c$ (95% interval)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return pts


def flow_points(sets: dict) -> dict:
    """{(method, dt): (f_ext, fraction, low, high)} (flow.flow_curve of the counts)."""
    return {k: flow_curve(*verdict_counts(s["verdicts"])) for k, s in sets.items()}


def draw_flow_fraction(sets: dict, path, by=("method", "dt")) -> dict:
    pts = flow_points(sets)
    fig = Figure(figsize=(5, 3.6))
    ax = fig.subplots()
    for key, (f, fr, lo, hi) in sorted(pts.items()):
        text = ", ".join(f"{k} = {v:g}" if k != "method" else v for k, v in zip(by, key))
        line, = ax.plot(f, fr, marker="o", label=text)
        ax.fill_between(f, lo, hi, color=line.get_color(), alpha=0.12)
    ax.set_xscale("log")
    ax.set_xlabel(r"$f_{ext}$")
    ax.set_ylabel("flow fraction")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return pts


def draw_reading_time(paths, path, key=("euler", 0.1), times=READ_TIMES,
                      rule=DEFAULT_RULE) -> list:
    rows = reading_rows(paths, key, times, rule)
    fig = Figure(figsize=(8, 3.2))
    a, b = fig.subplots(1, 2)
    t = [r["T"] for r in rows]
    fc = [r["fc"]["f_c"] for r in rows]
    lo = [r["fc"]["f_c"] - r["fc"]["low"] if math.isfinite(r["fc"]["low"]) else 0 for r in rows]
    hi = [r["fc"]["high"] - r["fc"]["f_c"] if math.isfinite(r["fc"]["high"]) else 0
          for r in rows]
    a.errorbar(t, fc, yerr=[lo, hi], marker="o", capsize=3)
    a.set_xscale("log")
    a.set_xlabel("reading time T")
    a.set_ylabel(r"$f_c$ read at T")
    b.plot(t, [r["changed"]["changed"] / max(r["changed"]["pairs"], 1) for r in rows],
           marker="o")
    b.set_xscale("log")
    b.set_xlabel("reading time T")
    b.set_ylabel(f"verdicts changed by t = {times[-1]:g}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return rows
