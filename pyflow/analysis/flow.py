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

__all__ = ["wilson_interval", "critical_force", "flow_curve", "fc_text",
           "likelihood_critical_force", "LR_THRESHOLD", "LAPSE"]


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


# ---- the drive search's estimator: a probit in log10 f_ext, likelihood-ratio interval --

#: the deviance threshold of the likelihood-ratio interval.  chi^2_1(0.95) = 3.84 is
#: the asymptotic value; with ~100 runs, most of them placed near f_c by the search,
#: it covered the true f_c in 93% to 94% of the oracle's searches, so the threshold is
#: raised to 5.5, which covered 95% to 98% over widths 0 (a step) to 0.3 decades
#: (docs/ensemble.md, "Drive search"; tests/ensemble/test_search.py checks it on 1,000 searches)
LR_THRESHOLD = 5.5
#: the widths s (decades of f_ext) the profile likelihood maximises over: 1e-4 (a step
#: to within the drives' resolution) to 3 decades (no dependence on the drive)
_S_GRID = np.logspace(-4.0, math.log10(3.0), 28)
#: how far (decades) beyond the outermost drives the interval may reach before an end
#: is called open
_MARGIN = 0.5


#: the lapse rate of the flow model: a run's verdict is the other one with probability
#: LAPSE / 2 whatever the drive, P = LAPSE / 2 + (1 - LAPSE) Phi(z).  Some runs are odd
#: (at phi = 1.2, N = 900 one run of 12 at f_ext = 1e-4, six times below f_c, creeps and
#: is undecided, counted as flowing): without a lapse one such run forces the probit
#: wide and the interval with it, and a 2% lapse in the oracle's verdicts brought the
#: step's coverage down to 88%; with LAPSE = 0.02 it covered 96% to 100% with and
#: without lapses (docs/ensemble.md, "Drive search").  Symmetric, so P = 1/2 at f_c.
LAPSE = 0.02


def _loglik(m, ls, x, k, n) -> np.ndarray:
    """log-likelihood at centres m (M,) and widths 10**ls (M, S): (M, S)."""
    from scipy.special import ndtr
    z = (x[None, None, :] - m[:, None, None]) / (10.0 ** ls)[:, :, None]
    # the lapse keeps P within [LAPSE / 2, 1 - LAPSE / 2]: its logs need no tail care,
    # and the lapse is symmetric, so the other verdict's probability is 1 - P
    p = LAPSE / 2 + (1.0 - LAPSE) * ndtr(z)
    return (k * np.log(p) + (n - k) * np.log1p(-p)).sum(-1)


def _profile(m, x, k, n) -> np.ndarray:
    """max over s of the log-likelihood of P(flow | f) = Phi((log10 f - m) / s) at each m:
    the best of the s grid, then of a finer grid between its two neighbours, then the
    parabola through the best fine value and its neighbours (equal steps in log s)."""
    m = np.atleast_1d(np.asarray(m, np.float64))
    ls0 = np.log10(_S_GRID)
    ll = _loglik(m, np.broadcast_to(ls0, (len(m), len(ls0))), x, k, n)
    j = np.clip(ll.argmax(1), 1, len(ls0) - 2)
    h = ls0[1] - ls0[0]
    ls = ls0[j][:, None] + np.linspace(-h, h, 11)[None, :]
    ll = _loglik(m, ls, x, k, n)
    j = np.clip(ll.argmax(1), 1, ls.shape[1] - 2)
    r = np.arange(len(m))
    a, b, c = ll[r, j - 1], ll[r, j], ll[r, j + 1]
    den = a - 2 * b + c
    top = np.where(den < 0, b - 0.125 * (a - c) ** 2 / np.where(den < 0, den, -1.0), b)
    return np.maximum(ll.max(1), np.minimum(top, b + 1.0))


def _separated(x, k, n):
    """(a, b): the drives either side of a clean step (every run arrested at and below
    a, every run flowing at and above b), or None."""
    for i in range(len(x) - 1):
        if np.all(k[:i + 1] == 0) and np.all(k[i + 1:] == n[i + 1:]):
            return float(x[i]), float(x[i + 1])
    return None


def _refine_max(a, b, x, k, n) -> tuple[float, float]:
    """The profile likelihood's top between a and b (log10 f_c): two rounds of a
    33-point grid, each round around the best point of the one before."""
    best = (a, -np.inf)
    for _ in range(2):
        g = np.linspace(a, b, 33)
        pg = _profile(g, x, k, n)
        t = int(np.argmax(pg))
        best = max(best, (float(g[t]), float(pg[t])), key=lambda v: v[1])
        h = g[1] - g[0]
        a, b = g[t] - h, g[t] + h
    return best


def _deviance_crossing(a, b, pmax, threshold, x, k, n) -> float:
    """Where the deviance 2 (pmax - profile) crosses the threshold between a (inside)
    and b (outside): two rounds of a 33-point grid, then linear interpolation."""
    for _ in range(2):
        g = np.linspace(a, b, 33)
        dev = 2.0 * (pmax - _profile(g, x, k, n)) - threshold
        out_ = np.flatnonzero(dev > 0)
        if len(out_) == 0:
            return float(b)
        t = int(out_[0])
        if t == 0:
            return float(g[0])
        a, b = g[t - 1], g[t]
    d0, d1 = dev[t - 1], dev[t]
    return float(a + (b - a) * (-d0) / (d1 - d0)) if d1 != d0 else float(b)


def likelihood_critical_force(f_ext, flowing, total, threshold: float = LR_THRESHOLD) -> dict:
    """{'f_c', 'low', 'high', 'below_range', 'above_range'}: the flow probability
    modelled as a probit in log10 f_ext with a small lapse, P = LAPSE / 2 + (1 - LAPSE)
    Phi((log10 f - log10 f_c) / s) with the width s >= 0 free (s -> 0: a step), fitted
    by maximum likelihood to the counts
    (flowing of total at each drive); the interval is {f_c : 2 (max l - max_s l(f_c, s))
    <= threshold} (profile likelihood ratio).  At a clean step (every run arrested below
    a drive gap, every run flowing above it) f_c is the gap's geometric midpoint.
    As the fixed scan's estimator (critical_force): a flow fraction >= 1/2 at the
    smallest drive is 'below_range' (f_c NaN), one < 1/2 at the largest 'above_range';
    an end beyond the drives by more than half a decade is open (NaN).  The drive
    search's estimator (pyflow.ensemble.search), and the f_c of every searched line."""
    f = np.asarray(f_ext, np.float64)
    k = np.asarray(flowing, np.float64)
    n = np.asarray(total, np.float64)
    keep = n > 0
    f, k, n = f[keep], k[keep], n[keep]
    nan = math.nan
    out = {"f_c": nan, "low": nan, "high": nan, "below_range": False, "above_range": False}
    if len(f) == 0:
        return out
    if np.any(f <= 0):
        raise ValueError("f_ext values must be > 0 for a log-axis fit")
    o = np.argsort(f)
    x, k, n = np.log10(f[o]), k[o], n[o]
    if k[0] / n[0] >= 0.5:
        out["below_range"] = True
        return out
    if k[-1] / n[-1] < 0.5:
        out["above_range"] = True
        return out
    lo, hi = x[0] - _MARGIN, x[-1] + _MARGIN
    m = np.unique(np.concatenate([np.linspace(lo, hi, 61)] +
                                 [np.linspace(a, b, 8) for a, b in zip(x[:-1], x[1:])]))
    P = _profile(m, x, k, n)
    sep = _separated(x, k, n)

    i0 = int(np.argmax(P))
    if sep is None:
        mhat, pmax = _refine_max(m[max(i0 - 1, 0)], m[min(i0 + 1, len(m) - 1)], x, k, n)
        if pmax < P[i0]:
            mhat, pmax = float(m[i0]), float(P[i0])
    else:
        mhat = 0.5 * (sep[0] + sep[1])
        pmax = max(float(P.max()), float(_profile(mhat, x, k, n)[0]))

    inside = np.flatnonzero(2.0 * (pmax - P) <= threshold)
    if len(inside) == 0:            # the interval is narrower than the grid's spacing
        inside = np.array([min(int(np.searchsorted(m, mhat)), len(m) - 1)])
    i, j = int(inside[0]), int(inside[-1])
    low = high = nan
    if i > 0:
        low = _deviance_crossing(min(m[i], mhat), m[i - 1], pmax, threshold, x, k, n)
    if j < len(m) - 1:
        high = _deviance_crossing(max(m[j], mhat), m[j + 1], pmax, threshold, x, k, n)
    out.update(f_c=float(10 ** mhat), low=nan if math.isnan(low) else float(10 ** low),
               high=nan if math.isnan(high) else float(10 ** high))
    return out
