"""The steady-state window of an energy trace.

Rule (documented in docs/analysis.md): the reference is the last half of the trace,
with mean mu and standard deviation s.  The steady state starts at the first sample
whose energy is within mu + 2 s (the transient from the Poisson start comes down from
above; for a trace that rises, within mu - 2 s).  The window is [t_start, t_end].
The trace is called stationary when the means of its third and fourth quarters agree
within 2 s.
"""
from __future__ import annotations

import numpy as np

__all__ = ["steady_window"]


def steady_window(t, energy) -> dict:
    t = np.asarray(t, dtype=np.float64)
    e = np.asarray(energy, dtype=np.float64)
    if t.shape != e.shape or t.ndim != 1 or len(t) < 8:
        raise ValueError("steady_window needs t and energy of equal length >= 8")
    half = e[len(e) // 2:]
    mu, s = float(half.mean()), float(half.std())
    if e[0] >= mu:
        inside = e <= mu + 2 * s
    else:
        inside = e >= mu - 2 * s
    k = int(np.argmax(inside))
    q = len(e) // 4
    stationary = abs(e[2 * q:3 * q].mean() - e[3 * q:].mean()) <= 2 * s + 1e-300
    return {"t_start": float(t[k]), "t_end": float(t[-1]), "index": k, "mean": mu,
            "std": s, "stationary": bool(stationary)}
