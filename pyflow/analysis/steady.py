"""The steady-state window of an energy trace.

Rule (docs/analysis.md): MSER, the marginal standard error rule (White 1997) for the
initial transient: over truncation points d in the first half of the trace, choose the
d that minimises the squared standard error of the mean of what remains,
    MSER(d) = sum_{k >= d} (E_k - mean_{k >= d} E)^2 / (n - d)^2.
The window is [t_d, t_end].  It adapts to stepwise traces (plateaus after
rearrangements) where a fixed band around the late mean would discard good data.
The window is called stationary when a linear fit to 10 batch means of it has a slope
within 3 standard errors of zero.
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
    # tail sums from each d to the end (about the mean: keeps flat traces exact)
    c = e - e.mean()
    s1 = np.cumsum(c[::-1])[::-1]
    s2 = np.cumsum((c * c)[::-1])[::-1]
    m = n - np.arange(n)
    var_sum = s2 - s1 * s1 / m                       # sum of squared deviations
    mser = var_sum / (m * m)
    d = int(np.argmin(mser[: n // 2 + 1]))
    w = e[d:]
    mu = float(w.mean())
    # stationary: no significant trend in the window, by a linear fit to 10 batch means
    # (batch means tame the autocorrelation; |slope| within 3 standard errors of 0)
    stationary = True
    if len(w) >= 20:
        parts = np.array_split(np.arange(len(w)), 10)
        bm = np.array([w[ix].mean() for ix in parts])
        tm = np.array([t[d:][ix].mean() for ix in parts])
        slope, icpt = np.polyfit(tm, bm, 1)
        res = bm - (slope * tm + icpt)
        se = np.sqrt(np.sum(res**2) / (len(bm) - 2) / np.sum((tm - tm.mean()) ** 2))
        stationary = bool(abs(slope) <= 3 * se + 1e-15 * (abs(mu) + 1e-300) / (tm[-1] - tm[0]))
    return {"t_start": float(t[d]), "t_end": float(t[-1]), "index": d, "mean": mu,
            "std": float(w.std()), "stationary": bool(stationary)}
