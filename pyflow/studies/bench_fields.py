"""The cost of the averaged fields (pyflow.analysis.fields): the fields of S
snapshots of one run at N disks, on one core.

    python -m pyflow.studies.bench_fields [--N 900] [--snapshots 1000] [--spacing 1.0]
    python -m pyflow.studies.bench_fields --movie DIR [--N 900] [--snapshots 1000]

The snapshots are made first (the paper's case at f_ext = 1e-2, flowing, one every
10 t0 after 2,000 t0), then run_sums and combine are timed by the process's CPU
time (the issue's target: 1,000 snapshots at N = 900 in at most 10 s).  --movie
runs one such task through the ensemble driver into DIR/movie.h5 (one snapshot
every 10 t0) and times the movie of each colouring, wall clock, ffmpeg included
(target: 1,000 frames of N = 900 in under a minute)."""
from __future__ import annotations

from .. import _threads  # noqa: F401  (before numpy: one core)

import argparse
import sys
import time

import numpy as np

from ..analysis import fields as fl
from ..engine.geometry import Geometry
from ..engine.params import Params
from ..engine.simulation import Simulation
from ..store.reader import Snapshots

__all__ = ["make_snapshots", "time_fields", "time_movies", "main"]


def make_snapshots(N: int, count: int, every: float = 10.0, seed: int = 1):
    """(Snapshots, diameters, Params, Geometry) of one flowing run."""
    p = Params(N=N, f_ext=1e-2)
    sim = Simulation(p, seed=seed)
    sim.run(int(round(2000.0 / p.dt)))
    steps = int(round(every / p.dt))
    pos, img, t = [], [], []
    for _ in range(count):
        sim.run(steps)
        w, im = sim.wrapped_with_images()
        pos.append(w)
        img.append(im[:, 0])
        t.append(sim.time)
    snaps = Snapshots(np.array(t), np.array(pos), np.array(img), np.zeros((count, N), int))
    return snaps, sim.diameters, p, Geometry.of(p, sim.box)


def time_fields(snaps, d, p, geo, spacing: float = 1.0, r_cut: float = 1.35) -> dict:
    grid = fl.Grid.over(geo.box, spacing)
    t0 = time.process_time()
    s = fl.run_sums(snaps, np.arange(len(snaps)), d, geo, p, grid, r_cut, r_cut)
    F = fl.combine([s], grid, geo)
    cpu = time.process_time() - t0
    return {"N": p.N, "snapshots": len(snaps), "boxes": grid.size, "cpu_s": cpu,
            "ms_per_snapshot": 1e3 * cpu / len(snaps),
            "mean_vx": float(np.nanmean(F.velocity[..., 0]))}


_MOVIE_CONFIG = """
[model]
N = {N}
f_ext = 1e-2
[run]
realizations = 1
t_max = {t_max}
seed = 3
energy_every = 10.0
snapshot_every = 10.0
checkpoint_every = {t_max}
"""


def time_movies(directory, N: int, snapshots: int) -> list[dict]:
    """Wall time of the movie of one task of `snapshots` snapshots, per colouring."""
    import subprocess
    from pathlib import Path

    from ..plot.movie import COLORS, movie
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    (d / "movie.toml").write_text(_MOVIE_CONFIG.format(N=N, t_max=10.0 * snapshots))
    if not (d / "movie.h5").exists():
        subprocess.run([sys.executable, "-m", "pyflow.ensemble", "movie.toml", "-o",
                        "movie.h5"], cwd=d, check=True, capture_output=True)
    out = []
    for c in COLORS:
        t0 = time.perf_counter()
        r = movie(d / "movie.h5", "c0000_r0000", d / "movie.mp4", color=c, progress=False)
        out.append({"color": c, "frames": r["frames"], "seconds": time.perf_counter() - t0,
                    "encoder": r["encoder"]})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyflow.studies.bench_fields",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--N", type=int, default=900)
    ap.add_argument("--snapshots", type=int, default=1000)
    ap.add_argument("--spacing", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--movie", metavar="DIR", help="time the movies instead (a store in DIR)")
    a = ap.parse_args(argv)
    if a.N < 16 or a.snapshots < 2 or a.repeats < 1:
        ap.error("--N >= 16, --snapshots >= 2 and --repeats >= 1")
    if a.movie:
        for r in time_movies(a.movie, a.N, a.snapshots):
            print(f"movie, N = {a.N}, colour {r['color']}: {r['frames']} frames in "
                  f"{r['seconds']:.1f} s wall ({r['encoder']})", flush=True)
        return 0
    snaps, d, p, geo = make_snapshots(a.N, a.snapshots)
    for _ in range(a.repeats):
        r = time_fields(snaps, d, p, geo, a.spacing)
        print(f"N = {r['N']}, {r['snapshots']} snapshots, {r['boxes']} boxes: "
              f"{r['cpu_s']:.2f} s CPU ({r['ms_per_snapshot']:.2f} ms a snapshot), "
              f"<v_x> = {r['mean_vx']:.4g}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
