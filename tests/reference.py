"""Independent all-pairs numpy implementation of the paper's model, for the tests.

Written from the paper's equations directly (not from the kernels): O(N^2) pairs
with the minimum image in x only, walls and obstacle as in "Simulation methods".
"""
import numpy as np


def pair_separations(pos, L_x, L_y=None):
    """Minimum image in x, and in y too when L_y is given (the bulk box)."""
    d = pos[:, None, :] - pos[None, :, :]
    d[..., 0] -= L_x * np.round(d[..., 0] / L_x)
    if L_y is not None:
        d[..., 1] -= L_y * np.round(d[..., 1] / L_y)
    return d


def forces_energy(pos, sigma, box, p):
    """Total forces (N, 2) and energy parts (pair, wall, obstacle)."""
    L_x, L_y = box
    N = len(pos)
    f = np.zeros((N, 2))
    f[:, 0] = p.f_ext
    d = pair_separations(pos, L_x, None if p.walls else L_y)
    r = np.sqrt(np.sum(d * d, axis=-1))
    s = 0.5 * (sigma[:, None] + sigma[None, :])
    iu = np.triu_indices(N, 1)
    contact = np.zeros((N, N), bool)
    contact[iu] = r[iu] < s[iu]
    ii, jj = np.nonzero(contact)
    u = 1.0 - r[ii, jj] / s[ii, jj]
    e_pair = np.sum(p.eps / p.alpha * u**p.alpha)
    mag = p.eps / s[ii, jj] * u ** (p.alpha - 1.0)          # -dv/dr
    fij = (mag / r[ii, jj])[:, None] * d[ii, jj]
    np.add.at(f, ii, fij)
    np.add.at(f, jj, -fij)
    e_wall = 0.0
    if p.K > 0 and p.walls:
        y = pos[:, 1]
        lo = y < p.w
        hi = y > L_y - p.w
        f[lo, 1] += p.K * (p.w - y[lo])
        f[hi, 1] -= p.K * (y[hi] - (L_y - p.w))
        e_wall = 0.5 * p.K * (np.sum((y[lo] - p.w) ** 2) + np.sum((y[hi] - (L_y - p.w)) ** 2))
    e_obs = 0.0
    if p.K > 0 and p.sigma_obs > 0:
        c = np.array([L_x / 2, L_y / 2])
        dc = pos - c
        dc[:, 0] -= L_x * np.round(dc[:, 0] / L_x)
        if not p.walls:
            dc[:, 1] -= L_y * np.round(dc[:, 1] / L_y)
        rc = np.sqrt(np.sum(dc * dc, axis=1))
        R = p.sigma_obs / 2
        inside = rc < R
        f[inside] += (-p.K * (rc[inside] - R) / rc[inside])[:, None] * dc[inside]
        e_obs = 0.5 * p.K * np.sum((rc[inside] - R) ** 2)
    return f, (e_pair, e_wall, e_obs)


def list_pairs(pos, sigma, L_x, skin, L_y=None):
    """All pairs i < j within s_ij + skin (minimum image in x, and y if L_y given)."""
    d = pair_separations(pos, L_x, L_y)
    r = np.sqrt(np.sum(d * d, axis=-1))
    s = 0.5 * (sigma[:, None] + sigma[None, :])
    i, j = np.nonzero(np.triu(r < s + skin, 1))
    return set(zip(i.tolist(), j.tolist()))


def contacts(pos, sigma, L_x):
    return list_pairs(pos, sigma, L_x, 0.0)


def seed_code_reference(pos, sigma, box, p, nsteps):
    """nsteps of the seed authors' published scheme, as the issue tracker describes
    their code (written from that description, not from pyflow's kernels): pair
    forces with the minimum image in x and y, a step with pairs + drive, then per
    particle the wall force at the moved position applied as a step, then the obstacle
    force (diameter sigma_obs_force) at the position after that.  Returns positions
    (x unwrapped) and the summed obstacle force on the particles of every step."""
    L_x, L_y = box
    dtz = p.dt / p.zeta
    R = p.sigma_obs_eff / 2
    c = np.array([L_x / 2, L_y / 2])
    pairs_only = p.replace(K=0.0, walls=False, boundary_substep=False)  # y images only
    obs = []
    for _ in range(nsteps):
        f, _ = forces_energy(pos, sigma, box, pairs_only)
        pos = pos + dtz * f
        y = pos[:, 1]
        lo, hi = y < p.w, y > L_y - p.w
        y[lo] += dtz * p.K * (p.w - y[lo])
        y[hi] -= dtz * p.K * (y[hi] - (L_y - p.w))
        dc = pos - c
        dc[:, 0] -= L_x * np.round(dc[:, 0] / L_x)
        rc = np.sqrt(np.sum(dc * dc, axis=1))
        inside = rc < R
        fo = (-p.K * (rc[inside] - R) / rc[inside])[:, None] * dc[inside]
        pos[inside] += dtz * fo
        obs.append(fo.sum(axis=0))
    return pos, np.array(obs)
