"""A fault storm: ``python -m pyflow.studies.fault_storm [--rounds 50] [--seed 1]
[--dir DIR]`` (docs/benchmarks.md, "Faults").

Each round runs a small two-rank study into a fresh store and injects one fault drawn
at random, at a random moment: a SIGKILL to the whole job, a SIGKILL to one rank, one
or two SIGTERMs, a SIGSTOP of a rank for a while, flipped bytes in or a cut of a task
file or checkpoint segment of the killed run, or a full disk (a tmpfs of a random size;
needs root).  Then it reruns the same command until the study completes (at most 4
times) and compares the
store with an uninterrupted one, array by array, after `check --set-aside` and a
rerun when check finds a damaged file or the run says so (exit 4; a resume verifies the task files' attributes,
not their arrays: flipped bytes there are found by check, as a user would run it).  Prints a line per round and the count
of rounds that ended with a store equal to the uninterrupted one.
"""
from __future__ import annotations

import argparse
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .. import store

__all__ = ["CONFIG", "FAULTS", "main"]

CONFIG = """[model]
N = 80
phi = 1.2
sigma_obs = 3.0
f_ext = [3e-3, 1e-2]
[run]
realizations = 3
t_max = 20000.0
seed = 5
energy_every = 10.0
snapshot_every = 5000.0
checkpoint_every = 1000.0
[arrest]
window = 500.0
"""

#: the store's name in each round (unique: the rank lookup matches it in command lines)
STORE = "storm.h5"

FAULTS = ("kill_job", "kill_rank", "term", "term_twice", "stop_rank", "flip_task",
          "cut_task", "flip_checkpoint", "full_disk")


def _mpirun() -> str:
    return str(Path(sys.executable).with_name("mpirun"))


def _start(d: Path, out: str):
    return subprocess.Popen([_mpirun(), "-n", "2", sys.executable, "-m", "pyflow.ensemble",
                             "c.toml", "-o", out], cwd=d, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _run(d: Path, out: str) -> subprocess.CompletedProcess:
    return subprocess.run([_mpirun(), "-n", "2", sys.executable, "-m", "pyflow.ensemble",
                           "c.toml", "-o", out], cwd=d, capture_output=True, text=True,
                          timeout=900)


def _arrays(path) -> dict:
    out = {}
    with store.open(path) as ens:
        for rec in ens:
            out.update({f"{rec.task_id}/{k}": v for k, v in rec.arrays().items()})
            out[f"{rec.task_id}@status"] = rec.status
    return out


def _same(a: dict, b: dict) -> bool:
    if sorted(a) != sorted(b):
        return False
    for k, v in a.items():
        w = b[k]
        if isinstance(v, np.ndarray):
            if v.dtype != w.dtype or not np.array_equal(v, w, equal_nan=True):
                return False
        elif v != w:
            return False
    return True


def _rank_pid(rank: int, out: str) -> int | None:
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            env = (p / "environ").read_bytes().split(b"\0")
            cmd = (p / "cmdline").read_bytes()
        except OSError:
            continue
        if f"\0{out}\0".encode() in cmd and f"PMI_RANK={rank}".encode() in env:
            return int(p.name)
    return None


def _damage(parts: Path, pattern: str, rng: random.Random, cut: bool) -> str:
    files = sorted(parts.glob(pattern))
    if not files:
        return "nothing to damage"
    f = rng.choice(files)
    size = f.stat().st_size
    if cut:
        os.truncate(f, rng.randrange(1, size))
        return f"cut {f.name}"
    with open(f, "r+b") as fh:
        at = rng.randrange(size // 4, size)
        fh.seek(at)
        b = fh.read(1)
        fh.seek(at)
        fh.write(bytes([b[0] ^ 0xFF]))
    return f"flipped byte {at} of {f.name}"


def _umount(m: Path) -> None:
    """Unmount, waiting for the ranks of an aborted run to let go of it."""
    for _ in range(50):
        if subprocess.run(["umount", str(m)], capture_output=True).returncode == 0:
            return
        time.sleep(0.2)
    subprocess.run(["umount", "-l", str(m)], check=True)


def _round(d: Path, fault: str, rng: random.Random) -> str:
    """Inject one fault into a run of the study in d (store s.h5); returns what was done."""
    out = STORE
    if fault == "full_disk":
        m = d / "disk"
        m.mkdir()
        size = rng.randrange(40, 400) * 1024
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(m)],
                       check=True)
        try:
            shutil.copy(d / "c.toml", m / "c.toml")
            r = _run(m, out)
            first = r.returncode
            shutil.copy(m / out, d / out) if (m / out).exists() else None
            if (m / f"{out}.parts").exists():
                shutil.copytree(m / f"{out}.parts", d / f"{out}.parts")
        finally:
            _umount(m)
        return f"tmpfs of {size // 1024} kB: exit {first}"
    p = _start(d, out)
    time.sleep(rng.uniform(0.5, 4.0))
    what = fault
    if fault in ("kill_job", "flip_task", "cut_task", "flip_checkpoint"):
        os.killpg(p.pid, signal.SIGKILL)
    elif fault == "kill_rank":
        pid = _rank_pid(rng.choice((0, 1)), out)
        if pid:
            os.kill(pid, signal.SIGKILL)
    elif fault in ("term", "term_twice"):
        os.killpg(p.pid, signal.SIGTERM)
        if fault == "term_twice":
            time.sleep(rng.uniform(0.0, 0.2))
            os.killpg(p.pid, signal.SIGTERM)
    elif fault == "stop_rank":
        pid = _rank_pid(1, out)
        if pid:
            os.kill(pid, signal.SIGSTOP)
            time.sleep(rng.uniform(0.5, 3.0))
            os.kill(pid, signal.SIGCONT)
    try:
        p.communicate(timeout=300)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        what += " (hung: killed after 300 s)"
    parts = d / f"{out}.parts"
    if fault == "flip_task":
        what += ", " + _damage(parts, "task_*.h5", rng, cut=False)
    elif fault == "cut_task":
        what += ", " + _damage(parts, "task_*.h5", rng, cut=True)
    elif fault == "flip_checkpoint":
        what += ", " + _damage(parts, "ckpt_*.h5", rng, cut=False)
    return what


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyflow.studies.fault_storm",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--dir", help="where the stores go (default: a temporary folder)")
    a = ap.parse_args(argv)
    rng = random.Random(a.seed)
    base = Path(a.dir) if a.dir else Path(tempfile.mkdtemp(prefix="pyflow-storm-"))
    base.mkdir(parents=True, exist_ok=True)
    ref_dir = base / "reference"
    ref_dir.mkdir(exist_ok=True)
    (ref_dir / "c.toml").write_text(CONFIG)
    r = _run(ref_dir, STORE)
    if r.returncode != 0:
        print(r.stderr, file=sys.stderr)
        return 1
    ref = _arrays(ref_dir / STORE)
    equal = 0
    for i in range(a.rounds):
        d = base / f"round{i:03d}"
        d.mkdir()
        (d / "c.toml").write_text(CONFIG)
        fault = rng.choice(FAULTS)
        what = _round(d, fault, rng)
        runs = 0
        while runs < 4:
            runs += 1
            r = _run(d, STORE)
            if r.returncode not in (0, 4):   # 4: a damaged file found: check says which
                continue
            # a finished store is checked whole, as a user would before trusting it;
            # what is damaged is set aside and the same command computes it again
            c = subprocess.run([sys.executable, "-m", "pyflow.ensemble", "check", STORE,
                                "--set-aside"], cwd=d, capture_output=True, text=True)
            if c.returncode == 0 and r.returncode == 0:
                break
            if c.returncode != 0:
                what += "; check set aside a damaged file"
        try:
            ok = r.returncode == 0 and _same(ref, _arrays(d / STORE))
        except store.StoreError as exc:
            ok, what = False, what + f"; unreadable: {exc}"
        equal += ok
        print(f"round {i + 1:3d}: {what}; {runs} rerun(s), exit {r.returncode}: "
              f"{'equal' if ok else 'DIFFERENT'}", flush=True)
        if ok:
            shutil.rmtree(d)
    print(f"{equal} of {a.rounds} rounds ended with a store equal to the uninterrupted one")
    return 0 if equal == a.rounds else 1


if __name__ == "__main__":
    sys.exit(main())
