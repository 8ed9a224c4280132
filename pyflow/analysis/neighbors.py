"""Neighbour-change events (paper, Appendix B).

Bond breaking of particle i between t and t + dt: a particle within r_min - dr/2 of i
at t is farther than r_min + dr/2 at t + dt.  Bond formation: the cutoffs reversed, a
particle within r_min - dr/2 at t + dt was farther than r_min + dr/2 at t.  changed is
their OR.  Both ends of a broken or formed bond are marked.
"""
from __future__ import annotations

import numpy as np

from ._geometry import as_positions, pairs_within, resolve, separations

__all__ = ["neighbor_change", "link_changes", "broken_links", "link_cutoffs"]


def broken_links(pairs_a: np.ndarray, rb: np.ndarray, box, r_out: float,
                 periodic_y: bool = False) -> np.ndarray:
    """The pairs of pairs_a (those within r_in at one time) that are beyond r_out in
    the positions rb of the other time."""
    if pairs_a.size == 0:
        return pairs_a.reshape(0, 2)
    db = separations(rb, pairs_a, box, periodic_y)
    return pairs_a[np.sum(db * db, axis=1) > r_out * r_out]


def link_changes(r0, r1, box, r_min: float, dr: float = 0.2, periodic_y: bool = False):
    """(broken, formed): the (M, 2) pairs i < j whose bond broke or formed between r0
    and r1 (the rule of the module docstring)."""
    box, periodic_y = resolve(box, periodic_y)
    r0, r1 = as_positions(r0, "r0"), as_positions(r1, "r1")
    if r0.shape != r1.shape:
        raise ValueError(f"r0 and r1 differ in shape: {r0.shape} and {r1.shape}")
    lo, hi = link_cutoffs(r_min, dr)
    return (broken_links(pairs_within(r0, box, lo, periodic_y), r1, box, hi, periodic_y),
            broken_links(pairs_within(r1, box, lo, periodic_y), r0, box, hi, periodic_y))


def link_cutoffs(r_min: float, dr: float) -> tuple[float, float]:
    """(r_min - dr/2, r_min + dr/2), checking 0 <= dr < 2 r_min."""
    if not (0 <= dr < 2 * r_min):
        raise ValueError(f"dr = {dr!r}: allowed range 0 <= dr < 2 r_min = {2 * r_min!r}")
    return r_min - dr / 2, r_min + dr / 2


def neighbor_change(r0, r1, box, r_min: float, dr: float = 0.2, periodic_y: bool = False):
    """(broken, formed, changed): boolean (N,) arrays."""
    b, f = link_changes(r0, r1, box, r_min, dr, periodic_y)
    n = len(np.asarray(r0))
    broken = np.zeros(n, bool)
    formed = np.zeros(n, bool)
    broken[b.ravel()] = True
    formed[f.ravel()] = True
    return broken, formed, broken | formed
