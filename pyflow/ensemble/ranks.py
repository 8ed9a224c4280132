"""The ranks' world and their way out: the MPI communicator (a one-rank stand-in
without mpi4py), the stop signal a run's handlers set, the exit codes, and the
deadlines that bound a run's end (an MPI runtime that hangs at exit cannot keep a
batch job alive)."""
from __future__ import annotations

import sys

__all__ = ["EXIT_CONFIG", "EXIT_FAILED", "EXIT_STORE", "EXIT_SIGINT", "EXIT_SIGTERM",
           "stop_signal", "on_signal", "mpi_world", "FINALIZE_DEADLINE",
           "WORKER_EXIT_DEADLINE", "exit_deadline", "exit_deadline_off", "finalize_within",
           "drain"]

EXIT_CONFIG, EXIT_FAILED, EXIT_STORE, EXIT_SIGINT, EXIT_SIGTERM = 2, 3, 4, 130, 143

#: the signal that asked the run to stop (0: none); set by on_signal, read by the
#: scheduler between chunks of work
stop_signal = {"sig": 0}


def on_signal(signum, frame):
    stop_signal["sig"] = signum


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


def drain(comm, MPI) -> None:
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
