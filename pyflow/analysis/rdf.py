"""Radial distribution function in the channel, and its first minimum (r_min of the
paper's appendices).

Edge correction by a guard region: only reference particles whose whole disc of
radius r_max lies in the accessible region (at least r_max from both walls' inner faces
and from the obstacle's edge) are counted, each against all particles, and the density
is N / A over the accessible area. An ideal gas then has g = 1 at every r (tested).
"""
from __future__ import annotations

import math

import numpy as np

from ._geometry import as_box, as_positions, pairs_within, resolve, separations

__all__ = ["rdf", "first_minimum", "neighbour_distance"]


# A little over 60 lines: the Geometry/keyword resolution sits beside the estimator.
def _boundaries(box, w, sigma_obs) -> tuple[float, float]:
    """(w, sigma_obs): a Geometry's, or those given beside a plain (L_x, L_y) box."""
    if hasattr(box, "box"):
        if w is not None or sigma_obs is not None:
            raise ValueError("rdf: give w and sigma_obs only with a plain (L_x, L_y) box; "
                             "a Geometry carries them")
        return box.w, box.sigma_obs
    if w is None or sigma_obs is None:
        raise ValueError("rdf needs the walls and the obstacle: pass a Geometry "
                         "(TaskRecord.geometry) or w= and sigma_obs= (0 for none)")
    return w, sigma_obs


def rdf(r, box, r_max: float = 3.0, bin_width: float = 0.02, *, w: float | None = None,
        sigma_obs: float | None = None, diameters=None, scaled: bool = False,
        periodic_y: bool = False):
    """(r_centres, g).  With scaled=True (needs diameters) the distance is r_ij / s_ij
    and g is normalised by the ideal-gas expectation of that scaled distance.

    box: a Geometry record (pyflow.engine.geometry: walls, obstacle force diameter and
    periodicity from the run), or (L_x, L_y) with w and sigma_obs given explicitly."""
    w, sigma_obs = _boundaries(box, w, sigma_obs)
    box, periodic_y = resolve(box, periodic_y)
    r = as_positions(r)
    L_x, L_y = as_box(box)
    if not (r_max > 0 and bin_width > 0 and bin_width < r_max):
        raise ValueError(f"r_max = {r_max!r}, bin_width = {bin_width!r}: allowed range "
                         "0 < bin_width < r_max")
    if scaled and diameters is None:
        raise ValueError("scaled=True needs the diameters")
    n = len(r)
    if periodic_y:
        w = 0.0
    area = L_x * (L_y - 2 * w) - math.pi * (sigma_obs / 2) ** 2
    y = r[:, 1]
    dx = r[:, 0] - L_x / 2
    dx -= L_x * np.round(dx / L_x)
    dy = y - L_y / 2
    if periodic_y:
        dy -= L_y * np.round(dy / L_y)
    rc = np.hypot(dx, dy)
    reach = r_max
    if scaled:
        reach = r_max * float(np.max(diameters))      # largest distance that scales to r_max
    ref = np.ones(n, bool) if periodic_y else (y >= w + reach) & (y <= L_y - w - reach)
    if sigma_obs > 0:
        ref &= rc >= sigma_obs / 2 + reach
    n_ref = int(ref.sum())
    if n_ref == 0:
        raise ValueError(f"no particle lies {reach:g} away from the walls and the obstacle: "
                         "lower r_max")
    pairs = pairs_within(r, box, reach, periodic_y)
    dist = np.hypot(*separations(r, pairs, box, periodic_y).T)
    edges = np.arange(0.0, r_max + 0.5 * bin_width, bin_width)
    centres = 0.5 * (edges[1:] + edges[:-1])
    i, j = pairs[:, 0], pairs[:, 1]
    if scaled:
        d = np.asarray(diameters, dtype=np.float64)
        x = dist / (0.5 * (d[i] + d[j]))
        counts = np.histogram(x[ref[i]], edges)[0] + np.histogram(x[ref[j]], edges)[0]
        # ideal gas: partner k of i sits in the x-bin with probability
        # 2 pi x s_ik^2 dx / A; sum over partners and reference particles
        dref = d[ref]
        s2 = 0.25 * (n * dref**2 + 2 * dref * d.sum() + np.sum(d * d)) - dref**2
        expect = 2 * math.pi * centres * bin_width / area * s2.sum()
    else:
        counts = np.histogram(dist[ref[i]], edges)[0] + np.histogram(dist[ref[j]], edges)[0]
        shell = math.pi * (edges[1:] ** 2 - edges[:-1] ** 2)
        expect = n_ref * (n - 1) / area * shell
    return centres, counts / expect


def first_minimum(r_centres, g, smooth: int = 5) -> float:
    """Position of the first minimum after the first peak of g (after a moving
    average over `smooth` bins, which keeps noise from making a spurious one)."""
    r_centres = np.asarray(r_centres, dtype=np.float64)
    g = np.asarray(g, dtype=np.float64)
    if smooth > 1:
        k = np.ones(smooth) / smooth
        gs = np.convolve(np.pad(g, smooth // 2, mode="edge"), k, mode="valid")[: len(g)]
    else:
        gs = g
    peak = int(np.argmax(gs))
    for k in range(peak + 1, len(gs) - 1):
        if gs[k] <= gs[k - 1] and gs[k] < gs[k + 1]:
            return float(r_centres[k])
    raise ValueError("g has no minimum after its first peak within r_max: raise r_max")


def neighbour_distance(r, geo) -> float:
    """The default r_min of neighbour changes and r_cut of D2min: the first minimum
    of g(r) of positions r (N, 2) in a Geometry (walls and the obstacle's force disk
    excluded), over r up to min(3, L_y/2 - w - 0.5)."""
    r_max = min(3.0, geo.box[1] / 2 - geo.w - 0.5)
    c, gr = rdf(r, geo, r_max=r_max, bin_width=0.02)
    return first_minimum(c, gr)
