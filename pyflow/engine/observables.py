"""Definitions shared by every layer that reports a sampled quantity."""
from __future__ import annotations

__all__ = ["ENERGY_PARTS", "total_energy", "pair_force"]

#: the parts of the potential energy (paper, Eq. of the pair potential; walls; obstacle)
ENERGY_PARTS = ("e_pair", "e_wall", "e_obs")


def total_energy(parts):
    """The total potential energy from its parts (a mapping with ENERGY_PARTS: arrays or
    floats): the one place where e_pair + e_wall + e_obs is written."""
    return parts["e_pair"] + parts["e_wall"] + parts["e_obs"]


def pair_force(r, s, p):
    """The repulsion -dv/dr = (eps/s) (1 - r/s)^(alpha - 1) of pairs at distances r
    with contact distances s_ij (paper, Eq. of the pair potential; r < s), for the
    analyses in Python (the kernels have their own, in fortran/forces.f90)."""
    return (p.eps / s) * (1.0 - r / s) ** (p.alpha - 1.0)
