"""Stores made by the real command line, shared by the end-to-end tests: the small
configs (TINY: seconds; LONG: long enough to be interrupted in flight), the command
under mpirun or alone, and the comparisons of two stores bit for bit."""
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pyflow import store
from pyflow.studies.fault_storm import CONFIG as FAULT_STORM_CONFIG

BIN = Path(sys.executable).parent
MPIRUN = str(BIN / "mpirun")

TINY = """
[model]
N = 80
phi = 1.2
sigma_obs = 3.0
f_ext = [1e-4, 1e-2]
[run]
realizations = 3
t_max = 400.0
seed = 11
energy_every = 5.0
snapshot_times = [0.0, 100.0, 400.0]
checkpoint_every = 100.0
[arrest]
window = 50.0
"""

# long enough to be interrupted in flight: 6 tasks of 2e5 steps each (the fault storm's
# study, one definition)
LONG = FAULT_STORM_CONFIG


def run_cli(args, np_=None, cwd=None, **kw):
    cmd = [sys.executable, "-m", "pyflow.ensemble", *args]
    if np_ is not None:
        cmd = [MPIRUN, "-n", str(np_), *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=600, **kw)


def task_arrays(path):
    """{task/path: array} for every dataset, and the attrs except wall-clock time."""
    out = {}
    with store.open(path) as ens:
        for rec in ens:
            name = rec.task_id
            out.update({f"{name}/{k}": v for k, v in rec.arrays().items()})
            for k in ("status", "error", "arrest_time", "detect_time", "t_end", "steps",
                      "n_builds", "cell", "realization", "task_index", "seed_entropy",
                      "seed_spawn_key"):
                out[f"{name}@{k}"] = getattr(rec, k)
            out[f"{name}@params"] = rec.params.identity()
    return out


def copy_store(src, dst):
    """A store is its index and its parts folder."""
    shutil.copyfile(src, dst)
    shutil.copytree(store.parts_dir(src), store.parts_dir(dst))


def store_bytes(path):
    """{relative name: bytes} of every file of a store (index and parts)."""
    files = [path] + sorted(store.parts_dir(path).glob("*"))
    return {f.name.replace(path.name, "OUT"): f.read_bytes() for f in files}


def assert_same(a, b):
    assert sorted(a) == sorted(b)
    for k in a:
        va, vb = a[k], b[k]
        if isinstance(va, np.ndarray):
            assert va.dtype == vb.dtype and np.array_equal(va, vb, equal_nan=True), k
        else:
            assert (va == vb) or (va != va and vb != vb), k


@pytest.fixture(scope="module")
def long_reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("long")
    (d / "long.toml").write_text(LONG)
    r = run_cli(["long.toml", "-o", "ref.h5"], np_=2, cwd=d)
    assert r.returncode == 0, r.stderr
    return d, task_arrays(d / "ref.h5")


def start_and_wait_for_checkpoint(d, out):
    p = subprocess.Popen([MPIRUN, "-n", "2", sys.executable, "-m", "pyflow.ensemble",
                          "long.toml", "-o", out], cwd=d, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    parts = store.parts_dir(d / out)
    t0 = time.time()
    while time.time() - t0 < 120:
        if parts.exists() and len(list(parts.glob("ckpt_*.h5"))) >= 1 and \
                len(list(parts.glob("task_*.h5"))) >= 1:
            return p
        time.sleep(0.05)
    p.kill()
    raise AssertionError("no checkpoint appeared")
