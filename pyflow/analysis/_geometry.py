"""Shared geometry of the analyses: minimum image in x (and in y for the bulk box,
periodic_y=True), neighbour pairs."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def as_positions(r, name="r") -> np.ndarray:
    r = np.asarray(r, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError(f"{name} has non-finite values")
    return r


def resolve(box, periodic_y: bool | None = False):
    """(box tuple, periodic_y) from a Geometry record (pyflow.engine.geometry) or a
    plain (L_x, L_y) with the periodic_y flag; a flag that contradicts the record is
    an error."""
    geo = getattr(box, "box", None)
    if geo is None:
        return as_box(box), bool(periodic_y)
    if periodic_y and not box.periodic_y:
        raise ValueError("periodic_y = True contradicts the Geometry (a walled channel)")
    return as_box(geo), bool(box.periodic_y)


def as_box(box) -> tuple[float, float]:
    if hasattr(box, "box"):                    # a Geometry record
        box = box.box
    L_x, L_y = (float(v) for v in box)
    if not (L_x > 0 and L_y > 0):
        raise ValueError(f"box must be (L_x, L_y) > 0, got {box!r}")
    return L_x, L_y


def min_image(d: np.ndarray, box, periodic_y: bool = False) -> np.ndarray:
    """Separations with the minimum image in x (and y if periodic_y), in place."""
    L_x, L_y = as_box(box)
    d[..., 0] -= L_x * np.round(d[..., 0] / L_x)
    if periodic_y:
        d[..., 1] -= L_y * np.round(d[..., 1] / L_y)
    return d


def pairs_within(r: np.ndarray, box, r_cut: float, periodic_y: bool = False) -> np.ndarray:
    """(M, 2) pairs i < j closer than r_cut (minimum image in x; in y only if
    periodic_y)."""
    L_x, L_y = as_box(box)
    if not r_cut > 0:
        raise ValueError(f"r_cut = {r_cut!r}: allowed range r_cut > 0")
    if 2 * r_cut >= L_x or (periodic_y and 2 * r_cut >= L_y):
        raise ValueError(f"r_cut = {r_cut!r} must be below half the periodic box side")
    pts = np.empty_like(r)
    pts[:, 0] = np.mod(r[:, 0], L_x)
    pts[pts[:, 0] >= L_x, 0] = 0.0
    if periodic_y:
        pts[:, 1] = np.mod(r[:, 1], L_y)
        pts[pts[:, 1] >= L_y, 1] = 0.0
        tree = cKDTree(pts, boxsize=[L_x, L_y])
    else:
        # y is not periodic: a period far larger than the channel makes the tree's
        # periodic topology act in x only
        y0 = r[:, 1].min() - r_cut
        pts[:, 1] = r[:, 1] - y0
        span = float(pts[:, 1].max()) + 4 * r_cut + 1.0
        tree = cKDTree(pts, boxsize=[L_x, 2 * span])
    return tree.query_pairs(r_cut, output_type="ndarray")


def separations(r: np.ndarray, pairs: np.ndarray, box, periodic_y: bool = False) -> np.ndarray:
    """r_j - r_i for each pair (i, j), minimum image."""
    d = r[pairs[:, 1]] - r[pairs[:, 0]]
    return min_image(d, box, periodic_y)
