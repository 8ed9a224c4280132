"""The scheduler: rank 0 (Root) owns the store and hands out tasks one at a time to
whichever rank asks; between chunks of its own task it serves the others, so all P
ranks compute.  The work source is a fixed scan's tasks (FixedWork) or a drive
search (pyflow/ensemble/searching.py SearchWork).  A task's seed depends only on
(config seed, task identity), and its chunking only on the config, so the results
are the same bits for any P and any scheduling order."""
from __future__ import annotations

import os
import platform
import signal
import sys
import time
from collections import deque
from pathlib import Path

from .. import store
from .config import EnsembleConfig
from .extend import resume_point
from .progress import Progress
from .provenance import now
from .ranks import EXIT_SIGINT, EXIT_SIGTERM, stop_signal
from .task import Stopped, TaskRun

__all__ = ["Root", "worker", "work_source", "FixedWork", "dispatch_order", "TAGS"]

TAG_READY, TAG_CKPT, TAG_RESULT, TAG_STOPPED, TAG_TASK, TAG_STOP, TAG_DONE, TAG_CANCEL = \
    range(1, 9)
#: the messages between the ranks, by tag
TAGS = {"ready": TAG_READY, "checkpoint": TAG_CKPT, "result": TAG_RESULT,
        "stopped": TAG_STOPPED, "task": TAG_TASK, "stop": TAG_STOP, "done": TAG_DONE,
        "cancel": TAG_CANCEL}


def work_source(cfg: EnsembleConfig, out: Path, finished):
    """The scheduler's work source: a fixed scan's tasks, or the drive search replayed
    from the store's finished tasks (pyflow/ensemble/searching.py)."""
    if cfg.search is None:
        return FixedWork(cfg, finished, out)
    from .searching import SearchWork
    with store.open(out) as ens:
        return SearchWork(cfg, out, [ens[t] for t in sorted(finished)])


def dispatch_order(tasks, finished) -> list:
    """Unfinished tasks, realization-major: a study stopped early (wall-clock limit,
    signal) has the same number of finished realizations in every cell, give or take one."""
    return sorted((t for t in tasks if t.task_id not in finished),
                  key=lambda t: (t.realization, t.cell))


class FixedWork:
    """A fixed scan's work for the scheduler: its unfinished tasks in dispatch order."""

    def __init__(self, cfg: EnsembleConfig, finished, out):
        tasks = cfg.tasks()
        self.queue = deque(dispatch_order(tasks, finished))
        self.total = len(tasks)
        self.finished_count = len(tasks) - len(self.queue)
        self.out = out

    def take(self):
        return self.queue.popleft() if self.queue else None

    def take_ahead(self):
        return None

    def complete(self) -> bool:
        return not self.queue

    def keeps_checkpoints(self, task) -> bool:
        return True

    def finished(self, task, result) -> None:
        store.write_task(self.out, task, result)

    def drain_cancel(self) -> list:
        return []

    def write_record(self) -> None:
        pass


class Root:
    """Rank 0's scheduler: hands out tasks one at a time to whichever rank asks, runs
    a task of its own in chunks between serving the others, writes every result
    before reading the next message, and on a stop signal checkpoints what is in
    flight.  `run()` is its event loop; the state it keeps is the work, the busy and
    waiting ranks, its own task and whether it is stopping."""

    def __init__(self, comm, MPI, cfg, out, work, log_every, pend=frozenset()):
        self.comm, self.MPI, self.cfg, self.out, self.work = comm, MPI, cfg, out, work
        self.pend, self.size = pend, comm.Get_size()
        self.prog = Progress(work.total, work.finished_count, log_every,
                             bound=cfg.search is not None)
        self.busy: dict[int, object] = {}          # rank -> its Task
        self.waiting: dict[int, float] = {}        # rank -> since when it waits for work
        self.released: set[int] = set()
        self.own: TaskRun | None = None
        self.stopping = False
        self.status = MPI.Status() if MPI is not None else None
        self.t_start, self.idle = time.perf_counter(), 0.0
        self.serial, self.handed = 0, {}           # hand-outs: a cancel names one
        self.held = None                           # the in-flight record as last written
        self.stop_ckpts: set[str] = set()          # tasks checkpointed by the stop
        self.wrote: dict[int, bool] = {}           # rank -> its last checkpoint written

    # ---- the ranks ---------------------------------------------------------------
    def note_holders(self) -> None:
        """Which rank holds which task, on disk (the next run names them if this one
        dies without a clean stop: a lost rank, a node gone)."""
        now_held = {str(r): t.task_id for r, t in self.busy.items()}
        if self.own is not None:
            now_held["0"] = self.own.task.task_id
        if now_held != self.held:
            store.write_running(self.out, {"host": platform.node(), "pid": os.getpid(),
                                           "updated": now(), "ranks": now_held})
            self.held = now_held

    def _unwait(self, dest) -> None:
        if dest in self.waiting:
            self.idle += time.perf_counter() - self.waiting.pop(dest)

    def give(self, dest) -> None:
        """A task for rank dest, or its release (done or stopping), or a wait (a
        search waiting for verdicts)."""
        if dest in self.released:
            return
        work = self.work
        t = None if self.stopping else (work.take() or work.take_ahead())
        if t is not None:
            self.serial += 1
            self.handed[dest] = self.serial
            self.comm.send((t, resume_point(self.out, t, self.pend), self.serial), dest=dest,
                           tag=TAG_TASK)
            self.busy[dest] = t
            self._unwait(dest)
            self.prog.update(running=len(self.busy) + (self.own is not None))
        elif self.stopping or work.complete():
            self.comm.send(None, dest=dest, tag=TAG_STOP if self.stopping else TAG_DONE)
            self.released.add(dest)
            self._unwait(dest)
        else:
            self.waiting.setdefault(dest, time.perf_counter())

    def finish(self, task, result) -> None:
        """A task's result: written before the next message; the runs chosen ahead
        that no decision took are cancelled; waiting ranks get the new probes."""
        work = self.work
        work.finished(task, result)
        work.write_record()
        for t in work.drain_cancel():
            if self.own is not None and self.own.task is t:
                self.own = None
            for r, bt in self.busy.items():
                if bt is t:
                    self.comm.send(self.handed[r], dest=r, tag=TAG_CANCEL)
        bad = result["status"] in ("failed", "unstable")
        # ranks computing from now on: those in flight plus those about to take one of
        # the tasks left (a worker whose result just arrived asks for the next at once)
        left = len(work.queue) if not self.stopping else 0
        self.prog.update(done=1, failed=int(bad), running=min(
            self.size, len(self.busy) + int(self.own is not None) + left))
        for dest in list(self.waiting):
            self.give(dest)

    def serve(self) -> None:
        """Every message waiting from the workers."""
        comm, MPI, status = self.comm, self.MPI, self.status
        while self.size > 1 and comm.Iprobe(source=MPI.ANY_SOURCE, tag=MPI.ANY_TAG,
                                            status=status):
            src, tag = status.Get_source(), status.Get_tag()
            msg = comm.recv(source=src, tag=tag)
            if tag == TAG_READY:
                self.busy.pop(src, None)           # a cancelled task's rank asks again
                self.give(src)
            elif tag == TAG_CKPT:
                self.wrote[src] = self.work.keeps_checkpoints(self.busy[src])
                if self.wrote[src]:
                    store.write_checkpoint(self.out, self.busy[src], msg)
            elif tag == TAG_RESULT:
                self.finish(self.busy.pop(src), msg)
            elif tag == TAG_STOPPED:               # (its checkpoint came just before:
                t = self.busy.pop(src, None)       # counted if it was written then)
                if t is not None and self.wrote.get(src, False):
                    self.stop_ckpts.add(t.task_id)
                self.stopping = True

    # ---- the loop ----------------------------------------------------------------
    def stop_all(self) -> None:
        """Stopping: release every worker, checkpoint the own task."""
        for r in range(1, self.size):
            if r not in self.released:
                self.comm.send(None, dest=r, tag=TAG_STOP)
                self.released.add(r)
                self._unwait(r)
        if self.own is not None:
            if self.work.keeps_checkpoints(self.own.task):
                store.write_checkpoint(self.out, self.own.task, self.own.checkpoint())
                self.stop_ckpts.add(self.own.task.task_id)
            self.own = None

    def advance_own(self) -> bool:
        """Take a task of its own if none, and run one chunk of it; whether it ran."""
        if self.own is None and not self.stopping:
            t = self.work.take() or self.work.take_ahead()
            if t is not None:
                self.own = TaskRun(self.cfg, t)
                ck = resume_point(self.out, t, self.pend)
                if ck is not None:
                    self.own.restore(ck)
                self.prog.update(running=len(self.busy) + 1)
        own = self.own
        if own is None:
            return False
        own.advance()
        if own.at_checkpoint() and self.work.keeps_checkpoints(own.task):
            store.write_checkpoint(self.out, own.task, own.checkpoint())
        if own.done:
            self.own = None
            self.finish(own.task, own.result())
        return True

    def run(self) -> int:
        """The event loop, to the end of the work or a stop; the exit code."""
        while True:
            self.serve()
            self.note_holders()
            if stop_signal["sig"] and not self.stopping:
                self.stopping = True
            if self.stopping:
                self.stop_all()
            if self.advance_own():
                continue
            if self.busy:
                t0 = time.perf_counter()
                time.sleep(0.002)                  # only the workers have work: wait
                self.idle += time.perf_counter() - t0
                continue
            # nothing runs, so no verdict can come: the work is done (or stopped)
            if not self.stopping and not self.work.complete():
                raise RuntimeError("the scheduler has no task to give while the work is "
                                   "not complete (a bug: please report it)")
            for dest in list(self.waiting):
                self.give(dest)
            if len(self.released) == self.size - 1:
                break
            time.sleep(0.002)                      # a worker has not asked yet
        return self.close()

    def close(self) -> int:
        """The store's closing attributes, the in-flight record dropped; the code."""
        self.prog.close()
        wall = time.perf_counter() - self.t_start
        idle_fraction = self.idle / (self.size * wall) if wall > 0 else 0.0
        store.merge(self.out, {"finished": now() if not self.stopping else "",
                               "idle_fraction": float(idle_fraction)})
        store.clear_running(self.out)              # a clean end: nothing was lost
        if self.cfg.search is not None:
            w = self.work
            print(f"pyflow.ensemble: the ranks were idle {100 * idle_fraction:.1f}% of the "
                  f"run's {wall:.1f} s x {self.size} rank(s); runs chosen ahead of a "
                  f"decision: {w.ahead_started} started, {w.ahead_adopted} taken by it",
                  file=sys.stderr, flush=True)
        if not self.stopping:
            return 0
        sig = stop_signal["sig"] or signal.SIGTERM
        k = len(self.stop_ckpts)
        # the count, not a blanket claim: a stop between tasks checkpoints none
        flying = (f"{k} task{'s' if k != 1 else ''} in flight checkpointed" if k else
                  "no task was in flight")
        print(f"pyflow.ensemble: stopped by {signal.Signals(sig).name}; {flying}. Rerun the "
              "same command to resume.", file=sys.stderr, flush=True)
        return EXIT_SIGINT if sig == signal.SIGINT else EXIT_SIGTERM


class _Cancelled(Exception):
    """The task chosen ahead that this rank runs is not wanted (a drive search)."""


def worker(comm, MPI, cfg) -> int:
    """A rank other than 0: asks for a task, runs it (checkpoints and the result sent
    to rank 0), asks again, until released; a stop checkpoints the task in flight."""
    current = {"serial": None}

    def should_stop():
        while comm.Iprobe(source=0, tag=TAG_CANCEL):
            if comm.recv(source=0, tag=TAG_CANCEL) == current["serial"]:
                raise _Cancelled()              # (a stale cancel of an earlier task: dropped)
        return bool(stop_signal["sig"]) or comm.Iprobe(source=0, tag=TAG_STOP)

    def send_ckpt(run):
        comm.send(run.checkpoint(), dest=0, tag=TAG_CKPT)

    comm.send(None, dest=0, tag=TAG_READY)
    status = MPI.Status()
    while True:
        msg = comm.recv(source=0, tag=MPI.ANY_TAG, status=status)
        if status.Get_tag() in (TAG_DONE, TAG_STOP):
            return 0
        if status.Get_tag() == TAG_CANCEL:      # for a task that ended meanwhile
            continue
        task, ck, current["serial"] = msg
        run = TaskRun(cfg, task)
        if ck is not None:
            run.restore(ck)
        try:
            run.run_to_end(should_stop=should_stop, on_checkpoint=send_ckpt)
        except _Cancelled:
            comm.send(None, dest=0, tag=TAG_READY)
            continue
        except Stopped:
            send_ckpt(run)
            comm.send(task.index, dest=0, tag=TAG_STOPPED)
            comm.recv(source=0, tag=TAG_STOP)
            return 0
        comm.send(run.result(), dest=0, tag=TAG_RESULT)
        comm.send(None, dest=0, tag=TAG_READY)
