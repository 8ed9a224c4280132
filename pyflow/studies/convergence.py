"""Is the yield drag converged?  ``python -m pyflow.studies.convergence STORE.h5 ...
[--long LONG.h5] [--size SIZE.h5 ...] [--size-long SIZE_LONG.h5] [--figures DIR]`` prints docs/convergence.md's tables.

The stores are those of runs/convergence_*.toml: the same drives and realizations (the
same initial states: a cell's seed does not depend on dt or the method) under every
setting (method, dt), recorded with the strictest arrest rule read (window 2000,
energy_rtol 1e-12), so that every looser rule's verdicts are in the traces
(pyflow/ensemble/reading_time.py).  Unless a table says otherwise, verdicts are read
with the default rule (docs/arrest.md: window 1000, energy_rtol 1e-10, disp_tol 1e-7).

Every f_c printed is pyflow.analysis.convergence.critical_force_of on the setting's
verdicts, which is the summary's f_c line (pyflow.ensemble summary --window ...:
tests/ensemble/test_convergence_rules.py checks that they agree); shifts, changed verdicts and
their intervals are the functions of pyflow.analysis.convergence.  Costs are the
stored wall-clock seconds of the runs (one core each).
"""
from __future__ import annotations

from .. import _threads  # noqa: F401  (before numpy: one core)

import argparse
import math
from pathlib import Path

import numpy as np

from .. import store
from ..analysis.convergence import critical_force_of, fc_shift, paired_changes
from ..analysis.flow import fc_text
from ..ensemble.arrest import ArrestRule
from ..ensemble.config import parse_config
from ..ensemble.reading_time import cells_at, check_reading_time, check_rule, records_at

__all__ = ["DEFAULT_RULE", "READ_TIMES", "RULES", "settings", "fc_text", "dt_table",
           "reading_table", "rule_table", "extension_rows", "extension_table",
           "extended_line_row", "extended_line_text", "draw_fc_dt", "draw_flow_fraction",
           "draw_reading_time", "main"]

DEFAULT_RULE = ArrestRule()
READ_TIMES = (1e4, 2.5e4, 5e4, 1e5)
RULES = [(w, r) for w in (500.0, 1000.0, 2000.0) for r in (1e-8, 1e-10, 1e-12)]


def settings(paths, at=None, rule=DEFAULT_RULE, by=("method", "dt")) -> dict:
    """{setting: {'verdicts': {(f_ext, realization): status}, 'seconds': stored wall
    seconds of the runs, 'steps_read': steps the runs take when stopped as read,
    'steps': steps they took}} of the stores, read at `at` under `rule`; a setting is
    the tuple of the `by` values of a run ('method' or a Params field)."""
    out: dict = {}
    for path in paths:
        with store.open(path) as ens:
            cfg = parse_config(ens.config_text)
            t = None if at is None else check_reading_time(at, cfg)
            ru = check_rule(rule, cfg)
            full = {r.task_id: r for r in ens}
            for rec in records_at(full.values(), cfg, t if t is not None else cfg.t_max, ru):
                p = rec.params
                key = tuple(rec.method if k == "method" else getattr(p, k) for k in by)
                s = out.setdefault(key, {"verdicts": {}, "seconds": 0.0, "steps": 0,
                                         "steps_read": 0})
                if (p.f_ext, rec.realization) in s["verdicts"]:
                    raise ValueError(f"{path}: setting {key} has f_ext = {p.f_ext:g}, "
                                     f"realization {rec.realization} twice (stores overlap)")
                s["verdicts"][(p.f_ext, rec.realization)] = rec.status
                whole = full[rec.task_id]
                s["seconds"] += whole.wall_seconds
                s["steps"] += whole.steps
                s["steps_read"] += int(round(rec.t_end / p.dt))
    return out


def _shift_text(sh: dict) -> str:
    if not math.isfinite(sh["ratio"]):
        return "-"
    if math.isnan(sh["low"]):
        return f"{sh['ratio'] - 1:+.0%} (interval open: {sh['open']:.0%} of resamples)"
    return f"{sh['ratio'] - 1:+.0%} ({sh['low'] - 1:+.0%} to {sh['high'] - 1:+.0%})"


def reference(sets: dict) -> tuple:
    """The finest setting: Heun at its smallest dt if present, else Euler's smallest."""
    heun = sorted(dt for m, dt in sets if m == "heun")
    return ("heun", heun[0]) if heun else ("euler", min(dt for _, dt in sets))


def dt_rows(sets: dict, n_boot: int = 2000) -> list[dict]:
    ref = reference(sets)
    rows = []
    for key in sorted(sets, key=lambda k: (k[0], -k[1])):
        v = sets[key]["verdicts"]
        row = {"method": key[0], "dt": key[1], "runs": len(v),
               "fc": critical_force_of(v), "reference": key == ref,
               "core_hours": sets[key]["seconds"] / 3600.0}
        if key != ref:
            row["shift"] = fc_shift(v, sets[ref]["verdicts"], n_boot=n_boot)
            row["changed"] = paired_changes(v, sets[ref]["verdicts"])
        rows.append(row)
    return rows


def dt_table(sets: dict, n_boot: int = 2000) -> str:
    rows = dt_rows(sets, n_boot)
    ref = reference(sets)
    out = [f"| method | dt | runs | f_c (95% interval) | f_c shift against {ref[0]} "
           f"{ref[1]:g} (95% paired) | verdicts changed (95%) | core-hours |",
           "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        if r["reference"]:
            sh = ch = "reference"
        else:
            sh = _shift_text(r["shift"])
            c = r["changed"]
            ch = f"{c['changed']}/{c['pairs']} ({c['low']:.0%} to {c['high']:.0%})"
        out.append(f"| {r['method']} | {r['dt']:g} | {r['runs']} | {fc_text(r['fc'])} | "
                   f"{sh} | {ch} | {r['core_hours']:.2f} |")
    return "\n".join(out)


def by_drive_table(sets: dict) -> str:
    """Verdicts changed against the reference, per drive."""
    ref = reference(sets)
    fs = sorted({f for f, _ in sets[ref]["verdicts"]})
    out = ["| method, dt | " + " | ".join(f"{f:.3g}" for f in fs) + " |",
           "| --- |" + " --- |" * len(fs)]
    for key in sorted(sets, key=lambda k: (k[0], -k[1])):
        if key == ref:
            continue
        by = paired_changes(sets[key]["verdicts"], sets[ref]["verdicts"])["by_drive"]
        out.append(f"| {key[0]} {key[1]:g} | " + " | ".join(
            f"{by[f][1]}/{by[f][0]}" if f in by else "-" for f in fs) + " |")
    return "\n".join(out)


def reading_rows(paths, key=("euler", 0.1), times=READ_TIMES, rule=DEFAULT_RULE
                 ) -> list[dict]:
    """Per reading time: f_c, the verdicts changed by the last time, and the cost of
    t_max = T against t_max = the last time (the steps of the runs as read)."""
    last = settings(paths, times[-1], rule)[key]
    rows = []
    for t in times:
        s = settings(paths, t, rule)[key]
        ch = paired_changes(s["verdicts"], last["verdicts"])
        rows.append({"T": t, "runs": len(s["verdicts"]), "fc": critical_force_of(s["verdicts"]),
                     "changed": ch, "cost": s["steps_read"] / last["steps_read"]})
    return rows


def reading_table(paths, key=("euler", 0.1), times=READ_TIMES) -> str:
    out = [f"| read at T | runs | f_c (95% interval) | verdicts changed by t = {times[-1]:g} "
           "(flowing at T, arrested later) | cost of t_max = T (of t_max = "
           f"{times[-1]:g}) |", "| --- | --- | --- | --- | --- |"]
    for r in reading_rows(paths, key, times):
        c = r["changed"]
        out.append(f"| {r['T']:g} | {r['runs']} | {fc_text(r['fc'])} | {c['changed']} "
                   f"({c['to_flow']}) of {c['pairs']} | {r['cost']:.0%} |")
    return "\n".join(out)


def rule_table(paths, keys=None) -> str:
    base = settings(paths)
    keys = keys or sorted(base, key=lambda k: (k[0], -k[1]))
    out = ["| window | energy_rtol | " + " | ".join(f"{m} {dt:g}: f_c, changed"
                                                 for m, dt in keys) + " |",
           "| --- | --- |" + " --- |" * len(keys)]
    for w, r in RULES:
        sets = settings(paths, rule=ArrestRule(window=w, energy_rtol=r))
        cells = []
        for k in keys:
            c = paired_changes(sets[k]["verdicts"], base[k]["verdicts"])
            cells.append(f"{fc_text(critical_force_of(sets[k]['verdicts']))}, "
                         f"{c['changed']}/{c['pairs']}")
        out.append(f"| {w:g} | {r:g} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def same_runs(long_path, paths, key=("euler", 0.1)) -> tuple[int, int]:
    """(runs of the long store found in `paths` under the same setting, N, sigma_obs,
    drive and realization, those whose traces are bit for bit those of the long run over the
    shorter run's samples): the same seeds give the same trajectory whatever t_max."""
    found = same = 0
    cell = lambda r: (r.params.N, r.params.sigma_obs, r.params.f_ext, r.realization)
    with store.open(long_path) as lo:
        longs = {cell(r): r for r in lo if (r.method, r.params.dt) == key}
        for path in paths:
            with store.open(path) as ens:
                for rec in ens:
                    k = cell(rec)
                    if (rec.method, rec.params.dt) != key or k not in longs:
                        continue
                    found += 1
                    a, b = rec.traces, longs[k].traces
                    n = len(a["t"])
                    same += all(np.array_equal(a[x], b[x][:n]) for x in a)
    return found, same


def _cells(ens, rule) -> list:
    """The cells of an open store at its t_max under `rule` (checked against the
    store's recorded rule)."""
    return cells_at(ens, None, rule=check_rule(rule, parse_config(ens.config_text)))


def line_rows(paths, rule=DEFAULT_RULE) -> list[dict]:
    """Per line of cells (every parameter but f_ext that differs, and the method) of the
    pooled stores, read under `rule`: f_c and the yield drag D_0 of the Herschel-Bulkley
    fit over the cells where every run moves (pyflow.studies.results' line report, the
    numbers of docs/results.md), with the runs per drive and their stored cost."""
    from ..analysis.ensemble import line_label, lines
    from .results import line_report
    from ..analysis.ensemble import duplicate_realization
    cells, seconds, sources = [], {}, []
    for path in paths:
        with store.open(path) as ens:
            sources.append((str(path), list(ens)))
            why = duplicate_realization(sources)
            if why is not None:
                raise ValueError(why)
            cells += _cells(ens, rule)
            for rec in ens:
                k = (rec.params.N, rec.params.sigma_obs)
                seconds[k] = seconds.get(k, 0.0) + rec.wall_seconds
    rows = []
    for key, cs in lines(cells, "f_ext").items():
        rep = line_report(cs)
        p = cs[0].params
        rows.append({"line": line_label(key, tex=False) or "all", "N": p.N,
                     "sigma_obs": p.sigma_obs, "runs": [c.decided for c in cs],
                     "drives": [c.params.f_ext for c in cs], "fc": rep["f_c"],
                     "fc_strict": rep["f_c_strict"], "fit": rep["drag_fit"],
                     "core_hours": seconds.get((p.N, p.sigma_obs), 0.0) / 3600.0})
    return rows


def extended_line_row(size_paths, long_path, rule=DEFAULT_RULE) -> dict:
    """The line of `long_path`'s (N, sigma_obs) from the size stores, with the long
    store's cells (runs extended past those stores' t_max, read at its own) in place of
    the cells of the same drives: f_c in both readings and the yield drag D_0 of the
    Herschel-Bulkley fit, by line_report as in line_rows."""
    from .results import line_report
    with store.open(long_path) as ens:
        long = _cells(ens, rule)
    keys = {(c.params.N, c.params.sigma_obs) for c in long}
    if len(keys) != 1:
        raise ValueError(f"{long_path}: expected one (N, sigma_obs) line, found {sorted(keys)}")
    key = keys.pop()
    drives = {c.params.f_ext for c in long}
    cells = list(long)
    for path in size_paths:
        with store.open(path) as ens:
            cells += [c for c in _cells(ens, rule)
                      if (c.params.N, c.params.sigma_obs) == key
                      and c.params.f_ext not in drives]
    cells.sort(key=lambda c: c.params.f_ext)
    rep = line_report(cells)
    return {"N": key[0], "sigma_obs": key[1], "drives": [c.params.f_ext for c in cells],
            "runs": [c.decided for c in cells], "fc": rep["f_c"],
            "fc_strict": rep["f_c_strict"], "fit": rep["drag_fit"]}


def extended_line_text(size_paths, long_path) -> str:
    r = extended_line_row(size_paths, long_path)
    fit = r["fit"]
    d0 = ("-" if not math.isfinite(fit["D_0"]) else
          f"{fit['D_0']:.3g} +- {fit['D_0_err']:.2g} ({fit['points']} points; D_0 / sigma_obs "
          f"= {fit['D_0'] / r['sigma_obs']:.3g})")
    return (f"N = {r['N']}, sigma_obs = {r['sigma_obs']:g} with the extended runs in place "
            f"of the same drives ({min(r['drives']):.3g} to {max(r['drives']):.3g}, "
            f"{len(r['drives'])} drives): f_c {fc_text(r['fc'])}; undecided as not flowing "
            f"{fc_text(r['fc_strict'])}; yield drag D_0 {d0}")


def size_table(paths, rule=DEFAULT_RULE) -> str:
    out = ["| line | N | sigma_obs | drives | runs per drive | f_c (95% interval) | f_c, "
           "undecided as not flowing | yield drag D_0 (fit points) | core-hours (the line's "
           "runs) |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in line_rows(paths, rule):
        fit = r["fit"]
        d0 = ("-" if not math.isfinite(fit["D_0"]) else
              f"{fit['D_0']:.3g} +- {fit['D_0_err']:.2g} ({fit['points']})")
        runs = sorted(set(r["runs"]))
        out.append(f"| {r['line']} | {r['N']} | {r['sigma_obs']:g} | {min(r['drives']):.3g} to "
                   f"{max(r['drives']):.3g} ({len(r['drives'])}) | "
                   f"{'-'.join(map(str, (runs[0], runs[-1]))) if len(runs) > 1 else runs[0]} | "
                   f"{fc_text(r['fc'])} | {fc_text(r['fc_strict'])} | {d0} | "
                   f"{r['core_hours']:.2f} |")
    return "\n".join(out)


def extension_rows(path, times) -> list[dict]:
    """Per reading time T of one store (runs extended past the t_max of another, same
    seeds): per drive the runs arrested, undecided (still creeping below the flow
    rule's speed) and flowing as the summary reads them at T, their mean velocity in
    units of the free speed f_ext / zeta, and f_c in both readings of the undecided
    runs (the summary's f_c lines at --at T)."""
    from ..analysis.ensemble import line_critical_force
    from ..ensemble.summary import cell_summaries
    rows = []
    for t in times:
        cells = cell_summaries(path, at=t)[0]
        cells = sorted(cells, key=lambda c: c.params.f_ext)
        rows.append({"T": t, "fc": line_critical_force(cells),
                     "fc_strict": line_critical_force(cells, strict=True),
                     "drives": [(c.params.f_ext, c.counts.get("arrested", 0),
                                 c.counts.get("undecided", 0), c.counts.get("flowing", 0),
                                 c.velocity[0] * c.params.zeta / c.params.f_ext)
                                for c in cells]})
    return rows


def extension_table(path, times=(1e5, 2e5, 3e5)) -> str:
    rows = extension_rows(path, times)
    fs = [d[0] for d in rows[0]["drives"]]
    out = ["| read at T | " + " | ".join(f"f_ext = {f:.3g}: arrested / undecided / "
                                           "flowing (mean v / free speed)" for f in fs)
           + " | f_c (95% interval) | f_c, undecided as not flowing |",
           "| --- |" + " --- |" * (len(fs) + 2)]
    for r in rows:
        cells = [f"{a} / {u} / {fl} ({v:.2g})" for _, a, u, fl, v in r["drives"]]
        out.append(f"| {r['T']:g} | " + " | ".join(cells) +
                   f" | {fc_text(r['fc'])} | {fc_text(r['fc_strict'])} |")
    return "\n".join(out)


_FIGURES = ("fc_points", "draw_fc_dt", "flow_points", "draw_flow_fraction",
            "draw_reading_time")


def __getattr__(name):
    """The figures live in convergence_figs (they read this module's tables)."""
    if name in _FIGURES:
        from . import convergence_figs
        return getattr(convergence_figs, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyflow.studies.convergence",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("stores", nargs="+", help="the stores of runs/convergence_*.toml")
    ap.add_argument("--long", help="the store of runs/convergence_long.toml (t_max = 3e5)")
    ap.add_argument("--size", nargs="+", help="the stores of runs/convergence_size_*.toml")
    ap.add_argument("--size-long", help="the store of runs/convergence_size_14400_long.toml "
                    "(the N = 14,400 runs near the step extended to t_max = 3e5)")
    ap.add_argument("--figures", help="write the figures into this folder")
    ap.add_argument("--boot", type=int, default=2000, help="bootstrap resamples")
    a = ap.parse_args(argv)
    sets = settings(a.stores)
    print("## dt and integrator (default arrest rule)\n")
    print(dt_table(sets, a.boot))
    print("\nVerdicts changed against the reference, per drive:\n")
    print(by_drive_table(sets))
    print("\n## Reading time (Euler, dt = 0.1)\n")
    print(reading_table(a.stores))
    if a.size:
        print("\n## System size (default arrest rule)\n")
        print(size_table(a.size))
    if a.long:
        print(f"\n## Runs extended to t = 3e5 ({a.long})\n")
        print(reading_table([a.long], times=(1e5, 2e5, 3e5)))
        found, same = same_runs(a.long, a.stores)
        print(f"\n{same} of the {found} runs also in {', '.join(a.stores)} have the same "
              "traces bit for bit over the shorter run's samples")
    if a.size_long:
        print(f"\n## N = 14,400 runs extended to t = 3e5 ({a.size_long})\n")
        print(extension_table(a.size_long))
        if a.size:
            found, same = same_runs(a.size_long, a.size)
            print(f"\n{same} of the {found} runs also in {', '.join(a.size)} have the same "
                  "traces bit for bit over the shorter run's samples")
            print("\n" + extended_line_text(a.size, a.size_long))
    print("\n## Arrest rule (verdicts changed against the default rule)\n")
    print(rule_table(a.stores))
    if a.figures:
        from .convergence_figs import draw_fc_dt, draw_flow_fraction, draw_reading_time
        d = Path(a.figures)
        d.mkdir(parents=True, exist_ok=True)
        draw_fc_dt(sets, d / "convergence_fc_dt.png")
        draw_flow_fraction(sets, d / "convergence_flow_fraction_dt.png")
        if a.size:
            size = settings(a.size, by=("N", "sigma_obs"))
            # N = 900: the paper's numerics (Euler, dt = 0.1) of the dt study
            base = settings(a.stores, by=("N", "sigma_obs", "method", "dt"))
            size.update({k[:2]: v for k, v in base.items() if k[2:] == ("euler", 0.1)})
            draw_flow_fraction(size, d / "convergence_flow_fraction_size.png",
                               by=("N", "sigma_obs"))
        draw_reading_time(a.stores, d / "convergence_reading_time.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
