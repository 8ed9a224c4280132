"""How often a finished SLURM job of runs/slurm_ensemble.sh fails to end, and why.

    python tools/finalize_hang.py --jobs 50 [--unbounded [--no-final-barrier]]
        [--grace 30] [--dir DIR] [--json OUT.json]

Starts the one-node SLURM of tests/slurm_local.py, then submits the project's batch
script (srun --mpi=pmi2, 2 ranks) on a small study (8 tasks of N = 100), one job at a
time, each into a store of its own.  A job "hangs" when it is still running `grace`
seconds after its store became final (rank 0's closing report in the job's log, the
ranks' output unbuffered); the tool then dumps every rank's Python and native stacks
(py-spy, in the venv) into DIR/hang-JOB.txt and cancels the job.  --unbounded runs the ranks without
the exit deadline (pyflow.ensemble.driver.run_ensemble with bounded_exit=False, as
before the deadline existed), to measure the rate of the hang itself, and
--no-final-barrier also without the barrier that precedes MPI_Finalize; without it the
command line's guard is in force, and a job whose watchdog fired shows "Timeout" in
its log.  Prints one line per job and the counts; --json writes them.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "tests" / "batch"))

import slurm_local  # noqa: E402
import test_slurm  # noqa: E402

VENV = Path(sys.prefix)
# the batch tests' study (tests/batch/test_slurm.py), 8 tasks of 2e5 steps instead of 24 of 4e5
STUDY = test_slurm.STUDY.replace("realizations = 12", "realizations = 4").replace(
    "t_max = 40000.0", "t_max = 20000.0").replace(
    "snapshot_times = [0.0, 20000.0, 40000.0]", "snapshot_times = []")
TASKS = 8
TERMINAL = {"COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY"}

# the ranks' interpreter without the exit deadline: -m pyflow.ensemble CONFIG ... runs
# run_ensemble(bounded_exit=False) and MPI_Finalize as plain mpi4py would at exit
UNBOUNDED = """#!{py}
import sys
args = sys.argv[1:]
if args[:2] == ["-m", "pyflow.ensemble"] and args[2:3] not in (["summary"], ["tasks"], ["check"]):
    from pyflow import _threads
    import argparse
    from pyflow.ensemble import driver
    from pyflow.ensemble.driver import run_ensemble
    if {no_barrier}:           # the ranks go to MPI_Finalize as each is done
        world = driver.mpi_world

        class _NoFinalBarrier:
            def __init__(self, c):
                self._c = c

            def __getattr__(self, k):
                return getattr(self._c, k)

            def Barrier(self):
                pass

        def mpi_world():
            c, M = world()
            return (_NoFinalBarrier(c) if M is not None else c), M
        driver.mpi_world = mpi_world
    ap = argparse.ArgumentParser()
    ap.add_argument("config"); ap.add_argument("-o"); ap.add_argument("--log-every", type=float)
    a = ap.parse_args(args[2:])
    sys.exit(run_ensemble(a.config, a.o, log_every=a.log_every, bounded_exit=False))
import os
os.execv("{py}", ["{py}"] + args)
"""


def _final(log: Path, stop: bool = False) -> bool:
    """Rank 0 has printed the closing report (the flow-fraction plot is its last line,
    written after the store is final and before the final barrier and MPI_Finalize);
    stop: the ranks have said they stopped on the signal."""
    if not log.exists():
        return False
    text = log.read_text(errors="replace")
    return "stopped by SIGTERM" in text if stop else "flow-fraction plot" in text


def _dump(cluster, jid: str, out: Path) -> None:
    """py-spy dumps of every python process of the job's steps."""
    r = subprocess.run(["pgrep", "-f", f"pyflow.ensemble .*s{jid}.h5"], capture_output=True,
                       text=True)
    pids = r.stdout.split()
    text = [f"job {jid}: pids {pids}"]
    for pid in pids:
        d = subprocess.run([str(VENV / "bin" / "py-spy"), "dump", "--native", "--pid", pid],
                           capture_output=True, text=True, timeout=60)
        text.append(f"--- pid {pid}\n{d.stdout}\n{d.stderr}")
    out.write_text("\n".join(text))


def one_job(cluster, d: Path, i: int, venv: Path, grace: float, stop: bool = False) -> dict:
    out = d / f"s{i}.h5"
    # stop: a study too long for the job; the script's own clock sends SIGTERM to the
    # ranks about 12 s in (a one-minute limit less STOP_MARGIN = 48 s), they checkpoint
    # and stop, and the job must end: the resubmit chain's path
    env = dict(cluster.env, VENV=str(venv), CONFIG="long.toml" if stop else "study.toml",
               OUT=out.name, LOG_EVERY="0", SRUN_MPI="pmi2",
               STOP_MARGIN="48" if stop else "20", PYTHONUNBUFFERED="1")
    r = subprocess.run(["sbatch", "--parsable", "--ntasks=2", "--time=1" if stop else "--time=10",
                        str(REPO / "runs" / "slurm_ensemble.sh")], cwd=d, env=env,
                       capture_output=True, text=True, timeout=60)
    if r.returncode != 0:
        raise SystemExit(f"sbatch: {r.stderr}")
    jid = r.stdout.strip().split(";")[0]
    t0, final_at, hung = time.time(), None, False
    while True:
        info = cluster.job(jid)
        state = info.get("JobState")
        if state in TERMINAL:
            break
        if final_at is None and _final(d / f"pyflow-{jid}.log", stop):
            final_at = time.time()
        if final_at is not None and time.time() - final_at > grace:
            hung = True
            _dump(cluster, jid, d / f"hang-{jid}.txt")
            cluster.run("scancel", jid, check=False)
        time.sleep(0.5)
    log = (d / f"pyflow-{jid}.log").read_text(errors="replace")
    return {"job": jid, "state": state, "exit": info.get("ExitCode"),
            "seconds": round(time.time() - t0, 1),
            "after_final": None if final_at is None else round(time.time() - final_at, 1),
            "hung": hung, "watchdog": "Timeout (" in log,
            "complete": "the study is complete" in log,
            "said_next": "the study is not complete" in log}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=50)
    ap.add_argument("--unbounded", action="store_true")
    ap.add_argument("--no-final-barrier", action="store_true",
                    help="with --unbounded: without the barrier before MPI_Finalize too "
                         "(as before the batch round added it)")
    ap.add_argument("--stop", action="store_true", help="jobs stopped by their time "
                    "budget (SIGTERM to the ranks, checkpoint, exit) instead of complete")
    ap.add_argument("--grace", type=float, default=30.0)
    ap.add_argument("--dir", default="finalize_hang")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    d = Path(a.dir).resolve()
    d.mkdir(parents=True, exist_ok=True)
    (d / "study.toml").write_text(STUDY)
    (d / "long.toml").write_text(STUDY.replace("t_max = 20000.0", "t_max = 400000.0"))
    venv = VENV
    if a.unbounded:            # a venv whose python is the wrapper (the script runs $VENV/bin/python)
        venv = d / "unbounded_venv"
        (venv / "bin").mkdir(parents=True, exist_ok=True)
        w = venv / "bin" / "python"
        w.write_text(UNBOUNDED.format(py=VENV / "bin" / "python",
                                      no_barrier=bool(a.no_final_barrier)))
        w.chmod(0o755)
    cluster = slurm_local.LocalSlurm(cpus=2).start()
    rows = []
    try:
        for i in range(a.jobs):
            row = one_job(cluster, d, i, venv, a.grace, a.stop)
            rows.append(row)
            print(json.dumps(row), flush=True)
    finally:
        cluster.stop()
    n = len(rows)
    print(f"{n} jobs ({'without' if a.unbounded else 'with'} the exit deadline): "
          f"{sum(r['hung'] for r in rows)} still running {a.grace:g} s after the store was "
          f"final, {sum(r['watchdog'] for r in rows)} ended by the watchdog, "
          f"{sum(r['complete'] for r in rows)} said 'the study is complete', "
          f"{sum(r['state'] == 'COMPLETED' for r in rows)} COMPLETED")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
