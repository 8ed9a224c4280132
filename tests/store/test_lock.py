"""One writer per store and no silent singletons: pyflow.store.lock and
pyflow.ensemble.launch, alone and through `python -m pyflow.ensemble`."""
import os
import platform
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pyflow import store
from pyflow.ensemble import launch
from pyflow.store import lock as store_lock

from ensemble_runs import LONG  # 6 tasks of 2e5 steps: long enough to be caught in flight

CLEAN_ENV = {k: v for k, v in os.environ.items()
             if not k.startswith(("SLURM_", "PMI_", "PMIX_", "OMPI_", "MV2_", "PBS_"))}


def cli(args, cwd, **env):
    return subprocess.run([sys.executable, "-m", "pyflow.ensemble", *args], cwd=cwd,
                          env={**CLEAN_ENV, **env}, capture_output=True, text=True,
                          timeout=300)


def tree_bytes(d: Path) -> dict:
    """Every file under d with its bytes (the store, its parts, the lock file)."""
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


# ---- launch.check_world with each launcher's environment -------------------------------

# (environment, COMM_WORLD size, the variable the refusal must name or None if allowed)
CASES = [
    ({}, 1, None),                                                    # plain python
    # inside sbatch, outside srun: the batch shell is one process (measured variables)
    ({"SLURM_JOB_ID": "7", "SLURM_NTASKS": "2", "SLURM_NPROCS": "2", "SLURM_PROCID": "0",
      "SLURM_TASKS_PER_NODE": "2"}, 1, None),
    # srun -n 2 without --mpi=pmi2 (measured: each rank has a world of 1)
    ({"SLURM_JOB_ID": "7", "SLURM_STEP_ID": "0", "SLURM_STEP_NUM_TASKS": "2",
      "SLURM_NTASKS": "2", "SLURM_PROCID": "1"}, 1, "SLURM_STEP_NUM_TASKS=2"),
    ({"SLURM_STEP_ID": "0", "SLURM_STEP_NUM_TASKS": "1", "SLURM_NTASKS": "1"}, 1, None),
    # srun -n 2 --mpi=pmi2 (measured): fine with a world of 2, refused with 1
    ({"SLURM_STEP_ID": "0", "SLURM_STEP_NUM_TASKS": "2", "PMI_SIZE": "2", "PMI_RANK": "0",
      "PMI_FD": "11", "PMI_JOBID": "1.0"}, 2, None),
    ({"SLURM_STEP_ID": "0", "SLURM_STEP_NUM_TASKS": "2", "PMI_SIZE": "2", "PMI_RANK": "0",
      "PMI_FD": "11"}, 1, "PMI_SIZE=2"),
    # mpirun -n 2 inside sbatch: hydra's proxy is a one-task step, PMI_SIZE is the truth
    ({"SLURM_STEP_ID": "0", "SLURM_STEP_NUM_TASKS": "1", "SLURM_NTASKS": "1",
      "PMI_SIZE": "2", "PMI_RANK": "1", "PMI_FD": "6"}, 2, None),
    ({"SLURM_STEP_ID": "0", "SLURM_STEP_NUM_TASKS": "1", "PMI_SIZE": "2", "PMI_RANK": "1"},
     1, "PMI_SIZE=2"),
    ({"PMI_SIZE": "1", "PMI_RANK": "0"}, 1, None),                    # mpiexec -n 1
    ({"OMPI_COMM_WORLD_SIZE": "4", "OMPI_COMM_WORLD_RANK": "3", "PMIX_RANK": "3"}, 1,
     "OMPI_COMM_WORLD_SIZE=4"),                                       # Open MPI's mpirun
    ({"OMPI_COMM_WORLD_SIZE": "4", "OMPI_COMM_WORLD_RANK": "0"}, 4, None),
    ({"MV2_COMM_WORLD_SIZE": "8", "MV2_COMM_WORLD_RANK": "0"}, 1, "MV2_COMM_WORLD_SIZE=8"),
    ({"PMIX_RANK": "2", "PMIX_NAMESPACE": "prterun-x-1"}, 1, "PMIX_RANK=2"),  # PMIx only
    ({"PMIX_RANK": "0", "PMIX_NAMESPACE": "prterun-x-1"}, 1, None),   # rank 0 cannot tell
    # PBS: the job script is one process whatever the allocation (Torque variables)
    ({"PBS_JOBID": "9.server", "PBS_NP": "64", "PBS_NUM_PPN": "64", "PBS_VNODENUM": "0",
      "PBS_TASKNUM": "1", "PBS_NODEFILE": "/var/spool/pbs/aux/9"}, 1, None),
    ({"PBS_JOBID": "9.server", "PBS_NP": "64", "PBS_VNODENUM": "5"}, 1, "PBS_VNODENUM=5"),
    ({"PMI_SIZE": "", "SLURM_STEP_NUM_TASKS": "x", "SLURM_STEP_ID": "0"}, 1, None),
]


@pytest.mark.parametrize("env,size,named", CASES)
def test_check_world_with_each_launcher(env, size, named):
    err = launch.check_world(size, env)
    if named is None:
        assert err is None, err
    else:
        assert err is not None and named in err and "world of 1 rank" in err, err
        assert "Fix:" in err


@pytest.mark.mpi
def test_refusal_says_what_to_do_for_srun():
    err = launch.check_world(1, {"SLURM_STEP_ID": "0", "SLURM_STEP_NUM_TASKS": "2"})
    assert "srun --mpi=pmi2" in err and "pip install --no-binary mpi4py" in err


@pytest.mark.mpi
@pytest.mark.parametrize("env", [{"PMI_SIZE": "2"},
                                 {"SLURM_STEP_ID": "0", "SLURM_STEP_NUM_TASKS": "2"}])
def test_driver_refuses_a_singleton_before_touching_any_file(tmp_path, env):
    (tmp_path / "long.toml").write_text(LONG)
    before = tree_bytes(tmp_path)
    r = cli(["long.toml", "-o", "out.h5"], tmp_path, **env)     # no mpirun
    assert r.returncode == 2, r.stderr
    assert "world of 1 rank" in r.stderr and list(env)[-1] in r.stderr, r.stderr
    assert tree_bytes(tmp_path) == before                     # not even a lock file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.toml"]


# ---- the lock itself --------------------------------------------------------------------

HOLDER = """
import sys, time
from pyflow.store import lock
held = lock.acquire(sys.argv[1])
print("held", flush=True)
time.sleep(600)
"""


def _holder(out):
    p = subprocess.Popen([sys.executable, "-c", HOLDER, str(out)], stdout=subprocess.PIPE,
                         text=True, env=CLEAN_ENV)
    assert p.stdout.readline().strip() == "held"
    return p


def test_lock_names_the_holder_and_a_killed_holder_is_taken_over(tmp_path):
    out = tmp_path / "x.h5"
    p = _holder(out)
    try:
        with pytest.raises(store_lock.StoreLocked) as exc:
            store_lock.acquire(out)
        msg = str(exc.value)
        assert f"host {platform.node()}, pid {p.pid}, started " in msg, msg
        assert "running on this host" in msg and "--force does not override" in msg
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
    assert store_lock.read_holder(store_lock.lock_path(out))["pid"] == p.pid   # stale text
    with store_lock.acquire(out) as held:                  # the kernel dropped the lock
        assert store_lock.read_holder(held.path)["pid"] == os.getpid()
        q = subprocess.run([sys.executable, "-c", HOLDER, str(out)], capture_output=True,
                           text=True, env=CLEAN_ENV, timeout=60)
        assert q.returncode != 0 and f"pid {os.getpid()}" in q.stderr, q.stderr
    p2 = _holder(out)                                     # released: others may take it
    p2.kill()
    p2.wait(timeout=30)


def test_second_acquire_in_one_process_is_refused_and_keeps_the_first(tmp_path):
    out = tmp_path / "y.h5"
    first = store_lock.acquire(out)
    try:
        with pytest.raises(store_lock.StoreLocked, match="already being written by this"):
            store_lock.acquire(out)
        # POSIX drops a process's lock when it closes any descriptor of the file: the
        # refused attempt must not have, so another process is still refused
        q = subprocess.run([sys.executable, "-c", HOLDER, str(out)], capture_output=True,
                           text=True, env=CLEAN_ENV, timeout=60)
        assert q.returncode != 0 and "StoreLocked" in q.stderr, q.stderr
    finally:
        first.release()
    store_lock.acquire(out).release()


def test_a_lock_file_replaced_between_open_and_lock_is_noticed(tmp_path, monkeypatch):
    """Someone replaces the lock file after this run opened it and before it locked it,
    and another run holds the new file: locking the orphaned old file must not let this
    run in (the lock is on what the path names after locking)."""
    out = tmp_path / "z.h5"
    path = store_lock.lock_path(out)
    real_open = store_lock._open
    holders = []

    def open_then_replaced(p):
        fd = real_open(p)
        if not holders:                 # once: the file is replaced and locked by another
            new = p.with_name(p.name + ".new")
            new.write_text("")
            os.replace(new, p)
            holders.append(_holder(out))
        return fd
    monkeypatch.setattr(store_lock, "_open", open_then_replaced)
    try:
        with pytest.raises(store_lock.StoreLocked) as exc:
            store_lock.acquire(out)
        assert f"pid {holders[0].pid}" in str(exc.value)
    finally:
        for h in holders:
            h.kill()
            h.wait(timeout=30)
    assert path.exists()


def test_lock_file_that_cannot_be_created_is_a_clear_error(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(store_lock.LockUnavailable, match="cannot create the lock file"):
        store_lock.acquire(tmp_path / "file" / "out.h5")


def test_holder_on_another_host_and_host_local_mounts():
    rec = {"host": "node042", "pid": 4242, "started": "2026-01-01T00:00:00+00:00",
           "user": "u", "job": "SLURM job 77"}
    text = store_lock.describe_holder(rec)
    assert text.startswith("host node042, pid 4242, started 2026-01-01T00:00:00+00:00, "
                           "SLURM job 77") and "another host" in text
    mounts = ("sv:/scratch /scratch nfs4 rw,relatime,vers=4.2,local_lock=none 0 0\n"
              "sv:/fast /fast nfs rw,vers=3,nolock 0 0\n"
              "mds@tcp:/lus /lus lustre rw,localflock 0 0\n"
              "mds@tcp:/lus2 /lus2 lustre rw,flock 0 0\n")
    assert store_lock.mount_warning("/scratch/a/OUT.h5.lock", mounts) is None
    assert "host-local locks" in store_lock.mount_warning("/fast/OUT.h5.lock", mounts)
    assert "host-local locks" in store_lock.mount_warning("/lus/x/OUT.h5.lock", mounts)
    assert store_lock.mount_warning("/lus2/x/OUT.h5.lock", mounts) is None


# ---- through the driver: refused and nothing changed; a SIGKILLed run's lock -------------

def _running_store(d: Path, out: str):
    p = subprocess.Popen([sys.executable, "-m", "pyflow.ensemble", "long.toml", "-o", out],
                         cwd=d, env=CLEAN_ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    t0 = time.time()
    while time.time() - t0 < 120:
        try:
            with store.open(d / out) as ens:
                if len(ens) >= 1 and ens.checkpoints:
                    return p
        except (OSError, store.StoreError):
            pass
        time.sleep(0.05)
    p.kill()
    raise AssertionError("the run wrote no task and checkpoint")


@pytest.mark.slow
def test_second_run_is_refused_even_with_force_and_changes_nothing(tmp_path):
    d = tmp_path
    (d / "long.toml").write_text(LONG)
    a = _running_store(d, "s.h5")
    try:
        a.send_signal(signal.SIGSTOP)          # frozen with the lock: the files hold still
        time.sleep(0.2)
        before = tree_bytes(d)
        assert any(k.startswith("s.h5.parts") for k in before)   # a store in flight
        for extra in ([], ["--force"]):
            r = cli(["long.toml", "-o", "s.h5", *extra], d)
            assert r.returncode == 2, r.stderr
            assert "is being written by another run" in r.stderr, r.stderr
            assert f"host {platform.node()}, pid {a.pid}, started " in r.stderr, r.stderr
            assert tree_bytes(d) == before, f"the refused run {extra} changed files"
    finally:
        a.send_signal(signal.SIGKILL)           # a killed job: its lock dies with it
        a.wait(timeout=30)
    with store.open(d / "s.h5") as ens:
        finished = len(ens)
    r = cli(["long.toml", "-o", "s.h5"], d)      # takes the lock over and resumes
    assert r.returncode == 0, r.stderr
    assert f"{finished} already finished" in r.stderr, r.stderr
    with store.open(d / "s.h5") as ens:
        assert len(ens) == 6 and not ens.checkpoints
