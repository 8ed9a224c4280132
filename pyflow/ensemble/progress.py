"""Progress of an ensemble run on rank 0: a tqdm bar on a terminal, else log lines.

Under mpirun or a batch system the ranks' output is not a terminal, so the lines must
come often enough to see the run move: one when a task finishes, at most one per
`gap` seconds, the gap growing with the elapsed time from 2 s to log_every (a long
study logs about once a minute), and a heartbeat every log_every seconds.  The ETA
comes from the tasks finished in this run.
"""
from __future__ import annotations

import datetime as _dt
import sys
import time

__all__ = ["Progress", "format_eta"]


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def format_eta(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


class Progress:
    def __init__(self, total: int, done: int, log_every: float, stream=None,
                 bound: bool = False):
        """bound: total is an upper bound (a drive search stops when its interval is
        narrow enough), said as such, and so is the ETA."""
        self.total, self.done, self.failed, self.running = total, done, 0, 0
        self.bound = bound
        self.t0, self.d0, self.last, self.log_every = time.time(), done, None, log_every
        self.stream = sys.stderr if stream is None else stream
        self.bar = None
        if self.stream.isatty():
            from tqdm import tqdm
            self.bar = tqdm(total=total, initial=done, unit="task", dynamic_ncols=True,
                            file=self.stream)

    def update(self, done: int = 0, failed: int = 0, running: int | None = None) -> None:
        """Count finished (and failed) tasks; running: ranks that hold a task now."""
        self.done += done
        self.failed += failed
        if running is not None:
            self.running = running
        if self.bar is not None:
            self.bar.update(done)
            self.bar.set_postfix(running=self.running, failed=self.failed)
            return
        now = time.time()
        since = now - (self.last if self.last is not None else self.t0)
        gap = min(self.log_every, max(2.0, (now - self.t0) / 20))
        if (done and (self.last is None or since >= gap)) or since >= self.log_every \
                or self.done == self.total:
            self.line(now)

    def line(self, now: float | None = None) -> None:
        now = time.time() if now is None else now
        self.last = now
        fresh = self.done - self.d0
        at_most = "at most " if self.bound else ""
        if fresh > 0:
            eta = (f"ETA {at_most}"
                   f"{format_eta((self.total - self.done) * (now - self.t0) / fresh)}")
        else:
            eta = "ETA after the first task"
        total = f"of at most {self.total}" if self.bound else f"/{self.total}"
        print(f"[{_now()}] tasks {self.done}{' ' if self.bound else ''}{total} done, "
              f"{self.running} running, {self.failed} failed, {eta}", file=self.stream,
              flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
