"""The store's costs at the size of a real study: ``python -m pyflow.bench --store DIR``.

Writes a synthetic store of runs/yield_drag_full.toml (4,900 tasks to t_max = 1e5,
energy_every = 10: 10,001 samples of 11 traces each) with all but `todo` tasks
finished, through the store's own writer, then measures: the size of the index and
of the whole store, the merge time, and a real resume (``python -m pyflow.ensemble``
on it): the time from its start until it computes (the line that reports the tasks
already finished is printed just before the first task starts), its wall time and its
peak memory (rank 0 is the only rank).
"""
from __future__ import annotations

import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .. import store
from ..ensemble.config import load_config
from ..ensemble.provenance import canonical

__all__ = ["synthetic_store", "store_costs"]


def _result(task, n_samples: int, rng) -> dict:
    n = task.params.N
    traces = {k: rng.random(n_samples) for k in store.TRACE_NAMES}
    traces["t"] = np.arange(n_samples) * 10.0
    traces["contacts"] = rng.integers(0, 3000, n_samples)
    return {"status": "flowing", "error": "", "arrest_time": np.nan, "detect_time": np.nan,
            "t_end": float(traces["t"][-1]), "steps": 10 * (n_samples - 1), "n_builds": 1,
            "wall_seconds": 1.0, "traces": traces,
            "snapshots": {"t": np.zeros(0), "positions": np.zeros((0, n, 2)),
                          "image": np.zeros((0, n), np.int32),
                          "image_y": np.zeros((0, n), np.int32)},
            "final": {"positions": rng.random((n, 2)), "image": np.zeros(n, np.int32),
                      "image_y": np.zeros(n, np.int32), "diameters": np.ones(n),
                      "box": np.array([90.0, 30.0])}}


def synthetic_store(config: Path, out: Path, todo: int = 2) -> dict:
    """Write the store; returns the seconds spent writing tasks and merging."""
    cfg = load_config(str(config))
    tasks = cfg.tasks()
    n_samples = int(round(cfg.t_max / cfg.energy_every)) + 1
    store.remove(out)
    store.create(out, cfg.text, {"config_canonical": canonical(cfg), "finished": ""})
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for t in tasks[:len(tasks) - todo]:
        store.write_task(out, t, _result(t, n_samples, rng))
    t1 = time.perf_counter()
    store.merge(out)
    t2 = time.perf_counter()
    return {"tasks": len(tasks) - todo, "samples": n_samples, "write_s": t1 - t0,
            "merge_s": t2 - t1}


def _du(path: Path) -> int:
    return path.stat().st_size + sum(f.stat().st_size for f in store.parts_dir(path).glob("*"))


def store_costs(workdir: Path, config: Path | None = None, todo: int = 2) -> dict:
    config = config or Path(__file__).resolve().parents[2] / "runs" / "yield_drag_full.toml"
    out = Path(workdir) / "synthetic.h5"
    row = synthetic_store(config, out, todo)
    row["index_MB"] = out.stat().st_size / 1e6
    row["store_GB"] = _du(out) / 1e9
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "pyflow.ensemble", str(config), "-o", str(out),
                          "--log-every", "600"], stderr=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True)
    for line in p.stderr:
        if "already finished" in line:
            row["resume_computes_after_s"] = time.perf_counter() - t0
            break
    p.stdout.read()
    p.wait()
    row["resume_wall_s"] = time.perf_counter() - t0
    row["resume_exit"] = p.returncode
    row["resume_peak_MB"] = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    t0 = time.perf_counter()
    store.merge(out, {"finished": "again"})        # a merge with nothing new to link
    row["remerge_s"] = time.perf_counter() - t0
    store.remove(out)
    return row


if __name__ == "__main__":
    print(store_costs(Path(sys.argv[1])))
