"""pyflow.results: the comparison with the paper and its qualitative checks.

The analytic parts are tested against constructed data; the CI-sized studies
(runs/quick/) run the real model through the ensemble driver on 2 ranks and must show
the paper's qualitative facts (they fail if the physics does not)."""
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pyflow.studies import results

ROOT = Path(__file__).resolve().parents[2]


def test_yield_drag_fit_recovers_a_herschel_bulkley_curve():
    v = np.geomspace(1e-4, 1e-2, 8)
    d = 0.42 + 3.0 * v**0.6
    fit = results.yield_drag_fit(v, d)
    assert fit["D_0"] == pytest.approx(0.42, rel=1e-4)
    assert fit["n"] == pytest.approx(0.6, rel=1e-4)
    zero = results.yield_drag_fit(v, 3.0 * v**0.6)          # no yield drag
    assert zero["D_0"] < 1e-4
    few = results.yield_drag_fit(v[:3], d[:3])
    assert math.isnan(few["D_0"]) and few["points"] == 3


def test_wake_density_of_uniform_and_emptied_configurations():
    rng = np.random.default_rng(1)
    box = (45.0, 15.0)
    R = 5.0
    pts = np.column_stack([rng.uniform(0, box[0], 200_000), rng.uniform(0, box[1], 200_000)])
    c = np.array(box) / 2
    pts = pts[np.hypot(*(pts - c).T) >= R]
    wake, up, n = results.wake_density(pts[None], box, 2 * R)
    mean = n / (box[0] * box[1] - math.pi * R * R)
    assert wake / mean == pytest.approx(1.0, abs=0.05)
    assert up / mean == pytest.approx(1.0, abs=0.05)
    dx = pts[:, 0] - c[0]
    empty = pts[~((dx > R) & (dx < R + 2.0) & (np.abs(pts[:, 1] - c[1]) < R / 2))]
    wake, up, n = results.wake_density(empty[None], box, 2 * R)
    assert wake == 0.0 and up / (n / (box[0] * box[1] - math.pi * R * R)) > 0.9


def _mpirun():
    exe = Path(sys.executable).parent / "mpirun"
    return str(exe) if exe.exists() else shutil.which("mpirun")


@pytest.mark.mpi
@pytest.mark.parametrize("study", results.STUDIES)
@pytest.mark.slow
def test_quick_study_shows_the_papers_qualitative_facts(study, tmp_path):
    """The CI-sized variant of each study, run for real on 2 ranks (about a minute for
    the yield drag, less for the others): every check must pass."""
    mpirun = _mpirun()
    assert mpirun, "mpirun not found (tools/install.sh installs MPICH)"
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    r = subprocess.run([mpirun, "-n", "2", sys.executable, "-m", "pyflow.results", study,
                        "--quick", str(tmp_path / "q.h5")], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=900)
    print(r.stdout, r.stderr)
    assert r.returncode == 0, r.stdout + r.stderr
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith(("PASS", "FAIL"))]
    want = {"yield-drag": 2, "seed-code": 2, "anisotropy": 1, "drive-maps": 2}[study]
    assert len(lines) == want and all(ln.startswith("PASS") for ln in lines)


@pytest.mark.slow
def test_checks_refuse_a_store_without_the_cells_they_need(tmp_path):
    cfg = ("[model]\nN = 120\nphi = 1.0\nsigma_obs = 3.0\nf_ext = [1e-3, 1e-2]\n[run]\n"
           "realizations = 1\nt_max = 200.0\nseed = 1\nenergy_every = 10.0\ncheckpoint_every = 100.0\n"
           "[arrest]\nwindow = 100.0\n")
    (tmp_path / "c.toml").write_text(cfg)
    r = subprocess.run([sys.executable, "-m", "pyflow.ensemble", "c.toml", "-o", "s.h5"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "pyflow.results", "yield-drag", "s.h5",
                        "--check"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 2 and "no cell phi = 1.2, f_ext = 0.001" in r.stderr
    r = subprocess.run([sys.executable, "-m", "pyflow.results", "anisotropy", "s.h5"],
                       cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 2 and "no snapshot pairs" in r.stderr and "snapshot_every" in r.stderr
    # stores of one model at other drives pool into one line; the same cell twice is refused
    (tmp_path / "d.toml").write_text(cfg.replace("f_ext = [1e-3, 1e-2]", "f_ext = [3e-3]"))
    r = subprocess.run([sys.executable, "-m", "pyflow.ensemble", "d.toml", "-o", "d.h5"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rep = results.yield_drag_report([tmp_path / "s.h5", tmp_path / "d.h5"])
    (line,) = rep.values()
    assert [c.params.f_ext for c in line["cells"]] == [1e-3, 3e-3, 1e-2]
    with pytest.raises(results.ResultsError, match="same cell twice"):
        results.yield_drag_report([tmp_path / "s.h5", tmp_path / "s.h5"])
    # a store of another model (here N) at the same drives is its own line, never mixed
    (tmp_path / "n.toml").write_text(cfg.replace("N = 120", "N = 100"))
    r = subprocess.run([sys.executable, "-m", "pyflow.ensemble", "n.toml", "-o", "n.h5"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rep = results.yield_drag_report([tmp_path / "s.h5", tmp_path / "n.h5"])
    assert sorted(dict(k)["N"] for k in rep) == [100, 120]
    assert all(len(line["cells"]) == 2 for line in rep.values())


def _row(scene_kw, flowing, arrested, delta=0.15):
    import pyflow
    from pyflow.analysis.ensemble import CellSummary
    p = pyflow.Params(phi=1.2, f_ext=3e-4, delta=delta, **scene_kw)
    return CellSummary(p, counts={"flowing": flowing, "undecided": 0, "arrested": arrested,
                                  "failed": 0, "unstable": 0},
                       flowing=flowing, decided=flowing + arrested)


def test_seed_code_check_reads_every_cell_of_each_scene():
    seed = dict(sigma_obs_force=5.0, pair_image_y=True, boundary_substep=True)
    good = {("a",): {"cells": [_row({}, 0, 3)]}, ("b",): {"cells": [_row(seed, 3, 0)]}}
    assert all(ok for _, ok, _ in results.seed_code_checks(good))
    # a second paper cell (another delta) that flows must fail the check
    bad = dict(good, c={"cells": [_row({}, 3, 0, delta=0.1)]})
    assert not all(ok for _, ok, _ in results.seed_code_checks(bad))
    with pytest.raises(results.ResultsError, match="missing"):
        results.seed_code_checks({("a",): {"cells": [_row({}, 0, 3)]}})
