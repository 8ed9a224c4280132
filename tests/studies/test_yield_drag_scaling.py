"""pyflow.studies.yield_drag_scaling: F_y = N f_c per searched line, the channel, and
the diagnostics of whether t_max resolves the verdicts, each against an independent
reading (the summary's f_c line, the stored box, positions unwrapped by hand, the
arrested state's drag trace)."""
import json
import math

import numpy as np
import pytest

from pyflow import store
from pyflow.ensemble.driver import run_ensemble
from pyflow.ensemble.summary import critical_forces
from pyflow.studies import yield_drag_scaling as yds

PAIRED = """
[model]
N = [150, 200]
phi = 1.2
sigma_obs = [2.5, 3.0]
[scan]
together = ["N", "sigma_obs"]
[search]
f_ext = [1e-5, 3e-3]
rel_width = 0.5
runs = 3
max_drives = 4
screen = 2
[run]
t_max = 10000.0
seed = 5
energy_every = 10.0
checkpoint_every = 2000.0
snapshot_times = [100.0]
[arrest]
window = 100.0
"""


@pytest.fixture(scope="module")
def paired(tmp_path_factory):
    d = tmp_path_factory.mktemp("scaling")
    (d / "p.toml").write_text(PAIRED)
    assert run_ensemble(str(d / "p.toml"), str(d / "p.h5"), quiet=True) == 0
    return d / "p.h5"


@pytest.mark.slow
def test_rows_agree_with_the_summary_and_the_store(paired):
    rows = yds.scaling_rows(paired)
    assert [(r["N"], r["sigma_obs"]) for r in rows] == [(150, 2.5), (200, 3.0)]
    lines = critical_forces(paired)
    with store.open(paired) as ens:
        recs = list(ens)
    for r in rows:
        # the f_c the summary prints, and F_y = N f_c
        assert any(r["resolved"] in ln and f"sigma_obs = {r['sigma_obs']:g}" in ln
                   for ln in lines), (r["resolved"], lines)
        if not math.isnan(r["f_c"]):
            assert r["F_y"] == pytest.approx(r["N"] * r["f_c"], rel=1e-15)
        mine = [x for x in recs if x.params.N == r["N"]]
        # the channel: the stored box of every run; the gap by hand
        assert {round(x.box[1], 12) for x in mine} == {round(r["L_y"], 12)}
        assert r["gap"] == pytest.approx(0.5 * (r["L_y"] - 1.0 - r["sigma_obs"]), rel=1e-12)
        assert r["runs"] == len(mine) and r["t_max"] == 10000.0


@pytest.mark.slow
def test_travel_is_the_mean_displacement_of_the_unwrapped_positions(paired):
    """travel() integrates the sampled mean v_x; by hand: the final positions unwrapped
    with their image counts, minus the positions at t = 100 (past the start's
    relaxation), averaged (the trapezoid's sampling error is small)."""
    with store.open(paired) as ens:
        checked = 0
        for rec in ens:
            snap = rec.snapshots
            assert snap.t[0] == 100.0
            x0 = snap.positions[0][:, 0] + snap.image[0] * rec.box[0]
            fin = rec.final
            L_x = rec.box[0]
            dx = float(np.mean(fin.positions[:, 0] + fin.image * L_x - x0))
            assert yds.travel(rec, since=100.0) == pytest.approx(dx, rel=0.02, abs=1e-3), \
                rec.task_id
            checked += 1
            if rec.status == "arrested":
                # an arrested state: the obstacle carries the whole drive N f_ext (to the
                # creep the arrest rule tolerates), N (f_ext - zeta <v_x>) exactly
                drag, v = rec.traces["drag_x"][-1], rec.traces["v_x"][-1]
                p = rec.params
                assert drag == pytest.approx(p.N * p.f_ext, rel=1e-4)
                assert drag == pytest.approx(p.N * (p.f_ext - p.zeta * v), rel=1e-9)
    assert checked >= 4


@pytest.mark.slow
def test_the_command_prints_the_table_the_json_and_draws(paired, tmp_path, capsys):
    assert yds.main([str(paired), "--figure", str(tmp_path / "f.png")]) == 0
    out = capsys.readouterr().out
    assert "| N | sigma_obs | L_y | gap |" in out and (tmp_path / "f.png").stat().st_size > 0
    assert yds.main([str(paired), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["N"] for r in rows] == [150, 200]
    assert yds.main([str(paired), "--json", "--select", "N=200"]) == 0
    assert [r["N"] for r in json.loads(capsys.readouterr().out)] == [200]
    assert yds.main([str(paired), "--select", "nokey=1"]) == 2
    assert "--select nokey=1: expected KEY=V1,V2" in capsys.readouterr().err
    assert yds.main([str(tmp_path / "none.h5")]) == 2
    assert "no such file" in capsys.readouterr().err
