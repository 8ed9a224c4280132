"""The accuracy study (pyflow/studies/accuracy.py): every (method, dt)
run starts from the relaxed state of the same system, and the reference is found by
its (method, dt), wherever it sits in the list."""
import random

import numpy as np
import pytest

import pyflow
from pyflow.studies import accuracy

SMALL = dict(N=300, sigma_obs=6.0)


def _relaxed(scene: str, t_relax: float) -> pyflow.Simulation:
    """The relaxed state built here, independently of the study's helpers."""
    p = pyflow.Params(**SMALL, **accuracy.SCENES[scene])
    sim = pyflow.Simulation(p, seed=accuracy.RELAX_SEED)
    sim.run(int(round(t_relax / p.dt)))
    return sim


@pytest.mark.parametrize("method", ["euler", "heun"])
@pytest.mark.parametrize("dt", [0.1, 0.025])
def test_every_run_starts_from_the_relaxed_state_of_the_same_system(method, dt):
    base = _relaxed("paper", 30.0)
    sim = accuracy._start(base, accuracy.RELAX_SEED, method, dt)
    np.testing.assert_array_equal(sim.diameters, base.diameters)
    assert sim.box == base.box
    assert sim.params.dt == dt and sim.method == method and sim.time == 0.0
    np.testing.assert_allclose(sim.positions, base.positions, rtol=0, atol=1e-12)
    assert sim.energy() == pytest.approx(base.energy(), rel=1e-10)


def test_a_seed_that_gives_other_diameters_is_refused():
    base = _relaxed("paper", 1.0)
    with pytest.raises(RuntimeError, match="other diameters"):
        accuracy._start(base, accuracy.RELAX_SEED + 1, "euler", 0.1)


def test_accuracy_table_runs_have_no_start_transient():
    """The energy at every run's first sample is the relaxed state's energy (to
    round-off); a packing with other diameters starts far from it (overlaps)."""
    t_relax = 30.0
    base = _relaxed("dense-fast", t_relax)
    e_relaxed = base.energy() / base.N
    assert e_relaxed > 0
    runs = accuracy.accuracy_table("dense-fast", (0.1, 0.05), t_relax, 8.0, **SMALL)
    assert len(runs) == 4
    for r in runs:
        assert r["status"] == "ok", r
        assert r["e_relaxed"] == pytest.approx(e_relaxed, rel=1e-12)
        assert r["e_start"] == pytest.approx(e_relaxed, rel=1e-9), r
    # the reference is Heun at the smallest dt, and it has no errors of its own
    ref = [r for r in runs if r["reference"]]
    assert [(r["method"], r["dt"]) for r in ref] == [("heun", 0.05)]
    assert all("err_pos" in r for r in runs if not r["reference"])


def _fake_runs(rng):
    """Synthetic finished runs: positions, energy, v_x, drag known in closed form."""
    runs = []
    for m in ("euler", "heun"):
        for dt in (0.2, 0.1, 0.05):
            pos = rng.normal(size=(7, 2))
            runs.append({"method": m, "dt": dt, "status": "ok", "error": "",
                         "pos_short": pos, "energy": 1.0 + dt, "v_x": 2.0 + dt,
                         "drag": 3.0 + dt})
    runs.append({"method": "euler", "dt": 0.4, "status": "unstable",
                 "error": "wall depth at t = 2"})
    return runs


@pytest.mark.parametrize("order", range(6))
def test_reference_is_picked_by_method_and_dt_in_any_order(order):
    rng = np.random.default_rng(order)
    runs = _fake_runs(rng)
    ref_expected = next(r for r in runs if (r["method"], r["dt"]) == ("heun", 0.05))
    pos = {(r["method"], r["dt"]): r.get("pos_short") for r in runs}
    if order == 0:          # the reference first: the old code lost its positions
        runs.remove(ref_expected)
        runs.insert(0, ref_expected)
    else:
        random.Random(order).shuffle(runs)
    ref = accuracy.compare(runs, ("heun", 0.05))
    assert ref is ref_expected and ref["reference"]
    p_ref = pos[("heun", 0.05)]
    for r in runs:
        assert "pos_short" not in r
        key = (r["method"], r["dt"])
        if r is ref or r["status"] != "ok":
            assert "err_pos" not in r and r["reference"] == (r is ref)
            continue
        assert not r["reference"]
        d = pos[key] - p_ref
        assert r["err_pos"] == pytest.approx(np.sqrt(np.mean(d[:, 0]**2 + d[:, 1]**2)))
        assert r["err_pos_max"] == pytest.approx(np.max(np.sqrt(d[:, 0]**2 + d[:, 1]**2)))
        assert r["err_energy"] == pytest.approx(abs(r["dt"] - 0.05) / 1.05)
        assert r["err_v_x"] == pytest.approx(abs(r["dt"] - 0.05) / 2.05)
        assert r["err_drag"] == pytest.approx(abs(r["dt"] - 0.05) / 3.05)


def test_a_missing_or_unstable_reference_is_a_clear_error():
    runs = _fake_runs(np.random.default_rng(0))
    with pytest.raises(ValueError, match="reference .*0.025.*0 runs"):
        accuracy.compare(runs, ("heun", 0.025))
    with pytest.raises(ValueError, match="unstable"):
        accuracy.compare(_fake_runs(np.random.default_rng(0)), ("euler", 0.4))
