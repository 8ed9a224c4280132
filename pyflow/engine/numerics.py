"""The numerical options of a run, one record: how the paper's model is integrated,
never what it is (Params).  Simulation takes a Numerics; the config's [run] table
carries its first four fields and [monitor] its Monitor (pyflow.ensemble.config).

>>> Numerics(method="heun").method
'heun'
>>> Numerics(skin=0.0)
Traceback (most recent call last):
...
pyflow.schema.InvalidValue: skin = 0.0 is invalid: allowed range skin > 0
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from ..schema import InvalidValue, check_record, key, read_table
from .order import SORT_EVERY, SORT_MIN_N

__all__ = ["Numerics", "Monitor", "METHODS", "CG_MAXITER", "STABILITY_MODES"]

#: the integrators and their kernel codes: the paper's explicit Euler (Eq.
#: overdamped_dynamics), and Heun's second-order predictor-corrector
METHODS = {"euler": 1, "heun": 2}
STABILITY_MODES = ("error", "warn", "off")
#: iterations the friction solve may take in one step before the run stops (Status.CG);
#: measured: at most ~60 at b / zeta = 10, cg_tol = 1e-12 (docs/benchmarks.md)
CG_MAXITER = 1000


@dataclass(frozen=True)
class Monitor:
    """The run-time monitors' tolerances, checked at every sampled state; 0 switches
    one off ([monitor] of the config)."""

    wall_tol: float = key(0.25, lo=0.0, allowed=">= 0 (0: off)", unit="sigma-bar", doc=(
        "run-time monitor: the deepest allowed penetration of a wall's layer"))
    obstacle_tol: float = key(1.0, lo=0.0, allowed=">= 0 (0: off), below sigma_obs / 2 to "
                              "be active", unit="sigma-bar", doc=(
        "run-time monitor: the deepest allowed penetration of the obstacle"))
    energy_jump: float = key(1.0, lo=0.0, allowed=">= 0 (0: off)", doc=(
        "run-time monitor: the largest relative energy jump between samples"))

    def __post_init__(self):
        check_record(self, "monitor")

    @classmethod
    def of(cls, overrides) -> "Monitor":
        """From a dict of overrides (unknown keys refused, naming them), a Monitor
        (itself) or None (the defaults)."""
        if isinstance(overrides, Monitor):
            return overrides
        return read_table(cls, "monitor", dict(overrides or {}))

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Numerics:
    """How a Simulation integrates: skin (the Verlet skin: numerics only, the
    trajectory is the same physics for any skin; the default is the fastest measured
    for the paper's case), method ('euler', the paper's, or 'heun'), stability
    ('error' refuses a dt above the wall/obstacle bound 2 zeta/K and warns above the
    contact estimate; 'warn' only warns; 'off' checks nothing: pyflow.engine.stability),
    cg_maxiter (the friction solve's iteration bound, b > 0 only), monitor and
    sort_every (how often the kernels' storage is re-sorted by cell for locality;
    None: pyflow.engine.order's default for N)."""

    skin: float = key(0.3, lo=0.0, lo_open=True, unit="sigma-bar",
                      doc="Verlet skin (numerics only)")
    method: str = key("euler", "choice", choices=tuple(METHODS),
                      doc="the integrator (the paper's: euler)")
    stability: str = key("error", "choice", choices=STABILITY_MODES,
                         doc="what a dt above the stability bound does (docs/stability.md)")
    cg_maxiter: int = key(CG_MAXITER, "int", lo=1, doc="the friction solve's iteration "
                                                       "bound", canon="changed")
    monitor: Monitor = field(default_factory=Monitor)
    sort_every: int | None = key(None, "int", lo=0, optional=True,
                                 allowed=f"integer >= 0 (0: never), or None (the default: "
                                 f"{SORT_EVERY} from N = {SORT_MIN_N:,} on, else never)",
                                 doc=(
        "steps between re-sorts of the disks' storage by cell (numerics only: memory "
        "locality; labels stay: pyflow.engine.order)"))

    def __post_init__(self):
        check_record(self)
        if not isinstance(self.monitor, Monitor):
            try:
                object.__setattr__(self, "monitor", Monitor.of(self.monitor))
            except TypeError:
                raise InvalidValue(f"monitor = {self.monitor!r} is invalid: allowed a "
                                   "Monitor or a dict of its keys", key="monitor") from None

    def replace(self, **changes) -> "Numerics":
        return dataclasses.replace(self, **changes)
