"""Benchmarks: ``python -m pyflow.bench [--quick] [--memory N] [--ensemble] [--analysis]
[--scenes] [--store DIR] [--friction] [--seed-code CPP]``.

Prints microseconds per step and nanoseconds per particle-step for the paper's case
(N = 900, phi = 1.2, delta = 0.15, f_ext = 1e-3, energy sampled every 100 steps) and
for N = 3600, 14400, 57600 at the same phi, in this one process (one core), and the
peak memory of a run at N = 10^6 (measured in a child process).  Figures go into
docs/benchmarks.md by hand, with the machine they were measured on.
"""
from __future__ import annotations

from .. import _threads  # noqa: F401  (before numpy: one core per process)

import argparse
import json
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .. import _buildinfo
from ..engine.params import Params
from ..engine.simulation import Simulation

__all__ = ["time_steps", "main"]


def time_steps(N: int, steps: int, repeats: int = 3, relax: int = 2000, seed: int = 1,
               sample_every: int = 100, **model) -> dict:
    """Median and best wall-clock time per step of `repeats` runs of `steps` steps,
    after `relax` steps that take the state past the initial transient."""
    p = Params(N=N, **model)
    sim = Simulation(p, seed=seed)
    sim.run(relax)
    times = []
    b0 = sim.n_builds
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim.run(steps, sample_every=sample_every)
        times.append((time.perf_counter() - t0) / steps)
    us = 1e6 * float(np.median(times))
    return {"N": N, "us_per_step": us, "ns_per_particle_step": 1e3 * us / N,
            "best_us_per_step": 1e6 * min(times), "steps": steps, "repeats": repeats,
            "builds_per_1000_steps": 1000 * (sim.n_builds - b0) / (steps * repeats),
            "pairs_per_particle": sim.n_pairs / N}


def _peak_memory_child(N: int, steps: int) -> None:
    p = Params(N=N)
    sim = Simulation(p, seed=1)
    sim.run(steps, sample_every=10)
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"N": N, "peak_rss_MB": rss_mb, "pairs": sim.n_pairs}))


def peak_memory(N: int, steps: int = 20) -> dict:
    """Peak resident memory of a fresh process that builds and runs an N-particle
    simulation (includes the interpreter and numpy, about 40 MB)."""
    out = subprocess.run([sys.executable, "-m", "pyflow.bench", "--_child", str(N),
                          str(steps)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


_EFF_CONFIG = """
[model]
N = 900
phi = 1.2
f_ext = 1e-2
[run]
realizations = {tasks}
t_max = {t_max}
seed = 3
energy_every = 10.0
checkpoint_every = {ckpt}
[arrest]
window = 1000.0
"""


def ensemble_efficiency(tasks: int = 8, t_max: float = 20000.0, ranks: int = 2) -> dict:
    """Wall time of `tasks` equal tasks (same parameters and length, no early arrest:
    f_ext = 1e-2 flows) on 1 and on `ranks` MPI ranks; parallel efficiency
    T_1 / (ranks T_ranks) and the driver's overhead per task on one rank
    ((T_1 - sum of the tasks' own compute time) / tasks)."""
    import tempfile
    from pathlib import Path
    from .. import store
    mpirun = str(Path(sys.executable).parent / "mpirun")
    out, compute = {}, {}
    with tempfile.TemporaryDirectory() as d:
        cfg = Path(d) / "eff.toml"
        cfg.write_text(_EFF_CONFIG.format(tasks=tasks, t_max=t_max, ckpt=t_max / 4))
        for p in (1, ranks):
            h5 = Path(d) / f"eff{p}.h5"
            t0 = time.perf_counter()
            subprocess.run([mpirun, "-n", str(p), sys.executable, "-m", "pyflow.ensemble",
                            str(cfg), "-o", str(h5)], check=True, capture_output=True)
            out[p] = time.perf_counter() - t0
            with store.open(h5) as ens:
                compute[p] = sum(rec.wall_seconds for rec in ens)
                statuses = sorted({rec.status for rec in ens})
    return {"tasks": tasks, "steps_per_task": int(t_max / 0.1), "T1": out[1],
            f"T{ranks}": out[ranks], "efficiency": out[1] / (ranks * out[ranks]),
            # the tasks' own compute time on P ranks against 1: < 1 when the cores
            # slow each other down (shared caches, the host), whatever the driver does
            "hardware_factor": compute[1] / compute[ranks],
            # how well the driver keeps the ranks busy with the work they had
            "scheduling_efficiency": compute[ranks] / (ranks * out[ranks]),
            "task_compute_s": compute[1], "overhead_per_task_s": (out[1] - compute[1]) / tasks,
            "statuses": statuses}


def analysis_speed(sizes=(900, 3600, 14400, 57600), repeats: int = 7) -> list[dict]:
    """Best wall time of D2min and neighbour change on two states of a run (lag 300)
    for each N, and of A-bar over 1000 snapshot pairs at N = 900."""
    from .. import analysis
    rows = []
    for N in sizes:
        sim = Simulation(Params(N=N), seed=1)
        sim.run(4000)
        r0 = sim.positions
        sim.run(3000)
        r1 = sim.positions
        p = sim.params
        c, g = analysis.rdf(r0, sim.box, r_max=3.0, bin_width=0.02, w=p.w,
                            sigma_obs=p.sigma_obs)
        rmin = analysis.first_minimum(c, g)

        def best(fn):
            ts = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                fn()
                ts.append(time.perf_counter() - t0)
            return 1e3 * min(ts)
        rows.append({"N": N, "r_min": rmin,
                     "d2min_ms": best(lambda: analysis.d2min(r0, r1, sim.box, rmin)),
                     "neighbor_change_ms": best(lambda: analysis.neighbor_change(
                         r0, r1, sim.box, rmin, 0.2))})
    sim = Simulation(Params(N=900), seed=2)
    sim.run(4000)
    snaps = []
    for _ in range(1001):
        sim.run(10)
        snaps.append(sim.unwrapped_positions)
    snaps = np.array(snaps)
    t0 = time.perf_counter()
    m, se, A = analysis.mean_anisotropy(snaps, sim.box, lag=1)
    rows.append({"abar_pairs": len(A), "abar_s": time.perf_counter() - t0, "abar": m})
    return rows


def scene_costs(steps: int = 4000, repeats: int = 7) -> list[dict]:
    """Cost per step of each scene and option against the full model, one process,
    the same N = 900 and phi = 1.2, interleaved repeats (best and median)."""
    variants = [
        ("full model: walls + obstacle, Hertz, measured every 100 steps", {}, 100, "euler"),
        ("channel without obstacle (sigma_obs = 0)", {"sigma_obs": 0.0}, 100, "euler"),
        ("bulk box periodic in y, no obstacle", {"walls": False, "sigma_obs": 0.0}, 100,
         "euler"),
        ("harmonic contacts (alpha = 2)", {"alpha": 2.0}, 100, "euler"),
        ("general alpha = 3 (pow path)", {"alpha": 3.0}, 100, "euler"),
        ("no measurements (trajectory only)", {}, 0, "euler"),
        ("measured every 1000 steps", {}, 1000, "euler"),
        ("measured every 10 steps", {}, 10, "euler"),
        ("measured every step", {}, 1, "euler"),
        ("Heun integrator (two force evaluations)", {}, 100, "heun"),
    ]
    sims = []
    for label, over, k, method in variants:
        sim = Simulation(Params(**over), seed=1, method=method)
        sim.run(4000)
        sims.append((label, sim, k))
    times = {label: [] for label, _, _ in sims}
    for _ in range(repeats):
        for label, sim, k in sims:
            t0 = time.perf_counter()
            sim.run(steps, sample_every=k)
            times[label].append(1e6 * (time.perf_counter() - t0) / steps)
    base = float(np.median(times[sims[0][0]]))
    return [{"scene": label, "median_us": float(np.median(times[label])),
             "best_us": float(np.min(times[label])),
             "relative": float(np.median(times[label])) / base} for label, _, _ in sims]


def snapshot_cost(t_max: float = 2000.0) -> list[dict]:
    """Wall time of one ensemble task (TaskRun) with and without snapshots every 10 t0,
    through the store's writer, per unit time."""
    import tempfile
    from pathlib import Path
    from ..ensemble.config import parse_config
    from ..store import create, write_task
    from ..ensemble.task import TaskRun
    rows = []
    for label, snap in (("energy trace only", "snapshot_times = []"),
                        ("snapshots every 10 t0", "snapshot_every = 10.0")):
        cfg = parse_config(f"""
[model]
f_ext = 1e-2
[run]
realizations = 1
t_max = {t_max}
seed = 1
energy_every = 10.0
{snap}
checkpoint_every = {t_max}
""")
        task = cfg.tasks()[0]
        with tempfile.TemporaryDirectory() as d:
            out = Path(d) / "s.h5"
            create(out, cfg.text, {})
            t0 = time.perf_counter()
            run = TaskRun(cfg, task)
            run.run_to_end()
            write_task(out, task, run.result())
            dt = time.perf_counter() - t0
            size = sum(f.stat().st_size for f in Path(d).rglob("*.h5"))
        rows.append({"scene": label, "seconds": dt, "ms_per_t0": 1e3 * dt / t_max,
                     "MB": size / 1e6})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyflow.bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer steps, N = 900 and 3600 only")
    ap.add_argument("--memory", type=int, default=1_000_000,
                    help="N for the peak-memory run (0 skips it; default 10^6)")
    ap.add_argument("--ensemble", action="store_true",
                    help="measure the MPI driver instead: efficiency of 8 equal tasks on 2 "
                         "ranks and the overhead per task")
    ap.add_argument("--analysis", action="store_true",
                    help="measure the analysis instead: D2min, neighbour change, A-bar")
    ap.add_argument("--scenes", action="store_true",
                    help="cost of each scene and option against the full model")
    ap.add_argument("--store", metavar="DIR",
                    help="measure the store instead: a synthetic store of "
                         "runs/yield_drag_full.toml in DIR (about 4.5 GB), its merge and a "
                         "resume (pyflow.studies.bench_store)")
    ap.add_argument("--friction", action="store_true",
                    help="the cost of bubble-bubble friction against the frictionless "
                         "step (pyflow.studies.bench_friction; with --quick N = 900 only)")
    ap.add_argument("--seed-code", metavar="CPP",
                    help="the seed authors' Foam_Dollet_2D.cpp: build it and time its "
                         "step against pyflow's, alternated (pyflow.studies.bench_seed)")
    ap.add_argument("--_child", nargs=2, type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.seed_code:
        from .bench_seed import main as seed_main
        return seed_main(args.seed_code, quick=args.quick)
    if args.friction:
        from .bench_friction import main as friction_main
        return friction_main(quick=args.quick)
    if args._child:
        _peak_memory_child(*args._child)
        return 0
    if args.store:
        from .bench_store import store_costs
        row = store_costs(Path(args.store))
        print(json.dumps(row, indent=1))
        return 0
    for flag, report in (("scenes", _scenes_report), ("analysis", _analysis_report),
                         ("ensemble", _ensemble_report)):
        if getattr(args, flag):
            report()
            return 0
    _steps_report(args.quick, args.memory)
    return 0


def _scenes_report() -> None:
    print("N = 900, phi = 1.2, delta = 0.15, f_ext = 1e-3, dt = 0.1, 7 interleaved "
          "repeats of 4000 steps")
    print(f"{'scene / option':64s} {'median us/step':>15} {'best':>8} {'vs full':>8}")
    for r in scene_costs():
        print(f"{r['scene']:64s} {r['median_us']:>15.2f} {r['best_us']:>8.2f} "
              f"{r['relative']:>8.2f}")
    for r in snapshot_cost():
        print(f"task to t = 2000 at f_ext = 1e-2, {r['scene']:24s}: {r['seconds']:.2f} s "
              f"({r['ms_per_t0']:.3f} ms per t0), file {r['MB']:.2f} MB")


def _analysis_report() -> None:
    rows = analysis_speed()
    print(f"{'N':>7} {'r_min':>6} {'D2min ms':>9} {'neighbour change ms':>20}")
    for r in rows[:-1]:
        print(f"{r['N']:>7} {r['r_min']:>6.3f} {r['d2min_ms']:>9.2f} "
              f"{r['neighbor_change_ms']:>20.2f}")
    r = rows[-1]
    print(f"A-bar over {r['abar_pairs']} snapshot pairs (N = 900): {r['abar_s']:.3f} s "
          f"(A-bar = {r['abar']:.3f})")


def _ensemble_report() -> None:
    r = ensemble_efficiency()
    print(f"ensemble: {r['tasks']} equal tasks of {r['steps_per_task']} steps (N = 900, "
          f"phi = 1.2, f_ext = 1e-2; statuses {r['statuses']})")
    print(f"  1 rank: {r['T1']:.2f} s   2 ranks: {r['T2']:.2f} s   parallel efficiency "
          f"{100 * r['efficiency']:.1f}%")
    print(f"  of which: task compute time 1 rank / 2 ranks {r['hardware_factor']:.3f}, "
          f"scheduling efficiency {100 * r['scheduling_efficiency']:.1f}%")
    print(f"  driver overhead per task (1 rank, start-up included): "
          f"{r['overhead_per_task_s']:.3f} s of {r['T1'] / r['tasks']:.2f} s")


def _steps_report(quick: bool, memory: int) -> None:
    """The step's cost at N = 900 to 57,600 (the default report)."""
    print(f"pyflow.bench on {platform.node()} ({platform.machine()}, "
          f"{platform.processor() or 'cpu'}), Python {platform.python_version()}, "
          f"numpy {np.__version__}")
    print(f"kernels: {_buildinfo.FC}, buildtype {_buildinfo.BUILDTYPE}, "
          f"-march=native {_buildinfo.NATIVE}")
    print("case: phi = 1.2, delta = 0.15, f_ext = 1e-3, dt = 0.1, energy every 100 steps")
    # short repeats, median and best: this VM's speed wanders by tens of percent
    sizes = [(900, 4000), (3600, 1000)] if quick else \
        [(900, 4000), (3600, 1000), (14400, 300), (57600, 100)]
    print(f"{'N':>7} {'us/step':>10} {'ns/particle-step':>17} {'best us/step':>13} "
          f"{'builds/1000':>12} {'pairs/N':>8}")
    rows = []
    for N, steps in sizes:
        r = time_steps(N, steps, repeats=5 if quick else 15, relax=4000)
        rows.append(r)
        print(f"{N:>7} {r['us_per_step']:>10.2f} {r['ns_per_particle_step']:>17.2f} "
              f"{r['best_us_per_step']:>13.2f} {r['builds_per_1000_steps']:>12.2f} "
              f"{r['pairs_per_particle']:>8.2f}", flush=True)
    if len(rows) > 1:
        ratio = rows[-1]["ns_per_particle_step"] / rows[0]["ns_per_particle_step"]
        print(f"cost per particle-step at N = {rows[-1]['N']} / at N = 900: {ratio:.2f}")
    if memory:
        m = peak_memory(memory)
        print(f"peak memory at N = {m['N']}: {m['peak_rss_MB']:.0f} MB "
              f"({m['pairs']} pairs in the list)")


if __name__ == "__main__":
    sys.exit(main())
