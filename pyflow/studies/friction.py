"""Does the dissipation change which state the flow arrests in?
``python -m pyflow.studies.friction [--quick]`` (docs/results.md, "Bubble-bubble
friction").

Paired runs: the same initial state (the same seed: the same diameters and Poisson
start) driven below the yield threshold with b / zeta = 0 and with friction, each until
the store's arrest rule (docs/arrest.md: window 1000, energy_rtol 1e-10, disp_tol 1e-7)
detects arrest or t_max is reached.  Per pair: the arrest times, the energy per disk of
the two arrested states, the largest force left on a disk (force balance), the drag
(N f_ext at arrest, by force balance) and the rms distance between the two arrested
configurations (x unwrapped: the distance the two flows ended apart).  Identical
arrested states would mean the landscape alone picks the state; different ones, that
the dissipation does.
"""
from __future__ import annotations

from .. import _threads  # noqa: F401  (before numpy: one core)

import argparse

import numpy as np

from ..engine.params import Params
from ..engine.simulation import Simulation
from ..ensemble.arrest import ArrestRule, first_arrest

__all__ = ["arrest_run", "paired_arrests", "main"]

SAMPLE = 10.0                 # t0 between samples, as the results' configs
RULE = ArrestRule()


def arrest_run(p: Params, seed: int, t_max: float) -> dict:
    """Run to arrest (the rule above, checked every window) or t_max."""
    sim = Simulation(p, seed=seed)
    k = int(round(SAMPLE / p.dt))
    m = int(round(RULE.window / SAMPLE))
    e, disp, t = [], [], []
    arrested = None
    while sim.time < t_max and arrested is None:
        s = sim.run(m * k, sample_every=k)
        e.extend(s.energy.tolist())
        disp.extend(s.max_disp.tolist())
        t.extend(s.t.tolist())
        j = first_arrest(np.asarray(e), np.asarray(disp), m, RULE)
        arrested = None if j is None else t[j] - m * SAMPLE
    f = sim.forces()
    return {"b": p.b, "seed": seed, "arrest_time": arrested, "t_end": sim.time,
            "E_per_N": sim.energy() / p.N, "f_max": float(np.abs(f).max()),
            "drag_x": float(sim.drag()[0]), "positions": sim.unwrapped_positions}


def paired_arrests(f_ext: float, b: float, seeds, t_max: float, N: int = 900,
                   sigma_obs: float = 10.0) -> list:
    out = []
    for seed in seeds:
        p = Params(N=N, f_ext=f_ext, sigma_obs=sigma_obs)
        a = arrest_run(p, seed, t_max)
        c = arrest_run(p.replace(b=b), seed, t_max)
        d = a.pop("positions") - c.pop("positions")
        out.append({"seed": seed, "frictionless": a, "friction": c,
                    "rms_apart": float(np.sqrt(np.mean(np.sum(d * d, axis=1))))})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyflow.studies.friction",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="N = 300, sigma_obs = 5, two seeds")
    ap.add_argument("--f-ext", type=float, default=3e-4, dest="f_ext")
    ap.add_argument("--b", type=float, default=1.0)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--t-max", type=float, default=1e5, dest="t_max")
    args = ap.parse_args(argv)
    N, sig, seeds = (300, 5.0, range(2)) if args.quick else (900, 10.0, range(args.seeds))
    print(f"N = {N}, phi = 1.2, delta = 0.15, f_ext = {args.f_ext:g}; b / zeta = 0 against "
          f"{args.b:g}; the same seed (initial state) in each pair; t_max = {args.t_max:g}")
    print("| seed | arrest time, b = 0 | with friction | E/N, b = 0 | with friction | "
          "largest |F_i| at the end, b = 0 | with friction | rms distance apart |")
    print("|---|---|---|---|---|---|---|---|")
    fmt = lambda v: "none" if v is None else f"{v:.4g}"       # noqa: E731
    for r in paired_arrests(args.f_ext, args.b, seeds, args.t_max, N, sig):
        a, c = r["frictionless"], r["friction"]
        print(f"| {r['seed']} | {fmt(a['arrest_time'])} | {fmt(c['arrest_time'])} | "
              f"{a['E_per_N']:.6f} | {c['E_per_N']:.6f} | {a['f_max']:.2e} | "
              f"{c['f_max']:.2e} | {r['rms_apart']:.3g} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
