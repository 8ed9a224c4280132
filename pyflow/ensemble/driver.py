"""The ensemble driver: ``mpirun -n P python -m pyflow.ensemble [CONFIG.toml] [-o OUT.h5]``.

Distributes independent realizations over MPI ranks (or runs them in one process
without mpirun), writes every finished task to disk before taking in the next result,
checkpoints tasks in flight, resumes an interrupted run, and ends with the flow-
fraction table and plot.  ``python -m pyflow.ensemble summary OUT.h5 [--at T]`` prints
the table of any ensemble file (at T: as it stood at time T); ``--extend`` continues
the flowing runs of a store to a larger t_max (pyflow/ensemble/extend.py).

The run's parts: the scheduler (pyflow/ensemble/scheduler.py: rank 0 hands out
tasks, every rank computes), the store's preparation and resume checks
(pyflow/ensemble/resume.py), the ranks' world, signals and exit deadlines
(pyflow/ensemble/ranks.py).  This module joins them: run_ensemble, the closing
report, the command line.
"""
from __future__ import annotations

from .. import _threads  # noqa: F401  (before numpy: one core per process)

import argparse
import signal
import sys
import warnings
from pathlib import Path

from .. import store
from ..analysis.flow import wilson_interval
from ..store import lock as store_lock
from . import launch
from .config import ConfigError, load_config
from .ranks import (EXIT_CONFIG, EXIT_FAILED, EXIT_SIGINT, EXIT_SIGTERM,  # noqa: F401
                    EXIT_STORE, FINALIZE_DEADLINE, WORKER_EXIT_DEADLINE, drain,
                    exit_deadline, exit_deadline_off, finalize_within, mpi_world, on_signal,
                    stop_signal)
from .resume import prepare
from .scheduler import Root, dispatch_order, work_source, worker  # noqa: F401
from .summary import (TABLE_KEY, cell_summaries, critical_forces, format_table, search_report,
                      store_estimator, summary_command, summary_rows, summary_table)

__all__ = ["main", "run_ensemble", "summary_table", "wilson_interval"]

#: the stop signal's state (pyflow.ensemble.ranks), under its former name here
_stop_signal = stop_signal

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
    stop_signal["sig"] = 0                  # a signal of an earlier run is not ours
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    lock = None
    try:
        out = Path(out)
        err, cfg = _read_config(config, rank, size, extend, force)
        if rank == 0 and err is None:
            held = []                        # the lock, as soon as it is taken
            err, finished, pend, work = _open_store(cfg, out, force, MPI, size, extend, held)
            lock = held[0] if held else None
        if size > 1:                 # any rank's error stops every rank, rank 0 tells
            err = next((e for e in comm.allgather(err) if e is not None), None)
        if err is not None:
            if rank == 0:
                print(f"pyflow.ensemble: error: {err}", file=sys.stderr)
            return EXIT_CONFIG
        if rank != 0:
            code = _guard(comm, size, worker, comm, MPI, cfg)
            if bounded_exit:                    # the barrier and Finalize: bounded
                exit_deadline(WORKER_EXIT_DEADLINE)
            comm.Barrier()           # see below
            drain(comm, MPI)
            return code
        if not quiet:
            _announce(cfg, out, size, finished, pend)
        code = _guard(comm, size, lambda: Root(comm, MPI, cfg, out, work, log_every,
                                               pend).run())
        code = _guard(comm, size, _report, out, code, quiet)
        if size > 1:
            # no rank reaches MPI_Finalize (where SIGTERM is back at its default action)
            # before the others are done: a late TERM would kill a finished worker and
            # its launcher would report 143 for a complete run (seen under srun)
            if bounded_exit:                      # the store is final: bounded from here
                exit_deadline(FINALIZE_DEADLINE)
            comm.Barrier()
            drain(comm, MPI)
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


def _open_store(cfg, out: Path, force: bool, MPI, size: int, extend: bool, held: list):
    """Rank 0: the store's lock (appended to held: released by the caller however this
    ends), then the store created or checked (pyflow.ensemble.resume) and the work
    source; (error or None, finished, pending, work)."""
    try:                             # one writer per store, before any change
        held.append(store_lock.acquire(out))
        finished, pend = prepare(cfg, out, force, MPI, size, extend)
        return None, finished, pend, work_source(cfg, out, finished)
    except (ConfigError, store_lock.StoreLocked, store.StoreFull) as exc:
        return str(exc), None, None, None
    except Exception as exc:         # noqa: BLE001 - a bug: every rank must hear it
        import traceback
        traceback.print_exc()
        return (f"preparing {out} failed ({type(exc).__name__}: {exc}); see above", None,
                None, None)


def _read_config(config, rank: int, size: int, extend: bool, force: bool):
    """(error or None, config): every rank parses the config, so errors are found
    before any file is touched; rank 0 alone says its warnings."""
    err = launch.check_world(size)
    if err is None and extend and force:
        err = ("--extend and --force: --force discards the store that --extend would "
               "continue; give one of them")
    if err is not None:
        return err, None
    try:
        with warnings.catch_warnings():
            if rank != 0:
                warnings.simplefilter("ignore")
            return None, load_config(config)
    except ConfigError as exc:
        return str(exc), None


def _announce(cfg, out: Path, size: int, finished, pend) -> None:
    """The run's first line: what it runs, on how many ranks, into which store."""
    if cfg.search is not None:
        sp = cfg.search
        print(f"pyflow.ensemble: a drive search on {len(cfg.cells)} line(s), f_ext in "
              f"[{sp.f_lo:g}, {sp.f_hi:g}] to +-{100 * sp.rel_width:g}%, {sp.runs} "
              f"run(s) per probe, at most {sp.max_drives} probes per line, on {size} "
              f"rank(s); {len(finished)} task(s) already finished; output {out}",
              file=sys.stderr, flush=True)
        return
    n = len(cfg.tasks())
    print(f"pyflow.ensemble: {len(cfg.cells)} parameter cell(s) x {cfg.realizations} "
          f"realization(s) = {n} tasks on {size} rank(s), {len(finished)} already "
          f"finished{f', {len(pend)} to extend to t_max' if pend else ''}; output "
          f"{out}", file=sys.stderr, flush=True)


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
