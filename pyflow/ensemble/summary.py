"""The flow-fraction table of a store: ``python -m pyflow.ensemble summary OUT.h5``.

Every number comes from pyflow.analysis.ensemble (cell_summary, line_critical_force);
this module only lays them out.  A value that does not apply (the mean arrest time of
a cell where no run arrested) prints as '-', never 'nan'.
"""
from __future__ import annotations

import math

from .. import store
from ..analysis.ensemble import (cell_summary, fmt_value, line_critical_force, line_label,
                                 lines)
from .config import parse_config

__all__ = ["cell_summaries", "summary_table", "summary_rows", "critical_forces", "format_table", "fmt_value"]

_HEAD = {"realizations": "real", "finished": "fin", "flowing": "flow", "arrested": "arr",
         "undecided": "und", "unstable": "unst", "failed": "fail",
         "flow_fraction": "flow_frac", "ff_low": "95%_low", "ff_high": "95%_high",
         "mean_arrest_time": "<t_arrest>", "mean_drag": "<drag_x>",
         "mean_velocity": "<v_x>", "mean_energy": "<E/N>"}


def cell_summaries(path) -> tuple[list, list, int]:
    """([CellSummary] in cell order, scanned keys, realizations) of a store.  Cells come from the
    stored config (so cells without a finished task still show); records are read one
    at a time."""
    with store.open(path) as ens:
        cfg = parse_config(ens.config_text)
        by_cell: dict = {}
        for rec in ens:
            by_cell.setdefault(rec.cell, []).append(rec.task_id)
        out = []
        for c, p in enumerate(cfg.cells):
            out.append(cell_summary(p, (ens[t] for t in by_cell.get(c, []))))
        return out, list(cfg.scan), cfg.realizations


def summary_table(path) -> list[dict]:
    """One row per parameter cell: the scanned keys (native types: str, bool, float),
    counts, flow fraction with its Wilson interval, and the per-cell means (None where
    a value does not apply)."""
    return summary_rows(*cell_summaries(path))


def summary_rows(cells, scan, realizations) -> list[dict]:
    """summary_table's rows from cell_summaries' result."""
    rows = []
    for c, cs in enumerate(cells):
        row = {k: getattr(cs.params, k) for k in scan} or {"cell": c}
        row.update(realizations=realizations, finished=cs.finished, **cs.counts,
                   flow_fraction=cs.flow_fraction, ff_low=cs.ff_low, ff_high=cs.ff_high,
                   mean_arrest_time=cs.mean_arrest_time, mean_drag=cs.drag[0],
                   mean_velocity=cs.velocity[0], mean_energy=cs.energy[0])
        rows.append({k: (None if isinstance(v, float) and math.isnan(v) else v)
                     for k, v in row.items()})
    return rows


def critical_forces(path_or_cells) -> list[str]:
    """One line per line of cells (every parameter but f_ext that differs): f_c with
    its interval, or what the scan resolves of it."""
    cells = path_or_cells
    if not isinstance(cells, list):
        cells = cell_summaries(path_or_cells)[0]
    if len({c.params.f_ext for c in cells}) < 2:
        return []
    out = []
    for key, cs in lines(cells, "f_ext").items():
        if any(c.params.f_ext <= 0 for c in cs):
            continue
        where = line_label(key, tex=False) or "all"
        fc = line_critical_force(cs)
        out.append(f"critical force f_c [{where}]: {fc['resolved']}")
    return out


def format_table(rows: list[dict]) -> str:
    if not rows:
        return "(no cells)"
    keys = list(rows[0])
    cols = [[_HEAD.get(k, k)] + [fmt_value(r[k]) for r in rows] for k in keys]
    widths = [max(len(x) for x in col) for col in cols]
    return "\n".join("  ".join(col[i].rjust(w) for col, w in zip(cols, widths))
                     for i in range(len(rows) + 1))
