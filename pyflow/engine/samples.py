"""The sample records of a run (Simulation.run) as named arrays."""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .kernels import SAMPLE
from .observables import total_energy

__all__ = ["Samples"]


@dataclass
class Samples:
    """Measurements at sampled steps, one entry per sample (arrays of equal length).

    t: time; step; max_disp: largest particle displacement since the previous sample;
    e_pair, e_wall, e_obs: potential energy parts (total: energy); drag_x, drag_y:
    force of the particles on the obstacle; v_x, v_y: mean particle velocity
    (sum of forces / (N zeta)); f_max: largest |f_i|; W_xx, W_xy, W_yy: pair virial
    sum_{i<j} r_ij,a f_ij,b (stress = -W/A; pressure (W_xx + W_yy)/(2A)); contacts:
    number of overlapping pairs; cg_iters: the friction solve's conjugate-gradient
    iterations per step since the previous sample (0 without friction, b = 0).
    """

    t: np.ndarray
    step: np.ndarray
    max_disp: np.ndarray
    e_pair: np.ndarray
    e_wall: np.ndarray
    e_obs: np.ndarray
    drag_x: np.ndarray
    drag_y: np.ndarray
    v_x: np.ndarray
    v_y: np.ndarray
    f_max: np.ndarray
    W_xx: np.ndarray
    W_xy: np.ndarray
    W_yy: np.ndarray
    contacts: np.ndarray
    cg_iters: np.ndarray

    @property
    def energy(self) -> np.ndarray:
        return total_energy(vars(self))

    def __len__(self) -> int:
        return len(self.t)

    #: SAMPLE columns stored under another name (divided by N zeta: velocities)
    RENAMED = {"sum_fx": "v_x", "sum_fy": "v_y"}

    @classmethod
    def from_records(cls, records: list[np.ndarray], N: int, zeta: float,
                     dt: float) -> "Samples":
        """From run_steps' sample columns (a list of (SAMPLE.size, k) arrays)."""
        data = np.concatenate(records, axis=1) if records else np.zeros((SAMPLE.size, 0))
        cols = {cls.RENAMED.get(k, k): v for k, v in zip(SAMPLE.names, data)}
        step = cols["step"].astype(np.int64)
        scale = 1.0 / (N * zeta)
        cols.update(t=step * dt, step=step, v_x=cols["v_x"] * scale,
                    v_y=cols["v_y"] * scale, contacts=cols["contacts"].astype(np.int64))
        return cls(**cols)


# every SAMPLE column is a Samples field (and nothing else is, but t)
assert {f.name for f in fields(Samples)} == \
    {"t"} | {Samples.RENAMED.get(k, k) for k in SAMPLE.names}
