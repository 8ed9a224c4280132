"""Stability of the explicit steps: the bound on dt, estimated before a run, and the
exact rate of a given state.

Explicit Euler on zeta dr/dt = -grad V is linearly stable while dt lambda_max < 2,
lambda_max the largest eigenvalue of A^-1 H: H the Hessian of V, A = zeta I without
friction (so dt lambda_H < 2 zeta), A = zeta I + b L with bubble-bubble friction
(L the contact graph's Laplacian, both components alike).  Heun: the same
bound.  The linearised step is dr' = (I - dt A^-1 H) dr.
- Walls and obstacle: harmonic of stiffness K, so lambda = K / zeta: dt < 2 zeta / K.
  This bound is exact for a particle inside a wall, and friction does not relax it: a
  layer of disks inside the wall moving together has no relative velocity, so it
  feels no friction (tests/engine/test_friction.py runs such a layer at the edge).  A run
  above it is refused.
- Contacts: v''(r) = (alpha - 1) eps / s^2 u^(alpha - 2), u = 1 - r/s the overlap. The
  estimate takes the densest configuration foreseeable from phi: the affine overlap
  u_phi = 1 - sqrt(phi_J / phi) (phi_J = 0.84) with a margin of 1.5 (at least 0.05,
  at most 1), the smallest contact s = (sigma_min + 1) / 2 (the smallest disk against an
  average one), and k = v'' there.  The pair Hessian k n n^T + (v'/r)(I - n n^T) is at
  most k I (v' < 0), so H <= k L and, for any vector u with mu = u.L u / u.u,
      u.H u / u.A u <= k mu / (zeta + b mu) <= k Lam / (zeta + b Lam),
  increasing in mu, Lam >= lambda_max(L); Gershgorin's Lam = 2 z for z = 6 contacts
  per disk.  So lambda_c <= 2 z k / (zeta + 2 z b): friction relaxes the contact
  bound, to dt < 2 (zeta + 2 z b) / (2 z k).  It is exact for a compressed ring
  (Lam = 4, every contact alike; tests/engine/test_friction.py).  (For alpha < 2, v'' grows
  as the overlap shrinks: u = 0.05 is used.)  It is an estimate (overlaps are not
  affine, the start is Poisson), so a dt above it gives a warning; the run-time
  monitors then catch a real instability.  rate_max(sim) gives the exact lambda_max of
  a state.
"""
from __future__ import annotations

import math
import warnings

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh

from ..schema import InvalidValue
from .params import Params
from .observables import pair_force

__all__ = ["stability_bound", "wall_bound", "check_dt", "DRIVE_STEP_MAX", "rate_max", "hessian", "friction_matrix", "PHI_J",
           "Z_CONTACTS", "LAM_EFF"]

PHI_J = 0.84
Z_CONTACTS = 6
#: the estimate's lambda_max(L), calibrated: Gershgorin's 2 z = 12 bounds it, but the
#: largest lambda_contact / k measured (pyflow.studies.contact_stability, docs/stability.md:
#: phi 1.2 to 1.6, delta 0.15 and 0.3, alpha 2.5 and 2, the Poisson start and the flow)
#: is 8.7; 10 keeps a margin for other seeds.  At 2 z the warning fired on the paper's
#: own phi = 1.3, where the exact bound of the flowing states is 0.47
LAM_EFF = 10.0


#: largest drive step f_ext dt / zeta (mean diameters) a run accepts under stability="error"
DRIVE_STEP_MAX = 0.5


def wall_bound(p: Params, walls: bool | None = None, obstacle: bool | None = None) -> float:
    """The exact bound 2 zeta / K of the harmonic walls and obstacle (inf without
    them); walls, obstacle: whether each acts (None: as the params say)."""
    walls = p.walls if walls is None else walls
    obstacle = p.sigma_obs_eff > 0 if obstacle is None else obstacle
    return 2.0 * p.zeta / p.K if (p.K > 0 and (walls or obstacle)) else math.inf


def stability_bound(p: Params, diameters: np.ndarray, walls: bool = True,
                    obstacle: bool = True) -> dict:
    """{'dt_wall', 'dt_contact', 'dt_max', 'u_max', 'lambda_contact', 's_min'} (inf
    where a term is absent); lambda_contact is the Hessian's estimate 2 z k,
    dt_contact the bound with friction 2 (zeta + 2 z b) / (2 z k), s_min the smallest
    contact it assumes."""
    dt_wall = wall_bound(p, walls, obstacle)
    u_phi = 1.0 - math.sqrt(PHI_J / p.phi) if p.phi > PHI_J else 0.0
    u_max = min(1.0, max(0.05, 1.5 * u_phi))
    # for alpha < 2 the stiffest contacts are the shallowest: take the floor overlap
    u = u_max if p.alpha >= 2.0 else 0.05
    s = 0.5 * (float(np.min(diameters)) + 1.0)
    k = (p.alpha - 1.0) * p.eps / s**2 * u ** (p.alpha - 2.0)
    lam_L = LAM_EFF
    lam = lam_L * k
    dt_contact = 2.0 * (p.zeta + p.b * lam_L) / lam if lam > 0 else math.inf
    return {"dt_wall": dt_wall, "dt_contact": dt_contact,
            "dt_max": min(dt_wall, dt_contact), "u_max": u_max, "lambda_contact": lam,
            "s_min": s}


def check_dt(p: Params, bound: dict, mode: str = "error", hint: str = "",
             soft: bool = True, stacklevel: int = 3) -> None:
    """The stability checks of dt, for the config (before a run: bound = {'dt_wall':
    wall_bound(p)}, soft = False) and for Simulation (stability_bound of its sample).

    Hard: dt at or above the exact wall/obstacle bound, or a free disk moving more
    than DRIVE_STEP_MAX mean diameters per step; mode 'error' raises InvalidValue
    (key 'dt', the message ending in `hint`), 'warn' warns.  Soft (warnings only): a
    drive step above 0.1 and dt above the contact estimate."""
    hard = []
    if p.dt >= bound["dt_wall"]:
        hard.append(f"dt = {p.dt!r} is at or above the stability bound of the harmonic walls "
                    f"and obstacle, 2 zeta / K = {bound['dt_wall']:.4g} (K = {p.K!r}; "
                    "bubble-bubble friction does not relax it: disks moving together feel "
                    f"none); a safe value is dt = {0.5 * bound['dt_wall']:.3g}")
    step = abs(p.f_ext) * p.dt / p.zeta
    if step > DRIVE_STEP_MAX:
        hard.append(f"dt = {p.dt!r} with f_ext = {p.f_ext!r}: a free disk moves "
                    f"f_ext dt / zeta = {step:.3g} mean diameters per step, more than "
                    f"{DRIVE_STEP_MAX}: contacts and the obstacle are not resolved (disks "
                    "can step through the obstacle); a safe value is dt = "
                    f"{0.1 * p.zeta / abs(p.f_ext):.3g}")
    for msg in hard:
        if mode == "error":
            raise InvalidValue(msg + hint, key="dt")
        warnings.warn(msg, RuntimeWarning, stacklevel=stacklevel)
    if not soft:
        return
    if 0.1 < step <= DRIVE_STEP_MAX:
        warnings.warn(f"dt = {p.dt!r} with f_ext = {p.f_ext!r}: a free disk moves "
                      f"{step:.3g} mean diameters per step; errors of order dt are large "
                      "(docs/accuracy.md)", RuntimeWarning, stacklevel=stacklevel)
    if p.dt >= bound["dt_contact"]:
        warnings.warn(
            f"dt = {p.dt!r} is above the estimated contact stability bound "
            f"{bound['dt_contact']:.4g} (overlap {bound['u_max']:.2f}, smallest contact "
            f"{bound['s_min']:.3f}, b = {p.b!r}, see pyflow/engine/stability.py); a safe "
            f"value is dt = {0.5 * bound['dt_contact']:.3g}", RuntimeWarning,
            stacklevel=stacklevel)


def _separations(sim, pairs: np.ndarray) -> np.ndarray:
    """(M, 2) minimum-image r_i - r_j of the given pairs, as the kernels see them."""
    pos = sim.positions
    L = np.asarray(sim.box)
    d = pos[pairs[:, 0]] - pos[pairs[:, 1]]
    periodic_y = (not sim.params.walls) or sim.params.pair_image_y
    for a in (0, 1) if periodic_y else (0,):
        d[:, a] -= L[a] * np.rint(d[:, a] / L[a])
    return d


def _contacts(sim):
    """(pairs, separations, s_ij) of the pairs in contact (r < s_ij) at sim's state."""
    pairs = sim.neighbour_pairs()
    sep = _separations(sim, pairs)
    sig = sim.diameters
    s = 0.5 * (sig[pairs[:, 0]] + sig[pairs[:, 1]])
    r = np.hypot(sep[:, 0], sep[:, 1])
    keep = r < s
    return pairs[keep], sep[keep], s[keep]


def _blocks(idx_i, idx_j, blocks, n):
    """The sparse (2n, 2n) matrix with the 2x2 blocks[k] at block (idx_i[k], idx_j[k])."""
    ab = np.arange(2)
    rows = np.broadcast_to(2 * idx_i[:, None, None] + ab[None, :, None], blocks.shape)
    cols = np.broadcast_to(2 * idx_j[:, None, None] + ab[None, None, :], blocks.shape)
    return sp.coo_matrix((blocks.ravel(), (rows.ravel(), cols.ravel())),
                         shape=(2 * n, 2 * n)).tocsr()


def _radial(sep, dvdr, d2vdr2):
    """2x2 Hessian blocks v'' n n^T + (v'/r)(I - n n^T) of radial potentials."""
    r = np.hypot(sep[:, 0], sep[:, 1])
    nn = np.einsum("ka,kb->kab", sep, sep) / (r * r)[:, None, None]
    eye = np.broadcast_to(np.eye(2), nn.shape)
    return d2vdr2[:, None, None] * nn + (dvdr / r)[:, None, None] * (eye - nn)


def hessian(sim, boundaries: bool = True) -> sp.csr_matrix:
    """The (2N, 2N) Hessian of the potential energy at sim's state (pairs, walls,
    obstacle; components interleaved: row 2i + a is disk i, component a).  Paper's
    Eq. for the pair potential and the harmonic walls and obstacle; boundaries=False:
    the contacts' part alone."""
    p, n = sim.params, sim.N
    pairs, sep, s = _contacts(sim)
    r = np.hypot(sep[:, 0], sep[:, 1])
    u = 1.0 - r / s
    dv = -pair_force(r, s, p)
    d2v = (p.alpha - 1.0) * (p.eps / s**2) * u ** (p.alpha - 2.0)
    blk = _radial(sep, dv, d2v)
    i, j = pairs[:, 0], pairs[:, 1]
    H = _blocks(np.concatenate([i, j, i, j]), np.concatenate([i, j, j, i]),
                np.concatenate([blk, blk, -blk, -blk]), n)
    if not boundaries:
        return H
    pos = sim.positions
    diag = np.zeros((n, 2))
    L_x, L_y = sim.box
    if p.walls and p.K > 0:              # as the kernels' switch (Simulation)
        inside = (pos[:, 1] < p.w) | (pos[:, 1] > L_y - p.w)
        diag[inside, 1] = p.K
    H = H + sp.diags(diag.ravel())
    if p.sigma_obs_eff > 0 and p.K > 0:
        R = 0.5 * p.sigma_obs_eff
        c = np.array([0.5 * L_x, 0.5 * L_y])
        d = pos - c
        d[:, 0] -= L_x * np.rint(d[:, 0] / L_x)
        if not p.walls:
            d[:, 1] -= L_y * np.rint(d[:, 1] / L_y)
        rc = np.hypot(d[:, 0], d[:, 1])
        k = np.flatnonzero((rc < R) & (rc > 0))
        if len(k):
            ob = _radial(d[k], p.K * (rc[k] - R), np.full(len(k), p.K))
            H = H + _blocks(k, k, ob, n)
    return H.tocsr()


def friction_matrix(sim) -> sp.csr_matrix:
    """A = zeta I + b L (2N x 2N, components interleaved as in hessian): the matrix of
    the friction model's velocities, A v = F, L the Laplacian of the contacts."""
    p, n = sim.params, sim.N
    pairs = _contacts(sim)[0]
    i, j = pairs[:, 0], pairs[:, 1]
    lap = sp.coo_matrix((np.concatenate([np.ones(len(i) * 2), -np.ones(len(i) * 2)]),
                         (np.concatenate([i, j, i, j]), np.concatenate([i, j, j, i]))),
                        shape=(n, n)).tocsr()
    return (p.zeta * sp.identity(2 * n) + p.b * sp.kron(lap, sp.identity(2))).tocsr()


def _lambda_max(H, A, p) -> float:
    if H.nnz == 0:
        return 0.0
    if p.b == 0.0:
        return float(eigsh(H / p.zeta, k=1, which="LA", return_eigenvectors=False)[0])
    return float(eigsh(H, k=1, M=A, which="LA", return_eigenvectors=False)[0])


def rate_max(sim) -> dict:
    """The exact largest eigenvalue of A^-1 H at sim's state (Lanczos, scipy eigsh on
    the generalised problem H u = lambda A u) and the Euler bound it gives:
    {'lambda_max', 'dt_max' = 2 / lambda_max}, and the same of the contacts' Hessian
    alone: {'lambda_contact', 'dt_contact'} (what stability_bound estimates)."""
    A, p = friction_matrix(sim), sim.params
    lam = _lambda_max(hessian(sim), A, p)
    lam_c = _lambda_max(hessian(sim, boundaries=False), A, p)
    bound = lambda x: 2.0 / x if x > 0 else math.inf  # noqa: E731
    return {"lambda_max": lam, "dt_max": bound(lam), "lambda_contact": lam_c,
            "dt_contact": bound(lam_c)}
