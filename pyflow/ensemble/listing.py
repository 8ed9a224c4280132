"""The tasks of a store with their parameters and status:
``python -m pyflow.ensemble tasks OUT.h5 [--status S ...] [--json]``.

One row per finished task (id, the parameters that vary across the store, realization,
status, t_end, arrest time, the kernel's wall seconds, the first line of an error), then
the tasks in flight (checkpointed, not finished).  The ids are those that
`python -m pyflow.plot ... --task ID` and `python -m pyflow.export OUT.h5 ID` take.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

from .. import store
from ..analysis.ensemble import STATUSES, fmt_value, varying_keys
from .summary import format_table

__all__ = ["task_rows", "tasks_command", "tasks_parser"]


def task_rows(path, statuses=None) -> tuple[list[dict], list[str]]:
    """([row per finished task], [ids of tasks in flight]); statuses: keep only these."""
    with store.open(path) as ens:
        recs = list(ens)
        keys = varying_keys([r.params for r in recs])
        if "f_ext" not in keys and recs:
            keys = ["f_ext"] + keys
        methods = {r.method for r in recs}
        rows = []
        for r in recs:
            if statuses and r.status not in statuses:
                continue
            err = [x for x in r.error.strip().splitlines() if x.strip()]
            row = {"task": r.task_id, **{k: getattr(r.params, k) for k in keys}}
            if len(methods) > 1:
                row["method"] = r.method
            row.update(realization=r.realization, status=r.status, t_end=r.t_end,
                       arrest_time=None if math.isnan(r.arrest_time) else r.arrest_time,
                       wall_seconds=r.wall_seconds,
                       error=(err[-1] if r.status == "failed" else err[0]) if err else "")
            rows.append(row)
        return rows, ens.checkpoints


def tasks_command(argv) -> int:
    a = tasks_parser().parse_args(argv)
    return _tasks(a)


def tasks_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m pyflow.ensemble tasks",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("store", help="OUT.h5")
    ap.add_argument("--status", nargs="+", choices=STATUSES, metavar="S",
                    help=f"only tasks of these statuses ({', '.join(STATUSES)})")
    ap.add_argument("--json", action="store_true", help="rows as JSON")
    return ap


def _tasks(a) -> int:
    try:
        rows, flying = task_rows(a.store, a.status)
    except (OSError, store.StoreError) as exc:
        print(f"pyflow.ensemble tasks: error: {exc}", file=sys.stderr)
        return 2
    if a.json:
        print(json.dumps({"tasks": rows, "in_flight": flying}, indent=1))
        return 0
    if rows:
        shown = [{k: (v if k != "error" or len(v) < 60 else v[:57] + "...") for k, v in r.items()}
                 for r in rows]
        print(format_table([{k: fmt_value(v) if not isinstance(v, str) else v
                             for k, v in r.items()} for r in shown]))
    else:
        print("(no finished task" + (" of these statuses)" if a.status else ")"))
    if flying:
        print(f"in flight (checkpointed): {', '.join(flying)}")
    return 0
