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
