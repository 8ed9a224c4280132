"""The drive search inside a run: the work source the scheduler asks for tasks
(pyflow/ensemble/scheduler.py), one LineSearch per line of the [model] scan.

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
from .search import LineSearch, decide, verdict_counts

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
        self.active: set = set()            # (line, i, r) of the real tasks queued or running
        self.ahead: dict = {}               # (line, i, r) -> Task: chosen ahead, running
        self.stash: dict = {}               # (line, i, r) -> result: chosen ahead, not adopted
        self.cancel: list = []              # Tasks chosen ahead that no decision wants
        self.ahead_started = self.ahead_adopted = 0
        self._ahead_of = {}                 # (line, i, r) -> the line's completed probes then
        self._ran_ahead: set = set()        # keys whose running task was started ahead
        self._guess: dict = {}              # line -> (state, ranked next probes)
        self.changed = True                 # the record on disk is out of date
        self._refill()

    def _key(self, task: Task) -> tuple:
        return (task.cell // self.spec.max_drives, self.spec.index_of(task.params.f_ext),
                task.realization)

    def _label(self, line: int, i: int, r: int) -> Task:
        """The task of (line, i, r) as the line's decisions so far place it."""
        order = self.lines[line].drives()
        d = order.index(i) if i in order else len(order)
        return self.cfg.search_task(line, d, i, r)

    def _refill(self) -> None:
        """Queue the pending probes' tasks; adopt what was chosen ahead (a stashed result
        is recorded at once, which may complete the probe: hence the loop)."""
        again = True
        while again:
            again = False
            want = []
            for line, s in enumerate(self.lines):
                p = s.pending
                if p is None:
                    continue
                for r in range(p.r0, p.r0 + p.runs):
                    key = (line, p.i, r)
                    if (p.i, r) in self.verdicts[line] or key in self.active:
                        continue
                    if key in self.stash:
                        self._record(self._label(*key), self.stash.pop(key))
                        self.ahead_adopted += 1
                        again = True
                        break
                    if key in self.ahead:        # running ahead: from now on a real task
                        del self.ahead[key]
                        self.active.add(key)
                        self._ran_ahead.add(key)
                        self.ahead_adopted += 1
                        continue
                    want.append((r, line, key))
                if again:
                    break
        for r, line, key in sorted(want, key=lambda w: (w[0], w[1])):
            self.queue.append(self._label(*key))
            self.active.add(key)
            self._ran_ahead.discard(key)
        # what was chosen ahead for a probe no decision took is cancelled
        for key, t in list(self.ahead.items()):
            p = self.lines[key[0]].pending
            if p is None or p.i != key[1] or not p.r0 <= key[2] < p.r0 + p.runs:
                if len(self.lines[key[0]].completed) > self._ahead_of[key]:
                    self.cancel.append(t)
                    del self.ahead[key]

    def _record(self, task: Task, result: dict) -> None:
        line, i, r = self._key(task)
        store.write_task(self.out, task, result)
        self.verdicts[line][(i, r)] = result["status"]
        self.core_seconds[line] += float(result["wall_seconds"])
        self.active.discard((line, i, r))
        before = len(self.lines[line].decisions)
        self.lines[line].advance(self.verdicts[line])
        if len(self.lines[line].decisions) != before:
            self.changed = True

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

    def keeps_checkpoints(self, task: Task) -> bool:
        """A task chosen ahead is never checkpointed (it may be relabelled or dropped;
        after a kill it runs again from its start, to the same bits)."""
        key = self._key(task)
        return key in self.active and key not in self._ran_ahead

    def finished(self, task: Task, result: dict) -> None:
        """A task's result: recorded (written, its verdict taken) if a decision wants it,
        else kept aside in case one does."""
        key = self._key(task)
        if key in self.active:
            self._record(self._label(*key), result)
            self._refill()
        else:
            self.ahead.pop(key, None)
            self.stash[key] = result

    def take_ahead(self, limit: int = 4) -> Task | None:
        """A task of the probe that the most likely outcome of the runs in flight would
        decide next (only while at most `limit` runs of the line's probe are in flight;
        its verdicts count only if that probe is decided: the decisions stay a function
        of the verdicts).  None when nothing is worth starting."""
        for line, s in enumerate(self.lines):
            p = s.pending
            if p is None:
                continue
            flying = [r for r in range(p.r0, p.r0 + p.runs)
                      if (p.i, r) not in self.verdicts[line]]
            if not flying or len(flying) > limit:
                continue
            for probe in self._ranked(line, p, len(flying)):
                for r in range(probe.r0, probe.r0 + probe.runs):
                    key = (line, probe.i, r)
                    if key in self.ahead or key in self.stash or key in self.active \
                            or (probe.i, r) in self.verdicts[line]:
                        continue
                    order = s.drives()
                    d = order.index(probe.i) if probe.i in order else len(order)
                    t = self.cfg.search_task(line, d, probe.i, r)
                    self.ahead[key] = t
                    self._ahead_of[key] = len(s.completed)
                    self.ahead_started += 1
                    return t
        return None

    def _ranked(self, line: int, p, u: int) -> list:
        """The next probes that the outcomes of the u runs in flight would decide, most
        likely first (binomial weights from the probe's verdicts so far)."""
        from math import comb
        s = self.lines[line]
        known = [self.verdicts[line][(p.i, r)] for r in range(p.r0, p.r0 + p.runs)
                 if (p.i, r) in self.verdicts[line]]
        state = (len(s.completed), len(known), u)
        if self._guess.get(line, (None,))[0] == state:
            return self._guess[line][1]
        k, n = verdict_counts(known)
        q = (k + 1) / (n + 2)
        weight: dict = {}
        for j in range(u + 1):
            d = decide(self.spec, s.completed + [(p, k + j, n + u)])
            if d.next is not None:
                w = comb(u, j) * q ** j * (1 - q) ** (u - j)
                weight[d.next] = weight.get(d.next, 0.0) + w
        ranked = sorted(weight, key=lambda pr: (-weight[pr], pr.i, pr.r0))
        self._guess[line] = (state, ranked)
        return ranked

    def drain_cancel(self) -> list:
        """The tasks chosen ahead that no decision took (to stop where they run)."""
        out, self.cancel = self.cancel, []
        return out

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
