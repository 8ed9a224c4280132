"""The engine against independent computations: brute force, finite differences,
analytic cases."""
import math

import numpy as np
import pytest

import pyflow
from pyflow.engine.geometry import accessible_area
from pyflow.engine.kernels import EST

from reference import contacts, forces_energy, list_pairs

SMALL = dict(N=120, phi=1.2, sigma_obs=3.0)


def small(**kw):
    return pyflow.Params(**{**SMALL, **kw})


def relaxed(p, seed=1, steps=200):
    sim = pyflow.Simulation(p, seed=seed)
    sim.run(steps)
    return sim


# ---- geometry -----------------------------------------------------------------------

@pytest.mark.parametrize("phi,expected", [(1.3, 15.1), (0.9, 17.6)])
def test_paper_channel_heights(phi, expected):
    sim = pyflow.Simulation(pyflow.Params(phi=phi, delta=0.15), seed=3)
    L_x, L_y = sim.box
    assert abs(L_y - expected) < 0.06
    assert L_x == pytest.approx(3.0 * L_y, rel=1e-15)


@pytest.mark.parametrize("phi,delta,sigma_obs,w", [(1.2, 0.15, 10.0, 0.5), (0.4, 0.3, 0.0, 0.0),
                                                   (1.6, 0.0, 4.0, 1.5)])
def test_box_gives_phi_over_accessible_area(phi, delta, sigma_obs, w):
    p = pyflow.Params(phi=phi, delta=delta, sigma_obs=sigma_obs, w=w)
    sim = pyflow.Simulation(p, seed=11)
    L_x, L_y = sim.box
    area = L_x * (L_y - 2 * w) - math.pi * (sigma_obs / 2) ** 2
    assert area == pytest.approx(accessible_area(p, L_x, L_y), rel=1e-14)
    phi_back = np.sum(math.pi * (sim.diameters / 2) ** 2) / area
    assert phi_back == pytest.approx(phi, rel=1e-13)


@pytest.mark.parametrize("N,delta", [(900, 0.15), (900, 0.001), (2, 0.3), (5000, 0.07)])
def test_exact_diameter_statistics(N, delta):
    d = pyflow.Simulation(pyflow.Params(N=N, delta=delta, sigma_obs=0.0), seed=5).diameters
    assert abs(d.mean() - 1.0) < 1e-14
    assert abs(d.std() - delta) < 1e-13        # population std (ddof = 0)


def test_initial_positions_in_accessible_region():
    p = pyflow.Params()
    sim = pyflow.Simulation(p, seed=2)
    L_x, L_y = sim.box
    pos = sim.positions
    assert np.all((pos[:, 0] >= 0) & (pos[:, 0] < L_x))
    assert np.all((pos[:, 1] >= p.w) & (pos[:, 1] <= L_y - p.w))
    rc = np.hypot(pos[:, 0] - L_x / 2, pos[:, 1] - L_y / 2)
    assert np.all(rc >= p.sigma_obs / 2)


# ---- forces -------------------------------------------------------------------------

@pytest.mark.parametrize("alpha", [2.5, 2.0, 3.3, 1.5])
def test_forces_match_brute_force_and_energy(alpha):
    p = small(alpha=alpha, delta=0.3)
    sim = relaxed(p)
    f_ref, e_ref = forces_energy(sim.positions, sim.diameters, sim.box, p)
    np.testing.assert_allclose(sim.forces(), f_ref, rtol=1e-11, atol=1e-13)
    parts = sim.energy_parts()
    assert parts["pair"] == pytest.approx(e_ref[0], rel=1e-12)
    assert parts["wall"] == pytest.approx(e_ref[1], rel=1e-12, abs=1e-300)
    assert parts["obstacle"] == pytest.approx(e_ref[2], rel=1e-12, abs=1e-300)


def _state_with_all_terms(alpha):
    """A state with pair overlaps, particles in both walls and in the obstacle."""
    p = small(alpha=alpha, delta=0.2, N=60, phi=1.0)
    sim = pyflow.Simulation(p, seed=4)
    pos = sim.positions
    L_x, L_y = sim.box
    pos[0] = (3.0, 0.2)                 # in the bottom wall
    pos[1] = (3.6, 0.5 * p.w)           # in the bottom wall, overlapping 0
    pos[2] = (7.0, L_y - 0.1)           # in the top wall
    pos[3] = (L_x / 2 + 1.0, L_y / 2 + 0.3)   # inside the obstacle
    pos[4] = (L_x - 0.1, 4.0)           # across the periodic seam from 5
    pos[5] = (0.3, 4.1)
    sim.positions = pos
    return p, sim


@pytest.mark.parametrize("alpha", [2.5, 2.0, 3.3])
def test_forces_are_minus_gradient_of_energy(alpha):
    p, sim = _state_with_all_terms(alpha)
    pos0 = sim.positions
    f = sim.forces() - np.array([p.f_ext, 0.0])
    parts0 = sim.energy_parts()
    assert parts0["pair"] > 0 and parts0["wall"] > 0 and parts0["obstacle"] > 0
    h = 1e-6
    fd = np.zeros_like(pos0)
    for i in range(len(pos0)):
        for a in range(2):
            e = []
            for sgn in (+1, -1):
                q = pos0.copy()
                q[i, a] += sgn * h
                sim.positions = q
                e.append(sim.energy())
            fd[i, a] = -(e[0] - e[1]) / (2 * h)
    np.testing.assert_allclose(f, fd, rtol=1e-6, atol=1e-8)


def test_newtons_third_law_and_force_balance():
    p = small(delta=0.3)
    sim = relaxed(p)
    pos = sim.positions
    # with no walls, obstacle or drive the pair forces alone must sum to zero
    free = pyflow.Simulation(small(delta=0.3, K=0.0, f_ext=0.0), seed=1)
    free.positions = pos
    assert np.abs(free.forces().sum(axis=0)).max() < 1e-12
    # with them: sum F = N f_ext + walls + obstacle, and the drag is minus the obstacle part
    L_x, L_y = sim.box
    c = np.array([L_x / 2, L_y / 2])
    dc = pos - c
    rc = np.hypot(dc[:, 0], dc[:, 1])
    R = p.sigma_obs / 2
    inside = rc < R
    f_obs = (-p.K * (rc[inside] - R) / rc[inside])[:, None] * dc[inside]
    y = pos[:, 1]
    f_wall = np.sum(np.where(y < p.w, p.K * (p.w - y), 0) - np.where(y > L_y - p.w,
                    p.K * (y - L_y + p.w), 0))
    expect = np.array([p.N * p.f_ext, f_wall]) + f_obs.sum(axis=0)
    np.testing.assert_allclose(sim.forces().sum(axis=0), expect, atol=1e-11)
    np.testing.assert_allclose(sim.drag(), -f_obs.sum(axis=0), atol=1e-12)


def test_analytic_pair_wall_obstacle():
    """Two disks, one wall contact, one obstacle contact: closed-form values."""
    p = pyflow.Params(N=2, phi=0.005, delta=0.0, sigma_obs=2.0, f_ext=0.0, K=7.0)
    sim = pyflow.Simulation(p, seed=0)
    L_x, L_y = sim.box
    r = 0.8
    y0 = L_y / 2 + 2.5              # clear of the obstacle and the walls
    sim.positions = [[1.0, y0], [1.0 + r, y0]]
    u = 1.0 - r / 1.0
    fmag = u**1.5                              # (eps/s) u^(alpha - 1), s = 1
    np.testing.assert_allclose(sim.forces(), [[-fmag, 0], [fmag, 0]], rtol=1e-14)
    assert sim.energy() == pytest.approx(u**2.5 / 2.5, rel=1e-14)
    # a particle at depth 0.2 in the bottom wall, the other 0.3 inside the obstacle
    sim.positions = [[1.0, p.w - 0.2], [L_x / 2 + 0.7, L_y / 2]]
    f = sim.forces()
    np.testing.assert_allclose(f[0], [0, 7.0 * 0.2], rtol=1e-13)
    np.testing.assert_allclose(f[1], [7.0 * 0.3, 0], rtol=1e-13)
    np.testing.assert_allclose(sim.drag(), [-7.0 * 0.3, 0], rtol=1e-13)
    parts = sim.energy_parts()
    assert parts["wall"] == pytest.approx(0.5 * 7 * 0.04, rel=1e-13)
    assert parts["obstacle"] == pytest.approx(0.5 * 7 * 0.09, rel=1e-13)


def test_virial_matches_brute_force():
    p = small(delta=0.3)
    sim = relaxed(p)
    pos, sig = sim.positions, sim.diameters
    from reference import pair_separations
    d = pair_separations(pos, sim.box[0])
    r = np.sqrt((d * d).sum(-1))
    s = 0.5 * (sig[:, None] + sig[None, :])
    i, j = np.nonzero(np.triu(r < s, 1))
    u = 1 - r[i, j] / s[i, j]
    fij = (u**1.5 / s[i, j] / r[i, j])[:, None] * d[i, j]
    W = np.einsum("ka,kb->ab", d[i, j], fij)
    np.testing.assert_allclose(sim.virial(), W, rtol=1e-12)
    np.testing.assert_allclose(sim.stress(), -W / sim.accessible_area, rtol=1e-12)


# ---- neighbour list -----------------------------------------------------------------

@pytest.mark.parametrize("delta,seed", [(0.0, 1), (0.15, 2), (0.3, 3)])
def test_verlet_list_equals_brute_force(delta, seed):
    p = pyflow.Params(N=400, delta=delta, phi=1.1, sigma_obs=5.0)
    sim = pyflow.Simulation(p, seed=seed)
    rng = np.random.default_rng(seed)
    pos = sim.positions
    # pile particles onto the periodic seam so pairs across it are tested
    seam = rng.choice(p.N, 60, replace=False)
    pos[seam, 0] = rng.uniform(-0.8, 0.8, 60) % sim.box[0]
    sim.positions = pos
    got = set(map(tuple, sim.neighbour_pairs().tolist()))
    want = list_pairs(sim.positions, sim.diameters, sim.box[0], sim.skin)
    assert got == want
    assert any(abs(sim.positions[i, 0] - sim.positions[j, 0]) > sim.box[0] / 2 for i, j in got)


def test_no_contact_missed_during_a_fast_run():
    """Every contact present after every step is in the list, for the largest pair
    diameter of the actual sample (delta = 0.3), under a strong drive."""
    p = pyflow.Params(N=300, delta=0.3, phi=1.0, sigma_obs=4.0, f_ext=0.3)
    sim = pyflow.Simulation(p, seed=9, skin=0.2)
    assert sim.diameters.max() > 1.7
    builds0 = sim.n_builds
    for _ in range(150):
        sim.run(1)
        pos = sim.positions
        listed = set(map(tuple, sim.neighbour_pairs().tolist()))
        assert contacts(pos, sim.diameters, sim.box[0]) <= listed
        f_ref, _ = forces_energy(pos, sim.diameters, sim.box, p)
        np.testing.assert_allclose(sim.forces(), f_ref, rtol=1e-10, atol=1e-12)
    assert sim.n_builds - builds0 >= 5            # the list really was rebuilt


def test_head_on_pair_is_listed_before_it_touches():
    """The rebuild-at-skin/2 rule: two pairs pushed apart by their overlaps drive B
    and C head-on (each moves up to ~0.25); their gap 0.3 exceeds the skin 0.2 at the
    build, and closes by twice the largest displacement.  Rebuilding only when a disk
    has moved a full skin would let B and C touch unlisted (a uniform drive, moving
    all disks together, cannot show this)."""
    p = pyflow.Params(N=4, phi=0.05, delta=0.0, sigma_obs=0.0, f_ext=0.0, dt=0.05)
    sim = pyflow.Simulation(p, seed=0, skin=0.2)
    y = sim.box[1] / 2
    start = np.array([[2.0, y], [2.3, y], [3.6, y], [3.9, y]])     # A B  C D
    sim.positions = start
    assert set(map(tuple, sim.neighbour_pairs().tolist())) == {(0, 1), (2, 3)}
    gaps = []
    for _ in range(60):
        sim.run(1)
        pos = sim.positions
        gaps.append(pos[2, 0] - pos[1, 0])
        f_ref, _ = forces_energy(pos, sim.diameters, sim.box, p)
        np.testing.assert_allclose(sim.forces(), f_ref, rtol=1e-12, atol=1e-14)
    assert min(gaps) < 0.9                        # B and C did come into contact
    ref = euler_reference(start, sim.diameters, sim.box, p, 60)
    np.testing.assert_allclose(sim.unwrapped_positions, ref, rtol=0, atol=1e-12)


def test_list_grows_instead_of_truncating():
    p = pyflow.Params(N=500, phi=1.3, delta=0.2)
    sim = pyflow.Simulation(p, seed=1)
    want = list_pairs(sim.positions, sim.diameters, sim.box[0], sim.skin)
    sim._list.grow(10)                             # capacity far below the need
    sim.positions = sim.positions                  # forces a rebuild
    assert set(map(tuple, sim.neighbour_pairs().tolist())) == want
    assert len(sim._list) >= len(want)


# ---- dynamics -----------------------------------------------------------------------

def euler_reference(pos, sigma, box, p, nsteps):
    for _ in range(nsteps):
        f, _ = forces_energy(pos, sigma, box, p)
        pos = pos + p.dt / p.zeta * f
    return pos


@pytest.mark.parametrize("alpha,f_ext", [(2.5, 1e-2), (2.0, 3e-2)])
def test_trajectory_equals_all_pairs_euler(alpha, f_ext):
    p = small(alpha=alpha, f_ext=f_ext, delta=0.2, N=150, dt=0.05)
    sim = pyflow.Simulation(p, seed=6, skin=0.15)
    start = sim.unwrapped_positions
    sim.run(300)
    ref = euler_reference(start, sim.diameters, sim.box, p, 300)
    np.testing.assert_allclose(sim.unwrapped_positions, ref, rtol=0, atol=1e-10)
    assert sim.time == pytest.approx(300 * p.dt)
    assert sim.n_builds > 1


@pytest.mark.parametrize("method", ["euler", "heun"])
def test_trajectory_at_zeta_not_one_equals_all_pairs_reference(method):
    """zeta = 2.5 in the paper's model (K dt / zeta = 0.4, not the seed code's 1):
    every force enters the step divided by zeta."""
    p = small(zeta=2.5, f_ext=5e-2, delta=0.2, N=150, dt=0.1)
    sim = pyflow.Simulation(p, seed=6, skin=0.15, method=method)
    start = sim.unwrapped_positions
    sim.run(300)
    ref = (euler_reference if method == "euler" else heun_reference)(
        start, sim.diameters, sim.box, p, 300)
    np.testing.assert_allclose(sim.unwrapped_positions, ref, rtol=0, atol=1e-10)
    drift = (sim.unwrapped_positions - start)[:, 0].mean()
    assert 0.5 * p.f_ext / p.zeta * sim.time < drift < p.f_ext / p.zeta * sim.time


def test_seed_reproduces_bits_and_splitting_does_not_matter():
    p = small(f_ext=1e-2)
    a, b, c = (pyflow.Simulation(p, seed=21) for _ in range(3))
    a.run(400)
    for _ in range(4):
        b.run(100)
    s = c.run(400, sample_every=7)        # sampling must not perturb the trajectory
    assert np.array_equal(a.unwrapped_positions, b.unwrapped_positions)
    assert np.array_equal(a.unwrapped_positions, c.unwrapped_positions)
    assert len(s) == 400 // 7 + 1 and s.step[0] == 0 and s.step[-1] == 399
    d = pyflow.Simulation(p, seed=22)
    assert not np.array_equal(d.positions, pyflow.Simulation(p, seed=21).positions)


def test_samples_are_the_state_measurements():
    p = small(f_ext=1e-2)
    sim = pyflow.Simulation(p, seed=3)
    s1 = sim.run(50, sample_every=25)
    assert list(s1.step) == [0, 25, 50]
    e_now = sim.energy()
    assert s1.energy[-1] == pytest.approx(e_now, rel=1e-13)
    f = sim.forces()
    assert s1.v_x[-1] == pytest.approx(f[:, 0].mean() / p.zeta, rel=1e-12)
    s2 = sim.run(50, sample_every=25)     # the state at step 50 is not sampled twice
    assert list(s2.step) == [75, 100]
    assert np.all(s2.max_disp > 0)


def test_positions_wrapped_and_unwrapped():
    p = small(f_ext=0.2, K=10.0)
    sim = pyflow.Simulation(p, seed=8)
    u0 = sim.unwrapped_positions
    sim.run(1500)
    L_x = sim.box[0]
    pos = sim.positions
    assert np.all((pos[:, 0] >= 0) & (pos[:, 0] < L_x))
    un = sim.unwrapped_positions
    assert np.allclose((un[:, 0] - pos[:, 0]) / L_x, np.round((un[:, 0] - pos[:, 0]) / L_x))
    assert (un[:, 0] - u0[:, 0]).mean() > L_x       # the sample crossed the seam
    assert np.all(np.abs(un[:, 0] - u0[:, 0]) < p.f_ext / p.zeta * sim.time + 5.0)


# ---- checkpoints --------------------------------------------------------------------

@pytest.mark.parametrize("method,at", [("euler", 137), ("heun", 1)])
def test_checkpoint_state_continues_bit_for_bit(method, at):
    p = small(f_ext=2e-2, delta=0.2)
    skin = 0.3 if method == "euler" else 0.05
    a = pyflow.Simulation(p, seed=31, method=method, skin=skin)
    a.run(at)                  # heun at step 1: the list was built with an enlarged skin
    state = a.get_state()
    if method == "heun":
        assert state["est"][EST.index["skin"]] > a.skin
    b = pyflow.Simulation(p, seed=999, method=method, skin=skin)   # another start
    b.set_state(state)
    sa = a.run(400, sample_every=10)
    sb = b.run(400, sample_every=10)
    assert np.array_equal(a.unwrapped_positions, b.unwrapped_positions)
    assert np.array_equal(sa.energy, sb.energy) and np.array_equal(sa.max_disp, sb.max_disp)
    assert a.n_builds == b.n_builds


# ---- integrators, stability bound, monitors -------------------------------

def heun_reference(pos, sigma, box, p, nsteps):
    for _ in range(nsteps):
        f1, _ = forces_energy(pos, sigma, box, p)
        pp = pos + p.dt / p.zeta * f1
        f2, _ = forces_energy(pp, sigma, box, p)
        pos = pos + 0.5 * p.dt / p.zeta * (f1 + f2)
    return pos


def test_heun_trajectory_equals_all_pairs_heun_and_converges_at_second_order():
    p = small(f_ext=1e-2, delta=0.2, N=150, dt=0.05)
    sim = pyflow.Simulation(p, seed=6, skin=0.15, method="heun")
    start = sim.unwrapped_positions
    sim.run(200)
    ref = heun_reference(start, sim.diameters, sim.box, p, 200)
    np.testing.assert_allclose(sim.unwrapped_positions, ref, rtol=0, atol=1e-10)
    # the error after t = 2 against a fine Heun run falls ~4x per halving of dt for
    # Heun and ~2x for Euler
    def final(method, dt):
        q = p.replace(dt=dt)
        s = pyflow.Simulation(q, seed=6, skin=0.15, method=method)
        s.positions = start
        s.run(int(round(2.0 / dt)))
        return s.unwrapped_positions
    fine = final("heun", 0.0025)
    e = {m: [np.abs(final(m, dt) - fine).max() for dt in (0.04, 0.02, 0.01)]
         for m in ("euler", "heun")}
    for m, order in (("euler", 1), ("heun", 2)):
        ratios = np.array(e[m][:-1]) / np.array(e[m][1:])
        assert np.all(np.abs(np.log2(ratios) - order) < 0.35), (m, ratios)


def test_dt_above_the_wall_bound_is_refused_with_a_safe_value():
    p = small(dt=0.25)                              # K dt / zeta = 2.5 > 2
    with pytest.raises(ValueError, match=r"dt = 0.25 is at or above the stability bound.*"
                                         r"2 zeta / K = 0.2.*safe value is dt = 0.1"):
        pyflow.Simulation(p, seed=0)
    with pytest.warns(RuntimeWarning, match="dt = 0.25"):
        pyflow.Simulation(p, seed=0, stability="warn")
    b = pyflow.Simulation(small(), seed=0).stability
    assert b["dt_wall"] == pytest.approx(0.2) and b["dt_contact"] > 0.1


def test_monitor_obstacle_depth_and_wall():
    p = small(f_ext=0.0, sigma_obs=3.0, delta=0.0)
    sim = pyflow.Simulation(p, seed=2)
    L_x, L_y = sim.box
    pos = sim.positions
    pos[7] = (L_x / 2 + 0.2, L_y / 2)               # 1.3 deep in a radius-1.5 obstacle
    sim.positions = pos
    with pytest.raises(pyflow.SimulationError, match=r"step 0: .*deeper than obstacle_tol.*"
                                                     r"\(particle 7\)") as exc:
        sim.run(10, sample_every=5)
    assert exc.value.cause == "obstacle" and exc.value.particle == 7 and exc.value.step == 0
    sim2 = pyflow.Simulation(p, seed=2, monitor={"obstacle_tol": 0})
    sim2.positions = pos
    sim2.run(10, sample_every=5)                    # switched off: pushed out, fine
    pos[7] = (3.0, -0.6)                            # past the bottom wall's outer face
    sim3 = pyflow.Simulation(p, seed=2)
    sim3.positions = pos
    with pytest.raises(pyflow.SimulationError, match="beyond a wall") as exc:
        sim3.run(10, sample_every=5)
    assert exc.value.particle == 7


def test_monitor_energy_jump():
    """Contacts 1e4 times too stiff for dt = 0.1 kick disks deep into the walls: with
    the wall and obstacle monitors off, the energy monitor stops the run."""
    p = small(eps=1e4, f_ext=0.0)
    sim = pyflow.Simulation(p, seed=3, stability="off",
                            monitor={"wall_tol": 0, "obstacle_tol": 0, "energy_jump": 1.0})
    with pytest.raises(pyflow.SimulationError, match="energy rose by more than") as exc:
        sim.run(200, sample_every=1)
    assert exc.value.cause == "energy_jump" and exc.value.step >= 1
    # setting positions starts a new reference: no jump reported against the old state
    sim2 = pyflow.Simulation(small(f_ext=0.0), seed=3, monitor={"energy_jump": 1e-6})
    sim2.run(10, sample_every=5)
    pos = sim2.positions
    pos[:40] = pos[40:80] + 0.05
    sim2.positions = pos
    sim2.run(0, sample_every=5)

def test_stability_matrix_has_no_silent_nan_and_clear_errors():
    from pyflow.studies.stability import stability_matrix
    rows = {r["cell"]: r for r in stability_matrix(quick=True)}
    assert all(r["outcome"] in ("ok", "refused", "stopped") for r in rows.values())
    assert rows["delta = 0.5"]["outcome"] == "refused" and "delta = 0.5" in \
        rows["delta = 0.5"]["detail"]
    assert rows["f_ext = 10"]["outcome"] == "refused" and "f_ext = 10" in \
        rows["f_ext = 10"]["detail"]
    assert rows["dt = 1.1 x wall bound (2 zeta/K)"]["outcome"] == "refused"
    assert rows["dt = 0.9 x wall bound (2 zeta/K)"]["outcome"] == "ok"
    assert rows["N = 2"]["outcome"] == "refused" and "sigma_obs" in rows["N = 2"]["detail"]
    assert rows["N = 1, sigma_obs = 0, delta = 0"]["outcome"] == "ok"
    assert rows["K = 1e-3"]["outcome"] == "stopped" and "beyond a wall" in \
        rows["K = 1e-3"]["detail"]
    assert rows["start: disks deep in the obstacle"]["outcome"] == "stopped"
    for label in ("phi = 0.3", "phi = 1.6", "f_ext = 0", "sigma_obs = 0", "N = 20000",
                  "K = 1e4, dt = 1e-4"):
        assert rows[label]["outcome"] == "ok", (label, rows[label])


def test_accuracy_quick_study_shows_first_and_second_order(tmp_path):
    import argparse
    from pyflow.studies.accuracy import run_study
    runs, orders, verdicts = run_study(argparse.Namespace(quick=True, N=300, sigma_obs=6.0,
                                                         realizations=1))
    for scene in orders:
        assert abs(orders[scene]["euler"] - 1.0) < 0.25, orders
        assert 1.6 < orders[scene]["heun"] < 2.8, orders
    ok = [r for r in runs if r["status"] == "ok" and r["dt"] == 0.1]
    assert all(r["cost"] > 0 for r in ok)
    assert {v["agreement"] for v in verdicts} <= {0.0, 0.5, 1.0}


# ---- the bulk box periodic in y (a scene) ----------------------------------

def bulk(**kw):
    return pyflow.Params(**{"N": 200, "phi": 1.2, "sigma_obs": 3.0, "walls": False,
                            "f_ext": 1e-2, "delta": 0.2, **kw})


def test_bulk_box_geometry_and_wrapping():
    p = bulk(sigma_obs=0.0)
    sim = pyflow.Simulation(p, seed=1)
    L_x, L_y = sim.box
    assert L_x * L_y == pytest.approx(np.sum(np.pi * sim.diameters**2 / 4) / p.phi, rel=1e-13)
    pos = sim.positions
    pos[:5, 1] = [-0.2, L_y + 0.1, 3 * L_y + 0.5, 0.0, -2 * L_y]
    sim.positions = pos
    y = sim.positions[:, 1]
    assert np.all((y >= 0) & (y < L_y))
    np.testing.assert_allclose(sim.unwrapped_positions[:5, 1], pos[:5, 1], atol=1e-12)


def test_bulk_box_list_forces_and_gradient():
    p = bulk()
    sim = pyflow.Simulation(p, seed=2)
    rng = np.random.default_rng(0)
    pos = sim.positions
    k = rng.choice(p.N, 40, replace=False)          # crowd both seams
    pos[k[:20], 1] = rng.uniform(-0.6, 0.6, 20) % sim.box[1]
    pos[k[20:], 0] = rng.uniform(-0.6, 0.6, 20) % sim.box[0]
    sim.positions = pos
    got = set(map(tuple, sim.neighbour_pairs().tolist()))
    want = list_pairs(sim.positions, sim.diameters, sim.box[0], sim.skin, sim.box[1])
    assert got == want
    L_y = sim.box[1]
    assert any(abs(sim.positions[i, 1] - sim.positions[j, 1]) > L_y / 2 for i, j in got)
    f_ref, e_ref = forces_energy(sim.positions, sim.diameters, sim.box, p)
    np.testing.assert_allclose(sim.forces(), f_ref, rtol=1e-11, atol=1e-13)
    parts = sim.energy_parts()
    assert parts["wall"] == 0 and parts["pair"] == pytest.approx(e_ref[0], rel=1e-12)
    # finite differences on a few particles near the y seam
    q0 = sim.positions
    h = 1e-6
    for i in k[:6]:
        for a in range(2):
            e = []
            for sg in (1, -1):
                q = q0.copy()
                q[i, a] += sg * h
                sim.positions = q
                e.append(sim.energy())
            fd = -(e[0] - e[1]) / (2 * h)
            assert fd == pytest.approx(f_ref[i, a] - (p.f_ext if a == 0 else 0), abs=1e-7)


def test_bulk_box_trajectory_equals_all_pairs_euler():
    p = bulk(dt=0.05, f_ext=3e-2)
    sim = pyflow.Simulation(p, seed=3, skin=0.15)
    start = sim.unwrapped_positions
    sim.run(300)
    ref = euler_reference(start, sim.diameters, sim.box, p, 300)
    np.testing.assert_allclose(sim.unwrapped_positions, ref, rtol=0, atol=1e-10)
    assert sim.n_builds > 1


def test_wrapped_positions_and_images_add_up_to_the_unwrapped():
    p = small(f_ext=0.2)
    sim = pyflow.Simulation(p, seed=4)
    for _ in range(6):
        sim.run(37)                        # call ends between list builds
        wr, img = sim.wrapped_with_images()
        np.testing.assert_allclose(wr + img * np.asarray(sim.box), sim.unwrapped_positions,
                                   rtol=0, atol=1e-9)
        assert np.all((wr[:, 0] >= 0) & (wr[:, 0] < sim.box[0]))


def test_heun_enlarged_skin_survives_a_list_growth_retry():
    """The number of builds (stored with every task) must not depend on the list
    capacity, which differs between a resumed run and an uninterrupted one."""
    p = small(f_ext=2e-2, delta=0.2)
    a = pyflow.Simulation(p, seed=31, method="heun", skin=0.05)
    b = pyflow.Simulation(p, seed=31, method="heun", skin=0.05)
    b._list.grow(10)                                # tiny capacity: growth mid-call
    b._ctr.rebuild = 1
    a._ctr.rebuild = 1
    a.run(50)
    b.run(50)
    assert np.array_equal(a.unwrapped_positions, b.unwrapped_positions)
    assert a.n_builds == b.n_builds
