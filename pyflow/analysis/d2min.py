"""D2min, the minimum non-affine squared displacement (paper, Appendix A; Falk and
Langer 1998):

    D2min_i = (1/n_i) sum_{j in N_i} | d_ij(t + dt) - (I + E*) d_ij(t) |^2,

with d_ij = r_j - r_i, N_i the n_i particles within r_cut of i at time t, and
I + E* = X Y^-1 the best local affine map, X = sum d_ij(t+dt) d_ij(t)^T,
Y = sum d_ij(t) d_ij(t)^T.  Undefined (NaN) where n_i < 3 (two neighbours fit the
four entries of the map exactly, so D2min would be 0 whatever happened) or Y is
singular (collinear neighbours).
"""
from __future__ import annotations

import numpy as np

from ._geometry import as_box, as_positions, pairs_within, resolve, separations
from .displacement import displacements

__all__ = ["d2min", "d2min_of_pairs"]


def d2min(r0, r1, box, r_cut: float, image0=None, image1=None,
          periodic_y: bool = False, image0_y=None, image1_y=None) -> np.ndarray:
    r0, r1 = as_positions(r0, "r0"), as_positions(r1, "r1")
    box, periodic_y = resolve(box, periodic_y)
    as_box(box)
    pairs = pairs_within(r0, box, r_cut, periodic_y)
    u = displacements(r0, r1, box, image0, image1, periodic_y, image0_y, image1_y)
    return d2min_of_pairs(len(r0), pairs, separations(r0, pairs, box, periodic_y), u)


def d2min_of_pairs(n: int, pairs: np.ndarray, d0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """D2min of n particles from their neighbour pairs at t (i, j), the pairs'
    separations d0 = r_j - r_i at t and the particles' displacements u (N, 2) to
    t + dt (the same definition as d2min, for callers that have the pairs)."""
    i, j = pairs[:, 0], pairs[:, 1]
    d1 = d0 + (u[j] - u[i])            # the same image of the pair at t + dt
    # each pair counts for both ends: from j's side d -> -d, which leaves the
    # outer products unchanged
    ends = np.concatenate([i, j])

    def acc(w):
        w2 = np.concatenate([w, w])
        return np.bincount(ends, weights=w2, minlength=n)

    Y = np.empty((n, 2, 2))
    X = np.empty((n, 2, 2))
    for a in range(2):
        for b in range(2):
            Y[:, a, b] = acc(d0[:, a] * d0[:, b])
            X[:, a, b] = acc(d1[:, a] * d0[:, b])
    count = np.bincount(ends, minlength=n)
    det = Y[:, 0, 0] * Y[:, 1, 1] - Y[:, 0, 1] * Y[:, 1, 0]
    scale = Y[:, 0, 0] + Y[:, 1, 1]
    ok = (count >= 3) & (det > 1e-12 * scale * scale)
    Yinv = np.zeros_like(Y)
    safe = np.where(ok, det, 1.0)
    Yinv[:, 0, 0] = Y[:, 1, 1] / safe
    Yinv[:, 1, 1] = Y[:, 0, 0] / safe
    Yinv[:, 0, 1] = -Y[:, 0, 1] / safe
    Yinv[:, 1, 0] = -Y[:, 1, 0] / safe
    J = np.einsum("nab,nbc->nac", X, Yinv)            # I + E*
    # residuals of both ends: for i, d1 - J_i d0; for j, -(d1 - J_j d0)
    res_i = d1 - np.einsum("kab,kb->ka", J[i], d0)
    res_j = d1 - np.einsum("kab,kb->ka", J[j], d0)
    s = np.bincount(i, weights=np.sum(res_i**2, axis=1), minlength=n) + \
        np.bincount(j, weights=np.sum(res_j**2, axis=1), minlength=n)
    out = np.full(n, np.nan)
    out[ok] = s[ok] / count[ok]
    return out
