"""The drive search (f_c to a stated precision): the [search] table's checks, the
estimator against a brute-force likelihood, the interval's coverage on a synthetic
oracle, and a searched store end to end (1 rank = 2 ranks = killed and resumed, bit for
bit; the record; the summary and the figures)."""
import json
import math
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from scipy.stats import norm

from pyflow import store
from pyflow.analysis.ensemble import FLOWING, cell_summary, line_critical_force
from pyflow.analysis.flow import LAPSE, LR_THRESHOLD, likelihood_critical_force
from pyflow.ensemble.config import ConfigError, parse_config
from pyflow.ensemble.search import LineSearch, SearchSpec, decide, oracle_search, verdict_counts

from ensemble_runs import MPIRUN, assert_same, run_cli, task_arrays

SEARCH = """
[model]
N = 80
phi = [1.2, 1.4]
sigma_obs = 3.0
[search]
f_ext = [1e-4, 1e-1]
rel_width = 0.3
runs = 3
max_drives = 5
[run]
t_max = 6000.0
seed = 11
energy_every = 5.0
snapshot_every = 1000.0
checkpoint_every = 600.0
[arrest]
window = 300.0
"""


# ---- the [search] table -------------------------------------------------------------

def _edit(old, new):
    assert old in SEARCH
    return SEARCH.replace(old, new)


@pytest.mark.parametrize("text,key", [
    (_edit("f_ext = [1e-4, 1e-1]", "f_ext = [1e-1, 1e-4]"), "[search] f_ext"),
    (_edit("f_ext = [1e-4, 1e-1]", "f_ext = [1e-3, 1e-3]"), "[search] f_ext"),
    (_edit("f_ext = [1e-4, 1e-1]", "f_ext = []"), "[search] f_ext"),
    (_edit("f_ext = [1e-4, 1e-1]", "f_ext = [0.0, 1e-1]"), "[search] f_ext"),
    (_edit("f_ext = [1e-4, 1e-1]", "f_ext = [1e-4, 1e-2, 1e-1]"), "[search] f_ext"),
    (_edit("f_ext = [1e-4, 1e-1]\n", ""), "[search] f_ext"),
    (_edit("rel_width = 0.3", "rel_width = 0.0"), "[search] rel_width"),
    (_edit("rel_width = 0.3", "rel_width = -0.1"), "[search] rel_width"),
    (_edit("rel_width = 0.3", "rel_width = 1.5"), "[search] rel_width"),
    (_edit("runs = 3", "runs = 0"), "[search] runs"),
    (_edit("runs = 3", "runs = 2.5"), "[search] runs"),
    (_edit("max_drives = 5", "max_drives = 1"), "[search] max_drives"),
    (_edit("runs = 3", "runs = 3\nscreen = 0"), "[search] screen"),
    (_edit("runs = 3", "runs = 3\nscreen = 4"), "[search] screen"),
    (_edit("runs = 3", "runs = 3\nscreen = 1.5"), "[search] screen"),
    (_edit("max_drives = 5", "max_dirves = 5"), "[search] max_dirves"),
    (_edit("sigma_obs = 3.0", "sigma_obs = 3.0\nf_ext = 1e-3"), "[model] f_ext and [search]"),
    (_edit("t_max = 6000.0", "t_max = 6000.0\nrealizations = 4"),
     "[run] realizations and [search]"),
])
def test_bad_search_values_are_refused_naming_the_key(text, key):
    with pytest.raises(ConfigError) as e:
        parse_config(text)
    assert key in str(e.value)


def test_bad_search_config_touches_nothing(tmp_path):
    (tmp_path / "bad.toml").write_text(_edit("runs = 3", "runs = 0"))
    r = run_cli(["bad.toml", "-o", "bad.h5"], cwd=tmp_path)
    assert r.returncode == 2 and "[search] runs = 0 is invalid: allowed range runs >= 1" in r.stderr
    assert not (tmp_path / "bad.h5").exists()


def test_search_grid_has_the_bracket_ends_and_the_step():
    spec = SearchSpec(1e-6, 1e-2, 0.1, 12, 12)
    assert spec.drive(0) == 1e-6 and spec.drive(spec.top) == 1e-2
    steps = np.diff(np.log10([spec.drive(i) for i in range(spec.top)]))
    assert np.allclose(steps, math.log10(1.1) / 4)
    for i in (0, 1, 17, spec.top - 1, spec.top):
        assert spec.index_of(spec.drive(i)) == i
    assert spec.index_of(3.3e-5 * 1.0001) is None


# ---- the estimator ------------------------------------------------------------------

def _brute(f, k, n, threshold=LR_THRESHOLD):
    """The profile likelihood-ratio interval on a dense (m, s) grid with scipy's normal
    cdf, independent of the estimator's grid, parabola and root finding."""
    x = np.log10(f)
    k, n = np.asarray(k, float), np.asarray(n, float)
    m = np.linspace(x.min() - 0.5, x.max() + 0.5, 4001)
    s = np.logspace(-4, math.log10(3.0), 600)
    best = np.full(len(m), -np.inf)
    lapse = LAPSE
    for sv in s:
        z = (x[None, :] - m[:, None]) / sv
        p = lapse / 2 + (1 - lapse) * norm.cdf(z)
        q = lapse / 2 + (1 - lapse) * norm.cdf(-z)
        ll = (k * np.log(p) + (n - k) * np.log(q)).sum(1)
        best = np.maximum(best, ll)
    dev = 2 * (best.max() - best)
    inside = m[dev <= threshold]
    return 10 ** m[np.argmax(best)], 10 ** inside.min(), 10 ** inside.max()


@pytest.mark.parametrize("k", [[0, 2, 5, 9, 12], [0, 1, 3, 4, 10], [1, 5, 6, 8, 11]])
def test_likelihood_interval_matches_brute_force(k):
    f = np.array([1e-4, 2e-4, 4e-4, 8e-4, 1.6e-3])
    n = [12] * 5
    fc = likelihood_critical_force(f, k, n)
    m, lo, hi = _brute(f, k, n)
    assert fc["f_c"] == pytest.approx(m, rel=3e-3)
    assert fc["low"] == pytest.approx(lo, rel=3e-3)
    assert fc["high"] == pytest.approx(hi, rel=3e-3)


def test_likelihood_at_a_clean_step_is_the_gap():
    fc = likelihood_critical_force([1e-4, 3e-4, 5e-4, 1e-3], [0, 0, 12, 12], [12] * 4)
    assert fc["f_c"] == pytest.approx(math.sqrt(3e-4 * 5e-4), rel=1e-9)
    # the interval holds the whole gap (any step inside it explains the data) and
    # reaches a little beyond (a smooth curve through the end drives' zero and one)
    assert fc["low"] <= 3e-4 * 1.001 and fc["low"] > 2e-4
    assert fc["high"] >= 5e-4 * 0.999 and fc["high"] < 8e-4


def test_likelihood_outside_the_drives():
    below = likelihood_critical_force([1e-4, 1e-3], [7, 12], [12, 12])
    above = likelihood_critical_force([1e-4, 1e-3], [0, 5], [12, 12])
    assert below["below_range"] and math.isnan(below["f_c"])
    assert above["above_range"] and math.isnan(above["f_c"])
    # a flat response: the interval is open at both ends
    flat = likelihood_critical_force([1e-4, 1e-3], [5, 7], [12, 12])
    assert math.isnan(flat["low"]) and math.isnan(flat["high"])


# ---- the decisions ------------------------------------------------------------------

def test_decisions_follow_the_rule_on_a_step():
    spec = SearchSpec(1e-6, 1e-2, 0.1, 4, 20)
    fc = 3.3e-4
    done = []
    drives = []
    while True:
        d = decide(spec, done)
        if d.done:
            break
        f = spec.drive(d.next.i)
        drives.append(f)
        done.append((d.next, 4 if f > fc else 0, 4))
    assert drives[:2] == [1e-6, 1e-2]                 # the bracket's ends first
    lf = np.log10(drives)
    # then bisection: every new drive halves the gap around f_c (to the grid's step)
    lo, hi = lf[0], lf[1]
    for x in lf[2:]:
        assert abs(x - 0.5 * (lo + hi)) <= spec.step / 2 + 1e-12
        lo, hi = (x, hi) if 10 ** x < fc else (lo, x)
    assert d.stopped == "converged" and d.low <= fc <= d.high
    assert d.high <= 1.1 * d.f_c and d.low >= 0.9 * d.f_c
    assert len(drives) == 8                       # 2 ends + 6 halvings of 4 decades


@pytest.mark.parametrize("fc,stopped,probes", [(1e-7, "below", 1), (0.5, "above", 2)])
def test_threshold_outside_the_bracket_is_reported_after_the_cheapest_probes(fc, stopped,
                                                                             probes):
    spec = SearchSpec(1e-6, 1e-2, 0.1, 12, 12)
    d, runs = oracle_search(spec, lambda f: float(f > fc), np.random.default_rng(0))
    assert d.stopped == stopped and runs == 12 * probes


def test_a_revisited_drive_takes_new_realizations():
    # a bracket of three grid points: every probe after the first three revisits one
    spec = SearchSpec(1e-3, 1.2e-3, 0.5, 2, 7)
    assert spec.top == 2
    flows = {0: 0, 1: 1, 2: 2}
    done = []
    while True:
        d = decide(spec, done)
        if d.done:
            break
        done.append((d.next, flows[d.next.i], 2))
    assert len(done) >= 4
    seen = {}
    for p, _, _ in done:
        assert p.r0 == seen.get(p.i, 0) and p.runs == 2
        seen[p.i] = p.r0 + p.runs
    assert sum(seen.values()) == 2 * len(done) and max(seen.values()) > 2


def test_a_screen_stands_far_from_f_c_and_is_topped_up_near_it_or_when_mixed():
    """screen = 4 of runs = 12 on a step: the ends and the far bisections keep their 4
    unanimous runs; a drive within (1 + rel_width)^2 of the estimate after its screen
    gets the other 8 at once; a mixed screen is topped up before anything else; the
    top-ups do not count toward max_drives."""
    from pyflow.ensemble.search import Probe
    spec = SearchSpec(1e-6, 1e-2, 0.1, 12, 12, screen=4)
    fc = 3.3e-4
    done, ds = [], []
    while True:
        d = decide(spec, done)
        ds.append(d)
        if d.done:
            break
        done.append((d.next, d.next.runs if spec.drive(d.next.i) > fc else 0, d.next.runs))
    assert d.stopped == "converged" and d.low <= fc <= d.high
    assert [p.runs for p, _, _ in done[:2]] == [4, 4]
    for j, (p, k, n) in enumerate(done):
        if p.r0 == 0:
            assert p.runs == 4
            near = ds[j + 1].next is not None and ds[j + 1].next == Probe(p.i, 4, 8)
            m = ds[j + 1].f_c
            if j >= 2 and not math.isnan(m):
                assert near == (abs(math.log10(spec.drive(p.i) / m)) <= 2 * math.log10(1.1))
        else:                                 # a top-up: the same drive, right after
            assert p == Probe(done[j - 1][0].i, 4, 8) and done[j - 1][0].r0 == 0
    tops = sum(p.r0 == 4 for p, _, _ in done)
    assert 0 < tops < len(done) - 2 and d.probes == len(done) - tops
    runs = sum(p.runs for p, _, _ in done)
    assert runs < 12 * (len(done) - tops)            # fewer runs than without a screen
    # a mixed screen: topped up first, and the budget counts drives, not top-ups
    spec = SearchSpec(1e-6, 1e-2, 0.1, 12, 3, screen=4)
    done = [(Probe(0, 0, 4), 0, 4), (Probe(spec.top, 0, 4), 4, 4)]
    d = decide(spec, done)
    done.append((d.next, 2, 4))
    d = decide(spec, done)
    assert d.next == Probe(done[-1][0].i, 4, 8) and d.probes == 3
    done.append((d.next, 3, 8))
    d = decide(spec, done)
    assert d.stopped == "budget" and d.probes == 3 and len(done) == 4


def test_undecided_counts_as_flowing_and_failures_are_left_out():
    st = ["flowing", "undecided", "arrested", "failed", "unstable"]
    assert verdict_counts(st) == (2, 3)
    assert verdict_counts(st, strict=True) == (1, 3)


# ---- the interval is honest ---------------------------------------------------------

@pytest.mark.parametrize("width,lapse,searches,screen", [
    (0.0, 0.0, 1000, None), (0.05, 0.0, 1000, None), (0.0, 0.03, 300, None),
    (0.0, 0.0, 1000, 4), (0.05, 0.0, 1000, 4), (0.0, 0.03, 300, 4)])
@pytest.mark.slow
def test_the_interval_covers_the_true_f_c_in_at_least_93_percent(width, lapse, searches,
                                                                 screen):
    """Seeded searches on an oracle (no kernel): a probit in log10 f_ext of known centre
    and width (decades), the step (width 0), and the step with a lapse (a run flows
    with probability `lapse` whatever the drive: the odd creeping run); the true f_c (a
    flow probability of 1/2) is drawn over 0.6 decades.  With and without a screen of
    4 runs (measured: median runs 96, 96, 108 without; 48, 60, 48 with)."""
    spec = SearchSpec(1e-6, 1e-2, 0.1, 12, 12, screen)
    rng = np.random.default_rng(20261220 + int(width * 1000) + int(lapse * 1e4))
    covered, runs, stopped = 0, [], {}
    for _ in range(searches):
        fc = 10 ** (-3.3 + 0.6 * rng.random())
        if width == 0:
            p = lambda f, fc=fc: lapse + (1 - lapse) * float(f > fc)   # noqa: E731
        else:
            p = lambda f, fc=fc: float(norm.cdf(math.log10(f / fc) / width))  # noqa: E731
        d, n = oracle_search(spec, p, rng)
        runs.append(n)
        stopped[d.stopped] = stopped.get(d.stopped, 0) + 1
        lo = 0.0 if math.isnan(d.low) else d.low
        hi = math.inf if math.isnan(d.high) else d.high
        covered += lo <= fc <= hi
    print(f"width {width}, lapse {lapse}, screen {screen}: coverage "
          f"{covered / searches:.3f}, median runs {np.median(runs):g}, stopped {stopped}")
    assert covered >= 0.93 * searches
    assert stopped.get("converged", 0) >= 0.9 * searches
    assert np.median(runs) <= (120 if screen is None else 72)


# ---- a searched store end to end ----------------------------------------------------

@pytest.fixture(scope="module")
def searched(tmp_path_factory):
    d = tmp_path_factory.mktemp("search")
    (d / "s.toml").write_text(SEARCH)
    r1 = run_cli(["s.toml", "-o", "one.h5"], np_=1, cwd=d)
    assert r1.returncode == 0, r1.stderr
    r2 = run_cli(["s.toml", "-o", "two.h5"], np_=2, cwd=d)
    assert r2.returncode == 0, r2.stderr
    return d, r1, r2


def _record(path):
    with store.open(path) as ens:
        return [{k: v for k, v in vars(s).items() if k != "core_seconds"}
                for s in ens.searches]


@pytest.mark.mpi
@pytest.mark.slow
def test_one_and_two_ranks_search_the_same_drives_bit_for_bit(searched):
    d, r1, r2 = searched
    a, b = task_arrays(d / "one.h5"), task_arrays(d / "two.h5")
    assert_same(a, b)
    assert _record(d / "one.h5") == _record(d / "two.h5")
    assert "idle" in r2.stderr


@pytest.mark.slow
@pytest.mark.mpi
def test_the_record_is_the_replay_of_the_stored_verdicts(searched):
    """The stored decisions against a replay of the rule (LineSearch) from the verdicts
    of the task records alone; the core-seconds against the records' wall times."""
    d, _, _ = searched
    cfg = parse_config(SEARCH)
    with store.open(d / "one.h5") as ens:
        recs = list(ens)
        lines = ens.searches
    assert [s.stopped for s in lines] == ["below", "budget"]
    for s in lines:
        mine = [r for r in recs if r.cell // cfg.search.max_drives == s.line]
        verdicts = {(cfg.search.index_of(r.params.f_ext), r.realization): r.status
                    for r in mine}
        replay = LineSearch(cfg.search)
        replay.replay(verdicts)
        assert replay.done and replay.last.stopped == s.stopped
        assert [cfg.search.drive(p.i) for p, _, _ in replay.completed] == \
            [p.f_ext for p in s.probes]
        assert [(k, n) for _, k, n in replay.completed] == \
            [(p.flowing, p.decided) for p in s.probes]
        assert s.core_seconds == pytest.approx(sum(r.wall_seconds for r in mine), rel=1e-12)
        assert len(mine) == s.runs
        # the cells: the d-th distinct drive of line l is cell l * max_drives + d
        order = list(dict.fromkeys(p.f_ext for p in s.probes))
        for r in mine:
            assert r.cell == s.line * cfg.search.max_drives + order.index(r.params.f_ext)
        # realizations at one drive are distinct seeds
        keys = [r.seed_spawn_key for r in mine]
        assert len(set(keys)) == len(keys)
    last = lines[1]
    fc = likelihood_critical_force([p.f_ext for p in last.probes],
                                   [p.flowing for p in last.probes],
                                   [p.decided for p in last.probes])
    assert (last.f_c, last.low, last.high) == (fc["f_c"], fc["low"], fc["high"])


def _counts_by_hand(path, line_phi):
    """(f, flowing, decided) per drive of one line, from the raw records."""
    by = {}
    with store.open(path) as ens:
        for rec in ens:
            if rec.params.phi != line_phi:
                continue
            a = by.setdefault(rec.params.f_ext, [0, 0])
            a[0] += rec.status in FLOWING
            a[1] += rec.status in FLOWING + ("arrested",)
    f = sorted(by)
    return f, [by[x][0] for x in f], [by[x][1] for x in f]


@pytest.mark.slow
@pytest.mark.mpi
def test_summary_of_a_searched_store(searched):
    d, _, _ = searched
    r = run_cli(["summary", "one.h5"], cwd=d)
    assert r.returncode == 0, r.stderr
    f, k, n = _counts_by_hand(d / "one.h5", 1.4)
    fc = likelihood_critical_force(f, k, n)
    want = (f"critical force f_c [phi = 1.4]: {fc['f_c']:.3g} (95% interval "
            f"{fc['low']:.3g} to {fc['high']:.3g})")
    assert want in r.stdout
    assert "critical force f_c [phi = 1.2]: f_c < 0.0001" in r.stdout
    assert "search [phi = 1.4]: stopped at its budget of 5 probes" in r.stdout
    assert "core-hours" in r.stdout
    # every probed drive has its row
    for x in f:
        assert f"{x:.4g}" in r.stdout
    j = json.loads(run_cli(["summary", "one.h5", "--json"], cwd=d).stdout)
    assert want in j["critical_forces"]
    s = {x["line"]: x for x in j["searches"]}
    assert s["phi = 1.4"]["f_c"] == fc["f_c"] and s["phi = 1.4"]["probes"] == 5
    with store.open(d / "one.h5") as ens:
        secs = sum(rec.wall_seconds for rec in ens if rec.params.phi == 1.4)
    assert s["phi = 1.4"]["core_hours"] == pytest.approx(secs / 3600, rel=1e-12)
    assert len(j["rows"]) == 1 + len(f)
    # the strict reading: undecided runs as not flowing
    rs = run_cli(["summary", "one.h5", "--strict"], cwd=d)
    with store.open(d / "one.h5") as ens:
        ks = [sum(rec.status == "flowing" for rec in ens
                  if rec.params.phi == 1.4 and rec.params.f_ext == x) for x in f]
    fs = likelihood_critical_force(f, ks, n)
    if fs["above_range"]:
        assert "critical force f_c [phi = 1.4]: f_c >" in rs.stdout
    else:
        assert f"critical force f_c [phi = 1.4]: {fs['f_c']:.3g}" in rs.stdout


@pytest.mark.mpi
@pytest.mark.parametrize("figure", ["flow-fraction", "drag", "drag-velocity", "displacement",
                                    "d2min", "neighbor-change", "nonaffine", "energy",
                                    "anisotropy"])
@pytest.mark.slow
def test_figures_take_a_searched_store(searched, figure, tmp_path):
    from pyflow.plot import render
    from pyflow.plot.ensemble_figs import store_lines
    d, _, _ = searched
    kw = {"lags": (1000.0,)} if figure == "anisotropy" else {}
    png = render(figure, d / "one.h5", tmp_path / f"{figure}.png", **kw)
    assert png.stat().st_size > 10_000
    if figure == "flow-fraction":
        from pyflow.plot import Options
        from pyflow.plot.ensemble_figs import fig_flow_fraction
        with store.open(d / "one.h5") as ens:
            opt = Options()
            (pre, by_line), = store_lines([ens], opt)
            fig = fig_flow_fraction([ens], opt)
        labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        f, k, n = _counts_by_hand(d / "one.h5", 1.4)
        fc = likelihood_critical_force(f, k, n)["f_c"]
        assert any(f"{fc:.2g}" in lab and "1.4" in lab for lab in labels), labels
        # the drawn points are the probed drives
        assert sorted(c.params.f_ext for c in by_line[(("phi", 1.4),)]) == f


ONE_LINE = SEARCH.replace("phi = [1.2, 1.4]", "phi = 1.4")


@pytest.mark.mpi
@pytest.mark.parametrize("np_", [2, 3])
@pytest.mark.slow
def test_runs_chosen_ahead_keep_the_ranks_busy_and_change_nothing(searched, np_):
    """One line: while a probe's last runs are in flight the idle ranks start the probe
    its most likely outcome decides; the drives, f_c and every array are those of one
    rank, bit for bit (three ranks on two cores: oversubscribed, still the same)."""
    d, _, _ = searched
    (d / "one_line.toml").write_text(ONE_LINE)
    r1 = run_cli(["one_line.toml", "-o", "line1.h5"], cwd=d)
    assert r1.returncode == 0, r1.stderr
    r = run_cli(["one_line.toml", "-o", f"line{np_}.h5"], np_=np_, cwd=d)
    assert r.returncode == 0, r.stderr
    m = re.search(r"idle ([0-9.]+)% .* (\d+) started, (\d+) taken", r.stderr)
    assert m, r.stderr
    assert int(m.group(2)) >= 1
    assert_same(task_arrays(d / "line1.h5"), task_arrays(d / f"line{np_}.h5"))
    assert _record(d / "line1.h5") == _record(d / f"line{np_}.h5")
    with store.open(d / f"line{np_}.h5") as ens:
        assert 0 <= ens.provenance["idle_fraction"] < 1
        assert ens.checkpoints == []


def _start(d, out, np_=2):
    cmd = [sys.executable, "-m", "pyflow.ensemble", "s.toml", "-o", out]
    if np_ > 1:
        cmd = [MPIRUN, "-n", str(np_)] + cmd
    return subprocess.Popen(cmd, cwd=d, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


@pytest.mark.mpi
@pytest.mark.parametrize("after", [2, 9])
@pytest.mark.slow
def test_killed_and_resumed_search_is_bit_for_bit(searched, after):
    """SIGKILL to the whole job once `after` task files exist (a probe in flight and
    decisions taken), then the same command: the same drives, f_c and arrays."""
    d, _, _ = searched
    out = f"kill{after}.h5"
    p = _start(d, out)
    parts = store.parts_dir(d / out)
    t0 = time.time()
    while time.time() - t0 < 300 and p.poll() is None:
        if parts.exists() and len(list(parts.glob("task_*.h5"))) >= after:
            break
        time.sleep(0.01)
    assert p.poll() is None, "the run ended before it could be killed"
    os.killpg(p.pid, signal.SIGKILL)
    p.communicate(timeout=60)
    with store.open(d / out) as ens:
        n_killed = len(ens)
    with store.open(d / "one.h5") as ens:
        n_total = len(ens)
    assert after <= n_killed < n_total
    # what the batch scripts read: a search's total is one more until it ends
    counts = run_cli(["summary", out, "--counts"], cwd=d).stdout.split()
    assert counts == [str(n_killed), str(n_killed + 1)]
    assert "incomplete" in run_cli(["summary", out], cwd=d).stdout
    r = run_cli(["s.toml", "-o", out], np_=1, cwd=d)
    assert r.returncode == 0, r.stderr
    assert_same(task_arrays(d / "one.h5"), task_arrays(d / out))
    assert _record(d / "one.h5") == _record(d / out)
    assert run_cli(["summary", out, "--counts"], cwd=d).stdout.split() == [str(n_total)] * 2


@pytest.mark.mpi
@pytest.mark.slow
def test_a_screened_search_is_bit_for_bit_on_one_and_two_ranks_and_after_a_kill(tmp_path):
    """[search] screen: the drives, the top-ups, f_c and every array are the same with
    1 and 2 ranks and after a SIGKILL and a resume; the record shows the screens."""
    (tmp_path / "s.toml").write_text(ONE_LINE.replace("runs = 3", "runs = 4\nscreen = 2"))
    r = run_cli(["s.toml", "-o", "one.h5"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rec = _record(tmp_path / "one.h5")
    probes = [(p.r0, p.runs) for p in rec[0]["probes"]]
    assert {q[1] for q in probes} == {2} and (2, 2) in probes, probes     # with a top-up
    r = run_cli(["s.toml", "-o", "two.h5"], np_=2, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert_same(task_arrays(tmp_path / "one.h5"), task_arrays(tmp_path / "two.h5"))
    assert _record(tmp_path / "two.h5") == rec
    p = _start(tmp_path, "kill.h5")
    parts = store.parts_dir(tmp_path / "kill.h5")
    t0 = time.time()
    while time.time() - t0 < 300 and p.poll() is None:
        if parts.exists() and len(list(parts.glob("task_*.h5"))) >= 3:
            break
        time.sleep(0.01)
    assert p.poll() is None, "the run ended before it could be killed"
    os.killpg(p.pid, signal.SIGKILL)
    p.communicate(timeout=60)
    r = run_cli(["s.toml", "-o", "kill.h5"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert_same(task_arrays(tmp_path / "one.h5"), task_arrays(tmp_path / "kill.h5"))
    assert _record(tmp_path / "kill.h5") == rec


@pytest.mark.slow
@pytest.mark.mpi
def test_a_searched_store_cannot_be_extended(searched, tmp_path):
    d, _, _ = searched
    (d / "s2.toml").write_text(SEARCH.replace("t_max = 6000.0", "t_max = 12000.0"))
    r = run_cli(["s2.toml", "-o", "one.h5", "--extend"], cwd=d)
    assert r.returncode == 2 and "--extend with [search]" in r.stderr


@pytest.mark.slow
@pytest.mark.mpi
def test_a_changed_search_on_an_existing_store_is_refused(searched):
    d, _, _ = searched
    (d / "s3.toml").write_text(SEARCH.replace("rel_width = 0.3", "rel_width = 0.2"))
    r = run_cli(["s3.toml", "-o", "one.h5"], cwd=d)
    assert r.returncode == 2 and "different configuration" in r.stderr


def _scheduled(cfg, verdict_of, rng, ranks, monkeypatch):
    """A drive search driven as the scheduler drives it, with `ranks` workers whose
    results arrive in a random order; runs chosen ahead when nothing else is left;
    a cancelled run may still deliver its result (it finished before the cancel came)."""
    from pyflow.ensemble import searching
    written = []
    monkeypatch.setattr(searching.store, "write_task",
                        lambda out, task, result: written.append(task.task_id))
    work = searching.SearchWork(cfg, "unused.h5")
    running, zombies, delivered = [], [], set()
    while not work.complete():
        while len(running) < ranks:
            t = work.take() or work.take_ahead()
            if t is None:
                break
            # a result once delivered is never computed again (kept or recorded)
            assert (t.seed_key, t.params.f_ext) not in delivered
            running.append(t)
        pool = running + zombies
        assert pool, "the search stalled with nothing running"
        t = pool[rng.integers(len(pool))]
        (running if t in running else zombies).remove(t)
        work.finished(t, {"status": verdict_of(t), "wall_seconds": 1.0})
        delivered.add((t.seed_key, t.params.f_ext))
        for c in work.drain_cancel():
            if c in running:
                running.remove(c)
                if rng.random() < 0.5:
                    zombies.append(c)
    return searching.search_record(cfg, work.lines, [0.0] * len(work.lines)), written, work


@pytest.mark.parametrize("width,screen", [(0.0, ""), (0.1, ""), (0.0, "\nscreen = 2"),
                                          (0.1, "\nscreen = 2")])
def test_any_order_of_verdicts_gives_the_same_search(width, screen, monkeypatch):
    cfg = parse_config(ONE_LINE.replace("rel_width = 0.3", "rel_width = 0.1")
                       .replace("runs = 3", "runs = 4" + screen)
                       .replace("max_drives = 5", "max_drives = 10"))
    fc = 2.2e-3

    def verdict_of(t):             # a fixed verdict per task identity (seed key)
        u = np.random.default_rng(list(t.seed_key)).random()
        p = float(t.params.f_ext > fc) if width == 0 else \
            float(norm.cdf(math.log10(t.params.f_ext / fc) / width))
        return "flowing" if u < p else "arrested"
    ref, ref_written, _ = _scheduled(cfg, verdict_of, np.random.default_rng(0), 1, monkeypatch)
    assert ref[0]["stopped"] in ("converged", "budget") and len(ref[0]["probes"]) >= 4
    ahead = adopted = cancelled = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        rec, written, work = _scheduled(cfg, verdict_of, rng, int(rng.integers(2, 6)),
                                        monkeypatch)
        assert rec == ref
        assert sorted(written) == sorted(ref_written)      # each task written once
        ahead += work.ahead_started
        adopted += work.ahead_adopted
        cancelled += work.ahead_started - work.ahead_adopted
    assert adopted > 0 and cancelled > 0


@pytest.mark.slow
def test_a_search_over_a_method_scan_has_a_line_per_method(tmp_path):
    """[run] method = [euler, heun] with [search]: a line per method, each searched, the
    summary's lines and the record naming the method; both lines start from the same
    initial states (the method is not in the seed)."""
    cfg = ONE_LINE.replace("t_max = 6000.0", "t_max = 6000.0\nmethod = [\"euler\", \"heun\"]")
    (tmp_path / "m.toml").write_text(cfg)
    r = run_cli(["m.toml", "-o", "m.h5"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = run_cli(["summary", "m.h5"], cwd=tmp_path).stdout
    for m in ("euler", "heun"):
        assert f"critical force f_c [method = {m}]" in out, out
        assert f"search [method = {m}]" in out, out
    with store.open(tmp_path / "m.h5") as ens:
        lines = ens.searches
        assert [s.method for s in lines] == ["euler", "heun"]
        first = {s.method: s.probes[0].f_ext for s in lines}
        assert first["euler"] == first["heun"] == 1e-4
        e = [r for r in ens if r.method == "euler" and r.params.f_ext == 1e-4]
        h = [r for r in ens if r.method == "heun" and r.params.f_ext == 1e-4]
        assert [r.seed_spawn_key for r in e] == [r.seed_spawn_key for r in h]
        assert e[0].cell // 5 == 0 and h[0].cell // 5 == 1


@pytest.mark.slow
@pytest.mark.mpi
def test_search_cost_agrees_with_the_summary(searched):
    """The cost study's numbers are the summary's (one definition each)."""
    from pyflow.ensemble.summary import search_lines
    from pyflow.studies.search_cost import cost_rows
    d, _, _ = searched
    rows = {r["line"]: r for r in cost_rows(d / "one.h5")}
    for s in search_lines(d / "one.h5"):
        r = rows[s["line"]]
        assert r["core_hours"] == pytest.approx(s["core_hours"], rel=1e-12)
        assert r["runs"] == s["runs"] and r["stopped"] == s["stopped"]
        for k in ("f_c", "low", "high"):
            assert (r[k] == s[k]) or (math.isnan(r[k]) and s[k] is None), k
    with store.open(d / "one.h5") as ens:
        steps = sum(rec.steps * rec.params.N for rec in ens if rec.params.phi == 1.4)
    assert rows["phi = 1.4"]["particle_steps"] == steps


@pytest.mark.parametrize("estimator", ["interpolation", "likelihood"])
def test_no_f_c_from_cells_without_a_decided_run(estimator):
    """A line whose runs all failed says nothing: no 'f_c > max' from empty counts."""
    from pyflow import Params
    cells = [cell_summary(Params(f_ext=f), []) for f in (1e-4, 1e-3)]
    for c in cells:
        c.counts["failed"] = 3
    fc = line_critical_force(cells, estimator=estimator)
    assert fc["resolved"] == "no decided run yet" and math.isnan(fc["f_c"])
