"""Arrested, flowing or undecided: the paper's criterion made precise.

The paper calls a run arrested when its total potential energy becomes strictly
constant at long times (section "Results: Effect of External Driving").  An arrested
state is a fixed point of the overdamped dynamics (all forces balance), so here a run
is **arrested at time t** when, over the window [t - W, t] of the energy samples,

  1. the energy is constant to a relative tolerance:
         max E - min E <= energy_rtol * |mean E|, and
  2. no particle moved more than disp_tol:  the sum over the window's sample
     intervals of the largest single-particle displacement (an upper bound of the
     largest displacement over the window) is <= disp_tol.

Both are needed: a crystal can slide at nearly constant energy (1 fails to see the
flow, 2 sees it), and condition 1 guards against a displacement bound met by chance
during a slow avalanche.  The arrest time recorded is t - W, the start of the first
quiet window; the run stops at the end of the chunk in which the test first passes.

A run that is not arrested by t_max is **flowing** when its mean velocity along the
drive over the last window is at least flow_vfrac * |f_ext| / zeta, and
**undecided** otherwise (a slowly relaxing, still decaying energy with no net flux
is not flow).  Defaults are justified by measurements in docs/arrest.md.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from ..schema import check_record, key

__all__ = ["ArrestRule", "first_arrest", "final_status"]


@dataclass(frozen=True)
class ArrestRule:
    """The arrest rule ([arrest] of the config; docs/arrest.md)."""

    window: float = key(1000.0, lo=0.0, lo_open=True, allowed="> 0, whole energy samples",
                        unit="t0", doc="the arrest rule's window W (docs/arrest.md)")
    energy_rtol: float = key(1e-10, lo=0.0, lo_open=True, doc=(
        "max E - min E over the window below this times |mean E|"))
    disp_tol: float = key(1e-7, lo=0.0, lo_open=True, unit="sigma-bar", doc=(
        "the summed largest displacement over the window below this"))
    flow_vfrac: float = key(0.05, lo=0.0, lo_open=True, doc=(
        "a run not arrested at t_max is flowing when its mean v_x >= this times |f_ext| / "
        "zeta, else undecided"))

    def __post_init__(self):
        check_record(self, "arrest")


def first_arrest(energy: np.ndarray, max_disp: np.ndarray, m: int, rule: ArrestRule,
                 start: int = 0) -> int | None:
    """Index k >= start of the first sample that closes a quiet window of m sample
    intervals (samples k-m .. k), or None.  max_disp[j] is the largest displacement
    between samples j-1 and j."""
    n = len(energy)
    lo = max(start, m)
    if n <= lo:
        return None
    e = np.asarray(energy[lo - m:], dtype=np.float64)
    win = sliding_window_view(e, m + 1)                   # rows: samples k-m .. k
    spread = win.max(axis=1) - win.min(axis=1)
    scale = np.abs(win.mean(axis=1))
    ok_e = spread <= rule.energy_rtol * scale
    d = np.asarray(max_disp[lo - m + 1:], dtype=np.float64)
    c = np.concatenate([[0.0], np.cumsum(d)])
    disp = c[m:] - c[:-m]                                  # sum over intervals k-m+1 .. k
    ok = ok_e & (disp <= rule.disp_tol)
    hit = np.flatnonzero(ok)
    return int(lo + hit[0]) if hit.size else None


def final_status(v_drive: np.ndarray, m: int, f_ext: float, zeta: float,
                 rule: ArrestRule) -> str:
    """'flowing' or 'undecided' for a run that reached t_max without arresting:
    v_drive are the sampled mean velocities along the drive direction."""
    if f_ext == 0.0 or len(v_drive) == 0:
        return "undecided"
    v = float(np.mean(v_drive[-(m + 1):]))
    return "flowing" if v >= rule.flow_vfrac * abs(f_ext) / zeta else "undecided"
