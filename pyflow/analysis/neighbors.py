"""Neighbour-change events (paper, Appendix B).

Bond breaking of particle i between t and t + dt: a particle within r_min - dr/2 of i
at t is farther than r_min + dr/2 at t + dt.  Bond formation: the cutoffs reversed, a
particle within r_min - dr/2 at t + dt was farther than r_min + dr/2 at t.  changed is
their OR.  Both ends of a broken or formed bond are marked.
"""
from __future__ import annotations

import numpy as np

from ._geometry import as_positions, pairs_within, resolve, separations

__all__ = ["neighbor_change"]


def _broken(ra, rb, box, r_in, r_out, periodic_y) -> np.ndarray:
    """Pairs within r_in in ra that are beyond r_out in rb."""
    pairs = pairs_within(ra, box, r_in, periodic_y)
    if pairs.size == 0:
        return pairs
    db = separations(rb, pairs, box, periodic_y)
    return pairs[np.sum(db * db, axis=1) > r_out * r_out]


def neighbor_change(r0, r1, box, r_min: float, dr: float = 0.2, periodic_y: bool = False):
    """(broken, formed, changed): boolean (N,) arrays."""
    box, periodic_y = resolve(box, periodic_y)
    r0, r1 = as_positions(r0, "r0"), as_positions(r1, "r1")
    if r0.shape != r1.shape:
        raise ValueError(f"r0 and r1 differ in shape: {r0.shape} and {r1.shape}")
    if not (0 <= dr < 2 * r_min):
        raise ValueError(f"dr = {dr!r}: allowed range 0 <= dr < 2 r_min = {2 * r_min!r}")
    n = len(r0)
    lo, hi = r_min - dr / 2, r_min + dr / 2
    broken = np.zeros(n, bool)
    formed = np.zeros(n, bool)
    b = _broken(r0, r1, box, lo, hi, periodic_y)
    broken[b.ravel()] = True
    f = _broken(r1, r0, box, lo, hi, periodic_y)
    formed[f.ravel()] = True
    return broken, formed, broken | formed
