"""The drive search inside a run: the work source the scheduler asks for tasks
(pyflow/ensemble/driver.py), one LineSearch per line of the [model] scan.

Every line's search is replayed from the finished tasks of the store (a resume), then
advanced as verdicts arrive; the tasks handed out are those of the lines' pending probes,
realization-major across the lines, so that while one line waits for its last verdicts
the ranks run the other lines' probes.  A task's identity (cell, realization, seed) is a
function of the decisions, which are a function of the verdicts: the same for any number
of ranks, any order in which verdicts arrive, and any resume.

Cells: the d-th distinct drive that line l probes is cell l * max_drives + d.
"""
from __future__ import annotations

import math
from collections import deque

from .. import store
from .config import ConfigError, EnsembleConfig, Task
from .search import LineSearch

__all__ = ["SearchWork", "search_record"]


def _drive_index(cfg: EnsembleConfig, f_ext: float) -> int:
    i = cfg.search.index_of(f_ext)
    if i is None:
        raise ConfigError(f"a task at f_ext = {f_ext!r} is not on this search's drive grid "
                          "(a store of another [search] or version); use --force or a new -o")
    return i


class SearchWork:
    """The searched config's work: take() the next task, finished() a result."""

    def __init__(self, cfg: EnsembleConfig, out, records=()):
        self.cfg, self.out = cfg, out
        self.spec = cfg.search
        self.lines = [LineSearch(self.spec) for _ in cfg.cells]
        self.verdicts: list[dict] = [{} for _ in cfg.cells]
        self.core_seconds = [0.0 for _ in cfg.cells]
        cells = {}
        for rec in records:
            line = rec.cell // self.spec.max_drives
            if not 0 <= line < len(self.lines):
                raise ConfigError(f"{out}: task {rec.task_id} is outside this search's "
                                  "lines; use --force or a new -o")
            i = _drive_index(cfg, rec.params.f_ext)
            want = cfg.search_task(line, 0, i, rec.realization)
            if (rec.seed_entropy, rec.seed_spawn_key) != (want.seed_entropy, want.seed_key):
                raise ConfigError(f"{out}: task {rec.task_id} was seeded with spawn key "
                                  f"{rec.seed_spawn_key}, this version seeds it with "
                                  f"{want.seed_key}; finish the store with the version "
                                  "that made it, or use --force or a new -o")
            self.verdicts[line][(i, rec.realization)] = rec.status
            self.core_seconds[line] += rec.wall_seconds
            cells[(line, i)] = rec.cell
        for line, s in enumerate(self.lines):
            s.replay(self.verdicts[line])
            order = s.drives()
            for (ln, i), c in cells.items():
                if ln == line and (i not in order or cfg.search_cell(line, order.index(i)) != c):
                    raise ConfigError(f"{out}: the stored task of cell {c} does not follow "
                                      "this search's decisions (a store of another version "
                                      "or config); use --force or a new -o")
        self.queue: deque = deque()
        self.active: set = set()            # (line, i, r) queued or running
        self.changed = True                 # the record on disk is out of date
        self._refill()

    def _refill(self) -> None:
        want = []
        for line, s in enumerate(self.lines):
            p = s.pending
            if p is None:
                continue
            d = s.drives().index(p.i)
            for r in range(p.r0, p.r0 + p.runs):
                key = (line, p.i, r)
                if (p.i, r) not in self.verdicts[line] and key not in self.active:
                    want.append((r, line, key, self.cfg.search_task(line, d, p.i, r)))
        for r, line, key, t in sorted(want, key=lambda w: (w[0], w[1])):
            self.queue.append(t)
            self.active.add(key)

    # ---- the scheduler's interface --------------------------------------------------
    @property
    def total(self) -> int:
        """An upper bound of the tasks (every line's budget)."""
        return len(self.lines) * self.spec.max_drives * self.spec.runs

    @property
    def finished_count(self) -> int:
        return sum(len(v) for v in self.verdicts)

    def take(self) -> Task | None:
        return self.queue.popleft() if self.queue else None

    def complete(self) -> bool:
        return all(s.done for s in self.lines)

    def finished(self, task: Task, result: dict) -> None:
        line = task.cell // self.spec.max_drives
        i = self.spec.index_of(task.params.f_ext)
        self.verdicts[line][(i, task.realization)] = result["status"]
        self.core_seconds[line] += float(result["wall_seconds"])
        self.active.discard((line, i, task.realization))
        before = len(self.lines[line].decisions)
        self.lines[line].advance(self.verdicts[line])
        if len(self.lines[line].decisions) != before:
            self.changed = True
            self._refill()

    def write_record(self) -> None:
        """The search's record into the store (after every decision)."""
        if self.changed:
            store.write_search(self.out, search_record(self.cfg, self.lines,
                                                       self.core_seconds))
            self.changed = False


def _num(v: float):
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def search_record(cfg: EnsembleConfig, lines: list[LineSearch], core_seconds) -> list[dict]:
    """The JSON-able record of every line (read back by pyflow.store's SearchLine)."""
    out = []
    for line, s in enumerate(lines):
        probes = []
        for j, (p, k, n) in enumerate(s.completed):
            d = s.decisions[j + 1] if j + 1 < len(s.decisions) else None
            probes.append({"f_ext": cfg.search.drive(p.i), "r0": p.r0, "runs": p.runs,
                           "flowing": k, "decided": n,
                           "f_c": _num(d.f_c) if d else None,
                           "low": _num(d.low) if d else None,
                           "high": _num(d.high) if d else None,
                           "next_f_ext": (cfg.search.drive(d.next.i)
                                          if d is not None and d.next is not None else None)})
        last = s.last
        out.append({"line": line, "params": cfg.cells[line].identity(),
                    "method": cfg.cell_methods[line], "probes": probes,
                    "stopped": last.stopped, "f_c": _num(last.f_c), "low": _num(last.low),
                    "high": _num(last.high), "core_seconds": float(core_seconds[line])})
    return out
