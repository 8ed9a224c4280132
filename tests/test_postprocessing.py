"""One definition per number, the typed reader, and the defects they let in.
Each test fails on the code before the fix it guards."""
import ast
import json
import math
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from pyflow import analysis, plot, store
from pyflow.analysis import ensemble as red
from pyflow.ensemble import run_ensemble
from pyflow.ensemble.summary import cell_summaries, critical_forces, format_table, summary_table
from pyflow.studies import results

from configs import config, tables

ROOT = Path(__file__).resolve().parents[1]

#: two drives (one arrests, one flows), 3 realizations to t = 1e4, snapshots every 100
SCAN = tables(model={"N": 120, "f_ext": [1e-5, 3e-3]},
              run={"t_max": 10000.0, "seed": 5, "energy_every": 10.0, "snapshot_every": 100.0,
                   "checkpoint_every": 2000.0}, arrest={"window": 100.0})


@pytest.fixture(scope="module")
def scan(ensemble_store):
    return ensemble_store(config(SCAN))


def _by_hand(path):
    """Per-cell numbers computed here from the raw HDF5 datasets with h5py (an
    independent reading of docs/analysis.md's policy)."""
    out = {}
    with h5py.File(path) as fh:
        for name in fh["tasks"]:
            g = fh["tasks"][name]
            p = json.loads(g.attrs["params"])
            st = g.attrs["status"]
            dx, vx = g["traces/drag_x"][()], g["traces/v_x"][()]
            h = len(dx) - 1 if st == "arrested" else len(dx) // 2
            c = out.setdefault(p["f_ext"], {"drag": [], "v": [], "k": 0, "n": 0})
            c["drag"].append(dx[h:].mean())
            c["v"].append(vx[h:].mean())
            c["k"] += st in ("flowing", "undecided")
            c["n"] += st in ("flowing", "undecided", "arrested")
    return out


def test_summary_figures_and_results_agree(scan):
    """The summary table, the drag and flow-fraction figures' data and
    pyflow.results give the same numbers, and they are the documented ones."""
    hand = _by_hand(scan)
    with store.open(scan) as ens:                # both per-run policies are exercised
        assert {r.status for r in ens} >= {"arrested", "flowing"}
    rows = {r["f_ext"]: r for r in summary_table(scan)}
    fig = plot.draw("drag", scan)
    (line,) = [c for c in fig.axes[0].containers]          # the errorbar of one line
    xs, ys = line.lines[0].get_data()
    rep = results.yield_drag_report(scan)
    (cells,) = [ln["cells"] for ln in rep.values()]
    for f, c in hand.items():
        want = float(np.mean(c["drag"]))
        assert rows[f]["mean_drag"] == pytest.approx(want, rel=1e-12)
        assert ys[list(xs).index(f)] == pytest.approx(want, rel=1e-12)
        (cs,) = [x for x in cells if x.params.f_ext == f]
        assert cs.drag[0] == pytest.approx(want, rel=1e-12)
        assert rows[f]["mean_velocity"] == pytest.approx(float(np.mean(c["v"])), rel=1e-12)
        assert rows[f]["flow_fraction"] == c["k"] / c["n"] == cs.flow_fraction
    fig = plot.draw("flow-fraction", scan)
    (ff,) = fig.axes[0].containers
    fx, fy = ff.lines[0].get_data()
    for f, c in hand.items():
        assert fy[list(fx).index(f)] == c["k"] / c["n"]


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            yield node.module or "", [a.name for a in node.names], node.level
        elif isinstance(node, ast.Import):
            yield from ((a.name, [], 0) for a in node.names)


def test_layering_only_the_store_knows_hdf5_and_no_private_imports():
    """Only pyflow/store uses h5py; no module imports another's private
    names; every import points down the layers."""
    layer = {"engine": 0, "store": 1, "analysis": 2, "ensemble": 3, "plot": 4, "studies": 5}
    for f in sorted((ROOT / "pyflow").rglob("*.py")):
        rel = f.relative_to(ROOT / "pyflow").parts
        here = layer.get(rel[0]) if len(rel) > 1 else None
        for mod, names, level in _imports(f):
            assert not (mod.split(".")[0] == "h5py" and rel[0] != "store"), f
            private = [n for n in names if n.startswith("_") and n not in ("_threads",
                       "_kernels", "_buildinfo", "__version__")]
            assert not private, (f, mod, private)
            if level >= 2 and here is not None and mod:
                there = layer.get(mod.split(".")[0])
                # the one upward import: the ensemble command's closing report draws
                # the flow-fraction figure (a lazy import in _closing_report)
                allowed = rel == ("ensemble", "driver.py") and mod == "plot"
                assert there is None or there <= here or allowed, (f, mod)


@pytest.mark.parametrize("key, values, shown", [
    ("scene", '["paper", "seed_code"]', ("scene = paper", "scene = seed-code")),
    pytest.param("walls", "[true, false]", ("walls = true", "walls = false"),
                 marks=pytest.mark.slow)])
def test_scan_over_strings_and_booleans_summarises(tmp_path, key, values, shown):
    """A scan over scene (strings) or a boolean, with f_ext, prints the values
    as written; the closing summary and `summary` do not crash."""
    cfg = config(SCAN, model={"N": 200, "f_ext": None}, run={
        "realizations": 1, "snapshot_every": None, "t_max": 600.0, "checkpoint_every": 200.0})
    cfg = cfg.replace("[run]", f"{key} = {values}\nf_ext = [1e-3, 1e-2]\n[run]")
    (tmp_path / "c.toml").write_text(cfg)
    r = subprocess.run([sys.executable, "-m", "pyflow.ensemble", "c.toml", "-o", "c.h5"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    s = subprocess.run([sys.executable, "-m", "pyflow.ensemble", "summary", "c.h5"],
                       cwd=tmp_path, capture_output=True, text=True)
    assert s.returncode == 0, s.stderr
    for out in (r.stdout, s.stdout):
        fc = [ln for ln in out.splitlines() if ln.startswith("critical force")]
        assert len(fc) == 2 and all(any(w in ln for ln in fc) for w in shown), out
        assert " nan" not in out
        assert key != "walls" or ("true" in out and "false" in out)
    rows = json.loads(subprocess.run([sys.executable, "-m", "pyflow.ensemble", "summary",
                                      "c.h5", "--json"], cwd=tmp_path, capture_output=True,
                                     text=True).stdout)
    want = {"scene": {"paper", "seed_code"}, "walls": {True, False}}[key]
    assert {r[key] for r in rows} == want


def test_rdf_of_the_seed_code_scene_excludes_the_force_disk():
    """The g(r) normalises by the area the obstacle's force leaves open."""
    from pyflow.engine.geometry import Geometry
    from pyflow.engine.params import Params
    p = Params(N=100, sigma_obs=8.0, sigma_obs_force=4.0)
    geo = Geometry.of(p, (30.0, 10.0))
    assert geo.sigma_obs == 4.0
    rng = np.random.default_rng(1)
    # an ideal gas filling everything but the walls and the force disk: g = 1
    pts = rng.uniform([0, 0.5], [30, 9.5], size=(60000, 2))
    pts = pts[np.hypot(pts[:, 0] - 15, pts[:, 1] - 5) > 2.0]
    c, g = analysis.rdf(pts[:6000], geo, r_max=1.0, bin_width=0.25)
    assert np.allclose(g, 1.0, atol=0.06)
    with pytest.raises(ValueError, match="needs the walls and the obstacle"):
        analysis.rdf(pts[:100], (30.0, 10.0), r_max=1.0)


def test_signal_handlers_are_restored_and_a_stop_is_not_inherited(tmp_path):
    """After an in-process run the caller's handlers are back, and a stop
    requested in one run does not stop the next."""
    from pyflow.ensemble import driver
    cfg = config(SCAN, model={"f_ext": 3e-3}, run={"realizations": 1, "t_max": 200.0})
    (tmp_path / "a.toml").write_text(cfg)
    mine = lambda *a: None  # noqa: E731
    old = signal.signal(signal.SIGINT, mine)
    try:
        driver._stop_signal["sig"] = signal.SIGTERM       # left over from an earlier stop
        assert run_ensemble(str(tmp_path / "a.toml"), str(tmp_path / "a.h5"), quiet=True) == 0
        assert signal.getsignal(signal.SIGINT) is mine
        with store.open(tmp_path / "a.h5") as ens:
            assert len(ens) == 1 and ens.provenance["finished"]
    finally:
        signal.signal(signal.SIGINT, old)


def test_plot_leaves_the_matplotlib_backend_alone(scan, tmp_path):
    """Drawing a figure does not switch a notebook's backend."""
    code = ("import matplotlib; matplotlib.use('svg'); from pyflow import plot; "
            f"plot.render('energy', {str(scan)!r}, {str(tmp_path / 'e.png')!r}); "
            "print(matplotlib.get_backend())")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "svg"


def test_programming_errors_are_not_reported_as_missing_data(scan, monkeypatch, tmp_path):
    """The render lets a KeyError through; the reader checks schema_version."""
    def broken(ens, opt, ax=None):
        raise KeyError("a bug")
    monkeypatch.setitem(plot.FIGURES, "energy", broken)
    with pytest.raises(KeyError, match="a bug"):
        plot.render("energy", scan, tmp_path / "x.png")
    bad = tmp_path / "v9.h5"
    with h5py.File(bad, "w") as fh:
        fh.attrs["schema"] = store.SCHEMA
        fh.attrs["schema_version"] = 9
    with pytest.raises(store.StoreError, match="schema_version 9"):
        store.open(bad)


def test_abar_error_needs_two_runs():
    """With one flowing run A-bar has no error (NaN), never the scatter of
    its correlated pairs; the results check refuses it."""
    table = {0.001: {"left": 0, "failed": 0, 100.0: (0.3, math.nan, 4, 1, 0)},
             0.2: {"left": 0, "failed": 0, 100.0: (0.1, 0.01, 8, 2, 0)}}
    with pytest.raises(results.ResultsError, match="at least 2 flowing runs"):
        results.anisotropy_checks({(): table})


def test_abar_table_error_is_over_runs(scan):
    """The error of a cell with one flowing run is
    NaN and with several it is the standard error of the per-run means."""
    with store.open(scan) as ens:
        recs = ens.select(f_ext=3e-3)
        flowing = [r for r in recs if r.status == "flowing"]
        assert len(flowing) >= 2
        t2 = red.abar_table(flowing, (100.0,), "delta")
        t1 = red.abar_table(flowing[:1], (100.0,), "delta")
        per = []
        for r in flowing:
            keep, s = red.steady_snapshots(r)
            _, _, A = analysis.mean_anisotropy(s.positions[keep[0]:], r.geometry, 1,
                                               image=s.image[keep[0]:])
            per.append(A.mean())
    (d,) = t2
    assert math.isnan(t1[d][100.0][1])
    assert t2[d][100.0][1] == pytest.approx(np.std(per, ddof=1) / math.sqrt(len(per)))


def _cell(f, flowing, arrested):
    from pyflow.engine.params import Params
    return red.CellSummary(Params(f_ext=f), counts={"flowing": flowing, "undecided": 0,
                                                    "arrested": arrested, "unstable": 0,
                                                    "failed": 0},
                           flowing=flowing, decided=flowing + arrested)


def test_open_interval_says_what_the_scan_resolves(scan):
    """No 'nan to nan'; a line says what the scan resolves."""
    # 3 runs per drive: the fraction crosses 1/2 between 1e-4 and 1e-3, but the Wilson
    # bands of 3 runs never cross 1/2 inside the scan: both ends are open
    few = [_cell(1e-4, 0, 3), _cell(1e-3, 3, 0)]
    fc = red.line_critical_force(few)
    assert math.isnan(fc["low"]) and math.isnan(fc["high"]) and math.isfinite(fc["f_c"])
    assert "below the scan" in fc["resolved"] and "above the scan" in fc["resolved"]
    assert "nan" not in fc["resolved"]
    # 40 runs per drive over a wide scan: both ends close
    many = [_cell(f, k, 40 - k) for f, k in ((1e-5, 0), (1e-4, 2), (1e-3, 38), (1e-2, 40))]
    fc = red.line_critical_force(many)
    assert "95% interval" in fc["resolved"] and "scan" not in fc["resolved"]
    assert red.line_critical_force([_cell(1e-4, 3, 0), _cell(1e-3, 3, 0)])["resolved"] \
        .startswith("f_c < 0.0001")
    assert red.line_critical_force([_cell(1e-4, 0, 3), _cell(1e-3, 0, 3)])["resolved"] \
        .startswith("f_c > 0.001")
    # the store's lines print it, and a value that does not apply prints as '-'
    lines = critical_forces(cell_summaries(scan)[0])
    assert lines and all("nan" not in ln for ln in lines)
    assert format_table([{"x": None, "y": math.nan}]).splitlines()[1].split() == ["-", "-"]


def test_particle_figures_draw_the_analysed_data(scan):
    """The particle figures draw what the analysis gives, computed here
    by hand from the stored snapshots (not only a file of some size)."""
    with store.open(scan) as ens:
        rec = ens["c0001_r0000"]
        s, box = rec.snapshots, rec.box
        k0 = list(s.t).index(300.0)
        u = s.positions[k0 + 1] - s.positions[k0]
        u[:, 0] += (s.image[k0 + 1] - s.image[k0]) * box[0]
    opt = dict(task="c0001_r0000", t0=300.0)
    fig = plot.draw("displacement", scan, **opt)
    (q,) = [c for c in fig.axes[0].collections if hasattr(c, "U")]
    np.testing.assert_allclose(q.U, u[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(q.V, u[:, 1], rtol=0, atol=1e-12)
    fig = plot.draw("nonaffine", scan, **opt)
    (sc,) = fig.axes[0].collections
    np.testing.assert_allclose(sc.get_offsets(), u - u.mean(axis=0), rtol=0, atol=1e-12)
    lam = np.linalg.eigvalsh(np.cov((u - u.mean(axis=0)).T, bias=True))
    assert f"A = {(lam[1] - lam[0]) / (lam[1] + lam[0]):.3f}" in fig.axes[0].get_title()
    # D2min: one colour per disk (the seam copies repeat some), undefined ones counted
    fig = plot.draw("d2min", scan, r_cut=1.3, **opt)
    with store.open(scan) as ens:
        D = analysis.d2min(s.positions[k0], s.positions[k0 + 1], ens["c0001_r0000"].geometry,
                           1.3, s.image[k0], s.image[k0 + 1])
    vals = np.ma.filled(fig.axes[0].collections[0].get_array(), np.nan)[:len(D)]
    np.testing.assert_allclose(vals, np.log10(np.maximum(D, 1e-12)), rtol=1e-12)
    bad = int(np.sum(~np.isfinite(D)))
    assert (f"grey: {bad} undefined" in fig.axes[0].get_title()) == (bad > 0)


@pytest.mark.mpi
def test_progress_lines_under_mpirun(tmp_path):
    """Without a terminal, lines come as tasks finish (with an ETA from the first
    ones) and count both ranks as running (a log of a batch job shows the progress)."""
    mpirun = Path(sys.executable).parent / "mpirun"
    cfg = config(SCAN, model={"f_ext": 3e-3, "N": 300}, run={
        "realizations": 4, "t_max": 4000.0, "snapshot_every": None})
    (tmp_path / "p.toml").write_text(cfg)
    r = subprocess.run([str(mpirun), "-n", "2", sys.executable, "-m", "pyflow.ensemble",
                        "p.toml", "-o", "p.h5"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "tasks " in ln and " done" in ln]
    assert len(lines) >= 2, r.stderr
    assert "ETA" in lines[0] and "unknown" not in lines[0]
    assert any("2 running" in ln for ln in lines[:-1]), lines


def test_costs_stay_linear_in_the_run(tmp_path):
    """Traces grow by doubling (not a concatenate per chunk), each checkpoint
    segment holds only the samples since the previous one, and a merge links task
    files without rewriting them."""
    from pyflow.ensemble.config import parse_config
    from pyflow.ensemble.task import TRACE_KEYS, TaskRun, TraceBuffer
    buf, caps = TraceBuffer(1), set()
    for _ in range(1000):
        buf.append({k: np.zeros(3) for k in TRACE_KEYS})
        caps.add(len(buf._a["t"]))
    assert len(buf) == 3000 and len(caps) <= 13          # log2(3000) reallocations
    cfg = parse_config(config(SCAN, run={"realizations": 1}))
    task = cfg.tasks()[1]
    out = tmp_path / "l.h5"
    store.create(out, cfg.text, {"config_canonical": ""})
    run = TaskRun(cfg, task)
    sizes = []
    while not run.done:
        run.advance()
        if run.at_checkpoint():
            ck = run.checkpoint()
            sizes.append((ck["trace_start"], len(ck["traces"]["t"])))
            store.write_checkpoint(out, task, ck)
    assert len(sizes) >= 2
    for (s0, n0), (s1, _) in zip(sizes, sizes[1:]):
        assert s1 == s0 + n0                             # contiguous, no overlap
    joined = store.read_checkpoint(out, task)
    assert np.array_equal(joined["traces"]["t"], run.traces["t"][:len(joined["traces"]["t"])])
    store.write_task(out, task, run.result())
    store.merge(out)
    f = store.parts_dir(out) / f"task_{task.task_id}.h5"
    stamp = (f.stat().st_mtime_ns, f.stat().st_ino)
    t2 = cfg.tasks()[0]
    run2 = TaskRun(cfg, t2)
    run2.run_to_end()
    store.write_task(out, t2, run2.result())
    assert store.merge(out) == 1
    assert (f.stat().st_mtime_ns, f.stat().st_ino) == stamp     # not rewritten
    assert out.stat().st_size < 20_000                         # the index is small
    with store.open(out) as ens:
        assert ens.task_ids == sorted([task.task_id, t2.task_id])
        assert np.array_equal(ens[task.task_id].traces["t"], run.traces["t"])
    # a reader from another directory follows the index's relative links
    r = subprocess.run([sys.executable, "-c", f"import h5py; f = h5py.File({str(out)!r}); "
                        f"print(len(f['tasks/{task.task_id}/traces/t']))"],
                       cwd="/", capture_output=True, text=True)
    assert r.returncode == 0 and int(r.stdout) == len(run.traces["t"]), r.stderr


def test_schema_1_stores_still_open(tmp_path):
    """Stores written before this layout (tasks embedded in OUT.h5) still read."""
    from pyflow.ensemble.config import parse_config
    from pyflow.ensemble.task import TaskRun
    cfg = parse_config(config(SCAN, run={"realizations": 1}))
    task = cfg.tasks()[0]
    run = TaskRun(cfg, task)
    run.run_to_end()
    res = run.result()
    old = tmp_path / "v1.h5"
    with h5py.File(old, "w") as fh:                 # the schema-1 layout, by hand
        fh.attrs["schema"], fh.attrs["schema_version"] = store.SCHEMA, 1
        fh.create_dataset("config", data=cfg.text, dtype=h5py.string_dtype())
        g = fh.create_group("tasks").create_group(task.task_id)
        for k in ("status", "error"):
            g.attrs[k] = res[k]
        for k in ("arrest_time", "detect_time", "t_end", "wall_seconds", "steps", "n_builds"):
            g.attrs[k] = res[k]
        for k, v in (("task_index", 0), ("cell", 0), ("realization", 0),
                     ("seed_entropy", task.seed_entropy)):
            g.attrs[k] = v
        g.attrs["seed_spawn_key"] = np.asarray(task.seed_key)
        g.attrs["params"] = json.dumps(task.params.identity(), sort_keys=True)
        for part in ("traces", "snapshots", "final"):
            sub = g.create_group(part)
            for k, v in res[part].items():
                sub.create_dataset(k, data=v)
    with store.open(old) as ens:
        assert ens.schema_version == 1
        assert np.array_equal(ens[task.task_id].traces["drag_x"], res["traces"]["drag_x"])
    assert summary_table(old)[0]["finished"] == 1
