"""Displacements, non-affine displacements and the anisotropy A (paper, section
"Anisotropy of plastic rearrangements")."""
from __future__ import annotations

import numpy as np

from ._geometry import as_box, as_positions, min_image, resolve

__all__ = ["displacements", "nonaffine", "anisotropy", "anisotropy_tensor", "mean_anisotropy"]


def displacements(r0, r1, box, image0=None, image1=None, periodic_y: bool = False,
                  image0_y=None, image1_y=None) -> np.ndarray:
    """(N, 2) displacements r1 - r0, minimum image in x (and y for the bulk box).

    With the stored image counts (snapshots/image, and image_y in the bulk box) the
    displacement is exact whatever its size; without them it is correct while every
    component is below half the periodic side.

    >>> import numpy as np
    >>> r0 = np.array([[9.5, 1.0]]); r1 = np.array([[0.5, 1.2]])   # across x = L_x = 10
    >>> displacements(r0, r1, (10.0, 4.0)).round(12).tolist()
    [[1.0, 0.2]]
    >>> displacements(r0, r1, (10.0, 4.0), image0=[0], image1=[2]).round(12).tolist()
    [[11.0, 0.2]]
    """
    box, periodic_y = resolve(box, periodic_y)
    r0, r1 = as_positions(r0, "r0"), as_positions(r1, "r1")
    if r0.shape != r1.shape:
        raise ValueError(f"r0 and r1 differ in shape: {r0.shape} and {r1.shape}")
    L_x, L_y = as_box(box)
    d = r1 - r0
    if image0 is not None and image1 is not None:
        d[:, 0] += (np.asarray(image1) - np.asarray(image0)) * L_x
        if periodic_y:
            if image0_y is None or image1_y is None:
                d[:, 1] -= L_y * np.round(d[:, 1] / L_y)
            else:
                d[:, 1] += (np.asarray(image1_y) - np.asarray(image0_y)) * L_y
        return d
    return min_image(d, box, periodic_y)


def nonaffine(r0, r1, box, image0=None, image1=None, **kw) -> np.ndarray:
    """Delta r_i^NA = Delta r_i - v-bar Delta t: the displacement minus the mean one
    (keywords as for displacements)."""
    d = displacements(r0, r1, box, image0, image1, **kw)
    return d - d.mean(axis=0)


def anisotropy_tensor(dna: np.ndarray) -> np.ndarray:
    """M = (1/N) sum_i dr_i^NA (dr_i^NA)^T; dna may carry leading axes (..., N, 2)."""
    return np.einsum("...na,...nb->...ab", dna, dna) / dna.shape[-2]


def _a_of_m(M: np.ndarray) -> np.ndarray:
    # eigenvalues of a symmetric 2x2: (tr -+ sqrt((a - c)^2 + 4 b^2)) / 2, so
    # A = (l_max - l_min) / (l_max + l_min) = sqrt((a - c)^2 + 4 b^2) / (a + c)
    a, b, c = M[..., 0, 0], M[..., 0, 1], M[..., 1, 1]
    tr = a + c
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(tr > 0, np.hypot(a - c, 2 * b) / tr, np.nan)


def anisotropy(r0, r1, box, image0=None, image1=None, **kw) -> float:
    """A = (l_max - l_min) / (l_max + l_min) of the tensor M of the non-affine
    displacements (NaN when nothing moved non-affinely)."""
    return float(_a_of_m(anisotropy_tensor(nonaffine(r0, r1, box, image0, image1, **kw))))


def mean_anisotropy(positions, box, lag: int, image=None, start: int = 0,
                    stride: int = 1, periodic_y: bool = False,
                    image_y=None, local_bins=None) -> tuple[float, float, np.ndarray]:
    """A-bar over all snapshot pairs (k, k + lag), k = start, start + stride, ...

    positions: (S, N, 2) snapshots at equal spacing; image: (S, N) image counts or
    None. Returns (mean, standard error, the A values). Vectorised over the pairs.
    local_bins = (nx, ny): a diagnostic beyond the paper, which subtracts the mean
    velocity of the whole system: subtract instead the mean displacement of the disks
    that start in the same cell of an nx x ny grid over the box (a coarse-grained
    local flow), which removes the spread of the streamwise displacement.
    """
    box, periodic_y = resolve(box, periodic_y)
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[2] != 2:
        raise ValueError(f"positions must have shape (S, N, 2), got {pos.shape}")
    if not (isinstance(lag, (int, np.integer)) and lag >= 1):
        raise ValueError(f"lag = {lag!r}: allowed range integer >= 1 (in snapshots)")
    k0 = np.arange(start, pos.shape[0] - lag, stride)
    if k0.size == 0:
        raise ValueError(f"lag = {lag} leaves no snapshot pair among {pos.shape[0]} "
                         f"snapshots from {start}")
    L_x, _ = as_box(box)
    d = pos[k0 + lag] - pos[k0]
    if image is not None:
        img = np.asarray(image)
        d[..., 0] += (img[k0 + lag] - img[k0]) * L_x
        if periodic_y:
            if image_y is None:
                d[..., 1] -= box[1] * np.round(d[..., 1] / box[1])
            else:
                iy = np.asarray(image_y)
                d[..., 1] += (iy[k0 + lag] - iy[k0]) * box[1]
    else:
        min_image(d, box, periodic_y)
    if local_bins is None:
        d -= d.mean(axis=1, keepdims=True)
    else:
        nx, ny = (int(v) for v in local_bins)
        if nx < 1 or ny < 1:
            raise ValueError(f"local_bins = {local_bins!r}: allowed range two integers >= 1")
        p0 = pos[k0]
        bx = np.clip(np.floor((p0[..., 0] % L_x) / L_x * nx).astype(np.int64), 0, nx - 1)
        by = np.clip(np.floor(p0[..., 1] / box[1] * ny).astype(np.int64), 0, ny - 1)
        flat = (np.arange(len(k0))[:, None] * (nx * ny) + bx * ny + by).ravel()
        size = len(k0) * nx * ny
        cnt = np.bincount(flat, minlength=size)
        for a in range(2):
            mean = np.bincount(flat, weights=d[..., a].ravel(), minlength=size) / \
                np.maximum(cnt, 1)
            d[..., a] -= mean[flat].reshape(d.shape[:2])
    A = _a_of_m(anisotropy_tensor(d))
    A = A[np.isfinite(A)]
    if A.size == 0:
        return float("nan"), float("nan"), A
    se = float(A.std(ddof=1) / np.sqrt(A.size)) if A.size > 1 else float("nan")
    return float(A.mean()), se, A
