"""Sample and box of the paper's channel: diameters, L_y from phi, Poisson start.

Paper, "Simulation methods": the packing fraction counts only the accessible area,
    phi = sum_i pi (sigma_i/2)^2 / (L_x (L_y - 2 w) - pi (sigma_obs/2)^2),
with L_x = gamma L_y.  This is a quadratic in L_y, solved exactly below.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import Params

__all__ = ["Geometry", "diameters", "channel_box", "accessible_area", "poisson_positions",
           "disks_for_width"]


@dataclass(frozen=True)
class Geometry:
    """Everything an analysis needs to know of the box, as one record.

    box: (L_x, L_y); periodic_y: the bulk box (walls = False) is periodic in y too;
    w: wall thickness (0 without walls); centre: the obstacle's centre (L_x/2, L_y/2);
    sigma_obs: the diameter the obstacle's force acts on (sigma_obs_force in the
    seed-code scene, else sigma_obs; 0: no obstacle).  Build it with of(params, box).
    """

    box: tuple[float, float]
    periodic_y: bool = False
    w: float = 0.0
    sigma_obs: float = 0.0

    def __post_init__(self):
        L_x, L_y = (float(v) for v in self.box)
        if not (math.isfinite(L_x) and math.isfinite(L_y) and L_x > 0 and L_y > 0):
            raise ValueError(f"box = {self.box!r}: allowed range L_x > 0, L_y > 0")
        object.__setattr__(self, "box", (L_x, L_y))
        if not (0.0 <= self.w < L_y / 2):
            raise ValueError(f"w = {self.w!r}: allowed range 0 <= w < L_y / 2")
        if not (0.0 <= self.sigma_obs < min(L_x, L_y)):
            raise ValueError(f"sigma_obs = {self.sigma_obs!r}: allowed range 0 <= sigma_obs "
                             "< min(L_x, L_y)")

    @classmethod
    def of(cls, p: Params, box) -> "Geometry":
        """The geometry of a run of parameters p in its box (L_x, L_y)."""
        walls = bool(p.walls)
        return cls(tuple(box), periodic_y=not walls, w=p.w if walls else 0.0,
                   sigma_obs=p.sigma_obs_eff if p.K > 0 else 0.0)

    @property
    def centre(self) -> tuple[float, float]:
        return (self.box[0] / 2, self.box[1] / 2)


def diameters(N: int, delta: float, rng: np.random.Generator) -> np.ndarray:
    """N Gaussian draws rescaled affinely to sample mean exactly 1 and population
    standard deviation exactly delta (paper Eq. 1; as the seed authors' code does).

    Raises ValueError when delta > 0 cannot be realised (N = 1) or when the
    rescaled sample has a diameter <= 0 (possible for delta >~ 0.3).
    """
    if delta == 0.0:
        return np.ones(N)
    if N < 2:
        raise ValueError(f"delta = {delta!r} needs N >= 2 (one disk has no spread); "
                         f"allowed range for N = {N}: delta = 0")
    z = rng.standard_normal(N)
    z -= z.mean()
    z /= np.sqrt(np.mean(z * z))
    sigma = 1.0 + delta * z
    # remove the last-bit drift of the affine map so the mean is 1 to rounding
    sigma += 1.0 - sigma.mean()
    smin = float(sigma.min())
    if 0.0 < smin < 0.1:
        import warnings
        warnings.warn(f"delta = {delta!r}: the smallest diameter is {smin:.3g} (less than a "
                      "tenth of the mean): its contacts are stiff (v'' ~ 1/s^2), see the "
                      "stability estimate", RuntimeWarning, stacklevel=3)
    if smin <= 0.0:
        raise ValueError(
            f"delta = {delta!r} gives {int(np.sum(sigma <= 0))} non-positive diameter(s) "
            f"(smallest {smin:.3g}) for this seed: a Gaussian sample needs roughly "
            f"delta < 1/{abs(float(z.min())):.2f} = {1.0 / abs(float(z.min())):.3f} here")
    return sigma


def accessible_area(p: Params, L_x: float, L_y: float) -> float:
    """Area open to particle centres: the channel minus the walls and the obstacle
    (the bulk box: all of it but the obstacle)."""
    w = p.w if p.walls else 0.0
    return L_x * (L_y - 2.0 * w) - math.pi * (p.sigma_obs / 2.0) ** 2


def channel_box(p: Params, sigma: np.ndarray) -> tuple[float, float]:
    """(L_x, L_y) for packing fraction phi of these diameters (exact quadratic root).

    gamma L_y^2 - 2 w gamma L_y - (A_disks / phi + pi sigma_obs^2 / 4) = 0.
    Raises ValueError when the obstacle does not fit the channel.
    """
    a_disks = math.pi / 4.0 * float(np.sum(sigma * sigma))
    c = a_disks / p.phi + math.pi * p.sigma_obs**2 / 4.0
    w = p.w if p.walls else 0.0
    L_y = w + math.sqrt(w**2 + c / p.gamma)
    L_x = p.gamma * L_y
    free_y = L_y - 2.0 * w
    if p.sigma_obs > 0.0 and not (p.sigma_obs < free_y and p.sigma_obs < L_x):
        raise ValueError(
            f"sigma_obs = {p.sigma_obs!r} does not fit the channel: with N = {p.N}, "
            f"phi = {p.phi!r}, gamma = {p.gamma!r} the free height is L_y - 2w = "
            f"{free_y:.4g} and L_x = {L_x:.4g}; allowed range 0 <= sigma_obs < "
            f"{min(free_y, L_x):.4g} (or raise N, lower phi)")
    sf = p.sigma_obs_force
    if sf is not None and sf > 0.0 and not (sf < free_y and sf < L_x):
        raise ValueError(
            f"sigma_obs_force = {sf!r} does not fit the channel: the free height is "
            f"L_y - 2w = {free_y:.4g} and L_x = {L_x:.4g}; allowed range 0 <= "
            f"sigma_obs_force < {min(free_y, L_x):.4g}")
    return L_x, L_y


def disks_for_width(p: Params, L_y: float) -> int:
    """The N whose channel (packing fraction p.phi, the rest of p) is closest to the
    width L_y: the inverse of channel_box, with sum sigma^2 = N (1 + delta^2) (the
    rescaled sample of diameters() has that sum for every seed),
        N = phi (gamma L_y (L_y - 2 w) - pi sigma_obs^2 / 4) / (pi (1 + delta^2) / 4).
    A scan of sigma_obs at a fixed channel width pairs each sigma_obs with this N
    ([scan] together in CONFIG.toml); the width then varies by < 1 / (2 dN/dL_y)."""
    w = p.w if p.walls else 0.0
    if not (math.isfinite(L_y) and L_y > 2.0 * w + p.sigma_obs):
        raise ValueError(f"L_y = {L_y!r}: allowed range L_y > 2 w + sigma_obs = "
                         f"{2.0 * w + p.sigma_obs:g} (the obstacle must fit the channel)")
    area = p.gamma * L_y * (L_y - 2.0 * w) - math.pi * p.sigma_obs**2 / 4.0
    return max(1, round(p.phi * area / (math.pi * (1.0 + p.delta**2) / 4.0)))


def poisson_positions(p: Params, box: tuple[float, float],
                      rng: np.random.Generator) -> np.ndarray:
    """Uniform (Poisson) positions of N centres in the accessible region: x in
    [0, L_x), y in [w, L_y - w], outside the obstacle disk (rejection sampling)."""
    L_x, L_y = box
    # (the seed-code scene's sigma_obs_force: outside the disk the force acts on)
    cx, cy, rad2 = L_x / 2.0, L_y / 2.0, (p.sigma_obs_eff / 2.0) ** 2
    w = p.w if p.walls else 0.0
    out = np.empty((p.N, 2))
    filled = 0
    while filled < p.N:
        m = max(16, int(1.3 * (p.N - filled)))
        xy = np.column_stack([rng.uniform(0.0, L_x, m), rng.uniform(w, L_y - w, m)])
        keep = xy[((xy[:, 0] - cx) ** 2 + (xy[:, 1] - cy) ** 2) >= rad2]
        take = min(len(keep), p.N - filled)
        out[filled:filled + take] = keep[:take]
        filled += take
    # Particle labels are arbitrary: number the disks column by column (cells of
    # width about 1.5), so neighbours in space are near in memory (cache locality
    # of the kernels' gathers at large N).  The diameters were drawn independently.
    col = np.floor(out[:, 0] / 1.5)
    return out[np.lexsort((out[:, 1], col))]
