"""Flow fraction against f_ext, and the critical force f_c (yield drag).

Estimator (docs/analysis.md): f_c is where the flow fraction crosses 1/2 on a log axis,
by linear interpolation in log10 f_ext between the last point below 1/2 and the first at
or above it.  Its interval comes from the 95% Wilson bands: the crossing of the upper
band gives the low end, that of the lower band the high end.  An end that the scanned
range does not reach is NaN (open); with no crossing at all f_c is NaN.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["wilson_interval", "critical_force", "flow_curve", "fc_text"]


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95% Wilson score interval of a binomial proportion k/n."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # the exact ends at k = 0 and k = n (rounding would leave 1e-17 off them)
    lo = 0.0 if k == 0 else max(0.0, mid - half)
    hi = 1.0 if k == n else min(1.0, mid + half)
    return (lo, hi)


def _crossing(logf, y) -> float:
    for a in range(len(y) - 1):
        if y[a] < 0.5 <= y[a + 1]:
            u = (0.5 - y[a]) / (y[a + 1] - y[a])
            return float(10 ** (logf[a] + u * (logf[a + 1] - logf[a])))
    if len(y) and y[0] >= 0.5:
        return -math.inf                      # already flowing at the smallest f_ext
    return math.nan


def flow_curve(f_ext, flowing, total):
    """Sorted (f, fraction, low, high) arrays from counts per f_ext."""
    f = np.asarray(f_ext, dtype=np.float64)
    o = np.argsort(f)
    k = np.asarray(flowing)[o]
    n = np.asarray(total)[o]
    frac = np.where(n > 0, k / np.maximum(n, 1), np.nan)
    ci = np.array([wilson_interval(int(a), int(b)) for a, b in zip(k, n)])
    return f[o], frac, ci[:, 0], ci[:, 1]


def critical_force(f_ext, flowing, total) -> dict:
    """{'f_c', 'low', 'high'} from flow counts per f_ext (see the module docstring)."""
    f, frac, lo, hi = flow_curve(f_ext, flowing, total)
    if np.any(f <= 0):
        raise ValueError("f_ext values must be > 0 for a log-axis crossing")
    lf = np.log10(f)
    fc = _crossing(lf, frac)
    low = _crossing(lf, hi)
    high = _crossing(lf, lo)
    clean = lambda v: math.nan if v == -math.inf else v  # noqa: E731
    return {"f_c": clean(fc), "low": clean(low), "high": clean(high),
            "below_range": fc == -math.inf}


def fc_text(fc: dict, digits: int = 3, brackets: bool = False,
            scan: str = "scan") -> str:
    """critical_force's result as text, 'f_c (low to high)' (or 'f_c [low, high]'
    with brackets) in `digits` significant digits, open ends said as such, and 'below
    the scan' / 'above the scan' when the step is outside it (`scan` names it).  The
    one formatter of f_c: docs/convergence.md's tables and docs/results.md's f_c lines
    differ only in these arguments."""
    if fc.get("below_range"):
        return f"below the {scan}"
    if math.isnan(fc["f_c"]):
        return f"above the {scan}"
    lo = "open" if math.isnan(fc["low"]) else f"{fc['low']:.{digits}g}"
    hi = "open" if math.isnan(fc["high"]) else f"{fc['high']:.{digits}g}"
    if brackets:
        return f"{fc['f_c']:.{digits}g} [{lo}, {hi}]"
    return f"{fc['f_c']:.{digits}g} ({lo} to {hi})"
