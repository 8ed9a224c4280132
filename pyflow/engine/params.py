"""The model's parameters: one validated, immutable record with the paper's defaults.

Symbols follow the paper ("Simulation methods"): N disks of mean diameter 1 and
polydispersity delta (Eq. 1) at packing fraction phi (Eq. for phi, accessible area),
channel L_x = gamma L_y, walls of thickness w and stiffness K, obstacle of diameter
sigma_obs, pair potential (eps/alpha)(1 - r/s_ij)^alpha, drive f_ext, damping zeta,
Euler step dt.  walls = False replaces the channel by a bulk box periodic in y (a scene
beyond the paper: no walls, w unused).

Three switches reproduce, one by one, the ways the seed authors' published code departs
from the paper's text (the "seed_code" scene, docs/model.md; never the default):
sigma_obs_force (the obstacle diameter in the force, while sigma_obs sizes the box: the
code's hard-coded 5), pair_image_y (pairs interact through the y boundary across the
walls: the code's minimum image in y), boundary_substep (walls and obstacle applied as
an Euler sub-step after the pair step: with K dt / zeta = 1 they become projections).

Bubble-bubble viscous friction (Durian's contact dissipation, the paper's stated
perspective; docs/model.md): b >= 0 adds b sum_j (v_i - v_j) over the contacts j of
disk i to the drag zeta v_i, solved each step to the relative residual cg_tol.  b = 0
(the default) is the paper's model; b and cg_tol at their defaults are left out of a
parameter set's identity, so seeds and stores made before they existed stay valid.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from typing import Any

from ..schema import InvalidValue, check_record, key, rule

__all__ = ["Params", "ALLOWED"]

#: each field's allowed range as the errors tell it (pyflow config --explain shows it)
ALLOWED: dict[str, str] = {}     # filled from the fields' rules below Params

#: the seed-code switches and their defaults (the paper's model); at these values they
#: are left out of a parameter set's identity, so seeds and stores made before the
#: switches existed stay valid
SCENE_DEFAULTS = {"sigma_obs_force": None, "pair_image_y": False, "boundary_substep": False}
#: named settings of the switches: [model] scene = "seed_code" (or a scan over names)
SCENES = {"paper": dict(SCENE_DEFAULTS),
          "seed_code": {"sigma_obs_force": 5.0, "pair_image_y": True,
                        "boundary_substep": True}}
_BOOLS = ("walls", "pair_image_y", "boundary_substep")
#: model extensions beyond the paper and their defaults (the paper's model), left out of
#: a parameter set's identity at these values for the same reason as SCENE_DEFAULTS
EXTENSION_DEFAULTS = {"b": 0.0, "cg_tol": 1e-8}


@dataclass(frozen=True)
class Params:
    """Parameters of one simulation; every field defaults to the paper's value.

    Raises InvalidValue (a ValueError; .key names the field) with the parameter, its
    value and the allowed range for any invalid field (NaN and infinities included);
    each field's rule is its metadata (pyflow.schema).  Conditions that involve the
    sample (the obstacle fitting the channel) are checked when the box is built.

    >>> p = Params(phi=1.2, f_ext=1e-3)
    >>> p.N, p.delta, p.sigma_obs, p.alpha
    (900, 0.15, 10.0, 2.5)
    >>> p.replace(delta=0.001).delta
    0.001
    >>> Params(phi=-1.0)
    Traceback (most recent call last):
    ...
    pyflow.schema.InvalidValue: phi = -1.0 is invalid: allowed range phi > 0
    """

    N: int = key(900, "int", lo=1, allowed="an integer N >= 1", doc="number of disks")
    phi: float = key(1.2, lo=0.0, lo_open=True, doc=(
        "packing fraction: the disks' area over the area open to centres (the channel "
        "minus the walls' layers and the obstacle); sets L_y"))
    delta: float = key(0.15, lo=0.0, unit="sigma-bar", doc=(
        "polydispersity: the standard deviation of the diameters (mean 1)"))
    gamma: float = key(3.0, lo=0.0, lo_open=True, doc="aspect ratio L_x / L_y of the channel")
    w: float = key(0.5, lo=0.0, unit="sigma-bar", doc=(
        "thickness of the walls' harmonic layers at the top and bottom"))
    sigma_obs: float = key(10.0, lo=0.0, allowed="sigma_obs >= 0 (0: no obstacle)",
                           unit="sigma-bar", doc="diameter of the circular obstacle at the "
                                                 "centre")
    K: float = key(10.0, lo=0.0, unit="eps / sigma-bar^2", doc=(
        "stiffness of the harmonic walls and obstacle"))
    alpha: float = key(2.5, lo=1.0, lo_open=True, doc=(
        "exponent of the pair potential (eps/alpha)(1 - r/s_ij)^alpha: 2.5 Hertz, "
        "2 harmonic"))
    f_ext: float = key(1e-3, allowed="any finite f_ext; f_ext >= 0 in a config",
                       unit="eps / sigma-bar", doc=(
        "the constant drive along x on every disk (replaced by [search] f_ext in a drive "
        "search)"))
    dt: float = key(0.1, lo=0.0, lo_open=True, unit="t0", doc="the Euler step")
    zeta: float = key(1.0, lo=0.0, lo_open=True, unit="t0 eps / sigma-bar^2", doc=(
        "the drag coefficient of zeta dr/dt = F"))
    eps: float = key(1.0, lo=0.0, lo_open=True, unit="eps", doc=(
        "the pair potential's energy scale"))
    walls: bool = key(True, "bool", allowed="True (the channel) or False (a bulk box "
                      "periodic in y)", doc="true: the channel; false: a bulk box periodic "
                                            "in y (no walls)")
    sigma_obs_force: float | None = key(
        None, lo=0.0, optional=True, allowed="sigma_obs_force >= 0, or absent (= sigma_obs)",
        unit="sigma-bar", doc="seed-code scene: the obstacle diameter in the force "
                              "(sigma_obs still sizes the box)")
    pair_image_y: bool = key(False, "bool", allowed="True or False (seed-code scene: pairs "
                             "see y images)", doc="seed-code scene: pairs interact through "
                                                  "the y boundary")
    boundary_substep: bool = key(False, "bool", allowed="True or False (seed-code scene: "
                                 "walls and obstacle as a sub-step)", doc=(
        "seed-code scene: walls and obstacle as an Euler sub-step"))
    b: float = key(0.0, lo=0.0, allowed="b >= 0 (0: no bubble-bubble friction, the paper's "
                   "model)", unit="zeta", doc=(
        "bubble-bubble viscous friction: b sum_j (v_i - v_j) over the contacts"))
    cg_tol: float = key(1e-8, lo=0.0, hi=1.0, lo_open=True, hi_open=True, allowed=(
        "0 < cg_tol < 1 (relative residual of the friction solve; 1e-8 recommended, "
        "docs/accuracy.md)"), doc="relative residual of the friction solve (b > 0)")

    def __post_init__(self) -> None:
        check_record(self)                      # each field's rule (pyflow.schema)
        # settings equivalent to the paper's model are stored as the defaults, so they
        # share its identity (seed, resume check): not a change of physics
        if self.sigma_obs_force is not None and self.sigma_obs_force == self.sigma_obs:
            object.__setattr__(self, "sigma_obs_force", None)
        if self.pair_image_y and not self.walls:       # the bulk box is periodic in y
            object.__setattr__(self, "pair_image_y", False)
        if self.boundary_substep and not self.walls:
            raise InvalidValue("boundary_substep = True is invalid with walls = False: "
                               "the seed code's sub-step belongs to its walled channel; "
                               "allowed range walls = True", key="boundary_substep")
        if self.boundary_substep and self.b > 0:
            raise InvalidValue(f"b = {self.b!r} is invalid with boundary_substep = True: "
                               "the seed code's sub-step scheme has no friction solve; "
                               "allowed range b = 0 there", key="b")

    # ---- conversions -------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def identity(self) -> dict[str, Any]:
        """to_dict() without the seed-code switches and the model extensions left at
        their defaults: what seeds, resume checks and stores compare (stable across
        versions that add switches)."""
        dflt = {**SCENE_DEFAULTS, **EXTENSION_DEFAULTS}
        return {k: v for k, v in self.to_dict().items()
                if not (k in dflt and v == dflt[k])}

    @property
    def scene(self) -> str:
        """'paper', 'seed_code' (the published code's three departures), or 'custom'."""
        now = {k: getattr(self, k) for k in SCENE_DEFAULTS}
        return next((name for name, sw in SCENES.items() if sw == now), "custom")

    @property
    def sigma_obs_eff(self) -> float:
        """Obstacle diameter the forces use (sigma_obs unless sigma_obs_force is set)."""
        return self.sigma_obs if self.sigma_obs_force is None else self.sigma_obs_force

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


ALLOWED.update({f.name: rule(f).range_text(f.name) for f in fields(Params)})
