"""Stability of the explicit steps: the bound on dt, estimated before a run.

Explicit Euler on zeta dr/dt = -grad V is linearly stable while dt lambda_max < 2 zeta,
lambda_max the largest eigenvalue of the Hessian of V (Heun: the same bound, 2 zeta).
- Walls and obstacle: harmonic of stiffness K, so lambda = K: dt < 2 zeta / K. This
  bound is exact for a particle inside a wall; a run above it is refused.
- Contacts: v''(r) = (alpha - 1) eps / s^2 u^(alpha - 2), u = 1 - r/s the overlap. The
  estimate takes the densest configuration foreseeable from phi: the affine overlap
  u_phi = 1 - sqrt(phi_J / phi) (phi_J = 0.84) with a margin of 1.5 (at least 0.05,
  at most 1), the smallest contact s = (sigma_min + 1) / 2 (the smallest disk against an
  average one), and Gershgorin's bound for z = 6 contacts per disk:
  lambda_c <= 2 z v''.  (For alpha < 2, v'' grows as the overlap shrinks: u = 0.05
  is used.)  It is an estimate (overlaps are not affine, the start is
  Poisson), so a dt above it gives a warning; the run-time monitors then catch a real
  instability.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from .params import Params

__all__ = ["stability_bound", "PHI_J", "Z_CONTACTS"]

PHI_J = 0.84
Z_CONTACTS = 6


def stability_bound(p: Params, diameters: np.ndarray, walls: bool = True,
                    obstacle: bool = True) -> dict:
    """{'dt_wall', 'dt_contact', 'dt_max', 'u_max', 'lambda_contact'} (inf where a term
    is absent)."""
    dt_wall = 2.0 * p.zeta / p.K if (p.K > 0 and (walls or obstacle)) else math.inf
    u_phi = 1.0 - math.sqrt(PHI_J / p.phi) if p.phi > PHI_J else 0.0
    u_max = min(1.0, max(0.05, 1.5 * u_phi))
    # for alpha < 2 the stiffest contacts are the shallowest: take the floor overlap
    u = u_max if p.alpha >= 2.0 else 0.05
    s = 0.5 * (float(np.min(diameters)) + 1.0)
    k = (p.alpha - 1.0) * p.eps / s**2 * u ** (p.alpha - 2.0)
    lam = 2 * Z_CONTACTS * k
    dt_contact = 2.0 * p.zeta / lam if lam > 0 else math.inf
    return {"dt_wall": dt_wall, "dt_contact": dt_contact,
            "dt_max": min(dt_wall, dt_contact), "u_max": u_max, "lambda_contact": lam}


# ---- the test matrix of the extremes: python -m pyflow.stability ----------------------

def _base(quick: bool) -> dict:
    return dict(N=300, sigma_obs=6.0) if quick else dict(N=900)


def matrix_cells(quick: bool = False) -> list[tuple[str, dict, dict]]:
    """(label, Params overrides, options) for every cell: one factor at a time around the
    paper's case, plus the combinations that make a factor meaningful."""
    b = _base(quick)
    big_n = 20_000 if quick else 100_000
    cells = []
    for phi in (0.3, 0.9, 1.3, 1.6):
        cells.append((f"phi = {phi}", {**b, "phi": phi}, {}))
    for delta in (0.0, 0.001, 0.3, 0.5):
        cells.append((f"delta = {delta}", {**b, "delta": delta}, {}))
    for f in (0.0, 1e-7, 1.0, 10.0):
        cells.append((f"f_ext = {f:g}", {**b, "f_ext": f}, {}))
    for n in (1, 2, 3, big_n):
        cells.append((f"N = {n}", {**b, "N": n}, {}))
        if n <= 3:
            cells.append((f"N = {n}, sigma_obs = 0", {**b, "N": n, "sigma_obs": 0.0},
                          {}))
            cells.append((f"N = {n}, sigma_obs = 0, delta = 0", {**b, "N": n,
                          "sigma_obs": 0.0, "delta": 0.0}, {}))
    cells.append(("sigma_obs = 0", {**b, "sigma_obs": 0.0}, {}))
    for fac in (0.9, 1.1):
        cells.append((f"dt = {fac} x wall bound (2 zeta/K)", {**b, "dt": fac * 0.2}, {}))
    for fac in (0.9, 1.1):
        cells.append((f"dt = {fac} x contact estimate", {**b}, {"dt_contact_factor": fac}))
    cells.append(("start: disks deep in the bottom wall", {**b}, {"start": "wall"}))
    cells.append(("start: disks deep in the obstacle", {**b}, {"start": "obstacle"}))
    cells.append(("K = 1e4 (dt = 0.1)", {**b, "K": 1e4}, {}))
    cells.append(("K = 1e4, dt = 1e-4", {**b, "K": 1e4, "dt": 1e-4}, {}))
    cells.append(("K = 1e-3", {**b, "K": 1e-3}, {}))
    cells.append(("K = 0 (no walls, no obstacle force)", {**b, "K": 0.0}, {}))
    return cells


def run_cell(over: dict, opts: dict, steps: int = 600) -> dict:
    """Build and run one cell; the outcome is 'ok' (finite state, every disk within the
    walls' outer faces) or the clear error that stopped it."""
    import warnings
    from .simulation import Simulation, SimulationError
    t0 = time.perf_counter()
    out = {"outcome": "", "detail": "", "warnings": []}
    try:
        with warnings.catch_warnings(record=True) as wlist:
            warnings.simplefilter("always")
            p = Params(**over)
            if "dt_contact_factor" in opts:
                probe = Simulation(p, seed=1, stability="off")
                p = p.replace(dt=opts["dt_contact_factor"] * probe.stability["dt_contact"])
            sim = Simulation(p, seed=1)
            out["warnings"] = [str(w.message).split(";")[0] for w in wlist]
        if opts.get("start"):
            pos = sim.positions
            L_x, L_y = sim.box
            k = max(1, p.N // 20)
            if opts["start"] == "wall":
                pos[:k, 1] = 0.05                        # 0.45 deep in a 0.5 wall
            else:
                ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
                pos[:k] = np.column_stack([L_x / 2 + 0.5 * np.cos(ang),
                                           L_y / 2 + 0.5 * np.sin(ang)])
            sim.positions = pos
        s = sim.run(steps, sample_every=50)
        pos = sim.positions
        finite = np.all(np.isfinite(pos)) and np.all(np.isfinite(s.energy))
        if not finite:
            out.update(outcome="SILENT NaN", detail="non-finite state without an error")
        else:
            out.update(outcome="ok", detail=f"E/N = {s.energy[-1] / p.N:.3g}, "
                       f"<v_x> = {np.mean(s.v_x):.3g}, dt = {p.dt:.3g}")
    except ValueError as exc:
        out.update(outcome="refused", detail=str(exc))
    except SimulationError as exc:
        out.update(outcome="stopped", detail=str(exc))
    out["seconds"] = time.perf_counter() - t0
    return out


def stability_matrix(quick: bool = False) -> list[dict]:
    rows = []
    for label, over, opts in matrix_cells(quick):
        r = run_cell(over, opts)
        r["cell"] = label
        rows.append(r)
    return rows


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="python -m pyflow.stability",
                                 description="Run the matrix of extremes (docs/stability.md).")
    ap.add_argument("--quick", action="store_true", help="N = 300 base, N = 2e4 large cell")
    ap.add_argument("-o", "--output", help="write the table as markdown here")
    a = ap.parse_args(argv)
    rows = stability_matrix(a.quick)
    base = _base(a.quick)
    lines = [f"Base: the paper's parameters with {base}; 600 steps, samples every 50, "
             "default monitors. Command: `python -m pyflow.stability"
             f"{' --quick' if a.quick else ''}`.", "",
             "| cell | outcome | detail | warnings | s |", "| --- | --- | --- | --- | --- |"]
    for r in rows:
        det = r["detail"].replace("|", "/")
        wr = "; ".join(r["warnings"]).replace("|", "/")
        lines.append(f"| {r['cell']} | {r['outcome']} | {det} | {wr} | {r['seconds']:.2f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if a.output:
        Path(a.output).write_text(text)
    return 1 if any(r["outcome"] == "SILENT NaN" for r in rows) else 0


if __name__ == "__main__":
    raise SystemExit(main())
