"""The pieces docs/convergence.md stands on besides the reading time: the
verdicts under another arrest rule read from the traces (studies 3), and the same
initial states under every dt (study 1's paired verdicts).  Each check compares with
an independent computation: a store run with that rule from the start, a Simulation
built here from the task's seed, the seed hash recomputed from its definition."""
import hashlib
import json
import math
import subprocess
import sys

import h5py
import numpy as np
import pytest

from pyflow import store
from pyflow.engine.params import Params
from pyflow.engine.simulation import Simulation
from pyflow.ensemble import run_ensemble
from pyflow.ensemble.config import ConfigError, parse_config
from pyflow.ensemble.arrest import ArrestRule
from pyflow.ensemble.reading_time import cells_at, record_at, records_at
from pyflow.ensemble.summary import cell_summaries, critical_forces, summary_table

# end-to-end runs: `pytest -m "not slow"` leaves this file out
pytestmark = pytest.mark.slow

# at f_ext = 1e-5 the runs arrest at different times, at 3e-3 they flow (asserted below)
SCAN = """
[model]
N = 120
sigma_obs = 3.0
phi = 1.2
f_ext = [1e-5, 3e-3]
[run]
realizations = 3
t_max = 12000.0
seed = 5
energy_every = 10.0
snapshot_times = []
checkpoint_every = 2000.0
[arrest]
window = {window}
energy_rtol = {rtol}
disp_tol = {disp}
"""
STRICT = dict(window=200.0, rtol=1e-12, disp=1e-7)
LOOSER = [dict(window=100.0, rtol=1e-10, disp=1e-7), dict(window=200.0, rtol=1e-8, disp=1e-7),
          dict(window=100.0, rtol=1e-12, disp=1e-7), dict(window=200.0, rtol=1e-12, disp=1e-6)]


def _run(d, name, text):
    (d / f"{name}.toml").write_text(text)
    assert run_ensemble(str(d / f"{name}.toml"), str(d / f"{name}.h5"), quiet=True) == 0
    return d / f"{name}.h5"


def _rule(r):
    return {"window": r["window"], "energy_rtol": r["rtol"], "disp_tol": r["disp"]}


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    d = tmp_path_factory.mktemp("rules")
    strict = _run(d, "strict", SCAN.format(**STRICT))
    direct = [_run(d, f"loose{i}", SCAN.format(**r)) for i, r in enumerate(LOOSER)]
    return d, strict, direct


def _stored(path):
    with store.open(path) as ens:
        return {r.task_id: (r.status, r.arrest_time) for r in ens}


@pytest.mark.slow
def test_a_looser_rule_read_from_the_traces_equals_a_run_made_with_it(stores):
    """Task by task, the verdict and arrest time read under a looser rule from the
    strict store equal those the looser rule recorded when it ran; so do the cells'
    counts, flow fractions, means and f_c lines, through the API and the command line."""
    d, strict, direct = stores
    st = _stored(strict)
    assert {"arrested", "flowing"} <= {s for s, _ in st.values()}
    moved = 0
    for r, path in zip(LOOSER, direct):
        want = _stored(path)
        rule = _rule(r)
        with store.open(strict) as ens:
            cfg = parse_config(ens.config_text)
            got = {x.task_id: (x.status, x.arrest_time)
                   for x in records_at(ens, cfg, None, ArrestRule(**rule))}
            assert [c.counts for c in cells_at(ens, None, rule=rule)] == \
                [c.counts for c in cell_summaries(path)[0]]
        assert got.keys() == want.keys()
        for tid in want:
            assert got[tid][0] == want[tid][0], (r, tid)
            assert got[tid][1] == want[tid][1] or (math.isnan(got[tid][1])
                                                   and math.isnan(want[tid][1])), (r, tid)
        moved += sum(want[t][1] != st[t][1] for t in want if st[t][0] == "arrested")
        assert summary_table(strict, rule=rule) == summary_table(path)
        assert critical_forces(strict, rule=rule) == critical_forces(path)
        args = ["--window", str(r["window"]), "--energy-rtol", str(r["rtol"]),
                "--disp-tol", str(r["disp"])]
        a = subprocess.run([sys.executable, "-m", "pyflow.ensemble", "summary", str(strict),
                            *args], capture_output=True, text=True, timeout=300)
        b = subprocess.run([sys.executable, "-m", "pyflow.ensemble", "summary", str(path)],
                           capture_output=True, text=True, timeout=300)
        assert a.returncode == b.returncode == 0, a.stderr
        head, *rest = a.stdout.splitlines()
        assert head.startswith("read with the arrest rule window = ")
        assert rest == b.stdout.splitlines()
    # the looser rules did fire earlier: reading with the stored rule would fail above
    assert moved > 0


def test_reading_at_T_under_a_rule_combines_both(stores):
    d, strict, direct = stores
    both = cell_summaries(strict, at=3000.0, rule=_rule(LOOSER[0]))[0]
    with store.open(strict) as ens:
        cfg = parse_config(ens.config_text)
        rule = ArrestRule(**_rule(LOOSER[0]))
        counts = {}
        for rec in ens:
            x = record_at(rec, 3000.0, cfg, rule)
            counts.setdefault(rec.cell, []).append(x.status)
    for c, cs in enumerate(both):
        assert cs.counts["arrested"] == counts[c].count("arrested")
        assert cs.counts["flowing"] == counts[c].count("flowing")


@pytest.mark.parametrize("rule, field", [
    ({"window": 400.0}, "window"), ({"window": 15.0}, "window"), ({"window": 10.0}, "window"),
    ({"energy_rtol": 1e-13}, "energy_rtol"), ({"disp_tol": 1e-8}, "disp_tol"),
    ({"energy_rtol": -1.0}, "energy_rtol"), ({"window": math.nan}, "window"),
    ({"flow_vfrac": 0.0}, "flow_vfrac"), ({"tolerance": 1e-8}, "tolerance")])
def test_a_stricter_or_invalid_rule_is_refused_naming_the_field(stores, rule, field):
    d, strict, _ = stores
    before = strict.read_bytes()
    with pytest.raises(ConfigError, match=field):
        summary_table(strict, rule=rule)
    assert strict.read_bytes() == before


def test_a_stricter_rule_on_the_command_line_exits_2_with_the_range(stores):
    d, strict, _ = stores
    r = subprocess.run([sys.executable, "-m", "pyflow.ensemble", "summary", str(strict),
                        "--window", "400"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and not r.stdout
    assert "window = 400.0" in r.stderr and "<= window <= the store's 200" in r.stderr


# ---- the same initial states under every dt -------------------------------------------

DT_SCAN = """
[model]
N = 120
sigma_obs = 3.0
phi = 1.2
f_ext = [1e-4, 1e-3]
dt = [0.1, 0.05]
[run]
realizations = 2
t_max = 100.0
seed = 9
energy_every = 10.0
snapshot_times = [0.0]
checkpoint_every = 50.0
method = ["euler", "heun"]
"""


def _legacy_key(p: Params) -> int:
    """The seed hash by its definition: sha256 of the identity at dt = 0.1."""
    text = json.dumps(p.replace(dt=0.1).identity(), sort_keys=True)
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


def test_every_dt_and_method_runs_the_same_initial_states(tmp_path):
    """Each realization starts from the same state at every dt and method, and from
    different states across realizations and drives: seen in the stored t = 0
    snapshots and in Simulations built here from the tasks' seeds."""
    cfg = parse_config(DT_SCAN)
    tasks = cfg.tasks()
    assert len(tasks) == 2 * 2 * 2 * 2
    for t in tasks:                      # the default dt's seed is the one stores had
        assert t.seed_key == (_legacy_key(t.params), t.realization)
    path = tmp_path / "dt.h5"
    (tmp_path / "dt.toml").write_text(DT_SCAN)
    assert run_ensemble(str(tmp_path / "dt.toml"), str(path), quiet=True) == 0
    start = {}
    with store.open(path) as ens:
        for rec in ens:
            x0 = rec.snapshots.positions[0]
            start.setdefault((rec.params.f_ext, rec.realization), []).append(
                (rec.params.dt, rec.method, x0))
    for (f, r), runs in start.items():
        assert sorted((dt, m) for dt, m, _ in runs) == [(0.05, "euler"), (0.05, "heun"),
                                                       (0.1, "euler"), (0.1, "heun")]
        for _, _, x0 in runs[1:]:
            assert np.array_equal(x0, runs[0][2]), (f, r)
        t = next(t for t in tasks if t.params.f_ext == f and t.realization == r)
        sim = Simulation(t.params, seed=t.seed_sequence())
        assert np.array_equal(sim.positions, runs[0][2])
    firsts = [runs[0][2] for runs in start.values()]
    assert all(not np.array_equal(a, b) for i, a in enumerate(firsts) for b in firsts[:i])


def test_a_store_seeded_by_another_rule_is_not_resumed(tmp_path, capsys):
    """A store whose finished tasks carry another seed (made by a version with another
    seed rule) is refused, naming the task, and left byte for byte as it was."""
    text = DT_SCAN.replace("realizations = 2", "realizations = 1")
    (tmp_path / "a.toml").write_text(text)
    path = tmp_path / "a.h5"
    assert run_ensemble(str(tmp_path / "a.toml"), str(path), quiet=True) == 0
    part = sorted(store.parts_dir(path).glob("*"))[0]
    with h5py.File(part, "r+") as f:
        g = next(iter(f.values()))
        while "seed_spawn_key" not in g.attrs:
            g = next(iter(g.values()))
        g.attrs["seed_spawn_key"] = np.asarray([123, 0], dtype=np.int64)
        store.layout.seal(g)               # as that version would have written it
    files = [path] + sorted(store.parts_dir(path).glob("*"))
    before = {f: f.read_bytes() for f in files}
    assert run_ensemble(str(tmp_path / "a.toml"), str(path), quiet=True) == 2
    err = capsys.readouterr().err
    assert "seeded with spawn key (123, 0)" in err and "seed rule changed" in err
    assert {f: f.read_bytes() for f in files} == before


# ---- the study's numbers (pyflow.analysis.convergence, pyflow.studies.convergence) ----

from pyflow.analysis.convergence import (critical_force_of, fc_shift,  # noqa: E402
                                         paired_changes, verdict_counts)
from pyflow.studies import convergence as study  # noqa: E402


def test_the_study_f_c_is_the_summary_f_c_line(stores):
    """One definition: the study's f_c of a setting read under a rule is the number the
    summary prints for the store read under that rule, and the figure's point."""
    d, strict, direct = stores
    for r in LOOSER:
        sets = study.settings([strict], rule=ArrestRule(**_rule(r)))
        (key, s), = sets.items()
        fc = critical_force_of(s["verdicts"])
        line, = critical_forces(strict, rule=_rule(r))
        assert f"{fc['f_c']:.3g}" in line
        for end, open_text in (("low", "below the scan"), ("high", "above the scan")):
            assert (open_text if math.isnan(fc[end]) else f"{fc[end]:.3g}") in line
        assert study.fc_points(sets)[key[0]] == [(key[1], fc["f_c"], fc["low"], fc["high"])]
        assert study.dt_rows(sets, n_boot=100)[0]["fc"] == fc
        # the counts are the summary table's
        rows = summary_table(strict, rule=_rule(r))
        assert verdict_counts(s["verdicts"])[1] == [x["flowing"] + x["undecided"] for x in rows]


def test_the_cost_of_a_stop_read_from_the_traces_is_that_of_the_direct_run(stores):
    """steps_read under a looser rule (the runs stopped where that rule stops them)
    equals the steps the runs made with that rule really took."""
    d, strict, direct = stores
    saved = 0
    for r, path in zip(LOOSER, direct):
        read = study.settings([strict], rule=ArrestRule(**_rule(r)))
        ran = study.settings([path], rule=ArrestRule(**_rule(r)))
        (a,), (b,) = read.values(), ran.values()
        assert a["steps_read"] == b["steps"] == b["steps_read"]
        saved += a["steps"] - a["steps_read"]
    assert saved > 0


def test_paired_changes_by_hand():
    a = {(1.0, 0): "flowing", (1.0, 1): "arrested", (2.0, 0): "undecided",
         (2.0, 1): "arrested", (3.0, 0): "unstable"}
    b = {(1.0, 0): "arrested", (1.0, 1): "arrested", (2.0, 0): "flowing",
         (2.0, 1): "flowing", (3.0, 0): "flowing", (4.0, 0): "flowing"}
    c = paired_changes(a, b)
    assert (c["pairs"], c["changed"], c["to_flow"], c["to_arrest"]) == (4, 2, 1, 1)
    assert c["by_drive"] == {1.0: (2, 1), 2.0: (2, 1)}
    assert 0 < c["low"] < 0.5 < c["high"] < 1


def _map(fracs, n=12):
    """Verdicts with round(frac * n) flowing runs at each drive."""
    return {(f, r): ("flowing" if r < round(x * n) else "arrested")
            for f, x in fracs.items() for r in range(n)}


def test_fc_shift_against_an_analytic_case():
    """Equal maps: ratio 1 and a zero-width interval; a map whose step sits one drive
    higher: f_c moves by the log-interpolated amount, inside its interval."""
    fs = [1e-4 * 1.25 ** k for k in range(8)]
    base = _map(dict(zip(fs, [0, 0, 0, 0.25, 0.75, 1, 1, 1])))
    moved = _map(dict(zip(fs, [0, 0, 0, 0, 0.25, 0.75, 1, 1])))
    same = fc_shift(base, base, n_boot=200)
    assert same["ratio"] == same["low"] == same["high"] == 1.0
    sh = fc_shift(moved, base, n_boot=400, seed=3)
    assert sh["ratio"] == pytest.approx(1.25, rel=1e-12)       # one drive step up
    assert sh["low"] <= sh["ratio"] <= sh["high"] and sh["high"] > sh["low"]
    with pytest.raises(ValueError, match="n_boot = 50: allowed range n_boot >= 100"):
        fc_shift(base, base, n_boot=50)


# SCAN with a dt scan, the strict rule and a drive far above the threshold
QUICK_DT = SCAN.format(**STRICT).replace("f_ext = [1e-5, 3e-3]",
                                         "f_ext = [1e-5, 3e-2]\ndt = [0.1, 0.05, 0.025]")


@pytest.mark.slow
def test_quick_far_from_f_c_no_verdict_changes_with_dt(tmp_path):
    """The issue's qualitative fact on a small system: at drives far below and far above
    the threshold, Euler at dt = 0.1, 0.05, 0.025 and Heun at 0.05 never disagree on
    flow against arrest, run by run (the same initial states), under the default rule's
    window and the strict one: far above every run flows under every setting; far
    below a run is arrested, or still relaxing (undecided, moving at less than 5% of
    the free speed) at this short t_max, never flowing."""
    (tmp_path / "e.toml").write_text(QUICK_DT)
    (tmp_path / "h.toml").write_text(QUICK_DT.replace("dt = [0.1, 0.05, 0.025]", "dt = 0.05")
                                     .replace("seed = 5", "seed = 5\nmethod = \"heun\""))
    paths = [tmp_path / "e.h5", tmp_path / "h.h5"]
    for name, path in zip("eh", paths):
        assert run_ensemble(str(tmp_path / f"{name}.toml"), str(path), quiet=True) == 0
    for rule in (ArrestRule(window=100.0), ArrestRule(window=200.0, energy_rtol=1e-12)):
        sets = study.settings(paths, rule=rule)
        assert sorted(sets) == [("euler", 0.025), ("euler", 0.05), ("euler", 0.1),
                                ("heun", 0.05)]
        for r in range(3):
            low = {s["verdicts"][(1e-5, r)] for s in sets.values()}
            assert low <= {"arrested", "undecided"} and "arrested" in low, (rule, r, low)
            assert {s["verdicts"][(3e-2, r)] for s in sets.values()} == {"flowing"}
    # the report counts the verdicts that change, as paired_changes does
    sets = study.settings(paths, rule=ArrestRule(window=100.0))
    ref = sets[("heun", 0.05)]["verdicts"]
    text = study.dt_table(sets, n_boot=100)
    for key, s in sets.items():
        if key != ("heun", 0.05):
            c = paired_changes(s["verdicts"], ref)
            assert f"| {key[0]} | {key[1]:g} | 6 |" in text
            assert f"| {c['changed']}/{c['pairs']} (" in text
    # the figures plot the tables' numbers
    pts = study.draw_fc_dt(sets, tmp_path / "fc.png")
    rows = {(r["method"], r["dt"]): r["fc"] for r in study.dt_rows(sets, n_boot=100)}
    for m, line in pts.items():
        for dt, fc, lo, hi in line:
            want = rows[(m, dt)]
            assert (fc, lo, hi) == (want["f_c"], want["low"], want["high"]) or \
                all(math.isnan(x) and math.isnan(y) for x, y in
                    zip((fc, lo, hi), (want["f_c"], want["low"], want["high"])))
    flow = study.draw_flow_fraction(sets, tmp_path / "ff.png")
    for key, (f, frac, lo, hi) in flow.items():
        fs, k, n = verdict_counts(sets[key]["verdicts"])
        assert list(f) == fs and list(frac) == [a / b for a, b in zip(k, n)]
    reading = study.draw_reading_time(paths, tmp_path / "rt.png", key=("euler", 0.1),
                                      times=(6000.0, 12000.0), rule=ArrestRule(window=100.0))
    assert [r["T"] for r in reading] == [6000.0, 12000.0]
    assert reading[-1]["cost"] == 1.0 and reading[0]["cost"] < 1.0
    assert all((tmp_path / n).stat().st_size > 0 for n in ("fc.png", "ff.png", "rt.png"))


# ---- the contact warning (docs/stability.md) ------------------------

import warnings  # noqa: E402

from pyflow.engine.stability import LAM_EFF, hessian, rate_max  # noqa: E402
from pyflow.studies.contact_stability import measure_cell  # noqa: E402

def test_the_contacts_hessian_is_the_hessian_without_the_boundaries():
    """hessian(boundaries=False) equals the full Hessian of the same state with the
    walls and the obstacle switched off (K = 0), an independent assembly."""
    p = Params(N=300, sigma_obs=6.0, phi=1.3, f_ext=1e-3, dt=0.05)
    sim = Simulation(p, seed=4)
    sim.run(2000)
    off = Simulation(p.replace(K=0.0), seed=4, stability="off")
    off.positions = sim.positions
    assert abs(hessian(sim, boundaries=False) - hessian(off)).max() < 1e-13
    assert abs(hessian(sim) - hessian(off)).max() > 1.0          # the walls do enter


@pytest.mark.parametrize("alpha", [2.5, 2.0])
def test_the_calibrated_contact_estimate_holds_on_new_states(alpha):
    """On a smaller system and other seeds than the calibration's: lambda_contact / k of
    the start and the flow stays below LAM_EFF, so the estimate is on the safe side of
    the exact bound, and the contacts alone depart (E/N by > 2%) only above it."""
    r = measure_cell(alpha, 1.2, 0.3, N=300, sigma_obs=6.0, t_run=400.0, dt_channel=(0.15,),
                     dt_bulk=(0.8,))
    assert r["lam_over_k"] < LAM_EFF
    assert r["dt_estimate"] <= min(r["dt_start"], r["dt_flow"])
    assert r["dt_bulk_edge"] > r["dt_estimate"]


def _warns(p):
    for seed in range(1, 100):
        try:
            with warnings.catch_warnings(record=True) as w:
                warnings.simplefilter("always")
                Simulation(p, seed=seed)
            return [str(x.message) for x in w if "contact stability" in str(x.message)]
        except ValueError:
            continue


def test_the_contact_warning_fires_where_the_exact_bound_is_below_dt_only():
    """The paper's phi = 1.2, 1.3 and 1.6 at dt = 0.1 (exact bounds of their flowing
    states 0.34 to 0.53) no longer warn; harmonic disks at delta = 0.3, whose flowing
    states' exact bound is 0.083 (docs/stability.md), do."""
    for phi in (1.2, 1.3, 1.6):
        assert _warns(Params(phi=phi)) == [], phi
    msg = _warns(Params(phi=1.2, delta=0.3, alpha=2.0))
    assert len(msg) == 1 and "dt = 0.1 is above the estimated contact stability bound" in msg[0]


SIZES = """
[model]
N = {N}
sigma_obs = [2.5, 3.0]
phi = 1.2
f_ext = [1e-5, 3e-3]
[run]
realizations = 2
t_max = 6000.0
seed = 5
energy_every = 10.0
snapshot_times = []
checkpoint_every = 2000.0
"""


def test_the_size_table_and_figure_per_family(tmp_path):
    """Study 4's table and figure from stores of two N, two obstacle sizes each: per
    (N, sigma_obs) line, f_c in both readings equals the summary's f_c line of that
    line (undecided counted as flowing, and as not: the one function of both), the
    runs per drive and the line's cost are the stored ones, and the figure draws one
    flow-fraction curve per line with the flow fractions of the summary."""
    from pyflow.analysis import ensemble as red
    from pyflow.analysis.flow import fc_text
    from pyflow.studies import convergence as conv
    paths = [_run(tmp_path, f"n{n}", SIZES.format(N=n)) for n in (100, 160)]
    table = conv.size_table(paths).splitlines()
    assert table[0].count("|") == 10 and len(table) == 2 + 4
    want = {}
    for path in paths:
        cells = cell_summaries(path)[0]
        with store.open(path) as ens:
            for key, cs in red.lines(cells, "f_ext").items():
                p = cs[0].params
                secs = sum(r.wall_seconds for r in ens if r.params.sigma_obs == p.sigma_obs)
                want[(p.N, p.sigma_obs)] = (fc_text(red.line_critical_force(cs)),
                                            fc_text(red.line_critical_force(cs, strict=True)),
                                            secs / 3600, [c.flow_fraction for c in cs])
    for row in table[2:]:
        col = [c.strip() for c in row.strip("|").split("|")]
        fc, strict, secs, _ = want[(int(col[1]), float(col[2]))]
        assert col[4] == "2" and col[5] == fc and col[6] == strict
        assert float(col[8]) == pytest.approx(secs, abs=0.006)
    sets = conv.settings(paths, by=("N", "sigma_obs"))
    pts = conv.draw_flow_fraction(sets, tmp_path / "size.png", by=("N", "sigma_obs"))
    assert (tmp_path / "size.png").stat().st_size > 0 and set(pts) == set(want)
    for key, (f, frac, lo, hi) in pts.items():
        assert list(frac) == pytest.approx(want[key][3])


def test_the_extension_table_and_the_same_runs(tmp_path):
    """The N = 14,400 follow-up's report (studies.convergence --size-long): a store run
    on past another's t_max with the same seeds.  Its table read at the shorter t_max
    gives, drive by drive, the counts, mean velocity and f_c lines of the store that
    stopped there (independent runs), and at its own t_max those of its own summary;
    same_runs pairs the runs by N, sigma_obs, drive and realization (a store of another
    N with the same drives pairs with none) and finds them the same bit for bit; the
    line with the extended runs in place of the same drives is the summary's cells of
    the long store and the size store's other drives, through line_report."""
    from pyflow.analysis.ensemble import line_critical_force
    from pyflow.analysis.flow import fc_text
    from pyflow.studies import convergence as conv
    one = SIZES.replace("sigma_obs = [2.5, 3.0]", "sigma_obs = 2.5")
    short = _run(tmp_path, "short", one.format(N=100).replace("t_max = 6000.0", "t_max = 3000.0"))
    other = _run(tmp_path, "other", one.format(N=160).replace("t_max = 6000.0", "t_max = 3000.0"))
    long = _run(tmp_path, "long", one.format(N=100))
    assert conv.same_runs(long, [short, other]) == (4, 4)
    rows = conv.extension_rows(long, (3000.0, 6000.0))
    for row, path in zip(rows, (short, long)):
        cells = sorted(cell_summaries(path)[0], key=lambda c: c.params.f_ext)
        assert [d[0] for d in row["drives"]] == [c.params.f_ext for c in cells]
        for d, c in zip(row["drives"], cells):
            assert d[1:4] == tuple(c.counts.get(s, 0) for s in ("arrested", "undecided",
                                                                  "flowing"))
            assert d[4] == pytest.approx(c.velocity[0] / c.params.f_ext, rel=1e-12)
        assert fc_text(row["fc"]) == fc_text(line_critical_force(cells))
        assert fc_text(row["fc_strict"]) == fc_text(line_critical_force(cells, strict=True))
    table = conv.extension_table(long, (3000.0, 6000.0)).splitlines()
    assert len(table) == 4 and table[2].startswith("| 3000 |") and table[3].count("|") == 6
    # the line with the extended runs in place of the same drives: a size store with
    # one more drive (1e-3) whose shared drives must be replaced by the long store's
    wide = _run(tmp_path, "wide", one.format(N=100).replace("t_max = 6000.0", "t_max = 3000.0")
                .replace("f_ext = [1e-5, 3e-3]", "f_ext = [1e-5, 1e-3, 3e-3]"))
    row = conv.extended_line_row([wide, other], long)
    want = sorted([c for c in cell_summaries(wide)[0] if c.params.f_ext == 1e-3] +
                  cell_summaries(long)[0], key=lambda c: c.params.f_ext)
    assert row["drives"] == [1e-5, 1e-3, 3e-3] and (row["N"], row["sigma_obs"]) == (100, 2.5)
    assert fc_text(row["fc"]) == fc_text(line_critical_force(want))
    assert fc_text(row["fc_strict"]) == fc_text(line_critical_force(want, strict=True))
    from pyflow.studies.results import line_report
    fit = line_report(want)["drag_fit"]
    assert row["fit"]["points"] == fit["points"]
    assert row["fit"]["D_0"] == pytest.approx(fit["D_0"], rel=1e-12, nan_ok=True)
    assert "N = 100, sigma_obs = 2.5" in conv.extended_line_text([wide, other], long)
