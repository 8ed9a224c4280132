"""The verdicts and f_c read at a time T from
the stored traces (summary --at T), a resumable extension of t_max (--extend), and a
scan over the integrator ([run] method = [...]).  Each check compares against an
independent computation: a run stopped at T, a run made at the longer t_max from the
start, the raw HDF5 datasets read with h5py, a Simulation stepped here."""
import json
import math
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from pyflow import plot, store
from pyflow.engine.simulation import Simulation
from pyflow.ensemble import driver, run_ensemble
from pyflow.ensemble.config import ConfigError, parse_config
from pyflow.ensemble.provenance import canonical
from pyflow.ensemble.reading_time import cells_at, check_reading_time, record_at
from pyflow.ensemble.summary import cell_summaries, critical_forces, summary_table

MPIRUN = str(Path(sys.executable).parent / "mpirun")
T = 6000.0

# as tests/test_postprocessing.py's SCAN: at f_ext = 1e-5 one run arrests before T, one
# between T and 2T, one never; at 3e-3 all flow (checked in the tests that rely on it)
SCAN = """
[model]
N = 120
sigma_obs = 3.0
phi = 1.2
f_ext = [1e-5, 3e-3]
[run]
realizations = 3
t_max = {t_max}
seed = 5
energy_every = 10.0
snapshot_every = 1000.0
checkpoint_every = 2000.0
[arrest]
window = 100.0
"""
SHORT, LONG = SCAN.format(t_max=T), SCAN.format(t_max=2 * T)
ATTRS = ("status", "error", "arrest_time", "detect_time", "t_end", "steps", "n_builds",
         "cell", "realization", "seed_entropy", "seed_spawn_key", "method")


def _run(d, name, text, **kw):
    (d / f"{name}.toml").write_text(text)
    code = run_ensemble(str(d / f"{name}.toml"), str(d / f"{name}.h5"), quiet=True, **kw)
    return code, d / f"{name}.h5"


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """The same tasks run to t_max = T and to 2T."""
    d = tmp_path_factory.mktemp("conv")
    code_a, a = _run(d, "short", SHORT)
    code_b, b = _run(d, "long", LONG)
    assert code_a == code_b == 0
    return d, a, b


def copy_store(src, dst):
    shutil.copyfile(src, dst)
    shutil.copytree(store.parts_dir(src), store.parts_dir(dst))


def store_bytes(path):
    files = [path] + sorted(store.parts_dir(path).glob("*"))
    return {f.name.replace(path.name, "OUT"): f.read_bytes() for f in files}


def records(path):
    """{task id: (arrays, attrs)} of every task of a store."""
    with store.open(path) as ens:
        return {r.task_id: (r.arrays(), {k: getattr(r, k) for k in ATTRS}) for r in ens}


def assert_same_tasks(a, b):
    assert sorted(a) == sorted(b)
    for tid in a:
        (xa, aa), (xb, ab) = a[tid], b[tid]
        assert sorted(xa) == sorted(xb), tid
        for k in xa:
            assert xa[k].dtype == xb[k].dtype and np.array_equal(xa[k], xb[k], equal_nan=True), \
                (tid, k)
        for k in aa:
            same = aa[k] == ab[k] or (isinstance(aa[k], float) and math.isnan(aa[k])
                                      and math.isnan(ab[k]))
            assert same, (tid, k, aa[k], ab[k])


def cli(*args, cwd=None, mpi=None):
    cmd = [sys.executable, "-m", "pyflow.ensemble", *args]
    if mpi:
        cmd = [MPIRUN, "-n", str(mpi), *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=600)


# ---- reading time -------------------------------------------------------------------

@pytest.mark.mpi
def test_verdicts_read_at_T_equal_those_of_runs_stopped_at_T(pair):
    """The issue's check: a verdict read at T from a longer run equals that of a run
    stopped at T, task by task, and so do the cells' means and the f_c lines."""
    d, short, long_ = pair
    cfg = parse_config(LONG)
    with store.open(short) as sa, store.open(long_) as sb:
        st_a = {r.task_id: r.status for r in sa}
        st_b = {r.task_id: r.status for r in sb}
        # the scenario the check needs: arrested and flowing at T, and a verdict that the
        # longer run changes (arrested between T and 2T)
        assert {"arrested", "flowing"} <= set(st_a.values())
        assert any(st_a[t] != st_b[t] for t in st_a)
        for rb in sb:
            ra, v = sa[rb.task_id], record_at(rb, T, cfg)
            assert v.status == ra.status, rb.task_id
            assert v.arrest_time == ra.arrest_time or (math.isnan(v.arrest_time)
                                                       and math.isnan(ra.arrest_time))
            assert np.array_equal(v.traces["t"], ra.traces["t"]), rb.task_id
    at_t, stopped = cell_summaries(long_, at=T)[0], cell_summaries(short)[0]
    with store.open(long_) as sb:                # the API without the config's cells
        assert [c.counts for c in cells_at(sb, T)] == [c.counts for c in stopped]
    for x, y in zip(at_t, stopped):
        assert x.counts == y.counts and x.mean_arrest_time == y.mean_arrest_time
        assert (x.flow_fraction, x.ff_low, x.ff_high) == (y.flow_fraction, y.ff_low, y.ff_high)
        for k in ("drag", "velocity", "energy"):
            assert np.allclose(getattr(x, k), getattr(y, k), rtol=1e-13, atol=0, equal_nan=True)
    assert critical_forces(long_, at=T) == critical_forces(short)
    assert critical_forces(long_) != critical_forces(short)     # the verdicts did move
    # the command line: the same table and f_c lines, and the same JSON rows
    r_at, r_t = cli("summary", str(long_), "--at", str(T)), cli("summary", str(short))
    assert r_at.returncode == r_t.returncode == 0, r_at.stderr
    head, *rest = r_at.stdout.splitlines()
    assert head.startswith(f"as read at t = {T:g}") and rest == r_t.stdout.splitlines()
    j_at = json.loads(cli("summary", str(long_), "--at", str(T), "--json").stdout)
    assert j_at == json.loads(cli("summary", str(short), "--json").stdout)


def test_reading_at_t_max_is_the_stored_summary(pair):
    _, _, long_ = pair
    assert summary_table(long_, at=2 * T) == summary_table(long_)


@pytest.mark.mpi
@pytest.mark.parametrize("at", [0.0, -10.0, 6005.0, 2 * T + 10.0, math.nan, math.inf])
def test_bad_reading_times_are_refused_naming_at_and_the_range(pair, at):
    _, _, long_ = pair
    with pytest.raises(ConfigError, match=r"--at .*whole number of \[run\] energy_every = 10 "
                                          r"in the range 0 < T <= t_max = 12000"):
        summary_table(long_, at=at)
    r = cli("summary", str(long_), "--at", str(at))
    assert r.returncode == 2 and "--at" in r.stderr and "0 < T <= t_max" in r.stderr
    assert not r.stdout


def test_check_reading_time_and_critical_forces_of_read_cells(pair):
    _, _, long_ = pair
    assert check_reading_time(6000, parse_config(LONG)) == 6000.0
    with pytest.raises(ValueError, match="the cells are read already"):
        critical_forces(cell_summaries(long_)[0], at=T)


def _fake(cfg, status, t_last, v=0.0, quiet_from=None, steps=None):
    """A record with synthetic traces every 10 up to t_last: the energy moves until
    quiet_from, then stays constant and no particle moves."""
    t = np.arange(0.0, t_last + 5.0, 10.0)
    e = 1.0 + np.where(t < (quiet_from or np.inf), 1e-3 * np.sin(t), 0.0)
    disp = np.where(t <= (quiet_from or np.inf), 1e-3, 0.0)
    z = np.zeros_like(t)
    tr = {"t": t, "e_pair": e, "e_wall": z, "e_obs": z, "drag_x": 1.0 + t, "drag_y": z,
          "v_x": np.full_like(t, v), "v_y": z, "max_disp": disp, "f_max": z,
          "contacts": np.zeros(len(t), np.int64), "cg_iters": z}
    p = cfg.cells[0]
    return SimpleNamespace(task_id="c0000_r0000", cell=0, realization=0, params=p,
                           method="euler", status=status, error="boom" * (status == "unstable"),
                           arrest_time=math.nan, detect_time=math.nan, t_end=float(t[-1]),
                           steps=cfg.steps(p, t[-1]) if steps is None else steps, traces=tr)


def test_reading_time_rule_on_synthetic_records():
    """Each branch of the rule, on traces made here (window 100 = 10 samples)."""
    cfg = parse_config(SCAN.format(t_max=1000.0))
    quiet = _fake(cfg, "arrested", 420.0, quiet_from=300.0)
    r = record_at(quiet, 1000.0, cfg)          # samples 300..400 are the first quiet window
    assert (r.status, r.detect_time, r.arrest_time) == ("arrested", 400.0, 300.0)
    # a run stops at the end of the chunk (500 steps = 50 here) in which its rule fired
    assert r.traces["t"][-1] == 400.0
    later = _fake(cfg, "arrested", 480.0, quiet_from=310.0)
    r = record_at(later, 1000.0, cfg)          # fired at 410: that chunk ends at 450
    assert (r.detect_time, r.traces["t"][-1]) == (410.0, 450.0)
    r = record_at(quiet, 400.0, cfg)
    assert r.status == "arrested" and r.traces["t"][-1] == 400.0
    assert record_at(quiet, 390.0, cfg).status == "undecided"     # v = 0: no flux
    fast = _fake(cfg, "flowing", 1000.0, v=1e-5)                  # >= 0.05 f_ext / zeta
    assert record_at(fast, 500.0, cfg).status == "flowing"
    assert len(record_at(fast, 500.0, cfg).traces["drag_x"]) == 51
    bad = _fake(cfg, "unstable", 200.0, v=1e-5)
    assert record_at(bad, 150.0, cfg).status == "flowing"         # it was fine at 150
    r = record_at(bad, 350.0, cfg)                                # it ended before 350
    assert (r.status, r.error, len(r.traces["t"])) == ("unstable", "boom", 21)
    short = _fake(cfg, "flowing", 500.0, v=1e-5)                  # an extension pending
    assert record_at(short, 400.0, cfg).status == "flowing"
    assert record_at(short, 600.0, cfg) is None


# ---- extending t_max ----------------------------------------------------------------

@pytest.fixture
def count_steps(monkeypatch):
    """Steps every Simulation.run computes in this process (the in-process driver)."""
    done = []
    orig = Simulation.run

    def run(self, nsteps, sample_every=0):
        done.append(int(nsteps))
        return orig(self, nsteps, sample_every)
    monkeypatch.setattr(Simulation, "run", run)
    return done


def test_extension_is_bit_for_bit_and_continues_from_the_final_state(pair, tmp_path,
                                                                     count_steps):
    d, short, long_ = pair
    x = tmp_path / "x.h5"
    copy_store(short, x)
    before = records(short)
    (tmp_path / "long.toml").write_text(LONG)
    assert run_ensemble(str(tmp_path / "long.toml"), str(x), quiet=True, extend=True) == 0
    assert_same_tasks(records(x), records(long_))
    # only the flowing and undecided tasks ran, each from where it stopped
    want = sum(records(long_)[t][1]["steps"] - a["steps"] for t, (_, a) in before.items()
               if a["status"] in ("flowing", "undecided"))
    assert want > 0 and sum(count_steps) == want
    with store.open(x) as ens:
        assert ens.config_text == LONG and ens.provenance["finished"]
        hist = json.loads(ens.provenance["extensions"])
        assert [(h["t_max_from"], h["t_max_to"]) for h in hist] == [(T, 2 * T)]
    # the extended store resumes as a finished one: nothing runs again
    count_steps.clear()
    assert run_ensemble(str(tmp_path / "long.toml"), str(x), quiet=True) == 0
    assert sum(count_steps) == 0


def test_extension_stopped_twice_and_resumed_is_bit_for_bit(pair, tmp_path, monkeypatch):
    """SIGTERM in flight (as the driver's handler records it) at the first checkpoint
    of each run: resumed once with --extend, then by the plain command."""
    d, short, long_ = pair
    y = tmp_path / "y.h5"
    copy_store(short, y)
    (tmp_path / "long.toml").write_text(LONG)
    orig = store.write_checkpoint

    def stop_after(path, task, ck):
        orig(path, task, ck)
        driver._stop_signal["sig"] = signal.SIGTERM
    monkeypatch.setattr(store, "write_checkpoint", stop_after)
    for _ in range(2):                          # the first run, then its resume
        code = run_ensemble(str(tmp_path / "long.toml"), str(y), quiet=True, extend=True)
        assert code == driver.EXIT_SIGTERM
        with store.open(y) as ens:              # readable, the extension half done
            short_ones = [r for r in ens if r.status in ("flowing", "undecided")
                          and r.t_end < 2 * T]
            assert short_ones and ens.provenance["finished"] == ""
            n = len(ens)
        assert list(store.parts_dir(y).glob("ckpt_*.h5"))
        # the summary leaves the tasks short of t_max out; read at T it has them all
        assert sum(r["finished"] for r in summary_table(y)) == n - len(short_ones)
        assert summary_table(y, at=T) == summary_table(short)
    monkeypatch.setattr(store, "write_checkpoint", orig)
    assert run_ensemble(str(tmp_path / "long.toml"), str(y), quiet=True) == 0
    assert not list(store.parts_dir(y).glob("ckpt_*.h5"))
    assert_same_tasks(records(y), records(long_))


@pytest.mark.mpi
def test_extension_under_two_mpi_ranks(pair, tmp_path):
    d, short, long_ = pair
    w = tmp_path / "w.h5"
    copy_store(short, w)
    (tmp_path / "long.toml").write_text(LONG)
    r = cli("long.toml", "-o", "w.h5", "--extend", cwd=tmp_path, mpi=2)
    assert r.returncode == 0, r.stderr
    assert "to extend to t_max" in r.stderr
    assert_same_tasks(records(w), records(long_))


@pytest.mark.parametrize("edit,key", [
    (("seed = 5", "seed = 6"), "[run] seed"),
    (("phi = 1.2", "phi = 1.1"), "[model] phi"),
    (("f_ext = [1e-5, 3e-3]", "f_ext = [1e-5, 3e-3, 1e-2]"), "[model] f_ext"),
    (("N = 120", "N = 120\ndelta = 0.2"), "[model] delta"),
    (("realizations = 3", "realizations = 4"), "[run] realizations"),
    (("snapshot_every = 1000.0", "snapshot_every = 500.0"), "[run] snapshot_every"),
    (("seed = 5", "seed = 5\nmethod = 'heun'"), "[run] method"),
    (("window = 100.0", "window = 200.0"), "[arrest] window"),
    (("[arrest]", "[monitor]\nwall_tol = 0.5\n[arrest]"), "[monitor] wall_tol"),
    ((f"t_max = {2 * T}", "t_max = 4000.0"), "[run] t_max = 4000.0 is below"),
])
def test_refused_extensions_name_the_key_and_change_nothing(pair, tmp_path, capsys, edit,
                                                            key):
    d, short, _ = pair
    z = tmp_path / "z.h5"
    copy_store(short, z)
    before = store_bytes(z)
    (tmp_path / "bad.toml").write_text(LONG.replace(*edit))
    assert run_ensemble(str(tmp_path / "bad.toml"), str(z), quiet=True, extend=True) == 2
    err = capsys.readouterr().err
    assert key in err and "--extend" in err, err
    assert store_bytes(z) == before


def test_extension_refusals_without_a_store_or_a_state(pair, tmp_path, capsys):
    d, short, _ = pair
    (tmp_path / "long.toml").write_text(LONG)
    cfg = str(tmp_path / "long.toml")
    assert run_ensemble(cfg, str(tmp_path / "none.h5"), quiet=True, extend=True) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not (tmp_path / "none.h5").exists()
    v = tmp_path / "v.h5"
    copy_store(short, v)
    before = store_bytes(v)
    assert run_ensemble(cfg, str(v), quiet=True, extend=True, force=True) == 2
    assert "--extend and --force" in capsys.readouterr().err
    assert run_ensemble(cfg, str(v), quiet=True) == 2             # no --extend: refused
    assert "add --extend" in capsys.readouterr().err
    assert store_bytes(v) == before
    # a store written before finished tasks kept their state cannot be extended
    for f in store.parts_dir(v).glob("task_*.h5"):
        with h5py.File(f, "a") as fh:
            del fh["task/state"]
    before = store_bytes(v)
    assert run_ensemble(cfg, str(v), quiet=True, extend=True) == 2
    err = capsys.readouterr().err
    with store.open(v) as ens:
        first = next(r.task_id for r in ens if r.status in ("flowing", "undecided"))
    assert "without its full final state" in err and f"task {first} " in err, err
    assert store_bytes(v) == before


# ---- the method scan ----------------------------------------------------------------

METHODS = SCAN.format(t_max=T).replace("seed = 5", 'seed = 5\nmethod = ["euler", "heun"]') \
    .replace("snapshot_every = 1000.0", "snapshot_times = [0.0, 3000.0]") \
    .replace("realizations = 3", "realizations = 2")


@pytest.fixture(scope="module")
def methods(tmp_path_factory):
    d = tmp_path_factory.mktemp("methods")
    code, path = _run(d, "m", METHODS)
    assert code == 0
    return path


def _by_hand(path):
    """{(f_ext, method): per-cell numbers} from the raw datasets (docs/analysis.md's
    policy: arrested, the last sample; otherwise the second half)."""
    out = {}
    with h5py.File(path) as fh:
        for name in fh["tasks"]:
            g = fh["tasks"][name]
            st = g.attrs["status"]
            dx, vx = g["traces/drag_x"][()], g["traces/v_x"][()]
            h = len(dx) - 1 if st == "arrested" else len(dx) // 2
            key = (json.loads(g.attrs["params"])["f_ext"], g.attrs["method"])
            c = out.setdefault(key, {"drag": [], "v": [], "k": 0, "n": 0})
            c["drag"].append(dx[h:].mean())
            c["v"].append(vx[h:].mean())
            c["k"] += st in ("flowing", "undecided")
            c["n"] += st in ("flowing", "undecided", "arrested")
    return out


def test_method_scan_pairs_start_from_the_same_state(methods):
    cfg = parse_config(METHODS)
    assert cfg.method is None and cfg.cell_methods == ("euler", "heun") * 2
    with store.open(methods) as ens:
        recs = list(ens)
        assert [r.method for r in recs] == ["euler"] * 2 + ["heun"] * 2 + ["euler"] * 2 + \
            ["heun"] * 2
        for e in (r for r in recs if r.method == "euler"):
            h = ens[f"c{e.cell + 1:04d}_r{e.realization:04d}"]
            assert h.method == "heun" and h.params == e.params
            assert h.seed_spawn_key == e.seed_spawn_key
            se, sh = e.snapshots, h.snapshots
            assert se.t[0] == sh.t[0] == 0.0
            assert np.array_equal(se.positions[0], sh.positions[0])
            assert np.array_equal(e.final.diameters, h.final.diameters)
            assert e.traces["e_pair"][0] == h.traces["e_pair"][0]
            assert not np.array_equal(e.final.positions, h.final.positions)
        # each task ran its own method: its first samples equal a Simulation's, stepped
        # here from the task's seed
        for r in (recs[0], recs[2]):
            sim = Simulation(r.params, seed=np.random.SeedSequence(
                r.seed_entropy, spawn_key=r.seed_spawn_key), method=r.method)
            s = sim.run(300, sample_every=100)
            assert np.array_equal(s.e_pair, r.traces["e_pair"][:4]), r.method


@pytest.mark.mpi
def test_method_scan_through_summary_and_figures(methods):
    hand = _by_hand(methods)
    assert {k[1] for k in hand} == {"euler", "heun"}
    rows = {(r["f_ext"], r["method"]): r for r in summary_table(methods)}
    assert sorted(rows) == sorted(hand)
    for key, c in hand.items():
        assert rows[key]["mean_drag"] == pytest.approx(float(np.mean(c["drag"])), rel=1e-12)
        assert rows[key]["mean_velocity"] == pytest.approx(float(np.mean(c["v"])), rel=1e-12)
        assert rows[key]["flow_fraction"] == c["k"] / c["n"]
    r = cli("summary", str(methods))
    assert r.returncode == 0, r.stderr
    head = r.stdout.splitlines()[0].split()
    assert head[:2] == ["f_ext", "method"]
    fc = [ln for ln in r.stdout.splitlines() if ln.startswith("critical force")]
    assert len(fc) == 2 and "[method = euler]" in fc[0] and "[method = heun]" in fc[1]
    j = json.loads(cli("summary", str(methods), "--json").stdout)
    assert {(x["f_ext"], x["method"]) for x in j} == set(hand)
    for figure, value in (("drag", lambda c: float(np.mean(c["drag"]))),
                          ("flow-fraction", lambda c: c["k"] / c["n"])):
        fig = plot.draw(figure, methods)
        ax = fig.axes[0]
        labels = {h.get_label(): h for h in ax.containers}
        for m in ("euler", "heun"):
            (lab,) = [lb for lb in labels if f"method = {m}" in lb]
            xs, ys = labels[lab].lines[0].get_data()
            for f in (1e-5, 3e-3):
                assert ys[list(xs).index(f)] == pytest.approx(value(hand[(f, m)]), rel=1e-12)


def test_single_method_string_and_stores_made_before(pair, tmp_path):
    cfg = parse_config(SHORT.replace("seed = 5", "seed = 5\nmethod = 'heun'"))
    assert (cfg.method, cfg.methods, cfg.method_scan) == ("heun", ("heun",), False)
    assert len(cfg.cells) == 2 and {t.method for t in cfg.tasks()} == {"heun"}
    assert json.loads(canonical(cfg))["method"] == "heun"      # the form stores hold
    assert json.loads(canonical(parse_config(SHORT)))["method"] == "euler"
    for bad in ("'rk4'", "[]", '["euler", "euler"]', "[1]", '["euler", "rk4"]'):
        with pytest.raises(ConfigError, match=r"\[run\] method = .* is invalid: allowed range "
                           "'euler', 'heun'"):
            parse_config(SHORT.replace("seed = 5", f"seed = 5\nmethod = {bad}"))
    # a store whose records lack the method (written before): the config's, or 'euler'
    d, short, _ = pair
    old = tmp_path / "old.h5"
    copy_store(short, old)
    for f in store.parts_dir(old).glob("task_*.h5"):
        with h5py.File(f, "a") as fh:            # (and no digest: written before them)
            del fh["task"].attrs["method"]
            del fh["task"].attrs[store.layout.DIGEST]
    with store.open(old) as ens:
        assert {r.method for r in ens} == {"euler"}
    assert summary_table(old) == summary_table(short)
    assert "method" not in summary_table(old)[0]
    with h5py.File(old, "a") as fh:
        text = fh["config"][()].decode()
        del fh["config"]
        fh.create_dataset("config", data=text.replace("seed = 5", "seed = 5\nmethod = 'heun'"),
                          dtype=h5py.string_dtype())
    with store.open(old) as ens:
        assert {r.method for r in ens} == {"heun"}
