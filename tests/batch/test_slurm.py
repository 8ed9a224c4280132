"""The batch scripts as a user runs them: runs/slurm_ensemble.sh under a real
one-node SLURM started on 127.0.0.1 by tests/slurm_local.py (slurm-wlm and munge are
installed when missing; if SLURM cannot be started the tests fail, never skip), and
runs/pbs_ensemble.sh with qsub's environment faked (Debian has no PBS server).

Only what a user would change is changed: --ntasks and --time on the sbatch command
line, VENV, CONFIG, OUT (and RESUBMIT, STOP_MARGIN, LOG_EVERY) in the environment.
Every store is compared with an independent `mpirun -n 2` run of the same study, task by
task and array by array, bit for bit.
"""
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import slurm_local
from pyflow import store
from pyflow.store.layout import task_file

pytestmark = [pytest.mark.slurm, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
SLURM_SCRIPT = REPO / "runs" / "slurm_ensemble.sh"
PBS_SCRIPT = REPO / "runs" / "pbs_ensemble.sh"
VENV = Path(sys.prefix)                    # the venv running the tests: the README's .venv
MPIRUN = VENV / "bin" / "mpirun"

# 24 tasks of 4e5 steps at N = 100 (~1.5 s each on one core of the development VM)
STUDY = """
[model]
N = 100
phi = 1.2
sigma_obs = 3.0
f_ext = [3e-3, 1e-2]
[run]
realizations = 12
t_max = 40000.0
seed = 7
energy_every = 10.0
snapshot_times = [0.0, 20000.0, 40000.0]
checkpoint_every = 5000.0
[arrest]
window = 500.0
"""
N_TASKS = 24
# one task of 6e6 steps (~20 s): no job of a few seconds can finish it
ONE_LONG_TASK = STUDY.replace("f_ext = [3e-3, 1e-2]", "f_ext = 1e-2").replace(
    "realizations = 12", "realizations = 1").replace("t_max = 40000.0", "t_max = 600000.0")
# the chain's study: the same 24 tasks three times as long (~3 to 5 s each), ~40 to 60 s
# on 2 ranks, so that jobs of ~10 s of compute need three or more of them even on a
# machine with nothing else to do
CHAIN_STUDY = STUDY.replace("t_max = 40000.0", "t_max = 120000.0")
TERMINAL = {"COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY",
            "PREEMPTED", "BOOT_FAIL", "DEADLINE"}
DONE = re.compile(r"tasks (\d+)/(\d+) done")


def store_arrays(path) -> dict:
    """{task id: {array path: ndarray}} through the store reader."""
    with store.open(path) as ens:
        return {rec.task_id: rec.arrays() for rec in ens}


def assert_same_store(ref: dict, path) -> None:
    got = store_arrays(path)
    assert sorted(got) == sorted(ref), f"{path}: tasks differ"
    for tid, arrays in ref.items():
        assert sorted(got[tid]) == sorted(arrays), (tid, "array names differ")
        for name, a in arrays.items():
            b = got[tid][name]
            assert a.dtype == b.dtype and a.shape == b.shape, (tid, name)
            assert np.array_equal(a, b, equal_nan=True), (tid, name, "bits differ")


def _interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


@pytest.fixture(scope="module")
def cluster():
    c = slurm_local.LocalSlurm(cpus=4)
    previous = signal.signal(signal.SIGTERM, _interrupt)    # a SIGTERM still stops SLURM
    try:
        try:
            c.start()
        except (slurm_local.SlurmError, OSError, subprocess.SubprocessError) as exc:
            pytest.fail(f"SLURM could not be started on 127.0.0.1: {exc}", pytrace=False)
        yield c
    finally:
        c.stop()
        signal.signal(signal.SIGTERM, previous)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The study run by `mpirun -n 2` outside any batch system."""
    d = tmp_path_factory.mktemp("reference")
    (d / "study.toml").write_text(STUDY)
    r = subprocess.run([str(MPIRUN), "-n", "2", sys.executable, "-m", "pyflow.ensemble",
                        "study.toml", "-o", "ref.h5"], cwd=d, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    ref = store_arrays(d / "ref.h5")
    assert len(ref) == N_TASKS
    return ref


@pytest.fixture(scope="module")
def chain_reference(tmp_path_factory):
    """CHAIN_STUDY run by `mpirun -n 2` outside any batch system (the studies that must
    outlast a job: the SLURM chain and the PBS stop), and the machine's pace measured on
    it: the seconds one of its tasks takes on one rank now (jobs' time budgets are sized
    in tasks from it, so that a loaded machine changes the seconds, not the outcome)."""
    d = tmp_path_factory.mktemp("chain_reference")
    t0 = time.time()
    (d / "chain.toml").write_text(CHAIN_STUDY)
    r = subprocess.run([str(MPIRUN), "-n", "2", sys.executable, "-m", "pyflow.ensemble",
                        "chain.toml", "-o", "chain_ref.h5"], cwd=d, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    elapsed = time.time() - t0
    ref = store_arrays(d / "chain_ref.h5")
    assert len(ref) == N_TASKS
    with store.open(d / "chain_ref.h5") as ens:
        kernel = max(rec.wall_seconds for rec in ens)
    # the slowest task's kernel time, or the run's wall time per task and rank
    return ref, max(kernel, 2.0 * elapsed / N_TASKS)


def submit(cluster, cwd: Path, out: str, *opts, config="study.toml", **env) -> str:
    """sbatch the project's script as a user would; returns the job id."""
    if not (cwd / config).exists():
        (cwd / config).write_text(STUDY if config == "study.toml" else ONE_LONG_TASK)
    e = dict(cluster.env, VENV=str(VENV), CONFIG=config, OUT=out, LOG_EVERY="0")
    e.update({k: str(v) for k, v in env.items()})
    r = subprocess.run(["sbatch", "--parsable", *opts, str(SLURM_SCRIPT)], cwd=cwd, env=e,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip().split(";")[0]


def job_log(cwd: Path, jid: str) -> str:
    f = cwd / f"pyflow-{jid}.log"            # the script's --output=%x-%j.log
    return f.read_text(errors="replace") if f.exists() else ""


def wait_end(cluster, cwd, jid, timeout=300) -> dict:
    t0 = time.time()
    while time.time() - t0 < timeout:
        info = cluster.job(jid)
        if info.get("JobState") in TERMINAL:
            return info
        time.sleep(0.5)
    raise AssertionError(f"job {jid} still {info.get('JobState')} after {timeout} s:\n"
                         f"{job_log(cwd, jid)}\n{cluster.logs()}")


def wait_log(cluster, cwd, jid, pattern, timeout=180):
    t0 = time.time()
    while time.time() - t0 < timeout:
        m = re.search(pattern, job_log(cwd, jid))
        if m:
            return m
        if cluster.job(jid).get("JobState") in TERMINAL:
            break
        time.sleep(0.2)
    raise AssertionError(f"job {jid}: no {pattern!r} in its log:\n{job_log(cwd, jid)}")


def wait_fresh_task(cluster, d, jid, out, timeout=180) -> str:
    """The id of a task not finished with exactly one checkpoint segment (it has most
    of its chunks ahead), once there is one."""
    parts = store.parts_dir(out)
    t0 = time.time()
    while time.time() - t0 < timeout:
        segs: dict[str, int] = {}
        for f in parts.glob("ckpt_*.h5"):
            tid = f.name[len("ckpt_"):].split(".")[0]
            segs[tid] = segs.get(tid, 0) + 1
        for tid, k in segs.items():
            if k == 1 and not task_file(out, tid).exists():
                return tid
        if cluster.job(jid).get("JobState") in TERMINAL:
            break
        time.sleep(0.05)
    raise AssertionError(f"job {jid}: no task in flight:\n{job_log(d, jid)}")


def finish_events(text: str) -> tuple[int, int]:
    """(tasks finished before the job, finished by its end) from its progress lines:
    with --log-every 0 every finished task prints one line."""
    before = int(re.search(r"(\d+) already finished", text).group(1))
    done = [int(m.group(1)) for m in DONE.finditer(text)]
    return before, max(done, default=before)


# ---- (1) and (3): one ensemble on 2 ranks; a second job on its store is refused -------

@pytest.fixture(scope="module")
def first_and_second(cluster, tmp_path_factory):
    d = tmp_path_factory.mktemp("first")
    a = submit(cluster, d, "one.h5", "--ntasks=2", "--time=10")
    wait_log(cluster, d, a, DONE.pattern)           # A is computing: it holds the lock
    b = submit(cluster, d, "one.h5", "--ntasks=2", "--time=10")
    b_info = wait_end(cluster, d, b)
    a_state_then = cluster.job(a)["JobState"]
    a_info = wait_end(cluster, d, a)
    return d, (a, a_info, a_state_then), (b, b_info)


@pytest.mark.mpi
@pytest.mark.slow
def test_two_task_job_is_one_ensemble_equal_to_mpirun(first_and_second, reference):
    d, (a, info, _), _ = first_and_second
    text = job_log(d, a)
    assert info["JobState"] == "COMPLETED" and info["ExitCode"] == "0:0", text
    headers = re.findall(r"= (\d+) tasks on (\d+) rank\(s\)", text)
    assert headers == [(str(N_TASKS), "2")], text      # one ensemble, on 2 ranks
    assert text.count("critical force f_c") == 1, text  # one summary
    assert "the study is complete" in text
    assert_same_store(reference, d / "one.h5")


@pytest.mark.mpi
def test_second_job_on_the_same_store_is_refused(first_and_second, reference, cluster):
    d, (a, a_info, a_state_then), (b, b_info) = first_and_second
    text = job_log(d, b)
    assert a_state_then == "RUNNING"                    # B ended while A was running
    assert b_info["ExitCode"] == "2:0", text
    m = re.search(r"is being written by another run \(host (\S+), pid (\d+), started (\S+), "
                  r"SLURM job (\d+)", text)
    assert m, text
    assert m.group(1) == cluster.host and m.group(4) == a, text
    assert "tasks on" not in text and "not resubmitting" not in text
    assert a_info["JobState"] == "COMPLETED"
    assert_same_store(reference, d / "one.h5")          # A's result is intact


# ---- (2): scancel --signal=TERM mid-run, then the same job again resumes ---------------

@pytest.mark.mpi
@pytest.mark.slow
def test_scancel_term_stops_cleanly_and_resubmission_resumes(cluster, reference, tmp_path):
    d = tmp_path
    # STOP_MARGIN: the script's own stop 40 s in, a bound on the job should a rank hang
    # after its clean stop (its TERMs end such a rank; seen in MPI_Finalize under srun)
    c = submit(cluster, d, "term.h5", "--ntasks=2", "--time=10", STOP_MARGIN=560)
    m = wait_log(cluster, d, c, r"tasks ([1-9]\d*)/\d+ done")     # one task finished
    assert int(m.group(1)) < N_TASKS // 2, "the study ran too fast to be stopped mid-run"
    # and a task surely in flight: one just past its first of 8 chunks (a TERM sent right
    # after a finish could find both ranks between tasks, which checkpoints none)
    fresh = wait_fresh_task(cluster, d, c, d / "term.h5")
    subprocess.run(["scancel", "--signal=TERM", c], env=cluster.env, check=True, timeout=30)
    info = wait_end(cluster, d, c)
    text = job_log(d, c)
    assert info["ExitCode"] == "143:0", text
    m = re.search(r"stopped by SIGTERM; (\d+) tasks? in flight checkpointed", text)
    assert m and int(m.group(1)) >= 1, text
    assert "the run exited with 143" in text                 # the batch shell went on
    assert "Traceback" not in text and "Killed" not in text and "Abort" not in text, text
    with store.open(d / "term.h5") as ens:
        stopped_at = len(ens)
        assert len(ens.checkpoints) == int(m.group(1)), (ens.checkpoints, text)
        assert fresh in ens.checkpoints, (fresh, ens.checkpoints, text)
    assert 1 <= stopped_at < N_TASKS
    r = submit(cluster, d, "term.h5", "--ntasks=2", "--time=10")
    info = wait_end(cluster, d, r)
    text = job_log(d, r)
    assert info["ExitCode"] == "0:0", text
    assert f"{stopped_at} already finished" in text, text
    assert_same_store(reference, d / "term.h5")


# ---- (4): the self-resubmitting variant -----------------------------------------------

def follow_chain(cluster, d, first) -> list[tuple[str, str, dict]]:
    jobs, jid = [], first
    while jid is not None:
        assert len(jobs) < 30, "the chain does not end"
        info = wait_end(cluster, d, jid, timeout=180)
        text = job_log(d, jid)
        jobs.append((jid, text, info))
        m = re.search(r"queued job (\d+)", text)
        jid = m.group(1) if m else None
    return jobs


@pytest.mark.mpi
@pytest.mark.slow
def test_chain_completes_a_study_longer_than_a_job(cluster, chain_reference, tmp_path):
    # Each job computes for about 4 tasks' time on a rank (the pace measured just before,
    # at least 10 s): the study is 12 tasks a rank, so three or more jobs whatever the
    # machine's speed.  The script's --signal=TERM@300 would fire at once in so short a
    # job: lowered too.
    ref, pace = chain_reference
    window = max(10, math.ceil(4 * pace))
    minutes = math.ceil((window + 50) / 60)
    d = tmp_path
    (d / "chain.toml").write_text(CHAIN_STUDY)
    first = submit(cluster, d, "chain.h5", "--ntasks=2", f"--time={minutes}",
                   config="chain.toml", RESUBMIT=1, STOP_MARGIN=60 * minutes - window,
                   SBATCH_SIGNAL="TERM@10")
    jobs = follow_chain(cluster, d, first)
    logs = "\n".join(f"=== job {j}\n{t}" for j, t, _ in jobs)
    assert len(jobs) >= 3, logs
    assert "the study is complete" in jobs[-1][1], logs
    for jid, text, info in jobs[:-1]:
        assert "time budget used up" in text and "the run exited with 143" in text, text
        assert info["ExitCode"] == "0:0", text         # stopped, successor queued
    assert jobs[-1][2]["ExitCode"] == "0:0"
    # no task twice: the finish events of all jobs add up to the study, and each job
    # starts from exactly what the previous one finished
    events, previous = 0, 0
    for jid, text, _ in jobs:
        before, done = finish_events(text)
        assert before == previous, logs
        assert done > before, logs                      # every job made progress
        events += done - before
        previous = done
    assert events == N_TASKS, logs
    assert_same_store(ref, d / "chain.h5")


@pytest.mark.mpi
@pytest.mark.slow
def test_chain_stops_when_a_job_finishes_no_task(cluster, chain_reference, tmp_path):
    # the long task is 5 chain tasks of steps: a window of at most 2 of them (2 to 6 s)
    # cannot finish it at the pace measured
    _, pace = chain_reference
    window = max(2, min(6, math.floor(2 * pace)))
    d = tmp_path
    jid = submit(cluster, d, "slow.h5", "--ntasks=2", "--time=1", config="long.toml",
                 RESUBMIT=1, STOP_MARGIN=60 - window, SBATCH_SIGNAL="TERM@5")
    info = wait_end(cluster, d, jid, timeout=120)
    text = job_log(d, jid)
    assert "not resubmitting: this job finished no task" in text, text
    assert info["ExitCode"] == "1:0", text
    assert "queued job" not in text
    assert cluster.run("squeue", "-h", "-o", "%i").stdout.split() == []


# ---- PBS: the same logic with qsub's environment faked ----------------------------------

# the ranks' interpreter for the next test: `-m pyflow.ensemble` as the command line runs
# it, but rank 1 sends rank 0 one message nobody reads just before the final barrier
# (what a late request or a stop's last message leaves); everything else runs as is
LEFT_MESSAGE = """#!{py}
import os
import sys
args = sys.argv[1:]
if args[:2] == ["-m", "pyflow.ensemble"] and args[2:3] not in (["summary"], ["tasks"],
                                                               ["check"]):
    from pyflow import _threads
    from pyflow.ensemble import driver
    world = driver.mpi_world

    class LeftMessage:
        def __init__(self, comm):
            self._comm = comm

        def __getattr__(self, name):
            return getattr(self._comm, name)

        def Barrier(self):
            if self._comm.Get_rank() == 1:
                self._comm.send("left unread", dest=0, tag=99)
            self._comm.Barrier()

    def mpi_world():
        comm, MPI = world()
        return (LeftMessage(comm) if MPI is not None else comm), MPI
    driver.mpi_world = mpi_world
    sys.exit(driver.main(args[2:]))
os.execv("{py}", ["{py}"] + args)
"""


@pytest.mark.mpi
def test_a_message_left_unread_at_the_end_cannot_hang_the_job(cluster, reference, tmp_path):
    """An unmatched message at MPI_Finalize makes MPICH's Finalize fail on the rank that
    holds it, and under srun --mpi=pmi2 the other rank then waits in Finalize for good
    (tools/unmatched_finalize.py: 5 hangs in 5 without the script's --kill-on-bad-exit).
    The run drops such messages after its final barrier: the job completes, exit 0,
    with the store of an uninterrupted run."""
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    py = venv / "bin" / "python"
    py.write_text(LEFT_MESSAGE.format(py=VENV / "bin" / "python"))
    py.chmod(0o755)
    jid = submit(cluster, tmp_path, "left.h5", "--ntasks=2", "--time=10", VENV=venv)
    info = wait_end(cluster, tmp_path, jid, timeout=240)
    text = job_log(tmp_path, jid)
    assert info["JobState"] == "COMPLETED" and info["ExitCode"] == "0:0", text
    assert "the study is complete" in text and "unmatched message" not in text, text
    assert_same_store(reference, tmp_path / "left.h5")


def test_scripts_parse():
    for script in (SLURM_SCRIPT, PBS_SCRIPT):
        r = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True)
        assert r.returncode == 0, (script, r.stderr)


FAKE_QSTAT = """#!/bin/bash
echo "Job Id: $2"
echo "    Resource_List.walltime = $FAKE_WALLTIME"
echo "    resources_used.walltime = 00:00:01"
"""
FAKE_QSUB = """#!/bin/bash
printf '%s\\n' "$@" > "$FAKE_QSUB_RECORD"
echo 2.fakepbs
"""


def _pbs_env(d: Path, jobid: str, **extra) -> dict:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("SLURM_", "PBS_", "PMI_", "PMIX_", "OMPI_"))}
    env.update(PATH=f"{d / 'bin'}:{env['PATH']}", PBS_JOBID=jobid, PBS_O_WORKDIR=str(d),
               PBS_NODEFILE=str(d / "nodefile"), PBS_ENVIRONMENT="PBS_BATCH",
               PBS_JOBNAME="pyflow", FAKE_QSUB_RECORD=str(d / "qsub.args"))
    env.update({k: str(v) for k, v in extra.items()})
    return env


@pytest.mark.mpi
@pytest.mark.slow
def test_pbs_script_stops_resubmits_and_resumes(chain_reference, tmp_path):
    # the chain's longer study: the 24 tasks of STUDY finished inside the first job's
    # 9 s on an idle machine (seen once in CI), and then nothing is left to stop
    import platform
    d = tmp_path
    (d / "bin").mkdir()
    for name, text in (("qstat", FAKE_QSTAT), ("qsub", FAKE_QSUB)):
        (d / "bin" / name).write_text(text)
        (d / "bin" / name).chmod(0o755)
    (d / "nodefile").write_text(f"{platform.node()}\n" * 2)     # 2 MPI processes
    (d / "study.toml").write_text(CHAIN_STUDY)
    ref, pace = chain_reference
    window = max(9, math.ceil(4 * pace))          # about 4 tasks a rank of the 12
    job1 = dict(VENV=VENV, CONFIG="study.toml", OUT="pbs.h5", RESUBMIT=1, LOG_EVERY=0,
                STOP_MARGIN=12, FAKE_WALLTIME=f"00:{(window + 13) // 60:02d}:"
                f"{(window + 13) % 60:02d}", SCRIPT=PBS_SCRIPT)
    r = subprocess.run(["bash", str(PBS_SCRIPT)], cwd="/", env=_pbs_env(d, "1.fakepbs", **job1),
                       capture_output=True, text=True, timeout=300 + 10 * window)
    assert r.returncode == 0, r.stderr
    assert f"stopping the run in {window} s" in r.stderr, r.stderr   # walltime - 1 - 12
    assert "= 24 tasks on 2 rank(s)" in r.stderr, r.stderr      # NRANKS from the nodefile
    assert "stopped by SIGTERM" in r.stderr and "queued job 2.fakepbs" in r.stderr, r.stderr
    args = (d / "qsub.args").read_text().splitlines()
    assert args[:2] == ["-W", "depend=afterany:1.fakepbs"] and args[-1] == str(PBS_SCRIPT)
    assert args[2] == "-v"
    passed = dict(kv.split("=", 1) for kv in args[3].split(","))
    assert passed["OUT"] == "pbs.h5" and passed["PYFLOW_CHAIN_INDEX"] == "2"
    assert passed["NRANKS"] == "2" and passed["RESUBMIT"] == "1"
    with store.open(d / "pbs.h5") as ens:
        stopped_at = len(ens)
    assert 1 <= stopped_at < N_TASKS
    (d / "qsub.args").unlink()
    # the successor, as PBS would start it: the -v variables, a Torque-style PBS_WALLTIME
    r = subprocess.run(["bash", str(PBS_SCRIPT)], cwd="/",
                       env=_pbs_env(d, "2.fakepbs", PBS_WALLTIME=900, **passed),
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"{stopped_at} already finished" in r.stderr and "the study is complete" in r.stderr
    assert not (d / "qsub.args").exists()                         # no resubmission
    assert_same_store(ref, d / "pbs.h5")
