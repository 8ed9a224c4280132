"""The flow-fraction table of a store: ``python -m pyflow.ensemble summary OUT.h5
[--at T] [--window W] [--energy-rtol R] [--disp-tol D] [--flow-vfrac F] [--json]
[--config]``.

Every number comes from pyflow.analysis.ensemble (cell_summary, line_critical_force);
this module only lays them out.  A value that does not apply (the mean arrest time of
a cell where no run arrested) prints as '-', never 'nan'.  at = T reads the verdicts
and means as they stood at time T, and rule = {...} (the --window ... options) under
another arrest rule no stricter than the stored one (pyflow/ensemble/reading_time.py).
"""
from __future__ import annotations

import argparse
import json
import math
import sys

from .. import store
from ..analysis.ensemble import (cell_summary, fmt_value, line_critical_force, line_label,
                                 line_order, lines)
from .config import ConfigError, parse_config
from .reading_time import check_reading_time, check_rule, records_at

__all__ = ["cell_summaries", "summary_table", "summary_rows", "critical_forces", "format_table",
           "fmt_value", "summary_command", "summary_parser", "store_estimator", "search_lines", "search_report", "task_counts"]

_HEAD = {"realizations": "real", "finished": "fin", "flowing": "flow", "arrested": "arr",
         "undecided": "und", "unstable": "unst", "failed": "fail",
         "flow_fraction": "flow_frac", "ff_low": "95%_low", "ff_high": "95%_high",
         "mean_arrest_time": "<t_arrest>", "mean_drag": "<drag_x>",
         "mean_velocity": "<v_x>", "mean_energy": "<E/N>"}


def cell_summaries(path, at: float | None = None, rule=None) -> tuple[list, list, int]:
    """([CellSummary] in cell order, scanned keys, realizations) of a store.  Cells come from the
    stored config (so cells without a finished task still show); records are read one
    at a time.  The scanned keys end with 'method' when [run] method is a list.
    at: the verdicts and means as they stood at time T (ConfigError naming --at if T
    is not a sampled time in 0 < T <= t_max).  rule: the verdicts under another arrest
    rule (an ArrestRule or a mapping of some of its fields), no stricter than the
    stored one (ConfigError naming the field otherwise; reading_time.check_rule)."""
    with store.open(path) as ens:
        cfg = parse_config(ens.config_text)
        if at is not None:
            at = check_reading_time(at, cfg)
        rule = None if rule is None else check_rule(rule, cfg)
        by_cell: dict = {}
        for rec in ens:
            by_cell.setdefault(rec.cell, []).append(rec.task_id)
        if cfg.search is not None:            # the cells: the drives the search probed
            out, real = [], []
            order = sorted(by_cell, key=lambda c: (c // cfg.search.max_drives,
                                                   ens[by_cell[c][0]].params.f_ext))
            for c in order:
                line = c // cfg.search.max_drives
                recs = records_at((ens[t] for t in by_cell[c]), cfg, at, rule)
                first = ens[by_cell[c][0]]
                out.append(cell_summary(first.params, recs, method=cfg.cell_methods[line]))
                real.append(1 + max(ens[t].realization for t in by_cell[c]))
            scan = list(cfg.scan) + ["f_ext"] + (["method"] if cfg.method_scan else [])
            return out, scan, real
        out = []
        for c, (p, m) in enumerate(zip(cfg.cells, cfg.cell_methods)):
            recs = records_at((ens[t] for t in by_cell.get(c, [])), cfg, at, rule)
            out.append(cell_summary(p, recs, method=m))
        return out, list(cfg.scan) + (["method"] if cfg.method_scan else []), cfg.realizations


def summary_table(path, at: float | None = None, rule=None) -> list[dict]:
    """One row per parameter cell: the scanned keys (native types: str, bool, float),
    counts, flow fraction with its Wilson interval, and the per-cell means (None where
    a value does not apply); at: as they stood at time T, rule: under another arrest
    rule (cell_summaries)."""
    return summary_rows(*cell_summaries(path, at, rule))


def summary_rows(cells, scan, realizations) -> list[dict]:
    """summary_table's rows from cell_summaries' result (realizations: one number for
    every cell, or one per cell: a searched store's drives)."""
    rows = []
    for c, cs in enumerate(cells):
        row = {k: cs.method if k == "method" else getattr(cs.params, k)
               for k in scan} or {"cell": c}
        real = realizations[c] if isinstance(realizations, list) else realizations
        row.update(realizations=real, finished=cs.finished, **cs.counts,
                   flow_fraction=cs.flow_fraction, ff_low=cs.ff_low, ff_high=cs.ff_high,
                   mean_arrest_time=cs.mean_arrest_time, mean_drag=cs.drag[0],
                   mean_velocity=cs.velocity[0], mean_energy=cs.energy[0])
        rows.append({k: (None if isinstance(v, float) and math.isnan(v) else v)
                     for k, v in row.items()})
    return rows


def store_estimator(path) -> str:
    """The f_c estimator of a store: 'likelihood' for a drive search's, else
    'interpolation' (pyflow.analysis.ensemble.line_critical_force)."""
    with store.open(path) as ens:
        return "likelihood" if parse_config(ens.config_text).search is not None \
            else "interpolation"


def critical_forces(path_or_cells, at: float | None = None, rule=None,
                    estimator: str | None = None, strict: bool = False) -> list[str]:
    """One line per line of cells (every parameter but f_ext that differs, and the
    method when it does): f_c with its interval, or what the scan resolves of it.
    at, rule: read at time T, under another arrest rule (a store path only:
    CellSummaries are read already).  estimator: line_critical_force's (default: the
    store's, store_estimator; for cells, 'interpolation'); strict: undecided runs
    counted as not flowing."""
    cells = path_or_cells
    if not isinstance(cells, list):
        estimator = estimator or store_estimator(path_or_cells)
        cells = cell_summaries(path_or_cells, at, rule)[0]
    elif at is not None or rule is not None:
        raise ValueError("critical_forces(cells, at=..., rule=...): the cells are read "
                         "already; give the store's path, or cells from "
                         "cell_summaries(path, at, rule)")
    if len({c.params.f_ext for c in cells}) < 2 and estimator != "likelihood":
        return []
    out = []
    for key, cs in lines(cells, "f_ext").items():
        if any(c.params.f_ext <= 0 for c in cs):
            continue
        # a store with one line names its phi (nothing else varies): never a bare "all"
        where = line_label(key, tex=False) or f"phi = {cs[0].params.phi:g}"
        fc = line_critical_force(cs, strict=strict, estimator=estimator or "interpolation")
        out.append(f"critical force f_c [{where}]: {fc['resolved']}")
    return out


def search_lines(path) -> list[dict] | None:
    """A searched store's lines: {'line': label, 'stopped', 'probes', 'runs',
    'core_hours', 'f_c', 'low', 'high'} (the search's last decision, NaN as None), the
    core-hours summed from the line's finished task records (their kernel calls' wall
    time on the machine that ran them); None for a fixed scan."""
    with store.open(path) as ens:
        cfg = parse_config(ens.config_text)
        if cfg.search is None:
            return None
        secs: dict = {}
        for rec in ens:
            line = rec.cell // cfg.search.max_drives
            secs[line] = secs.get(line, 0.0) + rec.wall_seconds
        searches = ens.searches or []
    vary = line_order(list(cfg.scan) + (["method"] if cfg.method_scan else []))
    out = []
    for s in searches:
        label = line_label(tuple((k, s.method if k == "method" else getattr(s.params, k))
                                 for k in vary), tex=False) or f"phi = {s.params.phi:g}"
        out.append({"line": label, "stopped": s.stopped, "probes": len(s.probes),
                    "runs": s.runs, "core_hours": secs.get(s.line, 0.0) / 3600.0,
                    **{k: (None if math.isnan(v) else v)
                       for k, v in (("f_c", s.f_c), ("low", s.low), ("high", s.high))}})
    return out


_STOPPED = {"converged": "converged (the interval within +-{w:g}%)",
            "budget": "stopped at its budget of {m} probes (the interval is wider than "
                      "+-{w:g}%)",
            "below": "f_c below the bracket (flow fraction >= 1/2 at its low end)",
            "above": "f_c above the bracket (flow fraction < 1/2 at its high end)",
            "": "in progress"}


def search_report(path) -> list[str]:
    """The lines printed under a searched store's f_c lines: per line, how the search
    ended, its probes and runs, and the core-hours it used."""
    rows = search_lines(path)
    if rows is None:
        return []
    with store.open(path) as ens:
        sp = parse_config(ens.config_text).search
    out = []
    for r in rows:
        how = _STOPPED[r["stopped"]].format(w=100 * sp.rel_width, m=sp.max_drives)
        out.append(f"search [{r['line']}]: {how}; {r['probes']} probe(s), {r['runs']} "
                   f"run(s), {r['core_hours']:.3g} core-hours (this machine's)")
    return out


#: what the table's short column names mean (printed under it)
TABLE_KEY = ("key: real = realizations, fin = finished, flow / arr / und = flowing / "
             "arrested / undecided (neither rule\n     fired by t_max), unst = unstable, "
             "fail = failed; flow_frac = (flow + und) / (flow + und + arr)\n     with its "
             "95% Wilson interval; <t_arrest>, <drag_x>, <v_x>, <E/N>: means over the "
             "cell's runs\n     (docs/ensemble.md, \"Summary\")")


def task_counts(path) -> tuple[int, int]:
    """(finished, total) tasks of a store, for the batch scripts: a fixed scan's total is
    its task count; a drive search's is the finished count when every line has stopped,
    one more otherwise (its total is not known before it ends)."""
    with store.open(path) as ens:
        cfg = parse_config(ens.config_text)
        done = len(ens)
        if cfg.search is None:
            return done, len(cfg.tasks())
        lines = ens.searches or []
        return done, done + (0 if lines and all(x.stopped for x in lines) else 1)


def completeness(path) -> str | None:
    """A line saying that the store is not complete (tasks or searches still to run),
    or None when it is."""
    with store.open(path) as ens:
        cfg = parse_config(ens.config_text)
        done, flying = len(ens), len(ens.checkpoints)
        if cfg.search is not None:
            lines = ens.searches or []
            going = [s for s in lines if not s.stopped]
            if lines and not going:
                return None
            return (f"incomplete: {len(going) if lines else len(cfg.cells)} of "
                    f"{len(cfg.cells)} search(es) still going ({done} task(s) finished); "
                    "rerun the run's command to finish: the f_c lines are provisional")
        total = len(cfg.tasks())
    if done >= total:
        return None
    return (f"incomplete: {done} of {total} tasks finished ({flying} checkpointed in "
            "flight); rerun the run's command to finish: the counts and f_c lines are "
            "provisional")


def format_table(rows: list[dict]) -> str:
    if not rows:
        return "(no cells)"
    keys = list(rows[0])
    cols = [[_HEAD.get(k, k)] + [fmt_value(r[k]) for r in rows] for k in keys]
    widths = [max(len(x) for x in col) for col in cols]
    return "\n".join("  ".join(col[i].rjust(w) for col, w in zip(cols, widths))
                     for i in range(len(rows) + 1))


def summary_command(argv) -> int:
    """``python -m pyflow.ensemble summary``: prints the table (or --json rows, or the
    stored --config); returns the exit code (2: an unreadable store or a bad --at)."""
    a = summary_parser().parse_args(argv)
    return _summary(a)


def summary_parser() -> argparse.ArgumentParser:
    """The summary command's options (docs/ensemble.md's usage lists them: a test
    checks)."""
    ap = argparse.ArgumentParser(prog="python -m pyflow.ensemble summary",
                                 description="Flow-fraction table of an ensemble file.")
    ap.add_argument("store", help="OUT.h5")
    ap.add_argument("--config", action="store_true", help="print the stored config")
    ap.add_argument("--json", action="store_true", help="rows as JSON")
    ap.add_argument("--at", type=float, metavar="T",
                    help="the verdicts, means and f_c as they stood at time T (a whole "
                    "number of energy_every, 0 < T <= t_max), from the stored traces")
    for opt, field in (("--window", "window"), ("--energy-rtol", "energy_rtol"),
                       ("--disp-tol", "disp_tol"), ("--flow-vfrac", "flow_vfrac")):
        ap.add_argument(opt, type=float, dest=field, metavar="X",
                        help=f"read the verdicts with the arrest rule's {field} = X (no "
                        "stricter than the stored rule: pyflow/ensemble/reading_time.py)")
    ap.add_argument("--strict", action="store_true",
                    help="f_c with undecided runs counted as not flowing")
    ap.add_argument("--counts", action="store_true",
                    help="print 'FINISHED TOTAL' tasks only (for batch scripts; a "
                    "search's total is FINISHED + 1 until every line has stopped)")
    return ap


def _summary(a) -> int:
    rule = {k: getattr(a, k) for k in ("window", "energy_rtol", "disp_tol", "flow_vfrac")
            if getattr(a, k) is not None} or None
    try:
        if a.config:
            print(store.stored_config(a.store))
            return 0
        if a.counts:
            print(*task_counts(a.store))
            return 0
        cells = cell_summaries(a.store, at=a.at, rule=rule)
        rows = summary_rows(*cells)
        est = store_estimator(a.store)
        searches = search_lines(a.store)
    except (OSError, store.StoreError, ConfigError) as exc:
        print(f"pyflow.ensemble summary: error: {exc}", file=sys.stderr)
        return 2
    fc_lines = critical_forces(cells[0], estimator=est, strict=a.strict)
    if a.json:
        if searches is None:
            print(json.dumps(rows, indent=1))
        else:
            print(json.dumps({"rows": rows, "critical_forces": fc_lines,
                              "searches": searches}, indent=1))
        return 0
    note = completeness(a.store)
    if note is not None:
        print(note)
    if a.at is not None:
        print(f"as read at t = {a.at:g} (pyflow/ensemble/reading_time.py):")
    if rule is not None:
        print("read with the arrest rule " + ", ".join(f"{k} = {v:g}" for k, v in rule.items())
              + " (the others as stored; pyflow/ensemble/reading_time.py):")
    print(format_table(rows))
    print(TABLE_KEY)
    for line in fc_lines:
        print(line)
    for line in search_report(a.store):
        print(line)
    return 0
