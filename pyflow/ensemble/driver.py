"""The ensemble driver: ``mpirun -n P python -m pyflow.ensemble [CONFIG.toml] [-o OUT.h5]``.

Distributes independent realizations over MPI ranks (or runs them in one process
without mpirun), writes every finished task to disk before taking in the next result,
checkpoints tasks in flight, resumes an interrupted run, and ends with the flow-
fraction table and plot.  ``python -m pyflow.ensemble summary OUT.h5 [--at T]`` prints
the table of any ensemble file (at T: as it stood at time T); ``--extend`` continues
the flowing runs of a store to a larger t_max (pyflow/ensemble/extend.py).

Scheduling: rank 0 owns the file and hands out tasks one at a time to whichever rank
asks; between chunks of its own task it serves the others, so all P ranks compute.
A task's seed depends only on (config seed, task identity), and its chunking only on
the config, so the results are the same bits for any P and any scheduling order.
"""
from __future__ import annotations

from .. import _threads  # noqa: F401  (before numpy: one core per process)

import argparse
import os
import platform
import signal
import warnings
import sys
import time
from collections import deque
from pathlib import Path

from .. import store
from .config import ConfigError, EnsembleConfig, load_config, parse_config
from .extend import (check_states, difference, differs_text, extension_error,
                     extension_provenance, pending, resume_point)
from ..analysis.flow import wilson_interval
from . import launch
from .summary import (TABLE_KEY, cell_summaries, critical_forces, format_table, search_report,
                      store_estimator, summary_command, summary_rows, summary_table)
from .progress import Progress
from .provenance import canonical, now, provenance
from .task import Stopped, TaskRun
from ..store import lock as store_lock

__all__ = ["main", "run_ensemble", "summary_table", "wilson_interval"]

TAG_READY, TAG_CKPT, TAG_RESULT, TAG_STOPPED, TAG_TASK, TAG_STOP, TAG_DONE, TAG_CANCEL = \
    range(1, 9)
EXIT_CONFIG, EXIT_FAILED, EXIT_STORE, EXIT_SIGINT, EXIT_SIGTERM = 2, 3, 4, 130, 143

_stop_signal = {"sig": 0}


def _on_signal(signum, frame):
    _stop_signal["sig"] = signum


# ---- MPI ---------------------------------------------------------------------------

class _Serial:
    """Stand-in for a one-rank communicator when mpi4py is absent."""
    rank, size = 0, 1

    def Get_rank(self):
        return 0

    def Get_size(self):
        return 1

    def Iprobe(self, **kw):
        return False


def mpi_world():
    try:
        from mpi4py import MPI
    except ImportError:
        return _Serial(), None
    return MPI.COMM_WORLD, MPI


#: seconds the end of a run (the final barrier and MPI_Finalize) may take once the store
#: is final (rank 0) or once a worker has no more work (it waits for rank 0's closing
#: report: hence the longer WORKER_EXIT_DEADLINE) before the process exits anyway
FINALIZE_DEADLINE = 60.0
WORKER_EXIT_DEADLINE = 300.0


def exit_deadline(seconds: float) -> None:
    """Arm a watchdog that ends the process after `seconds` (exit code 1, with a
    'Timeout' traceback on stderr) unless exit_deadline_off() comes first.  It is
    faulthandler's C thread: MPI calls that hold the GIL (mpi4py's Finalize does)
    cannot stop it, where a Python timer would never fire.  An MPI runtime that hangs
    at exit (seen under srun --mpi=pmi2, and under mpirun on a loaded machine: one rank
    in the final barrier, the other in MPI_Finalize) then cannot keep the job alive; the
    batch scripts read the store to say whether the study completed."""
    import faulthandler
    faulthandler.dump_traceback_later(seconds, exit=True, file=sys.__stderr__)


def exit_deadline_off() -> None:
    import faulthandler
    faulthandler.cancel_dump_traceback_later()


def finalize_within(finalize, code: int, seconds: float = FINALIZE_DEADLINE) -> int:
    """Call `finalize` (MPI.Finalize) under exit_deadline(seconds); returns `code`."""
    exit_deadline(seconds)
    try:
        finalize()
    finally:
        exit_deadline_off()
    return code


def _prepare(cfg: EnsembleConfig, out: Path, force: bool, MPI, size: int,
             extend: bool = False):
    """Create or check OUT.h5 (rank 0); returns (finished task ids, pending task ids:
    finished short of t_max, to continue; see pyflow/ensemble/extend.py).  With
    extend, a config that differs from the stored one only by a larger t_max replaces
    it (after every check passed: a refused extension changes nothing)."""
    if out.is_dir() or store.parts_dir(out).is_file():
        bad = out if out.is_dir() else store.parts_dir(out)
        raise ConfigError(f"-o {out}: {bad} is a {'directory' if bad.is_dir() else 'file'} "
                          f"where the store's {'index file' if bad == out else 'parts folder'} "
                          "goes; name a file such as OUT.h5 (nothing was changed)")
    if extend and cfg.search is not None:
        raise ConfigError("--extend with [search]: a searched store cannot be extended (its "
                          "drives were chosen from the verdicts at its t_max); run the "
                          "search with the larger t_max into a new -o")
    if force:
        store.remove(out)
    parts = store.parts_dir(out)
    if out.exists():
        new_prov = None
        _report_lost(out)
        _set_aside_damaged(out)
        try:
            with store.open(out) as ens:
                stored = str(ens.provenance.get("config_canonical", ""))
                if stored != canonical(cfg):
                    try:
                        old = parse_config(ens.config_text)
                        why = extension_error(old, cfg)
                    except ConfigError as exc:
                        old, why = None, f"--extend: the store's config does not parse ({exc})"
                    if not extend:
                        raise ConfigError(_refusal(out, old, cfg, why))
                    if why is not None:
                        raise ConfigError(why)
                    check_states(ens, cfg)
                    new_prov = extension_provenance(ens, old, cfg, now())
                if cfg.search is None:
                    _check_seeds(ens, cfg, out)
                if new_prov is not None or "extensions" in ens.provenance:
                    recs = list(ens)
                    pend = {r.task_id for r in recs if pending(r, cfg)}
                    finished = {r.task_id for r in recs} - pend
                else:
                    pend, finished = set(), set(ens.task_ids)
        except store.DamagedFile as exc:
            raise ConfigError(f"{exc}: the index of the store cannot be trusted. Its tasks "
                              f"are in {parts} (python -m pyflow.ensemble check {out} "
                              "lists them); restore the index from a copy, or use --force "
                              "to start over") from None
        except (OSError, store.StoreError) as exc:
            raise ConfigError(f"{out} exists but is not a readable pyflow ensemble ({exc}); "
                              "use --force to overwrite it or choose another -o") from None
        if new_prov is not None:
            store.merge(out, new_prov, config_text=cfg.text)     # one atomic rewrite
        return finished, pend
    if extend:
        raise ConfigError(f"--extend: {out} does not exist (an extension continues the runs "
                          "of an existing store)")
    if parts.exists() and any(parts.iterdir()):
        raise ConfigError(f"{parts} exists without {out}: the parts of another store's "
                          "run; use --force to start over")
    prov = provenance(MPI, size)
    prov["config_canonical"] = canonical(cfg)
    store.create(out, cfg.text, prov)
    return set(), set()


def _report_lost(out: Path) -> None:
    """Say what the previous run held when it died without a clean stop (its in-flight
    record is still there), then drop the record."""
    rec = store.read_running(out)
    if rec is None:
        if store.layout.running_file(out).exists():
            store.clear_running(out)
        return
    ranks = rec.get("ranks", {})
    held = "; ".join(f"rank {r} held task {t}" for r, t in
                     sorted(ranks.items(), key=lambda kv: int(kv[0]))) or "no rank held a task"
    print(f"pyflow.ensemble: the previous run of {out} (pid {rec.get('pid')} on "
          f"{rec.get('host')}, last update {rec.get('updated')}) ended without a clean "
          f"stop (a rank or node lost, a kill): {held}; those tasks continue from their "
          "last checkpoints", file=sys.stderr, flush=True)
    store.clear_running(out)


def _set_aside_damaged(out: Path) -> None:
    """The resume's integrity check (pyflow.store.integrity): damaged task files and
    checkpoint segments are set aside and said so; their tasks run again."""
    for c in store.set_aside_damaged(out):
        what = {"task": "the task runs again from its start",
                "checkpoint": "the task runs again from its last intact checkpoint (or "
                              "its start)",
                "search": "the search's record is rebuilt from the task files"}[c.kind]
        print(f"pyflow.ensemble: {c.file.name} is damaged ({c.problem}); set aside as "
              f"{c.file.name}.damaged: {what}", file=sys.stderr, flush=True)


def _refusal(out: Path, old, cfg: EnsembleConfig, why) -> str:
    """The message for a config that differs from the store's: which key, and what to do
    (--extend for a larger t_max; for more realizations or drives a second store, pooled)."""
    if old is None:
        what = why
    elif why is None and cfg.t_max > old.t_max:
        return (f"{out} holds a different configuration: only [run] t_max = {cfg.t_max!r} "
                f"differs from the store's {old.t_max!r}: add --extend to continue the "
                "flowing runs to it")
    else:
        diff = difference(old, cfg)
        what = differs_text(diff) if diff is not None else (
            f"[run] t_max = {cfg.t_max!r} differs from the store's t_max = {old.t_max!r}")
    return (f"{out} holds a different configuration: {what}. Rerun with the config stored "
            f"in it (python -m pyflow.ensemble summary {out} --config prints it), or use "
            "--force or a new -o. To add realizations or drives, run them into a second "
            "store (-o OTHER.h5; more realizations of the same cells need another [run] "
            "seed) and pool the two: python -m pyflow.plot flow-fraction A.h5 B.h5 --pool "
            "(more realizations or other drives), python -m pyflow.results yield-drag A.h5 "
            "B.h5 (other drives)")


def _check_seeds(ens, cfg: EnsembleConfig, out: Path) -> None:
    """Refuse to add runs to a store whose finished tasks were seeded otherwise than
    this version seeds them (a store made by a version with another seed rule):
    mixing the two would silently pair different initial states."""
    want = {t.task_id: (t.seed_entropy, tuple(t.seed_key)) for t in cfg.tasks()}
    for rec in ens:
        have = (rec.seed_entropy, rec.seed_spawn_key)
        if rec.task_id in want and have != want[rec.task_id]:
            raise ConfigError(
                f"{out}: task {rec.task_id} was seeded with spawn key {have[1]} but this "
                f"version seeds it with {want[rec.task_id][1]} (the seed rule changed: a "
                "cell's seed no longer depends on dt or cg_tol, see "
                "pyflow/ensemble/config.py SEED_FREE); finish this store with the version "
                "that made it, or start a new one with -o or --force")


def _work(cfg: EnsembleConfig, out: Path, finished):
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


# Long on purpose: the scheduler's event loop; its small closures share the loop's
# state (work, busy and waiting ranks, own task, stopping), which splitting would scatter.
def _root(comm, MPI, cfg, out, work, log_every, pend=frozenset()) -> int:
    size = comm.Get_size()
    prog = Progress(work.total, work.finished_count, log_every,
                    bound=cfg.search is not None)
    busy: dict[int, object] = {}               # rank -> its Task
    waiting: dict[int, float] = {}             # rank -> since when it waits for work
    released: set[int] = set()
    own: TaskRun | None = None
    stopping = False
    status = MPI.Status() if MPI is not None else None
    t_start, idle = time.perf_counter(), [0.0]
    serial, handed = [0], {}                   # hand-outs: a cancel names one, not a task
    held = [None]                              # the in-flight record as last written

    def note_holders():
        """Which rank holds which task, on disk (the next run names them if this one
        dies without a clean stop: a lost rank, a node gone)."""
        now_held = {str(r): t.task_id for r, t in busy.items()}
        if own is not None:
            now_held["0"] = own.task.task_id
        if now_held != held[0]:
            store.write_running(out, {"host": platform.node(), "pid": os.getpid(),
                                      "updated": now(), "ranks": now_held})
            held[0] = now_held

    def give(dest):
        if dest in released:
            return
        t = None if stopping else (work.take() or work.take_ahead())
        if t is not None:
            serial[0] += 1                     # names this hand-out (a cancel names it)
            handed[dest] = serial[0]
            comm.send((t, resume_point(out, t, pend), serial[0]), dest=dest, tag=TAG_TASK)
            busy[dest] = t
            if dest in waiting:
                idle[0] += time.perf_counter() - waiting.pop(dest)
            prog.update(running=len(busy) + (own is not None))
        elif stopping or work.complete():
            comm.send(None, dest=dest, tag=TAG_STOP if stopping else TAG_DONE)
            released.add(dest)
            if dest in waiting:
                idle[0] += time.perf_counter() - waiting.pop(dest)
        else:                                  # a search waits for verdicts: park it
            waiting.setdefault(dest, time.perf_counter())

    def finish(task, result):
        nonlocal own
        work.finished(task, result)            # written before the next message
        work.write_record()
        for t in work.drain_cancel():          # chosen ahead, and no decision took it
            if own is not None and own.task is t:
                own = None
            for r, bt in busy.items():
                if bt is t:
                    comm.send(handed[r], dest=r, tag=TAG_CANCEL)
        bad = result["status"] in ("failed", "unstable")
        # ranks computing from now on: those in flight plus those about to take one of
        # the tasks left (a worker whose result just arrived asks for the next at once)
        left = len(work.queue) if not stopping else 0
        prog.update(done=1, failed=int(bad),
                    running=min(size, len(busy) + int(own is not None) + left))
        for dest in list(waiting):             # new probes may have been decided
            give(dest)

    def serve():
        nonlocal stopping
        while size > 1 and comm.Iprobe(source=MPI.ANY_SOURCE, tag=MPI.ANY_TAG, status=status):
            src, tag = status.Get_source(), status.Get_tag()
            msg = comm.recv(source=src, tag=tag)
            if tag == TAG_READY:
                busy.pop(src, None)            # a cancelled task's rank asks again
                give(src)
            elif tag == TAG_CKPT:
                if work.keeps_checkpoints(busy[src]):
                    store.write_checkpoint(out, busy[src], msg)
            elif tag == TAG_RESULT:
                finish(busy.pop(src), msg)
            elif tag == TAG_STOPPED:
                busy.pop(src, None)
                stopping = True

    while True:
        serve()
        note_holders()
        if _stop_signal["sig"] and not stopping:
            stopping = True
        if stopping:
            for r in range(1, size):
                if r not in released:
                    comm.send(None, dest=r, tag=TAG_STOP)
                    released.add(r)
                    if r in waiting:
                        idle[0] += time.perf_counter() - waiting.pop(r)
            if own is not None:
                if work.keeps_checkpoints(own.task):
                    store.write_checkpoint(out, own.task, own.checkpoint())
                own = None
        if own is None and not stopping:
            t = work.take() or work.take_ahead()
            if t is not None:
                own = TaskRun(cfg, t)
                ck = resume_point(out, own.task, pend)
                if ck is not None:
                    own.restore(ck)
                prog.update(running=len(busy) + 1)
        if own is not None:
            own.advance()
            if own.at_checkpoint() and work.keeps_checkpoints(own.task):
                store.write_checkpoint(out, own.task, own.checkpoint())
            if own.done:
                task, result = own.task, own.result()
                own = None
                finish(task, result)
        elif busy:
            t0 = time.perf_counter()
            time.sleep(0.002)                  # only the workers have work: wait for them
            idle[0] += time.perf_counter() - t0
        else:
            # nothing runs, so no verdict can come: the work is done (or stopped)
            if not stopping and not work.complete():
                raise RuntimeError("the scheduler has no task to give while the work is "
                                   "not complete (a bug: please report it)")
            for dest in list(waiting):
                give(dest)
            if len(released) == size - 1:
                break
            time.sleep(0.002)                  # a worker has not asked yet
    prog.close()
    wall = time.perf_counter() - t_start
    idle_fraction = idle[0] / (size * wall) if wall > 0 else 0.0
    store.merge(out, {"finished": now() if not stopping else "",
                      "idle_fraction": float(idle_fraction)})
    store.clear_running(out)                   # a clean end: nothing was lost
    if cfg.search is not None:
        print(f"pyflow.ensemble: the ranks were idle {100 * idle_fraction:.1f}% of the "
              f"run's {wall:.1f} s x {size} rank(s); runs chosen ahead of a decision: "
              f"{work.ahead_started} started, {work.ahead_adopted} taken by it",
              file=sys.stderr, flush=True)
    if stopping:
        sig = _stop_signal["sig"] or signal.SIGTERM
        print(f"pyflow.ensemble: stopped by {signal.Signals(sig).name}; tasks in flight were "
              f"checkpointed. Rerun the same command to resume.", file=sys.stderr, flush=True)
        return EXIT_SIGINT if sig == signal.SIGINT else EXIT_SIGTERM
    return 0


class _Cancelled(Exception):
    """The task chosen ahead that this rank runs is not wanted (a drive search)."""


def _worker(comm, MPI, cfg) -> int:
    current = {"serial": None}

    def should_stop():
        while comm.Iprobe(source=0, tag=TAG_CANCEL):
            if comm.recv(source=0, tag=TAG_CANCEL) == current["serial"]:
                raise _Cancelled()              # (a stale cancel of an earlier task: dropped)
        return bool(_stop_signal["sig"]) or comm.Iprobe(source=0, tag=TAG_STOP)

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


def _guard(comm, size, fn, *args):
    """Run a rank's part; an unexpected exception aborts the whole MPI job instead of
    leaving the other ranks waiting forever (the file stays consistent: see store)."""
    try:
        return fn(*args)
    except store.StoreFull as exc:            # one clear line, no traceback: not a bug
        print(f"pyflow.ensemble: error: {exc}", file=sys.stderr, flush=True)
        if size > 1:
            comm.Abort(EXIT_STORE)
        return EXIT_STORE
    except Exception:
        import traceback
        traceback.print_exc()
        if size > 1:
            print(f"pyflow.ensemble: rank {comm.Get_rank()} failed: aborting all ranks; "
                  "rerun the same command to resume", file=sys.stderr, flush=True)
            comm.Abort(1)
        raise


def run_ensemble(config: str | None, out: str, force: bool = False,
                 log_every: float = 60.0, quiet: bool = False, extend: bool = False,
                 bounded_exit: bool = False) -> int:
    """Run (or resume) the ensemble of `config` into `out` on every rank of COMM_WORLD;
    returns the exit code (0, EXIT_CONFIG, EXIT_SIGINT or EXIT_SIGTERM).  SIGINT and
    SIGTERM stop the run cleanly; the handlers in force before are restored on return
    (with bounded_exit, the command line's, the run's stay to the process's exit).
    extend: `config` may differ from the stored one by a larger [run] t_max; the runs
    that were flowing or undecided continue to it (pyflow/ensemble/extend.py).
    bounded_exit (the command line): the final barrier runs under exit_deadline, so a
    hung MPI runtime cannot keep the process alive (the caller then finalizes MPI with
    finalize_within)."""
    comm, MPI = mpi_world()
    rank, size = comm.Get_rank(), comm.Get_size()
    _stop_signal["sig"] = 0                 # a signal of an earlier run is not ours
    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    lock = None
    try:
        out = Path(out)
        # every rank parses the config: errors are found before any file is touched
        err = launch.check_world(size)
        if err is None and extend and force:
            err = ("--extend and --force: --force discards the store that --extend would "
                   "continue; give one of them")
        cfg = None
        if err is None:
            try:
                with warnings.catch_warnings():
                    if rank != 0:            # rank 0 says it once
                        warnings.simplefilter("ignore")
                    cfg = load_config(config)
            except ConfigError as exc:
                err = str(exc)
        if rank == 0 and err is None:
            try:                             # one writer per store, before any change
                lock = store_lock.acquire(out)
                finished, pend = _prepare(cfg, out, force, MPI, size, extend)
                work = _work(cfg, out, finished)
            except (ConfigError, store_lock.StoreLocked, store.StoreFull) as exc:
                err = str(exc)
            except Exception as exc:         # noqa: BLE001 - a bug: every rank must hear it
                import traceback
                traceback.print_exc()
                err = f"preparing {out} failed ({type(exc).__name__}: {exc}); see above"
        if size > 1:                 # any rank's error stops every rank, rank 0 tells
            err = next((e for e in comm.allgather(err) if e is not None), None)
        if err is not None:
            if rank == 0:
                print(f"pyflow.ensemble: error: {err}", file=sys.stderr)
            return EXIT_CONFIG
        if rank != 0:
            code = _guard(comm, size, _worker, comm, MPI, cfg)
            if bounded_exit:                    # the barrier and Finalize: bounded
                exit_deadline(WORKER_EXIT_DEADLINE)
            comm.Barrier()           # see below
            _drain(comm, MPI)
            return code
        if not quiet and cfg.search is not None:
            sp = cfg.search
            print(f"pyflow.ensemble: a drive search on {len(cfg.cells)} line(s), f_ext in "
                  f"[{sp.f_lo:g}, {sp.f_hi:g}] to +-{100 * sp.rel_width:g}%, {sp.runs} "
                  f"run(s) per probe, at most {sp.max_drives} probes per line, on {size} "
                  f"rank(s); {len(finished)} task(s) already finished; output {out}",
                  file=sys.stderr, flush=True)
        elif not quiet:
            n = len(cfg.tasks())
            print(f"pyflow.ensemble: {len(cfg.cells)} parameter cell(s) x {cfg.realizations} "
                  f"realization(s) = {n} tasks on {size} rank(s), {len(finished)} already "
                  f"finished{f', {len(pend)} to extend to t_max' if pend else ''}; output "
                  f"{out}", file=sys.stderr, flush=True)
        code = _guard(comm, size, _root, comm, MPI, cfg, out, work, log_every, pend)
        code = _guard(comm, size, _report, out, code, quiet)
        if size > 1:
            # no rank reaches MPI_Finalize (where SIGTERM is back at its default action)
            # before the others are done: a late TERM would kill a finished worker and
            # its launcher would report 143 for a complete run (seen under srun)
            if bounded_exit:                      # the store is final: bounded from here
                exit_deadline(FINALIZE_DEADLINE)
            comm.Barrier()
            _drain(comm, MPI)
        return code
    finally:
        if lock is not None:
            lock.release()
        if not bounded_exit:
            # a library caller gets its handlers back; the command line keeps these
            # to its exit, so that a late TERM (a batch system's second one) cannot kill
            # a rank whose run has ended: its exit code stays the run's, and the exit
            # deadline bounds the exit
            for s, h in previous.items():
                signal.signal(s, h)


def _drain(comm, MPI) -> None:
    """Receive and drop the messages nobody will read: after a stop (a second SIGTERM
    during the clean stop, under load) a worker's last request or result can still be
    unmatched at rank 0, and MPI_Finalize then fails ("Communicator being freed has 1
    unmatched message(s)"): exit code 1 for a run that stopped cleanly (reproduced
    under mpirun with two busy loops on the cores, 4 runs in 4).  After the final
    barrier every rank has passed its last send, and the probes drive MPI's progress
    on what they delivered, so one probe loop finds them."""
    if MPI is None:
        return
    status = MPI.Status()
    while comm.Iprobe(source=MPI.ANY_SOURCE, tag=MPI.ANY_TAG, status=status):
        comm.recv(source=status.Get_source(), tag=status.Get_tag())


def _report(out: Path, code: int, quiet: bool) -> int:
    """The closing report and the failed tasks; the run's exit code.  It reads the
    store whole, so it is where flipped bytes in a finished task's arrays (which a
    resume does not read) come to light: said, with what to do, and exit code 4."""
    try:
        if code == 0 and not quiet:
            _closing_report(out)
        if code == 0 and _failed_report(out):
            code = EXIT_FAILED
    except store.DamagedFile as exc:
        print(f"pyflow.ensemble: error: {exc}: found while reading the store for its "
              f"report; run python -m pyflow.ensemble check {out} --set-aside, then "
              "rerun the same command to compute what was set aside", file=sys.stderr,
              flush=True)
        code = EXIT_STORE
    return code


def _failed_report(out: Path, most: int = 10) -> int:
    """Print the tasks of the store that failed or were unstable, with the first line of
    their reason; returns their number (the run's exit code is then EXIT_FAILED)."""
    with store.open(out) as ens:
        bad = [(r.task_id, r.status, r.error) for r in ens if r.status in ("failed",
                                                                          "unstable")]
        total = len(ens)
    if not bad:
        return 0
    print(f"pyflow.ensemble: {len(bad)} of {total} tasks did not run to their verdict "
          "(left out of every flow fraction):", file=sys.stderr)
    for tid, st, err in bad[:most]:
        lines = [x for x in err.strip().splitlines() if x.strip()]
        why = lines[-1] if st == "failed" and lines else (lines[0] if lines else "")
        print(f"  {tid} {st}: {why}", file=sys.stderr)
    if len(bad) > most:
        print(f"  ... and {len(bad) - most} more (python -m pyflow.ensemble summary {out} "
              "counts them; pyflow.store.open(...)[task].error holds each reason)",
              file=sys.stderr)
    print(f"pyflow.ensemble: exit code {EXIT_FAILED}: the study finished with failed tasks",
          file=sys.stderr, flush=True)
    return len(bad)


def _closing_report(out: Path) -> None:
    """The flow-fraction table, f_c and the flow-fraction plot of a finished run."""
    cells = cell_summaries(out)
    print(format_table(summary_rows(*cells)))
    print(TABLE_KEY)
    for line in critical_forces(cells[0], estimator=store_estimator(out)):
        print(line)
    for line in search_report(out):
        print(line)
    from ..plot import PlotError, render
    if not any(c.decided for c in cells[0]):
        print("no flow-fraction plot: no run was decided (every task failed or was unstable)")
        return
    try:
        png = render("flow-fraction", out, out.with_name(out.stem + "_flow_fraction.png"))
        print(f"flow-fraction plot: {png}")
    except PlotError as exc:
        print(f"no flow-fraction plot: {exc}")
    except OSError as exc:                    # a full disk, say: the store is complete
        print(f"no flow-fraction plot: {exc.strerror or exc} (the store is complete)")


# ---- command line -------------------------------------------------------------------

def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "summary":
        return summary_command(argv[1:])
    if argv and argv[0] == "tasks":
        from .listing import tasks_command
        return tasks_command(argv[1:])
    if argv and argv[0] == "check":
        from .checking import check_command
        return check_command(argv[1:])
    ap = argparse.ArgumentParser(
        prog="python -m pyflow.ensemble", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="other commands (each with its own --help):\n"
               "  python -m pyflow.ensemble summary OUT.h5 [--at T] [--json] [--config] "
               "[--strict]\n"
               "      [--window W] [--energy-rtol R] [--disp-tol D] [--flow-vfrac F]\n"
               "      the flow-fraction table, f_c per line, a search's decisions\n"
               "  python -m pyflow.ensemble tasks OUT.h5 [--status S ...] [--json]\n"
               "      every task with its parameters and status\n"
               "  python -m pyflow.ensemble check OUT.h5 [--set-aside] [--json]\n"
               "      is every file of the store intact (checksums)")
    ap.add_argument("config", nargs="?", help="CONFIG.toml (default: the embedded small "
                    "yield-drag scan; print it with --print-default)")
    ap.add_argument("-o", "--output", default="ensemble.h5", help="OUT.h5 (default %(default)s)")
    ap.add_argument("--force", action="store_true",
                    help="discard an existing OUT.h5 (and its parts) and start over")
    ap.add_argument("--extend", action="store_true",
                    help="CONFIG differs from OUT.h5's config only by a larger [run] t_max: "
                    "the runs that were flowing or undecided continue to it")
    ap.add_argument("--log-every", type=float, default=60.0,
                    help="seconds between progress lines when not on a terminal")
    ap.add_argument("--print-default", action="store_true", help="print the default config")
    a = ap.parse_args(argv)
    if a.print_default:
        from .config import DEFAULT_CONFIG
        print(DEFAULT_CONFIG, end="")
        return 0
    code = run_ensemble(a.config, a.output, force=a.force, log_every=a.log_every,
                        extend=a.extend, bounded_exit=True)
    _, MPI = mpi_world()
    if MPI is not None and MPI.Is_initialized() and not MPI.Is_finalized():
        # here, not at interpreter exit, and under the deadline armed before the final
        # barrier (re-armed: a worker's longer one ends with its barrier)
        return finalize_within(MPI.Finalize, code)
    exit_deadline_off()
    return code


if __name__ == "__main__":
    sys.exit(main())
