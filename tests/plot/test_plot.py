"""Figures and export from a tiny ensemble file."""
import subprocess
import sys

import numpy as np
import pytest

from pyflow import plot, store
from pyflow.plot.draw import line_label
from pyflow.plot.ensemble_figs import store_lines
from pyflow.export import export_task

from configs import config, tables

#: two phi x two drives, 2 realizations to t = 600, snapshots every 50
CFG = tables(model={"phi": [1.0, 1.2], "f_ext": [1e-3, 1e-2]},
             run={"realizations": 2, "t_max": 600.0, "seed": 3, "snapshot_every": 50.0,
                  "checkpoint_every": 300.0}, arrest={"window": 100.0})


def make(d, name: str, text: str):
    """d/name.h5, made from text by the command line (d/name.toml)."""
    (d / f"{name}.toml").write_text(text)
    r = subprocess.run([sys.executable, "-m", "pyflow.ensemble", f"{name}.toml", "-o",
                        f"{name}.h5"], cwd=d, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return d / f"{name}.h5"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("plot")
    (d / "c.toml").write_text(config(CFG))
    make(d, "s", config(CFG))
    # the same tasks without snapshots, for the missing-data errors
    make(d, "n", config(CFG, run={"snapshot_every": None, "snapshot_times": []}))
    return d


@pytest.mark.parametrize("figure", list(plot.FIGURES))
@pytest.mark.parametrize("ext,lo,hi", [(".png", 15_000, 3_000_000), (".pdf", 8_000, 3_000_000)])
def test_every_figure_renders(tiny, figure, ext, lo, hi):
    out = tiny / f"{figure}{ext}"
    sel = {"phi": [1.2], "f_ext": [1e-3]} if figure == "anisotropy" else None
    plot.render(figure, tiny / "s.h5", out, lag=100.0 if figure != "anisotropy" else None,
                select=sel)
    size = out.stat().st_size
    assert lo < size < hi, (figure, size)
    head = out.read_bytes()[:8]
    assert head.startswith(b"\x89PNG") if ext == ".png" else head.startswith(b"%PDF")


@pytest.mark.parametrize("figure", ["displacement", "d2min", "neighbor-change", "nonaffine",
                                    "anisotropy"])
def test_missing_snapshots_named(tiny, figure):
    with pytest.raises(plot.PlotError, match="snapshot"):
        plot.render(figure, tiny / "n.h5", tiny / "x.png")


def test_bad_requests_are_clear(tiny):
    with pytest.raises(plot.PlotError, match="unknown figure 'd3min'"):
        plot.render("d3min", tiny / "s.h5", tiny / "x.png")
    with pytest.raises(plot.PlotError, match="task 'c9999_r0000' is not in"):
        plot.render("energy", tiny / "s.h5", tiny / "x.png", task="c9999_r0000")
    with pytest.raises(plot.PlotError, match="no snapshot at --t0 = 7"):
        plot.render("d2min", tiny / "s.h5", tiny / "x.png", t0=7.0)
    with pytest.raises(plot.PlotError, match=r"\.png or \.pdf"):
        plot.render("energy", tiny / "s.h5", tiny / "x.jpg")
    r = subprocess.run([sys.executable, "-m", "pyflow.plot", "--list"], capture_output=True,
                       text=True)
    assert r.returncode == 0 and all(k in r.stdout for k in plot.FIGURES)
    r = subprocess.run([sys.executable, "-m", "pyflow.plot", "d2min", str(tiny / "n.h5"), "-o",
                        str(tiny / "y.png")], capture_output=True, text=True)
    assert r.returncode == 2 and "snapshot" in r.stderr


def test_extended_xyz_export_round_trip(tiny):
    out = tiny / "t.xyz"
    n = export_task(tiny / "s.h5", "c0001_r0001", out)
    lines = out.read_text().splitlines()
    with store.open(tiny / "s.h5") as ens:
        g = ens["c0001_r0001"]
        pos, img, t = g.snapshots.positions, g.snapshots.image, g.snapshots.t
        d, box = g.final.diameters, g.final.box
    assert n == len(t)
    N = pos.shape[1]
    M = int(lines[0]) - N                         # the scene: obstacle and wall beads
    assert M > 2 and len(lines) == n * (N + M + 2)
    assert f'Lattice="{float(box[0])!r} 0.0 0.0 0.0 {float(box[1])!r}' in lines[1]
    assert 'pbc="T F F"' in lines[1]
    assert "radius:R:1" in lines[1] and f"Time={float(t[0])!r}" in lines[1]
    last = np.array([ln.split()[1:] for ln in lines[-N - M:-M]], dtype=float)
    np.testing.assert_array_equal(last[:, 0:2], pos[-1])      # wrapped x, y: exact
    np.testing.assert_array_equal(last[:, 3], 0.5 * d)        # radius
    np.testing.assert_array_equal(last[:, 4], d)
    np.testing.assert_array_equal(last[:, 5], img[-1])


def test_bulk_box_ensemble_and_figures(tmp_path):
    make(tmp_path, "b", config(CFG, model={"phi": 1.2, "walls": False, "f_ext": 1e-2}))
    with store.open(tmp_path / "b.h5") as ens:
        s = ens["c0000_r0000"].snapshots
        assert s.image_y.shape == s.image.shape
        y = s.positions[..., 1]
        assert np.all((y >= 0) & (y < ens["c0000_r0000"].box[1]))
    for fig in ("d2min", "neighbor-change", "displacement"):
        out = plot.render(fig, tmp_path / "b.h5", tmp_path / f"{fig}.png", lag=100.0)
        assert out.stat().st_size > 15_000


@pytest.mark.parametrize("figure", sorted(plot.MULTI))
def test_ensemble_figures_overlay_several_stores(tiny, figure):
    out = tiny / f"two_{figure}.png"
    plot.render(figure, [tiny / "s.h5", tiny / "n.h5"], out, labels=("with", "without"))
    assert out.stat().st_size > 15_000
    with pytest.raises(plot.PlotError, match="2 store"):
        plot.render(figure, [tiny / "s.h5", tiny / "n.h5"], out, labels=("one",))


def test_single_task_figures_refuse_several_stores(tiny):
    with pytest.raises(plot.PlotError, match="draws one store"):
        plot.render("d2min", [tiny / "s.h5", tiny / "n.h5"], tiny / "x.png")


def test_select_and_pool(tiny):
    out = tiny / "sel.png"
    plot.render("flow-fraction", tiny / "s.h5", out, select={"phi": [1.2]})
    with pytest.raises(plot.PlotError, match="after --select"):
        plot.render("flow-fraction", tiny / "s.h5", out, select={"phi": [0.5]})
    with pytest.raises(plot.PlotError, match="--select phix: no such parameter"):
        plot.render("drag", tiny / "s.h5", out, select={"phix": [1.0]})
    # pooling a store with itself doubles every cell's runs but keeps one line per phi
    with store.open(tiny / "s.h5") as ens:
        [(_, one)] = store_lines([ens], plot.Options())
        [(_, two)] = store_lines([ens, ens], plot.Options(pool=True))
    assert one.keys() == two.keys()
    for k in one:
        assert [2 * c.finished for c in one[k]] == [c.finished for c in two[k]]
        assert [c.drag[0] for c in one[k]] == pytest.approx([c.drag[0] for c in two[k]])
    plot.render("drag-velocity", [tiny / "s.h5", tiny / "s.h5"], out, pool=True)


def test_stores_mixing_switch_settings_keep_their_lines(tmp_path):
    """Stores leave switches out at their defaults; the figures must still tell the
    cells apart (one line per setting) and --select must see the key everywhere."""
    make(tmp_path, "m", config(CFG, model={"phi": 1.2, "boundary_substep": [False, True]}))
    with store.open(tmp_path / "m.h5") as ens:
        [(_, lines)] = store_lines([ens], plot.Options())
        assert len(lines) == 2
        assert {dict(ln)["boundary_substep"] for ln in lines} == {False, True}
        [(_, only)] = store_lines([ens], plot.Options(select={"boundary_substep": [True]}))
        assert len(only) == 1
    for fig in ("flow-fraction", "drag-velocity"):
        plot.render(fig, tmp_path / "m.h5", tmp_path / f"{fig}.png",
                    select={"boundary_substep": [True]})
    # A-bar: one line per setting of the other varying keys (here the switch and
    # f_ext), each the table of its own records
    from pyflow.analysis.ensemble import abar_table
    fig = plot.draw("anisotropy", tmp_path / "m.h5", lags=[50.0])
    drawn = {t.get_text() for t in fig.axes[0].get_legend().get_texts()}
    assert len(drawn) == 4 and any("boundary_substep" in t for t in drawn), drawn
    checked = 0
    with store.open(tmp_path / "m.h5") as ens:
        for cont, (sub, f) in zip(fig.axes[0].containers,
                                  [(False, 1e-3), (False, 1e-2), (True, 1e-3), (True, 1e-2)]):
            recs = ens.select(boundary_substep=[sub], f_ext=[f])
            want = abar_table(recs, [50.0])
            (delta,) = want
            if 50.0 in want[delta]:
                assert cont.lines[0].get_data()[1][0] == pytest.approx(want[delta][50.0][0])
                checked += 1
    assert checked >= 2
    # the command line takes options before and after the stores
    r = subprocess.run([sys.executable, "-m", "pyflow.plot", "drag", "--select",
                        "boundary_substep=true", "m.h5", "-o", "d.png", "--labels", "x"],
                       cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_dpi_sets_the_png_size(tiny):
    small, big = tiny / "d90.png", tiny / "d300.png"
    plot.render("energy", tiny / "s.h5", small, dpi=90)
    plot.render("energy", tiny / "s.h5", big, dpi=300)
    import matplotlib.image as mpimg
    h90, h300 = mpimg.imread(small).shape[0], mpimg.imread(big).shape[0]
    assert h300 / h90 == pytest.approx(300 / 90, rel=0.02)
    with pytest.raises(plot.PlotError, match="--dpi 5: allowed range"):
        plot.render("energy", tiny / "s.h5", small, dpi=5)


def test_line_labels_name_scenes_and_booleans():
    seed = (("phi", 1.2), ("sigma_obs_force", 5.0), ("pair_image_y", True),
            ("boundary_substep", True))
    assert line_label(seed) == r"$\phi$ = 1.2, scene = seed-code"
    paper = (("phi", 1.2), ("sigma_obs_force", None), ("pair_image_y", False),
             ("boundary_substep", False))
    assert line_label(paper) == r"$\phi$ = 1.2, scene = paper"
    one = (("phi", 1.2), ("boundary_substep", True))
    assert line_label(one) == r"$\phi$ = 1.2, boundary_substep = true"
    # two switches at their defaults do not make "paper" when the third is unknown
    two = (("pair_image_y", False), ("boundary_substep", False))
    assert line_label(two) == "pair_image_y = false, boundary_substep = false"


#: the lower drive arrests, the higher flows
ARREST_CFG = tables(model={"phi": 1.4, "f_ext": [1e-4, 1e-1]},
                    run={"realizations": 1, "t_max": 6000.0, "snapshot_every": 500.0,
                         "checkpoint_every": 600.0}, arrest={"window": 300.0})


@pytest.fixture(scope="module")
def arrested_first(ensemble_store):
    """A store whose first task (lowest drive) arrests and whose second flows."""
    path = ensemble_store(config(ARREST_CFG))
    with store.open(path) as ens:
        assert ens["c0000_r0000"].status == "arrested"
        assert ens["c0001_r0000"].status == "flowing"
    return path


@pytest.mark.parametrize("figure", ["displacement", "d2min", "neighbor-change", "nonaffine"])
def test_snapshot_figures_default_to_a_flowing_task_and_name_an_arrested_one(arrested_first,
                                                                               figure):
    title = plot.draw(figure, arrested_first).axes[0].get_title()
    assert "c0001_r0000" in title and "arrested" not in title
    title = plot.draw(figure, arrested_first, task="c0000_r0000").axes[0].get_title()
    assert "c0000_r0000 (arrested at t = " in title


@pytest.mark.slow
def test_pooling_refuses_one_realization_run_twice(tiny, tmp_path):
    """Two stores made with the same seed hold the same realizations (same seed, same
    diameters): pooling them would count each run twice."""
    r = subprocess.run([sys.executable, "-m", "pyflow.ensemble", str(tiny / "c.toml"), "-o",
                        str(tmp_path / "again.h5")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    with pytest.raises(plot.PlotError, match="same realization twice"):
        plot.render("flow-fraction", [tiny / "s.h5", tmp_path / "again.h5"],
                    tmp_path / "x.png", pool=True)
    # another seed: independent realizations, pooled
    make(tmp_path, "b", config(CFG, run={"seed": 4}))
    from pyflow.plot.ensemble_figs import _pooled_cells
    with store.open(tiny / "s.h5") as a, store.open(tmp_path / "b.h5") as b:
        cells = _pooled_cells([a, b], None)
    assert sorted(c.finished for c in cells) == [4, 4, 4, 4]
    from pyflow.studies.convergence import line_rows
    with pytest.raises(ValueError, match="same realization twice"):
        line_rows([tiny / "s.h5", tmp_path / "again.h5"], rule={"window": 100.0})


def _overlaps(fig) -> list:
    """Pairs of tick labels of one axis whose drawn boxes intersect."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    bad = []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            boxes = [(t.get_text(), t.get_window_extent(r)) for t in
                     axis.get_ticklabels(which="both") if t.get_visible() and t.get_text()]
            for i in range(len(boxes)):
                for j in range(i + 1, len(boxes)):
                    if boxes[i][1].overlaps(boxes[j][1]):
                        bad.append((boxes[i][0], boxes[j][0]))
    return bad


@pytest.fixture(scope="module")
def narrow(tmp_path_factory):
    """Drives within a decade (3e-4 to 1.2e-3): matplotlib labels the minor ticks."""
    d = tmp_path_factory.mktemp("narrow")
    make(d, "n", config(CFG, model={"f_ext": [3e-4, 4e-4, 6e-4, 8e-4, 1.2e-3], "phi": 1.2},
                        run={"realizations": 1}))
    return d / "n.h5"


@pytest.mark.parametrize("figure", ["flow-fraction", "drag", "drag-velocity"])
def test_tick_labels_do_not_overlap(tiny, narrow, arrested_first, figure):
    """Drawn alone and into a small Axes of a user's figure (3.2 x 2.6 in), from drives
    within a decade and over three decades: no two tick labels of an axis overlap (the
    minor ticks of a short log axis were labelled and collided)."""
    from matplotlib.figure import Figure
    for path in (tiny / "s.h5", narrow, arrested_first):
        small = Figure(figsize=(3.2, 2.6))
        for fig in (plot.draw(figure, path), plot.draw(figure, path, ax=small.add_subplot())):
            assert _overlaps(fig) == [], (figure, path.name, _overlaps(fig))
            labels = [t.get_text() for t in fig.axes[0].xaxis.get_ticklabels() if t.get_text()]
            assert len(labels) >= 2


def test_abar_lags_are_the_papers_by_default():
    from pyflow.analysis.ensemble import PAPER_LAGS, default_lags
    assert default_lags(np.arange(0.0, 2001.0, 100.0)) == (PAPER_LAGS, False)
    assert default_lags(np.arange(0.0, 601.0, 50.0)) == ((100.0, 300.0), False)
    lags, fallback = default_lags(np.arange(0.0, 701.0, 70.0))
    assert fallback and lags == (70.0, 280.0)
    from pyflow.studies.results import anisotropy_report
    import inspect
    assert inspect.signature(anisotropy_report).parameters["lags"].default == PAPER_LAGS


def test_abar_lags_each_have_their_marker(tiny):
    fig = plot.draw("anisotropy", tiny / "s.h5", lags=(50.0, 100.0, 200.0),
                    select={"phi": [1.2], "f_ext": [1e-3]})
    markers = [c.lines[0].get_marker() for c in fig.axes[0].containers]
    assert len(markers) == len(set(markers)) >= 2


def test_flow_fraction_legend_gives_the_interval_open_or_not(tiny, arrested_first):
    from pyflow.analysis import ensemble as red
    from pyflow.analysis.flow import fc_text
    for path in (tiny / "s.h5", arrested_first):
        fig = plot.draw("flow-fraction", path)
        labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        with store.open(path) as ens:
            for key, cs in red.lines(red.cells_of(ens), "f_ext").items():
                fc = red.line_critical_force(cs)
                if np.isfinite(fc["f_c"]):
                    want = fc_text(fc, digits=2, scan="drives")
                    assert any(want in lab for lab in labels), (want, labels)
                    assert "to" in want           # both ends said, "open" when open


def test_plot_refusals_print_no_tex(tmp_path):
    make(tmp_path, "z", config(CFG, model={"f_ext": [0.0, 1e-2]},
                               run={"realizations": 1, "t_max": 100.0}))
    r = subprocess.run([sys.executable, "-m", "pyflow.plot", "flow-fraction", "z.h5", "-o",
                        "z.png"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 2 and "phi = 1:" in r.stderr and "$" not in r.stderr, r.stderr


def test_a_lag_that_is_not_a_snapshot_multiple_names_the_lag(tiny):
    with pytest.raises(plot.PlotError) as e:
        plot.render("d2min", tiny / "s.h5", tiny / "x.png", lag=75.0)
    msg = str(e.value)
    assert msg.startswith("--lag = 75:") and "--t0" not in msg and "50 apart" in msg


def test_export_of_a_wrong_task_id_prints_no_stray_quotes(tiny):
    r = subprocess.run([sys.executable, "-m", "pyflow.export", str(tiny / "s.h5"),
                        "c9999_r0000"], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.startswith("pyflow.export: error: task 'c9999_r0000' is not in"), r.stderr
    assert not r.stderr.startswith('pyflow.export: error: "')
