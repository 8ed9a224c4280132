"""The boxes of the averaged fields (pyflow.analysis.fields): a grid over the channel,
periodic in x (and y in the bulk box), and each box's area open to disk centres."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Grid", "open_area"]


@dataclass(frozen=True)
class Grid:
    """nx x ny boxes over [0, L_x) x [0, L_y]; box (iy, ix) at flat index iy nx + ix;
    periodic_y: the bulk box (y wraps too)."""

    nx: int
    ny: int
    L_x: float
    L_y: float
    periodic_y: bool = False

    @classmethod
    def over(cls, box, spacing: float, periodic_y: bool = False) -> "Grid":
        """The grid whose boxes are closest to spacing x spacing and fill the box
        (whole periods in x)."""
        L_x, L_y = (float(v) for v in box)
        if not (isinstance(spacing, (int, float)) and math.isfinite(spacing)
                and 0 < spacing <= min(L_x, L_y)):
            raise ValueError(f"spacing = {spacing!r}: allowed range 0 < spacing <= "
                             f"min(L_x, L_y) = {min(L_x, L_y):.4g}")
        return cls(max(1, round(L_x / spacing)), max(1, round(L_y / spacing)), L_x, L_y,
                   bool(periodic_y))

    @property
    def dx(self) -> float:
        return self.L_x / self.nx

    @property
    def dy(self) -> float:
        return self.L_y / self.ny

    @property
    def x(self) -> np.ndarray:
        return (np.arange(self.nx) + 0.5) * self.dx

    @property
    def y(self) -> np.ndarray:
        return (np.arange(self.ny) + 0.5) * self.dy

    @property
    def size(self) -> int:
        return self.nx * self.ny

    def index(self, pts: np.ndarray) -> np.ndarray:
        """Flat box index of each point (x wrapped, and y in the bulk box; in the
        channel a y beyond the box's edges is in the edge row: a centre pressed into
        a wall's layer)."""
        ix = np.floor(np.mod(pts[:, 0], self.L_x) / self.dx).astype(np.int64)
        y = np.mod(pts[:, 1], self.L_y) if self.periodic_y else pts[:, 1]
        iy = np.floor(y / self.dy).astype(np.int64)
        return np.clip(iy, 0, self.ny - 1) * self.nx + np.clip(ix, 0, self.nx - 1)


def open_area(grid: Grid, geo, quad: int = 256) -> np.ndarray:
    """(ny, nx) area of each box open to centres: y in [w, L_y - w] outside the
    obstacle's disk (diameter geo.sigma_obs at the centre); exact in y, midpoint
    quadrature of `quad` points a box in x (the obstacle's chord)."""
    w = geo.w
    cx, cy = geo.centre
    R = geo.sigma_obs / 2
    y0 = np.arange(grid.ny) * grid.dy
    y1 = y0 + grid.dy
    xs = (np.arange(grid.nx * quad) + 0.5) * (grid.dx / quad)        # (nx quad,)
    strip = np.clip(np.minimum(y1, grid.L_y - w) - np.maximum(y0, w), 0, None)
    h = np.sqrt(np.clip(R * R - (xs - cx) ** 2, 0, None))             # half chords
    lo = np.maximum(cy - h, w)[None, :]
    hi = np.minimum(cy + h, grid.L_y - w)[None, :]
    cut = np.clip(np.minimum(y1[:, None], hi) - np.maximum(y0[:, None], lo), 0, None)
    open_len = strip[:, None] - cut                                  # (ny, nx quad)
    return open_len.reshape(grid.ny, grid.nx, quad).sum(axis=2) * (grid.dx / quad)
