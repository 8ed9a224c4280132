"""The price of bubble-bubble friction: ``python -m pyflow.bench --friction [--quick]``.

For N = 900 and 14,400 (the paper's phi = 1.2, delta = 0.15, f_ext = 1e-3): the state
is relaxed without friction, then for every b / zeta in (0.1, 1, 10) and cg_tol in
(1e-6, 1e-8, 1e-10, 1e-12) relaxed further with that friction (so that the solve's
history and the contact network are those of the friction model), and timed against
the frictionless step of the same state: the repeats alternate a frictionless block
and a friction block, each of the same steps from the same settled state (the same
work in every repeat: the physics does not vary between them), and each time is the
best of its blocks, so
that both are measured in the same quiet moments of a shared machine (whose speed
wanders in bursts of seconds) and the ratio is not shifted by them.  Prints one line
per setting and a JSON record: microseconds per step (best of the repeats), the ratio
to the frictionless step, the mean conjugate-gradient iterations per step.
"""
from __future__ import annotations

from .. import _threads  # noqa: F401  (before numpy: one core per process)

import json
import time

import numpy as np

from ..engine.params import Params
from ..engine.simulation import Simulation

__all__ = ["B_OVER_ZETA", "CG_TOLS", "PLAN", "friction_costs", "main"]

B_OVER_ZETA = (0.1, 1.0, 10.0)
#: N: (timed steps, frictionless relaxation, friction settling): the benchmark's states
#: (pyflow.studies.friction_starts follows the same trajectories)
PLAN = {900: (2000, 20000, 2000), 14400: (200, 5000, 1000)}
CG_TOLS = (1e-6, 1e-8, 1e-10, 1e-12)


def _block(sim: Simulation, steps: int) -> tuple[float, float]:
    """(seconds per step, mean CG iterations per step) of one block of `steps` steps."""
    t0 = time.perf_counter()
    s = sim.run(steps, sample_every=steps)
    return (time.perf_counter() - t0) / steps, float(s.cg_iters[-1])


def friction_costs(N: int, steps: int, relax: int, settle: int, repeats: int = 5,
                   seed: int = 1) -> list[dict]:
    """One record per (b / zeta, cg_tol) at this N, see the module docstring."""
    base = Params(N=N)
    sim = Simulation(base, seed=seed)
    sim.run(relax)
    start = sim.get_state()
    out = []
    for b in B_OVER_ZETA:
        for tol in CG_TOLS:
            fr = Simulation(base.replace(b=b * base.zeta, cg_tol=tol), seed=seed)
            fr.set_state(start)
            fr.run(settle)
            settled = fr.get_state()
            ref = Simulation(base, seed=seed)
            t_ref, t, its = np.inf, np.inf, []
            for _ in range(repeats):             # interleaved: the same moments
                # every block the same steps from the same state, so that the best of
                # the repeats filters the machine's noise, not the physics (a block
                # with fewer contact changes needs fewer iterations)
                ref.set_state(settled)
                fr.set_state(settled)
                t_ref = min(t_ref, _block(ref, steps)[0])
                dt_block, it_block = _block(fr, steps)
                t = min(t, dt_block)
                its.append(it_block)
            it = float(np.mean(its))
            out.append({"N": N, "b_over_zeta": b, "cg_tol": tol, "us_per_step": 1e6 * t,
                        "frictionless_us_per_step": 1e6 * t_ref, "ratio": t / t_ref,
                        "cg_iters_per_step": it, "steps": steps, "repeats": repeats})
            print(f"N = {N:6d}  b/zeta = {b:5.1f}  cg_tol = {tol:.0e}: "
                  f"{1e6 * t:9.1f} us/step, {t / t_ref:5.2f} x the frictionless "
                  f"{1e6 * t_ref:8.1f} us/step, {it:5.1f} iterations/step", flush=True)
    return out


def main(quick: bool = False) -> int:
    plan = [(N, *PLAN[N]) for N in ((900,) if quick else (900, 14400))]
    if quick:
        plan = [(900, 300, 3000, 300)]
    records = []
    for N, steps, relax, settle in plan:
        records += friction_costs(N, steps, relax, settle)
    print(json.dumps(records))
    return 0
