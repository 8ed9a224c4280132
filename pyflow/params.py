"""The model's parameters: one validated, immutable record with the paper's defaults.

Symbols follow the paper ("Simulation methods"): N disks of mean diameter 1 and
polydispersity delta (Eq. 1) at packing fraction phi (Eq. for phi, accessible area),
channel L_x = gamma L_y, walls of thickness w and stiffness K, obstacle of diameter
sigma_obs, pair potential (eps/alpha)(1 - r/s_ij)^alpha, drive f_ext, damping zeta,
Euler step dt.  walls = False replaces the channel by a bulk box periodic in y (a scene
beyond the paper: no walls, w unused).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any

__all__ = ["Params"]

# (field, test, allowed range as told to the user)
_RULES = {
    "N": (lambda v: v >= 1, "an integer N >= 1"),
    "phi": (lambda v: v > 0, "phi > 0"),
    "delta": (lambda v: v >= 0, "delta >= 0"),
    "gamma": (lambda v: v > 0, "gamma > 0"),
    "w": (lambda v: v >= 0, "w >= 0"),
    "sigma_obs": (lambda v: v >= 0, "sigma_obs >= 0 (0: no obstacle)"),
    "K": (lambda v: v >= 0, "K >= 0"),
    "alpha": (lambda v: v > 1, "alpha > 1"),
    "f_ext": (lambda v: True, "any finite f_ext"),
    "dt": (lambda v: v > 0, "dt > 0"),
    "zeta": (lambda v: v > 0, "zeta > 0"),
    "eps": (lambda v: v > 0, "eps > 0"),
    "walls": (lambda v: True, "True (the channel) or False (a bulk box periodic in y)"),
}


@dataclass(frozen=True)
class Params:
    """Parameters of one simulation; every field defaults to the paper's value.

    Raises ValueError naming the parameter, its value and the allowed range for
    any invalid field (NaN and infinities included).  Conditions that involve the
    sample (the obstacle fitting the channel) are checked when the box is built.
    """

    N: int = 900
    phi: float = 1.2
    delta: float = 0.15
    gamma: float = 3.0
    w: float = 0.5
    sigma_obs: float = 10.0
    K: float = 10.0
    alpha: float = 2.5
    f_ext: float = 1e-3
    dt: float = 0.1
    zeta: float = 1.0
    eps: float = 1.0
    walls: bool = True

    def __post_init__(self) -> None:
        for fld in fields(self):
            name, value = fld.name, getattr(self, fld.name)
            test, allowed = _RULES[name]
            if name == "walls":
                if not isinstance(value, bool):
                    raise ValueError(f"walls = {value!r} is invalid: allowed range {allowed}")
                continue
            if name == "N":
                if isinstance(value, bool) or not isinstance(value, int):
                    if isinstance(value, float) and value.is_integer():
                        value = int(value)
                        object.__setattr__(self, "N", value)
                    else:
                        raise ValueError(f"N = {value!r} is invalid: allowed range {allowed}")
            else:
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ValueError(f"{name} = {value!r} is invalid: allowed range {allowed}"
                                     " (a real number)")
                value = float(value)
                object.__setattr__(self, name, value)
                if not math.isfinite(value):
                    raise ValueError(f"{name} = {value!r} is invalid: allowed range {allowed}"
                                     " (finite)")
            if not test(value):
                raise ValueError(f"{name} = {value!r} is invalid: allowed range {allowed}")

    # ---- conversions -------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Params":
        """Build from a mapping; unknown keys are an error naming the key."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown model parameter(s) {unknown}: allowed keys are "
                             f"{sorted(known)}")
        return cls(**data)

    def replace(self, **changes: Any) -> "Params":
        return dataclasses.replace(self, **changes)

    @property
    def mode(self) -> int:
        """Pair-force path of the kernels: 1 Hertz (5/2), 2 harmonic (2), 0 general."""
        return 1 if self.alpha == 2.5 else 2 if self.alpha == 2.0 else 0
