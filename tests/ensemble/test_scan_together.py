"""[scan] together: [model] lists stepped as one (an obstacle-size scan at a fixed
channel width pairs sigma_obs with N), and disks_for_width, the N of a channel width."""
import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from pyflow import plot, store
from pyflow.engine.geometry import channel_box, disks_for_width
from pyflow.engine.params import Params
from pyflow.ensemble.config import ConfigError, load_config, parse_config
from pyflow.ensemble.driver import run_ensemble
from pyflow.ensemble.summary import critical_forces, summary_table

# end-to-end runs: `pytest -m "not slow"` leaves this file out
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]

PAIRED = """
[model]
N = [150, 200]
phi = 1.2
sigma_obs = [2.5, 3.0]
f_ext = [1e-5, 3e-3]
[scan]
together = ["N", "sigma_obs"]
[run]
realizations = 2
t_max = 10000.0
seed = 5
energy_every = 10.0
checkpoint_every = 2000.0
[arrest]
window = 100.0
"""

# sigma_obs written first: the labels still name N first (one order for every label)
SEARCHED = PAIRED.replace("N = [150, 200]\n", "").replace(
    "sigma_obs = [2.5, 3.0]\n", "sigma_obs = [2.5, 3.0]\nN = [150, 200]\n").replace(
    "f_ext = [1e-5, 3e-3]\n", "").replace("realizations = 2\n", "") + """
[search]
f_ext = [1e-5, 3e-3]
rel_width = 0.5
runs = 2
max_drives = 3
"""


def test_together_steps_the_lists_as_one_and_crosses_the_rest():
    """The cells are the product over the axes, a group being one axis that sits where
    its first-written key is; the last axis varies fastest.  Written out by hand."""
    cfg = parse_config(PAIRED)
    got = [(p.N, p.sigma_obs, p.f_ext) for p in cfg.cells]
    assert got == [(150, 2.5, 1e-5), (150, 2.5, 3e-3), (200, 3.0, 1e-5), (200, 3.0, 3e-3)]
    three = PAIRED.replace("phi = 1.2", "phi = [1.2, 1.3]").replace(
        'together = ["N", "sigma_obs"]', 'together = [["sigma_obs", "N"]]')
    got = [(p.N, p.phi, p.sigma_obs, p.f_ext) for p in parse_config(three).cells]
    want = [(n, phi, s, f) for n, s in ((150, 2.5), (200, 3.0)) for phi in (1.2, 1.3)
            for f in (1e-5, 3e-3)]
    assert got == want
    # the seeds follow the parameters, as in a crossed scan: a paired cell has the seed
    # of the same cell in the full product
    crossed = parse_config(PAIRED.replace('together = ["N", "sigma_obs"]', ""))
    seeds = {json.dumps(t.params.identity(), sort_keys=True): t.seed_sequence().entropy
             for t in crossed.tasks()}
    for t in cfg.tasks():
        assert seeds[json.dumps(t.params.identity(), sort_keys=True)] == \
            t.seed_sequence().entropy


@pytest.mark.parametrize("together, names", [
    ('["N"]', "at least two keys"),
    ('["N", "dt"]', "'dt' is not a scanned [model] key"),
    ('["N", "phi"]', "'phi' is not a scanned [model] key"),
    ('[["N", "sigma_obs"], ["N", "f_ext"]]', "'N' is in more than one group"),
    ('3', "[scan] together = 3 is invalid: allowed range a list of [model] key names"),
    ('[["N", 3]]', "is invalid: allowed range a list of [model] key names"),
])
def test_bad_together_is_refused_naming_the_key(together, names):
    text = PAIRED.replace('["N", "sigma_obs"]', together)
    with pytest.raises(ConfigError, match=r"^\[scan\] together") as exc:
        parse_config(text)
    assert names in str(exc.value)


def test_unequal_lists_and_unknown_scan_keys_are_refused():
    with pytest.raises(ConfigError, match=r"lengths are \{'N': 3, 'sigma_obs': 2\}"):
        parse_config(PAIRED.replace("N = [150, 200]", "N = [150, 200, 250]"))
    with pytest.raises(ConfigError, match=r"\[scan\] zip: unknown key"):
        parse_config(PAIRED.replace("together =", "zip ="))


@pytest.fixture(scope="module")
def paired(tmp_path_factory):
    d = tmp_path_factory.mktemp("together")
    for name, text in (("fixed", PAIRED), ("searched", SEARCHED)):
        (d / f"{name}.toml").write_text(text)
        assert run_ensemble(str(d / f"{name}.toml"), str(d / f"{name}.h5"), quiet=True) == 0
    return d


@pytest.mark.slow
def test_a_paired_scan_runs_summarises_and_draws(paired):
    """Fixed drives: every task ran its own (N, sigma_obs) pair (read with h5py from
    the particle count of its final state and its params), the summary has a row per
    (pair, f_ext) with those numbers, and the figures draw one line per pair."""
    path = paired / "fixed.h5"
    hand = {}
    with h5py.File(path) as fh:
        for name in fh["tasks"]:
            g = fh["tasks"][name]
            p = json.loads(g.attrs["params"])
            dx = g["traces/drag_x"][()]
            h = len(dx) - 1 if g.attrs["status"] == "arrested" else len(dx) // 2
            hand.setdefault((p["N"], p["sigma_obs"], p["f_ext"]), []).append(dx[h:].mean())
    assert sorted(hand) == [(150, 2.5, 1e-5), (150, 2.5, 3e-3), (200, 3.0, 1e-5),
                            (200, 3.0, 3e-3)]
    with store.open(path) as ens:
        assert {(r.params.N, len(r.final.positions)) for r in ens} == {(150, 150), (200, 200)}
    rows = summary_table(path)
    assert {(r["N"], r["sigma_obs"], r["f_ext"]) for r in rows} == set(hand)
    for r in rows:
        assert r["mean_drag"] == pytest.approx(np.mean(hand[(r["N"], r["sigma_obs"],
                                                              r["f_ext"])]), rel=1e-12)
    for kind in ("drag", "flow-fraction"):
        fig = plot.draw(kind, path)
        labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        assert len(fig.axes[0].containers) == 2, kind
        assert any("N = 150, sigma_obs = 2.5" in t for t in labels), labels
        assert any("N = 200, sigma_obs = 3" in t for t in labels), labels


def test_a_paired_search_has_one_line_per_pair(paired):
    """A search on a paired scan: one search per (N, sigma_obs) pair, its f_c line in
    the summary, and the flow-fraction figure draws the pairs."""
    path = paired / "searched.h5"
    with store.open(path) as ens:
        lines = ens.searches
        assert [(s.params.N, s.params.sigma_obs) for s in lines] == [(150, 2.5), (200, 3.0)]
        assert {(r.params.N, r.params.sigma_obs) for r in ens} == {(150, 2.5), (200, 3.0)}
    fc = critical_forces(path)
    assert len(fc) == 2
    # the f_c lines and the search lines name each line the same way
    from pyflow.ensemble.summary import search_lines
    labels = [ln.split("[", 1)[1].split("]", 1)[0] for ln in fc]
    assert [s["line"] for s in search_lines(path)] == labels == \
        ["N = 150, sigma_obs = 2.5", "N = 200, sigma_obs = 3"]
    fig = plot.draw("flow-fraction", path)
    assert len(fig.axes[0].containers) == 2


def test_disks_for_width_inverts_the_channel():
    """channel_box of the N it returns gives the width to within half an N's change of
    width, and N +- 1 are farther; the width follows from the quadratic by hand."""
    for so in (0.0, 4.0, 10.0, 16.0):
        p = Params(N=900, phi=1.2, delta=0.15, sigma_obs=so)
        N = disks_for_width(p, 20.0)

        def width(n):
            return channel_box(p.replace(N=n), np.full(n, math.sqrt(1 + 0.15**2)))[1]
        err = abs(width(N) - 20.0)
        assert err < abs(width(N + 1) - 20.0) and err < abs(width(N - 1) - 20.0)
        # by hand: gamma L (L - 2w) = N pi (1 + delta^2) / (4 phi) + pi so^2 / 4
        c = N * math.pi * (1 + 0.15**2) / (4 * 1.2) + math.pi * so**2 / 4
        assert width(N) == pytest.approx(0.5 + math.sqrt(0.25 + c / 3.0), rel=1e-12)
    with pytest.raises(ValueError, match=r"L_y = 10.0: allowed range L_y > 2 w \+ sigma_obs"):
        disks_for_width(Params(sigma_obs=10.0), 10.0)


@pytest.mark.parametrize("name, width", [("search_obstacle_size.toml", 20.0)])
def test_the_obstacle_size_study_holds_its_width(name, width):
    """runs/search_obstacle_size.toml's N are the ones that keep L_y = 20 for each
    sigma_obs, and the channel-width study's N give the widths its header states."""
    cfg = load_config(str(ROOT / "runs" / name), warn=False)
    for p in cfg.cells:
        assert p.N == disks_for_width(p, width)
        box = channel_box(p, np.full(p.N, math.sqrt(1 + p.delta**2)))
        assert abs(box[1] - width) < 0.01
    cfg = load_config(str(ROOT / "runs" / "search_channel_width.toml"), warn=False)
    widths = [channel_box(p, np.full(p.N, math.sqrt(1 + p.delta**2)))[1] for p in cfg.cells]
    assert [round(w, 2) for w in widths] == [14.0, 15.57, 18.0, 24.0]
