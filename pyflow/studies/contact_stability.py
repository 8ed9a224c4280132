"""Where does Euler really go unstable at the contacts?  ``python -m
pyflow.studies.contact_stability [--quick]`` (docs/stability.md, "The contact warning
against measurement": the contact warning's estimate checked against runs).

Per cell (alpha, phi, delta), the paper's N = 900 system, one seed (the first whose
diameters are all positive):
- the a priori estimates of pyflow.engine.stability.stability_bound: Gershgorin's
  (Lam = 2 z = 12, the warning before this study) and the calibrated one (Lam = LAM_EFF);
- the exact linear bound 2 / lambda_contact (rate_max: Lanczos on the contacts' Hessian)
  at the Poisson start and, largest over four states, in the flow at f_ext = 1e-3 (the
  channel, dt = 0.025), and 2 / lambda_max with the walls and the obstacle;
- the channel run at dt = 0.1, 0.15, 0.19 (below the walls' exact bound 0.2, which is
  refused) from the same start to t = 2000: E/N over [1000, 2000] against dt = 0.025,
  and whether a run-time monitor stopped it;
- the contacts alone: the bulk box (no walls, no obstacle, f_ext = 0) relaxed to
  t = 2000 at dt = 0.025 and at each dt of DT_BULK; the measured edge is the first dt
  whose final E/N departs by more than DEPART from dt = 0.025's (or that fails),
  against 2 / lambda_contact of the relaxed state.
"""
from __future__ import annotations

from .. import _threads  # noqa: F401  (before numpy: one core)

import argparse
import math
import warnings

import numpy as np

from ..engine.params import Params
from ..engine.simulation import Simulation, SimulationError
from ..engine.stability import LAM_EFF, Z_CONTACTS, rate_max, stability_bound

__all__ = ["CELLS", "DT_BULK", "DEPART", "measure_cell", "table", "main"]

CELLS = [(alpha, phi, delta) for alpha in (2.5, 2.0) for phi in (1.2, 1.3, 1.6)
         for delta in (0.15, 0.3)]
DT_CHANNEL = (0.1, 0.15, 0.19)
DT_BULK = (0.1, 0.15, 0.2, 0.3, 0.4, 0.6, 0.8)
DT_REF = 0.025
DEPART = 0.02               # the relative change of E/N that counts as departed
T_RUN = 2000.0


def _seed(p: Params) -> int:
    for seed in range(1, 1000):
        try:
            Simulation(p, seed=seed, stability="off")
            return seed
        except ValueError:
            continue
    raise RuntimeError(f"no seed below 1000 gives positive diameters for {p}")


def _run(p: Params, seed: int, t: float, states: int = 0):
    """(E/N mean over the second half, final E/N, lambdas at `states` times, error)."""
    sim = Simulation(p, seed=seed, stability="off")
    k = int(round(10.0 / p.dt))
    n = int(round(t / p.dt))
    lams, e = [], []
    try:
        chunks = max(states, 1)
        for _ in range(chunks):
            s = sim.run(n // chunks, sample_every=k)
            e.extend((s.energy / p.N).tolist())
            if states:
                lams.append(rate_max(sim)["lambda_contact"])
    except SimulationError as exc:
        return math.nan, math.nan, lams, str(exc).split(";")[0][:90], sim
    e = np.asarray(e)
    return float(e[len(e) // 2:].mean()), float(e[-1]), lams, "", sim


def measure_cell(alpha: float, phi: float, delta: float, N: int = 900,
                 sigma_obs: float = 10.0, t_run: float = T_RUN,
                 dt_channel=DT_CHANNEL, dt_bulk=DT_BULK) -> dict:
    chan = Params(N=N, phi=phi, delta=delta, alpha=alpha, sigma_obs=sigma_obs, f_ext=1e-3,
                  dt=DT_REF)
    seed = _seed(chan)
    start = Simulation(chan, seed=seed, stability="off")
    est = stability_bound(chan, start.diameters)
    lam_start = rate_max(start)["lambda_contact"]
    e_ref, _, lams, err, sim = _run(chan, seed, t_run, states=4)
    assert not err, err
    full = rate_max(sim)["lambda_max"]
    channel = {}
    for dt in dt_channel:
        e, _, _, err, _ = _run(chan.replace(dt=dt), seed, t_run)
        channel[dt] = (e / e_ref - 1.0 if not err else math.nan, err)
    bulk = chan.replace(walls=False, sigma_obs=0.0, f_ext=0.0)
    _, b_ref, lam_b, err, _ = _run(bulk, seed, t_run, states=1)
    assert not err, err
    edge, bulk_dev = math.inf, {}
    for dt in dt_bulk:
        _, e, _, err, _ = _run(bulk.replace(dt=dt), seed, t_run)
        dev = e / b_ref - 1.0 if not err else math.nan
        bulk_dev[dt] = (dev, err)
        if edge == math.inf and (err or abs(dev) > DEPART):
            edge = dt
    k_lam = est["lambda_contact"] / LAM_EFF           # the estimate's stiffness k
    return {"alpha": alpha, "phi": phi, "delta": delta, "seed": seed,
            "dt_gershgorin": 2.0 / (Z_CONTACTS * 2 * k_lam), "dt_estimate": est["dt_contact"],
            "dt_start": 2.0 / lam_start, "dt_flow": 2.0 / max(lams), "dt_full": 2.0 / full,
            "lam_over_k": max(lams + [lam_start]) / k_lam,
            "channel": channel, "bulk": bulk_dev, "dt_bulk_linear": 2.0 / lam_b[-1],
            "dt_bulk_edge": edge}


def table(rows) -> str:
    head = ("| alpha | phi | delta | Gershgorin (before) | calibrated (warns above) | "
            "2/lambda_c start | 2/lambda_c flow | 2/lambda_max flow (walls) | "
            "max lambda_c / k | channel E/N change at dt = "
            + ", ".join(f"{d:g}" for d in DT_CHANNEL)
            + " | bulk: 2/lambda_c relaxed | bulk: measured edge |")
    out = [head, "|" + "|".join([" --- "] * (head.count("|") - 1)) + "|"]
    for r in rows:
        ch = ", ".join("stopped" if e else f"{d:+.1%}" for d, e in r["channel"].values())
        edge = ("none up to " + f"{max(r['bulk']):g}" if r["dt_bulk_edge"] == math.inf else
                f"{r['dt_bulk_edge']:g}")
        out.append(f"| {r['alpha']:g} | {r['phi']:g} | {r['delta']:g} | "
                   f"{r['dt_gershgorin']:.3f} | {r['dt_estimate']:.3f} | {r['dt_start']:.3f} | "
                   f"{r['dt_flow']:.3f} | {r['dt_full']:.3f} | {r['lam_over_k']:.2f} | {ch} | "
                   f"{r['dt_bulk_linear']:.3f} | {edge} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyflow.studies.contact_stability",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="N = 300 (sigma_obs 6), t = 400, two cells: a smoke run")
    a = ap.parse_args(argv)
    warnings.simplefilter("ignore", RuntimeWarning)     # the warnings are what is measured
    if a.quick:
        rows = [measure_cell(al, 1.2, 0.15, N=300, sigma_obs=6.0, t_run=400.0,
                             dt_channel=(0.15,), dt_bulk=(0.2, 0.8)) for al in (2.5, 2.0)]
    else:
        rows = []
        for c in CELLS:
            rows.append(measure_cell(*c))
            print(f"# done {c}", flush=True)
    print(table(rows))
    for r in rows:
        print(f"# bulk E/N change {r['alpha']:g} {r['phi']:g} {r['delta']:g}: " + ", ".join(
            f"{d:g}: {'stopped' if e else f'{v:+.2%}'}" for d, (v, e) in r["bulk"].items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
