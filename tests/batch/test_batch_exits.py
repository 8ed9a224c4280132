"""Every way out of the batch scripts says whether the study is complete and what the
user does next: driven here outside a batch system, with the launcher (srun, mpiexec)
replaced by a stand-in that exits as a launcher would when a SIGTERM arrives before
the ranks start Python (143), or when the disk is full (4).  The scripts under a real
SLURM: tests/batch/test_slurm.py."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ensemble_runs import TINY, run_cli

# end-to-end runs: `pytest -m "not slow"` leaves this file out
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
VENV = Path(sys.executable).parents[1]


def _script(tmp_path, which, rc, out="s.h5"):
    fake = tmp_path / "bin"
    fake.mkdir(exist_ok=True)
    for name in ("srun", "mpiexec"):
        (fake / name).write_text(f"#!/bin/sh\nexit {rc}\n")
        (fake / name).chmod(0o755)
    (tmp_path / "c.toml").write_text(TINY)
    env = {**os.environ, "PATH": f"{fake}:{os.environ['PATH']}", "VENV": str(VENV),
           "CONFIG": "c.toml", "OUT": out, "MPIEXEC": str(fake / "mpiexec")}
    for k in list(env):
        if k.startswith(("SLURM_", "PBS_")):
            del env[k]
    return subprocess.run(["bash", str(ROOT / "runs" / which)], capture_output=True,
                          text=True, cwd=tmp_path, env=env, timeout=120)


@pytest.mark.mpi
@pytest.mark.parametrize("which", ["slurm_ensemble.sh", "pbs_ensemble.sh"])
def test_a_term_before_python_started_says_what_to_do(tmp_path, which):
    r = _script(tmp_path, which, 143)
    assert r.returncode == 143, r.stderr
    assert "the run exited with 143; 0 of 0 tasks finished" in r.stderr
    assert "the study is not complete: the run stopped before it had made s.h5" in r.stderr
    assert "nothing was lost: submit this script again" in r.stderr


@pytest.mark.mpi
@pytest.mark.parametrize("which", ["slurm_ensemble.sh", "pbs_ensemble.sh"])
def test_an_unfinished_store_and_a_full_disk_say_what_to_do(tmp_path, which):
    (tmp_path / "c.toml").write_text(TINY)
    r = run_cli(["c.toml", "-o", "s.h5"], np_=1, cwd=tmp_path)
    assert r.returncode == 0
    # a store with some tasks: drop two finished tasks so that the study is unfinished
    for f in sorted((tmp_path / "s.h5.parts").glob("task_*.h5"))[:2]:
        f.unlink()
    subprocess.run([sys.executable, "-c", "from pyflow import store; "
                    "store.merge('s.h5', rewrite=True)"], cwd=tmp_path, check=True)
    r = _script(tmp_path, which, 143)
    assert r.returncode == 143
    assert "the study is not complete (4 of 6 tasks): submit this script again to " \
           "resume (RESUBMIT=1 chains the jobs)" in r.stderr, r.stderr
    r = _script(tmp_path, which, 4)
    assert r.returncode == 4
    assert "the store's file system is full (see the error above); free space, then " \
           "submit this script again to resume" in r.stderr, r.stderr
