"""The seed-code scene (docs/model.md): three switches that reproduce the seed
authors' published code, checked against an independent numpy implementation of
that scheme (tests/reference.py) and against analytic properties."""
import json

import numpy as np
import pytest

import pyflow
from pyflow.ensemble.config import ConfigError, parse_config
from reference import list_pairs, seed_code_reference

SEED = dict(sigma_obs_force=3.0, pair_image_y=True, boundary_substep=True)


def small(**kw):
    base = dict(N=150, phi=1.2, sigma_obs=5.0, f_ext=1e-2, delta=0.15)
    return pyflow.Params(**{**base, **kw})


@pytest.mark.parametrize("K,zeta", [(10.0, 1.0), (5.0, 1.0), (15.0, 1.0), (10.0, 2.0)])
def test_seed_scene_trajectory_equals_reference(K, zeta):
    """K dt / zeta = 1 is a projection; the other values tell an Euler sub-step from a
    projection and dt from dt / zeta."""
    p = small(**SEED, K=K, zeta=zeta)
    sim = pyflow.Simulation(p, seed=4)
    start = sim.unwrapped_positions
    sim.run(300)
    ref, _ = seed_code_reference(start, sim.diameters, sim.box, p, 300)
    np.testing.assert_allclose(sim.unwrapped_positions, ref, rtol=0, atol=1e-10)
    assert sim.n_builds > 1


@pytest.mark.parametrize("switch", ["sigma_obs_force", "pair_image_y", "boundary_substep"])
def test_each_switch_changes_the_trajectory(switch):
    """Every switch acts on its own (none is silently ignored)."""
    base = small()
    one = small(**{switch: SEED[switch]})
    a, b = pyflow.Simulation(base, seed=5), pyflow.Simulation(one, seed=5)
    a.run(300)
    b.run(300)
    assert not np.allclose(a.unwrapped_positions, b.unwrapped_positions, atol=1e-6)


def test_with_K_dt_one_walls_and_obstacle_are_projections():
    """K dt / zeta = 1: after every step each centre is on or outside the surfaces."""
    p = small(**SEED)
    assert p.K * p.dt / p.zeta == 1.0
    sim = pyflow.Simulation(p, seed=6)
    L_x, L_y = sim.box
    R = p.sigma_obs_force / 2
    for _ in range(50):
        sim.run(3)
        x = sim.positions
        assert x[:, 1].min() >= p.w - 1e-12 and x[:, 1].max() <= L_y - p.w + 1e-12
        dx = (x[:, 0] - L_x / 2 + L_x / 2) % L_x - L_x / 2
        r = np.hypot(dx, x[:, 1] - L_y / 2)
        assert r.min() >= R - 1e-12


def test_pairs_through_the_walls_are_listed():
    """pair_image_y: the list is the brute-force list with the minimum image in y."""
    p = small(**SEED, phi=1.4)
    sim = pyflow.Simulation(p, seed=7)
    sim.run(400)
    sim.positions = sim.positions                  # forces a rebuild at this state
    got = set(map(tuple, sim.neighbour_pairs().tolist()))
    want = list_pairs(sim.positions, sim.diameters, sim.box[0], sim.skin, L_y=sim.box[1])
    assert got == want
    seam = list_pairs(sim.positions, sim.diameters, sim.box[0], 0.0, L_y=sim.box[1]) - \
        list_pairs(sim.positions, sim.diameters, sim.box[0], 0.0)
    assert len(seam) > 0              # a compressed channel has contacts across the walls


def test_sampled_drag_and_velocity_are_the_substep_constraint():
    """Drag = minus the obstacle sub-step force of the next step; v = mean step / dt."""
    p = small(**SEED)
    sim = pyflow.Simulation(p, seed=8)
    sim.run(200)
    before = sim.unwrapped_positions
    s = sim.run(1, sample_every=1)          # samples the state at step 200, then steps
    _, obs = seed_code_reference(before, sim.diameters, sim.box, p, 1)
    np.testing.assert_allclose([s.drag_x[0], s.drag_y[0]], -obs[0], rtol=1e-9, atol=1e-12)
    v = (sim.unwrapped_positions - before).mean(axis=0) / p.dt
    np.testing.assert_allclose([s.v_x[0], s.v_y[0]], v, rtol=1e-9, atol=1e-13)
    assert abs(s.drag_x[0]) > 0           # the obstacle holds the flow back
    # the API agrees with the sampler
    sim2 = pyflow.Simulation(p, seed=8)
    sim2.run(200)
    np.testing.assert_allclose(sim2.drag(), -obs[0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(sim2.forces().mean(axis=0) / p.zeta, v, rtol=1e-9, atol=1e-13)


def test_the_box_is_sized_by_sigma_obs_not_by_the_force_diameter():
    a = pyflow.Simulation(small(), seed=9)
    b = pyflow.Simulation(small(**SEED), seed=9)
    assert a.box == b.box
    np.testing.assert_array_equal(a.diameters, b.diameters)
    # the start avoids only the disk the force acts on (diameter 3 instead of 5)
    L_x, L_y = b.box
    r = np.hypot(b.positions[:, 0] - L_x / 2, b.positions[:, 1] - L_y / 2)
    assert r.min() >= 1.5 and r.min() < 2.5


def test_seed_of_a_paper_cell_is_the_one_from_before_the_switches():
    """The cell hash of a parameter set without switches equals the hash of the
    13-field record that existed before them (computed here without identity())."""
    import hashlib
    from pyflow.ensemble.config import _cell_hash
    old_fields = ["N", "phi", "delta", "gamma", "w", "sigma_obs", "K", "alpha", "f_ext",
                  "dt", "zeta", "eps", "walls"]
    p = pyflow.Params(phi=1.1, f_ext=3e-4)
    text = json.dumps({k: getattr(p, k) for k in old_fields}, sort_keys=True)
    want = int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")
    assert _cell_hash(p) == want
    assert _cell_hash(p.replace(boundary_substep=True)) != want


def test_equivalent_settings_are_the_paper_model():
    assert pyflow.Params(sigma_obs_force=10.0) == pyflow.Params()
    assert pyflow.Params(walls=False, pair_image_y=True) == pyflow.Params(walls=False)
    with pytest.raises(ValueError, match="boundary_substep = True is invalid with walls"):
        pyflow.Params(walls=False, boundary_substep=True)
    with pytest.raises(ValueError, match="sigma_obs_force = 16.0 does not fit"):
        pyflow.Simulation(pyflow.Params(sigma_obs_force=16.0))


def test_paper_model_identity_is_unchanged_by_the_switches():
    """Seeds and resume checks hash Params.identity(): switches at their defaults are
    left out, so stores written before the switches existed stay valid."""
    p = pyflow.Params()
    assert set(p.to_dict()) - set(p.identity()) == {"sigma_obs_force", "pair_image_y",
                                                    "boundary_substep", "b", "cg_tol"}
    q = pyflow.Params(**SEED)
    assert q.identity()["sigma_obs_force"] == 3.0 and q.identity()["boundary_substep"]
    assert pyflow.Params.from_dict(json.loads(json.dumps(q.identity()))) == q
    assert pyflow.Params.from_dict(p.identity()) == p


def test_bad_switch_values_are_refused():
    with pytest.raises(ValueError, match="sigma_obs_force"):
        pyflow.Params(sigma_obs_force=-1.0)
    with pytest.raises(ValueError, match="pair_image_y"):
        pyflow.Params(pair_image_y=1)
    with pytest.raises(ValueError, match="boundary_substep"):
        pyflow.Simulation(small(boundary_substep=True), method="heun")
    text = "[model]\nN = 150\nsigma_obs = 4.0\nboundary_substep = 'yes'\n[run]\n" \
           "realizations = 1\nt_max = 10.0\nseed = 1\nenergy_every = 10.0\ncheckpoint_every = 10.0\n"
    with pytest.raises(ConfigError, match="boundary_substep"):
        parse_config(text)
    heun = text.replace("'yes'", "true").replace("[run]\n", "[run]\nmethod = 'heun'\n")
    with pytest.raises(ConfigError, match="method = 'heun' with \\[model\\] boundary_subst"):
        parse_config(heun)


def test_scene_presets_in_a_config():
    base = ("[model]\nN = 300\nsigma_obs = 6.0\n{model}\n[run]\nrealizations = 1\n"
            "t_max = 10.0\nseed = 1\nenergy_every = 10.0\ncheckpoint_every = 10.0\n")
    cfg = parse_config(base.format(model='scene = ["paper", "seed_code"]'))
    assert [p.scene for p in cfg.cells] == ["paper", "seed_code"]
    assert cfg.cells[0] == pyflow.Params(N=300, sigma_obs=6.0)
    seed = cfg.cells[1]
    assert (seed.sigma_obs_force, seed.pair_image_y, seed.boundary_substep) == (5.0, True, True)
    assert pyflow.Params(sigma_obs_force=4.0).scene == "custom"
    with pytest.raises(ConfigError, match="scene = 'seed-code' is invalid: allowed"):
        parse_config(base.format(model='scene = "seed-code"'))
    with pytest.raises(ConfigError, match="give the scene or its switches, not both"):
        parse_config(base.format(model='scene = "seed_code"\npair_image_y = false'))
