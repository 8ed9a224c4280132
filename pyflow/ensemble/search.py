"""The drive search: f_c of one line of parameters to a stated precision with the
fewest runs (the `[search]` table of CONFIG.toml; docs/ensemble.md, "Drive search").

A search probes one drive at a time with `runs` realizations; the next drive is a pure
function of the verdicts so far (decide), so the drives and f_c depend only on the
seeds: the same for any number of ranks, any scheduling order and any resume.

The rule, in decades x = log10 f_ext, on a grid of step g = log10(1 + rel_width) / 4
anchored at the bracket's low end (so revisited drives are the same numbers):
1. probe the bracket's low end, then its high end (the low end first: its runs mostly
   arrest early, the cheapest probe); a flow fraction >= 1/2 at the low end reports
   f_c below the bracket, one < 1/2 at the high end f_c above it, at once;
2. otherwise fit the verdicts (analysis.flow.likelihood_critical_force: a probit in x,
   width free, profile likelihood-ratio interval) and stop when the interval lies within
   f_c (1 +- rel_width) ('converged'), or after max_drives probes ('budget');
3. else probe: at a clean step (every run arrested below a gap, every run flowing above)
   the gap's midpoint (bisection); otherwise the midpoint of the wider half of the
   interval, [low, f_c] or [f_c, high] (an open end: the bracket's).  A drive probed
   before gets `runs` more realizations.
With `screen` < runs (optional), a new drive is probed first with `screen` runs.  If they
all flow or all arrest and the drive lies beyond a factor (1 + rel_width)^2 of the fit's
f_c (or no fit exists yet: the bracket's ends), the probe stands as it is: far from f_c
more runs would say the same.  Otherwise (mixed verdicts, or a drive near f_c) the same
drive gets the other runs - screen realizations before anything else is decided (a
top-up: it completes the probe and does not count toward max_drives).  On the oracle
(tests/ensemble/test_search.py) screen = 4 of runs = 12 halves the runs at the same coverage.
Undecided runs count as flowing (as the fixed scan counts them); failed and unstable
runs are left out of the counts.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..analysis.ensemble import FLOWING
from ..analysis.flow import likelihood_critical_force

#: a unanimous screen within a factor (1 + rel_width)^NEAR of the estimate is topped up
NEAR = 2.0

__all__ = ["SearchSpec", "Probe", "Decision", "LineSearch", "decide", "oracle_search"]


@dataclass(frozen=True)
class SearchSpec:
    """The `[search]` table: the bracket (f_lo, f_hi), rel_width, runs, max_drives and
    screen (None: every probe runs `runs` realizations at once)."""

    f_lo: float
    f_hi: float
    rel_width: float = 0.1
    runs: int = 12
    max_drives: int = 12
    screen: int | None = None

    @property
    def first_runs(self) -> int:
        """The realizations of a new drive's first probe."""
        return self.runs if self.screen is None else min(self.screen, self.runs)

    @property
    def step(self) -> float:
        """The drive grid's step in decades."""
        return math.log10(1.0 + self.rel_width) / 4.0

    @property
    def top(self) -> int:
        """The grid index of the bracket's high end (its low end is 0)."""
        return int(math.ceil((math.log10(self.f_hi) - math.log10(self.f_lo)) / self.step
                             - 1e-9))

    def drive(self, i: int) -> float:
        """f_ext of grid index i (the bracket's ends exactly at 0 and top)."""
        if i == 0:
            return float(self.f_lo)
        if i == self.top:
            return float(self.f_hi)
        return float(10.0 ** (math.log10(self.f_lo) + i * self.step))

    def index(self, x: float) -> int:
        """The grid index nearest to x = log10 f, inside the bracket."""
        i = int(round((x - math.log10(self.f_lo)) / self.step))
        return min(max(i, 0), self.top)

    def index_of(self, f_ext: float) -> int | None:
        """The grid index whose drive is f_ext (to rounding), or None."""
        i = self.index(math.log10(f_ext))
        for j in (i, i - 1, i + 1, self.top):
            if 0 <= j <= self.top and math.isclose(self.drive(j), f_ext, rel_tol=1e-12):
                return j
        return None


@dataclass(frozen=True)
class Probe:
    """One probe: `runs` realizations r0 .. r0 + runs - 1 at grid index i."""

    i: int
    r0: int
    runs: int


@dataclass(frozen=True)
class Decision:
    """The state after a completed probe (or before the first): the estimate and the
    next probe, or why the search stopped ('converged', 'budget', 'below', 'above')."""

    probes: int                   # completed probes (a screen's top-up not counted)
    f_c: float
    low: float
    high: float
    next: Probe | None
    stopped: str = ""             # '' while the search goes on

    @property
    def done(self) -> bool:
        return self.next is None


def _counts(spec: SearchSpec, done: list[tuple[Probe, int, int]]):
    """{grid index: [flowing, decided]} over the completed probes."""
    c: dict[int, list[int]] = {}
    for p, k, n in done:
        a = c.setdefault(p.i, [0, 0])
        a[0] += k
        a[1] += n
    return c


def decide(spec: SearchSpec, done: list[tuple[Probe, int, int]]) -> Decision:
    """The decision after the completed probes `done` [(Probe, flowing, decided)]: a
    pure function of the counts (the module docstring's rule)."""
    nan = math.nan
    counts = _counts(spec, done)
    used = {i: 0 for i in counts}
    for p, _, _ in done:
        used[p.i] = max(used[p.i], p.r0 + p.runs)
    first = spec.first_runs

    def probe(i):
        return Probe(i, used[i], spec.runs) if i in used else Probe(i, 0, first)
    n_top = sum(_is_top_up(spec, done, j) for j in range(len(done)))
    if done and first < spec.runs:
        p, k, n = done[-1]
        if p == Probe(p.i, 0, first) and 0 < k < n:        # a mixed screen: top it up
            return Decision(len(done) - n_top, nan, nan, nan,
                            Probe(p.i, first, spec.runs - first))
    n_done = len(done) - n_top                             # probes toward max_drives
    if 0 not in counts or counts[0][1] == 0:
        if n_done >= spec.max_drives:
            return Decision(n_done, nan, nan, nan, None, "budget")
        return Decision(n_done, nan, nan, nan, probe(0))
    k0, n0 = counts[0]
    if k0 / n0 >= 0.5:
        return Decision(n_done, nan, nan, nan, None, "below")
    if spec.top not in counts or counts[spec.top][1] == 0:
        if n_done >= spec.max_drives:
            return Decision(n_done, nan, nan, nan, None, "budget")
        return Decision(n_done, nan, nan, nan, probe(spec.top))
    k1, n1 = counts[spec.top]
    if k1 / n1 < 0.5:
        return Decision(n_done, nan, nan, nan, None, "above")
    idx = sorted(i for i in counts if counts[i][1] > 0)
    f = [spec.drive(i) for i in idx]
    k = [counts[i][0] for i in idx]
    n = [counts[i][1] for i in idx]
    fc = likelihood_critical_force(f, k, n)
    m, low, high = fc["f_c"], fc["low"], fc["high"]
    last = done[-1][0]
    if first < spec.runs and last == Probe(last.i, 0, first):
        # a unanimous screen near the estimate could be where f_c is: top it up
        f_i = spec.drive(last.i)
        if abs(math.log10(f_i / m)) <= NEAR * math.log10(1 + spec.rel_width):
            return Decision(n_done, m, low, high, Probe(last.i, first, spec.runs - first))
    r = spec.rel_width
    if (not math.isnan(low) and not math.isnan(high) and high <= m * (1 + r) * (1 + 1e-12)
            and low >= m * (1 - r) * (1 - 1e-12)):
        return Decision(n_done, m, low, high, None, "converged")
    if n_done >= spec.max_drives:
        return Decision(n_done, m, low, high, None, "budget")
    return Decision(n_done, m, low, high, probe(spec.index(_next_x(spec, idx, k, n, m, low,
                                                                   high))))


def _next_x(spec: SearchSpec, idx, k, n, m, low, high) -> float:
    """log10 of the next drive: a clean step's midpoint (every run arrested below a
    gap, every run flowing above it), else halfway from f_c to the wider side of its
    interval (the bracket's end where the interval is open)."""
    lx = math.log10
    xm = lx(m)
    xl = lx(spec.f_lo) if math.isnan(low) else lx(low)
    xh = lx(spec.f_hi) if math.isnan(high) else lx(high)
    ka, kn = np.asarray(k), np.asarray(n)
    step = None
    for a in range(len(idx) - 1):
        if np.all(ka[:a + 1] == 0) and np.all(ka[a + 1:] == kn[a + 1:]):
            step = (idx[a], idx[a + 1])
    if step is not None:
        return 0.5 * (lx(spec.drive(step[0])) + lx(spec.drive(step[1])))
    if xm - xl >= xh - xm:
        return 0.5 * (xl + xm)
    return 0.5 * (xm + xh)


def _is_top_up(spec: SearchSpec, done: list, j: int) -> bool:
    """Whether completed probe j tops up the mixed screen just before it."""
    first = spec.first_runs
    if j == 0 or first >= spec.runs:
        return False
    p, q = done[j][0], done[j - 1][0]
    return q == Probe(p.i, 0, first) and p == Probe(p.i, first, spec.runs - first)


def verdict_counts(statuses, strict: bool = False) -> tuple[int, int]:
    """(flowing, decided) of a probe's statuses: undecided counts as flowing unless
    strict; failed and unstable runs are left out."""
    flow = ("flowing",) if strict else FLOWING
    k = sum(s in flow for s in statuses)
    n = sum(s in FLOWING + ("arrested",) for s in statuses)
    return k, n


@dataclass
class LineSearch:
    """The search of one line, replayed from the verdicts known so far.

    verdicts: {(grid index, realization): status}.  After replay(), `decisions` holds
    one Decision per completed probe (the first: before any probe), `pending` the probe
    whose verdicts are not all in (None when the search stopped)."""

    spec: SearchSpec
    decisions: list = field(default_factory=list)
    completed: list = field(default_factory=list)     # [(Probe, flowing, decided)]
    pending: Probe | None = None

    def replay(self, verdicts: dict) -> None:
        """The decisions from the start, on these verdicts."""
        self.decisions, self.completed, self.pending = [], [], None
        self.advance(verdicts)

    def advance(self, verdicts: dict) -> None:
        """Continue from the pending probe with more verdicts (the same decisions as a
        replay from the start: each is a function of the completed probes only)."""
        while True:
            if self.pending is None:
                if self.decisions and self.last.done:
                    return
                d = decide(self.spec, self.completed)
                self.decisions.append(d)
                if d.done:
                    return
                self.pending = d.next
            p = self.pending
            stats = [verdicts.get((p.i, r)) for r in range(p.r0, p.r0 + p.runs)]
            if any(s is None for s in stats):
                return
            self.completed.append((p, *verdict_counts(stats)))
            self.pending = None

    @property
    def last(self) -> Decision:
        return self.decisions[-1]

    @property
    def done(self) -> bool:
        return bool(self.decisions) and self.last.done

    def drives(self) -> list[int]:
        """The distinct grid indices probed or pending, in order of first probe (a
        drive's position in this list is its cell within the line)."""
        out = []
        for p in [p for p, _, _ in self.completed] + ([self.pending] if self.pending else []):
            if p.i not in out:
                out.append(p.i)
        return out


def oracle_search(spec: SearchSpec, p_flow, rng: np.random.Generator) -> tuple[Decision, int]:
    """One search against a synthetic oracle (no kernel): each run at drive f flows
    with probability p_flow(f), drawn from rng.  Returns (final Decision, runs spent)."""
    verdicts: dict = {}
    s = LineSearch(spec)
    while True:
        s.advance(verdicts)
        if s.done:
            return s.last, sum(p.runs for p, _, _ in s.completed)
        p = s.pending
        q = p_flow(spec.drive(p.i))
        for r, u in zip(range(p.r0, p.r0 + p.runs), rng.random(p.runs)):
            verdicts[(p.i, r)] = "flowing" if u < q else "arrested"
