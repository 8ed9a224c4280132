"""Paired comparisons of the arrest/flow verdicts between numerical settings
(docs/convergence.md): the same initial states (a cell's seed does not depend on dt,
cg_tol or the method: pyflow/ensemble/config.py SEED_FREE) run or read under two
settings, compared run by run.

A *verdict map* is {(f_ext, realization): status} for one setting (statuses as in
pyflow.analysis.ensemble: flowing and undecided count as flow, arrested as not,
unstable and failed are left out of the flow fraction).  The numbers built on it:

- critical_force_of: f_c with its Wilson interval, pyflow.analysis.flow.critical_force
  on the map's counts: the same numbers as line_critical_force on the cells of that
  setting (the summary's f_c line; tests/ensemble/test_convergence_rules.py checks they agree);
- paired_changes: how many pairs change from flow to arrest or back between two maps;
- fc_shift: f_c of one map relative to a reference, with a paired bootstrap interval:
  resampling the realizations of each drive with replacement, the same draws in both
  maps (a pair stays a pair), 95% percentile interval of f_c / f_c_ref.
"""
from __future__ import annotations

import math

import numpy as np

from .ensemble import DECIDED, FLOWING
from .flow import critical_force, wilson_interval

__all__ = ["verdict_counts", "critical_force_of", "paired_changes", "fc_shift"]


def verdict_counts(verdicts: dict) -> tuple[list, list, list]:
    """(f_ext values sorted, flowing runs, decided runs) of a verdict map."""
    fs = sorted({f for f, _ in verdicts})
    k = [sum(1 for (g, _), s in verdicts.items() if g == f and s in FLOWING) for f in fs]
    n = [sum(1 for (g, _), s in verdicts.items() if g == f and s in DECIDED) for f in fs]
    return fs, k, n


def critical_force_of(verdicts: dict) -> dict:
    """{'f_c', 'low', 'high', 'below_range'} of a verdict map (module docstring)."""
    return critical_force(*verdict_counts(verdicts))


def paired_changes(a: dict, b: dict) -> dict:
    """Pairs decided in both maps whose flow/arrest verdict differs: {'pairs',
    'changed', 'low', 'high' (Wilson 95% of the changed fraction), 'by_drive': {f_ext:
    (pairs, changed)}, 'to_flow' (arrested in b, flowing in a), 'to_arrest'}."""
    common = sorted(k for k in a.keys() & b.keys() if a[k] in DECIDED and b[k] in DECIDED)
    by: dict = {}
    up = down = 0
    for key in common:
        fa, fb = a[key] in FLOWING, b[key] in FLOWING
        p, c = by.get(key[0], (0, 0))
        by[key[0]] = (p + 1, c + (fa != fb))
        up += fa and not fb
        down += fb and not fa
    n, ch = len(common), up + down
    lo, hi = wilson_interval(ch, n)
    return {"pairs": n, "changed": ch, "low": lo, "high": hi, "by_drive": by,
            "to_flow": up, "to_arrest": down}


def fc_shift(a: dict, ref: dict, n_boot: int = 2000, seed: int = 0) -> dict:
    """f_c(a) / f_c(ref) with its paired bootstrap 95% interval (module docstring):
    {'ratio', 'low', 'high', 'open': fraction of resamples without a crossing in one
    of the maps}.  Only pairs decided in both maps enter.  An interval is NaN when
    more than 2.5% of the resamples have no crossing (the end is not resolved)."""
    if n_boot < 100:
        raise ValueError(f"n_boot = {n_boot}: allowed range n_boot >= 100")
    common = [k for k in a.keys() & ref.keys() if a[k] in DECIDED and ref[k] in DECIDED]
    fs = sorted({f for f, _ in common})
    reals = {f: sorted(r for g, r in common if g == f) for f in fs}
    fa = np.array([[a[(f, r)] in FLOWING for r in reals[f]] for f in fs], dtype=object)
    fr = np.array([[ref[(f, r)] in FLOWING for r in reals[f]] for f in fs], dtype=object)

    def fc(flags, draw):
        k = [int(np.sum(np.asarray(flags[i], bool)[d])) for i, d in enumerate(draw)]
        return critical_force(fs, k, [len(d) for d in draw])["f_c"]
    whole = [np.arange(len(reals[f])) for f in fs]
    c_a, c_r = fc(fa, whole), fc(fr, whole)
    ratio = c_a / c_r if c_r > 0 else math.nan
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_boot):
        draw = [rng.integers(0, len(reals[f]), len(reals[f])) for f in fs]
        x, y = fc(fa, draw), fc(fr, draw)
        out.append(x / y if (math.isfinite(x) and math.isfinite(y) and y > 0) else math.nan)
    out = np.asarray(out)
    bad = float(np.mean(~np.isfinite(out)))
    if bad > 0.025:
        lo = hi = math.nan
    else:
        # the few resamples without a crossing (at most 2.5%) are left out
        lo, hi = np.nanpercentile(out, [2.5, 97.5])
    return {"ratio": ratio, "low": float(lo), "high": float(hi), "open": bad}
