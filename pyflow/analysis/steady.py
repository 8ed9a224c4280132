"""The steady-state window of an energy trace.

Rule (docs/analysis.md): MSER, the marginal standard error rule (White 1997) for the
initial transient: over truncation points d in the first half of the trace, choose the
d that minimises the squared standard error of the mean of what remains,
    MSER(d) = sum_{k >= d} (E_k - mean_{k >= d} E)^2 / (n - d)^2.
The window is [t_d, t_end].  It adapts to stepwise traces (plateaus after
rearrangements) where a fixed band around the late mean would discard good data.
The trace is called stationary when the means of the window's two halves agree within
3 standard errors (the standard error estimated from 10 batch means).
"""
from __future__ import annotations

import numpy as np

__all__ = ["steady_window"]


def steady_window(t, energy) -> dict:
    t = np.asarray(t, dtype=np.float64)
    e = np.asarray(energy, dtype=np.float64)
    if t.shape != e.shape or t.ndim != 1 or len(t) < 8:
        raise ValueError("steady_window needs t and energy of equal length >= 8")
    n = len(e)
    # tail sums from each d to the end
    s1 = np.cumsum(e[::-1])[::-1]
    s2 = np.cumsum((e * e)[::-1])[::-1]
    m = n - np.arange(n)
    var_sum = s2 - s1 * s1 / m                       # sum of squared deviations
    mser = var_sum / (m * m)
    d = int(np.argmin(mser[: n // 2 + 1]))
    w = e[d:]
    mu = float(w.mean())
    half = len(w) // 2
    b = np.array_split(w, 10) if len(w) >= 20 else [w]
    se = float(np.std([x.mean() for x in b], ddof=1) / np.sqrt(len(b))) if len(b) > 1 else 0.0
    stationary = abs(w[:half].mean() - w[half:].mean()) <= 3 * np.sqrt(2) * se + 1e-300 \
        if half else True
    return {"t_start": float(t[d]), "t_end": float(t[-1]), "index": d, "mean": mu,
            "std": float(w.std()), "stationary": bool(stationary)}
