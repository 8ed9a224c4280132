"""Does an unmatched message at MPI_Finalize hang a job, under srun --mpi=pmi2 and under
mpirun?  The candidate cause of the srun hang at exit (docs/benchmarks.md, "Faults"):
a worker's last request still unreceived at rank 0 when both call MPI_Finalize, which
under mpirun ends in "Communicator being freed has 1 unmatched message(s)" (exit 1).

    python tools/unmatched_finalize.py --runs 10 [--grace 60] [--dir DIR] [--json OUT]

Each run starts 2 ranks of a probe (no pyflow code: mpi4py alone): rank 1 sends rank 0
a small message (eager) that rank 0 never receives ('unmatched'), or receives
('drained': the control), both pass a barrier and call MPI_Finalize, then print
'finalized'.  Under srun the probe runs in a one-node SLURM (tests/slurm_local.py) as a
batch job, under plain srun --mpi=pmi2 (as the batch round's script) and with
--kill-on-bad-exit=1 (as runs/slurm_ensemble.sh now); a run "hangs" when it is still running `grace` seconds after both ranks
passed the barrier (the ranks' stacks are then dumped with py-spy and the job
cancelled).  Prints one line per run and the counts per launcher and mode.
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

import slurm_local  # noqa: E402

VENV = Path(sys.prefix)
PROBE = """\
import sys
from mpi4py import MPI
mode = sys.argv[1]
comm = MPI.COMM_WORLD
rank = comm.Get_rank()
if rank == 1:
    comm.send({"ready": 1}, dest=0, tag=7)
if rank == 0 and mode == "drained":
    comm.recv(source=1, tag=7)
comm.Barrier()
print(f"rank {rank} passed the barrier", flush=True)
MPI.Finalize()
print(f"rank {rank} finalized", flush=True)
"""
TERMINAL = {"COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY"}


def _dump(pattern: str, out: Path) -> None:
    pids = subprocess.run(["pgrep", "-f", pattern], capture_output=True,
                          text=True).stdout.split()
    text = [f"pids {pids}"]
    for pid in pids:
        d = subprocess.run([str(VENV / "bin" / "py-spy"), "dump", "--native", "--pid", pid],
                           capture_output=True, text=True, timeout=60)
        text.append(f"--- pid {pid}\n{d.stdout}\n{d.stderr}")
    out.write_text("\n".join(text))


def srun_run(cluster, d: Path, i: int, mode: str, grace: float, kill: bool = False) -> dict:
    """kill: srun --kill-on-bad-exit=1 (runs/slurm_ensemble.sh's since the faults round;
    the batch round's script had no such option)."""
    tag = f"{mode}{'-kill' if kill else ''}-{i}"
    log = d / f"srun-{tag}.log"
    script = d / f"job-{tag}.sh"
    script.write_text(f"#!/bin/bash\nsrun --mpi=pmi2{' --kill-on-bad-exit=1' if kill else ''} "
                      f"-n 2 {VENV / 'bin' / 'python'} -u {d / 'probe.py'} {mode} "
                      f"probe-{tag}\n")
    r = subprocess.run(["sbatch", "--parsable", "--ntasks=2", "--time=5", f"--output={log}",
                        str(script)], cwd=d, env=cluster.env, capture_output=True, text=True,
                       timeout=60)
    if r.returncode != 0:
        raise SystemExit(f"sbatch: {r.stderr}")
    jid = r.stdout.strip().split(";")[0]
    t0, passed_at, hung = time.time(), None, False
    while True:
        info = cluster.job(jid)
        state = info.get("JobState")
        if state in TERMINAL:
            break
        text = log.read_text(errors="replace") if log.exists() else ""
        if passed_at is None and text.count("passed the barrier") == 2:
            passed_at = time.time()
        if passed_at is not None and time.time() - passed_at > grace:
            hung = True
            _dump(f"probe-{tag}", d / f"hang-srun-{tag}.txt")
            cluster.run("scancel", jid, check=False)
        time.sleep(0.2)
    text = log.read_text(errors="replace") if log.exists() else ""
    return {"launcher": "srun --kill-on-bad-exit=1" if kill else "srun", "mode": mode,
            "run": i, "job": jid, "state": state,
            "exit": info.get("ExitCode"), "seconds": round(time.time() - t0, 1),
            "hung": hung, "finalized": text.count("finalized"),
            "unmatched_error": "unmatched message" in text}


def mpirun_run(d: Path, i: int, mode: str, grace: float) -> dict:
    t0 = time.time()
    try:
        r = subprocess.run([str(VENV / "bin" / "mpirun"), "-n", "2",
                            str(VENV / "bin" / "python"), "-u", str(d / "probe.py"), mode,
                            f"probe-{mode}-{i}"], capture_output=True, text=True,
                           timeout=grace + 30)
        out, code, hung = r.stdout + r.stderr, r.returncode, False
    except subprocess.TimeoutExpired as exc:
        _dump(f"probe-{mode}-{i}", d / f"hang-mpirun-{mode}-{i}.txt")
        subprocess.run(["pkill", "-f", f"probe-{mode}-{i}"])
        out = (exc.stdout or b"").decode() + (exc.stderr or b"").decode()
        code, hung = None, True
    return {"launcher": "mpirun", "mode": mode, "run": i, "exit": code,
            "seconds": round(time.time() - t0, 1), "hung": hung,
            "finalized": out.count("finalized"), "unmatched_error": "unmatched message" in out}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--grace", type=float, default=60.0)
    ap.add_argument("--dir", default="unmatched_finalize")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    d = Path(a.dir).resolve()
    d.mkdir(parents=True, exist_ok=True)
    (d / "probe.py").write_text(PROBE)
    rows = []
    for i in range(a.runs):
        for mode in ("unmatched", "drained"):
            rows.append(mpirun_run(d, i, mode, a.grace))
            print(json.dumps(rows[-1]), flush=True)
    cluster = slurm_local.LocalSlurm(cpus=2).start()
    try:
        for i in range(a.runs):
            for mode, kill in (("unmatched", False), ("drained", False), ("unmatched", True)):
                rows.append(srun_run(cluster, d, i, mode, a.grace, kill))
                print(json.dumps(rows[-1]), flush=True)
    finally:
        cluster.stop()
    for launcher, mode in (("mpirun", "unmatched"), ("mpirun", "drained"), ("srun", "unmatched"),
                           ("srun", "drained"), ("srun --kill-on-bad-exit=1", "unmatched")):
        rs = [r for r in rows if (r["launcher"], r["mode"]) == (launcher, mode)]
        if rs:
            print(f"{launcher} {mode}: {len(rs)} runs, {sum(r['hung'] for r in rs)} hung, "
                  f"{sum(r['unmatched_error'] for r in rs)} said 'unmatched message', "
                  f"{sum(r['finalized'] == 2 for r in rs)} with both ranks finalized, exit "
                  f"codes {sorted({str(r['exit']) for r in rs})}, longest "
                  f"{max(r['seconds'] for r in rs):.1f} s")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
