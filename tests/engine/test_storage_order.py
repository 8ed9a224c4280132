"""The kernels' storage order (pyflow.engine.order) and the plain step's fused move
(pyflow_integrate forces_and_move), against independent computations: a re-sorted
storage changes no label, no observable beyond rounding and no bit of a split or
restored run; every step moves each disk by dt/zeta times the force the separate
force evaluation gives at its state; the pair pass of many blocks is the brute force's.
"""
import numpy as np
import pytest

import pyflow
from pyflow.engine import order
from pyflow.engine.kernels import CTR, cells
from pyflow.engine.numerics import Numerics

from reference import forces_energy

# several blocks of 256 pairs (about 1,100 pairs), a fast drive: disks cross the seam
P = pyflow.Params(N=400, phi=1.2, sigma_obs=3.0, f_ext=0.05, delta=0.2)


def sim_of(params=P, seed=5, every=0, **kw):
    return pyflow.Simulation(params, seed=seed, numerics=Numerics(sort_every=every, **kw))


def test_default_re_sorts_only_large_systems():
    assert order.sort_every(None, order.SORT_MIN_N - 1) == 0
    assert order.sort_every(None, order.SORT_MIN_N) == order.SORT_EVERY
    assert order.sort_every(0, 10**6) == 0 and order.sort_every(7, 10) == 7
    assert pyflow.Simulation(P, seed=1).sort_every == 0
    big = pyflow.Params(N=order.SORT_MIN_N, phi=1.2)
    assert pyflow.Simulation(big, seed=1).sort_every == order.SORT_EVERY
    with pytest.raises(ValueError, match="sort_every = -1 is invalid: allowed range"):
        Numerics(sort_every=-1)


def test_cell_order_is_columns_then_y_and_stable():
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 10, size=(500, 2))
    p = order.cell_order(x, lx=10.0, ly=10.0, column=1.5)
    col = np.floor(x[p, 0] / 1.5)
    assert np.all(np.diff(col) >= 0)
    same = np.diff(col) == 0
    assert np.all(np.diff(x[p, 1])[same] >= 0)
    assert np.array_equal(order.cell_order(x[p], lx=10.0, ly=10.0, column=1.5), np.arange(500))
    assert np.array_equal(order.to_labels(order.to_storage(x, p), p), x)
    # two re-sorts in a row: the composed order maps the twice-moved storage to labels
    q = rng.permutation(500)
    twice = order.to_storage(order.to_storage(x, p), q)
    assert np.array_equal(order.to_labels(twice, order.compose(order.compose(None, p), q)),
                          x)


def test_re_sorted_storage_keeps_every_label_and_observable():
    plain, moved = sim_of(every=0), sim_of(every=25)
    assert np.array_equal(plain.diameters, moved.diameters)
    plain.run(300)
    moved.run(300)
    st = moved.get_state()
    assert "order" in st and not np.array_equal(st["order"], np.arange(P.N))
    assert "order" not in plain.get_state()
    # the same disks, each under its label (the sums' order differs: rounding only)
    assert np.array_equal(moved.diameters, plain.diameters)
    np.testing.assert_allclose(moved.unwrapped_positions, plain.unwrapped_positions,
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(moved.positions, plain.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(moved.forces(), plain.forces(), rtol=0, atol=1e-9)
    np.testing.assert_allclose(moved.velocities(), plain.velocities(), rtol=0, atol=1e-9)
    assert moved.energy() == pytest.approx(plain.energy(), rel=1e-9)
    wr, img = moved.wrapped_with_images()
    np.testing.assert_allclose(wr + img * np.asarray(moved.box), moved.unwrapped_positions,
                               rtol=0, atol=1e-9)
    # the pairs by label: the contacts of the two runs are the same pairs
    def contacts(sim):
        pos, d = sim.unwrapped_positions, sim.diameters
        pairs = sim.neighbour_pairs()
        dx = pos[pairs[:, 0]] - pos[pairs[:, 1]]
        dx[:, 0] -= sim.box[0] * np.round(dx[:, 0] / sim.box[0])
        s = 0.5 * (d[pairs[:, 0]] + d[pairs[:, 1]])
        return {tuple(q) for q in pairs[np.hypot(*dx.T) < s]}
    assert contacts(moved) == contacts(plain) and len(contacts(plain)) > P.N


def test_re_sorted_run_is_split_and_restore_invariant_bit_for_bit():
    one = sim_of(every=40)
    s_one = one.run(500, sample_every=30)
    parts = sim_of(every=40)
    for k in (1, 39, 83, 200, 177):
        parts.run(k, sample_every=30)
    assert np.array_equal(parts.unwrapped_positions, one.unwrapped_positions)
    half = sim_of(every=40)
    half.run(120, sample_every=30)
    # the state by label: xs is the unwrapped positions of the last sample (step 120)
    st = half.get_state()
    assert np.array_equal(st["xs"], half.unwrapped_positions)
    assert np.array_equal(st["x"] + st["img"] * np.asarray(half.box),
                          half.unwrapped_positions)
    back = sim_of(seed=99, every=40)
    back.set_state(st)
    s_back = back.run(380, sample_every=30)
    assert np.array_equal(back.unwrapped_positions, one.unwrapped_positions)
    assert np.array_equal(back.diameters, one.diameters)
    first = int(np.searchsorted(s_one.step, s_back.step[0]))    # after the restore
    assert s_back.step[0] == 150 and np.array_equal(s_back.step, s_one.step[first:])
    for col in ("energy", "drag_x", "v_x", "W_xy"):
        assert np.array_equal(getattr(s_back, col), getattr(s_one, col)[first:]), col


def test_a_sample_at_a_re_sort_is_the_same_however_the_run_was_split():
    """The sample due at a re-sort's step is taken before the re-sort, whether the
    stretch before it sampled or not."""
    a, b = sim_of(every=40), sim_of(every=40)
    a.run(80)
    b.run(79)
    sa, sb = a.run(30, sample_every=10), b.run(31, sample_every=10)
    assert sa.step[0] == 80 and sb.step[0] == 80
    for col in ("energy", "W_xy", "drag_x", "max_disp"):
        assert np.array_equal(getattr(sa, col), getattr(sb, col)), col


def test_samples_of_a_re_sorted_run_are_the_unsorted_runs():
    plain, moved = sim_of(every=0), sim_of(every=25)
    sp, sm = plain.run(300, sample_every=20), moved.run(300, sample_every=20)
    for col in ("energy", "W_xy", "drag_x", "v_x", "max_disp"):
        np.testing.assert_allclose(getattr(sm, col), getattr(sp, col), rtol=1e-8,
                                   atol=1e-12, err_msg=col)


def test_friction_run_re_sorted_keeps_its_velocities_and_history():
    """The history moves with its disks: the solve's start (the extrapolation of the
    last three levels, two of them from before the re-sort at step 390) and the
    iterations it saves are the unsorted run's."""
    fr = pyflow.Params(N=400, phi=1.2, sigma_obs=3.0, f_ext=0.02, b=1.0, cg_tol=1e-10)
    plain, moved = sim_of(fr, every=0), sim_of(fr, every=30)
    plain.run(100)
    moved.run(100)
    s_plain, s_moved = plain.run(291, sample_every=10), moved.run(291, sample_every=10)
    assert moved.get_state()["order"] is not None
    np.testing.assert_allclose(moved.unwrapped_positions, plain.unwrapped_positions,
                               rtol=0, atol=1e-7)
    np.testing.assert_allclose(moved.velocities(), plain.velocities(), rtol=0, atol=1e-7)
    np.testing.assert_allclose(moved.friction_start(), plain.friction_start(), rtol=0,
                               atol=1e-7)
    it_plain, it_moved = s_plain.cg_iters[1:].mean(), s_moved.cg_iters[1:].mean()
    assert it_plain > 3 and abs(it_moved - it_plain) < 0.03 * it_plain
    # the contacts' fingerprint hashes labels: the same contacts, the same fingerprint
    ctr = [dict(zip(CTR.names, s.get_state()["ctr"].tolist())) for s in (plain, moved)]
    assert ctr[0]["contact_hash"] >= 0
    assert ctr[1]["contact_hash"] == ctr[0]["contact_hash"]
    assert ctr[1]["contact_jump"] == ctr[0]["contact_jump"]


def test_errors_name_the_particle_by_its_label():
    sim = sim_of(every=25)
    sim.run(100)
    st = sim.get_state()
    assert not np.array_equal(st["order"], np.arange(P.N))
    label = 17
    centre = np.array(sim.box) / 2
    for key in ("x", "xref", "xs"):
        st[key] = st[key].copy()
        st[key][label] = centre            # exactly at the obstacle's centre
    st["img"] = st["img"].copy()
    st["img"][label] = 0
    again = sim_of(every=25)
    again.set_state(st)
    with pytest.raises(pyflow.SimulationError) as err:
        again.run(1)
    assert err.value.particle == label and f"(particle {label})" in str(err.value)


def test_a_bad_order_is_refused_and_changes_nothing():
    sim = sim_of(every=25)
    sim.run(60)
    st = sim.get_state()
    keep = sim.get_state()
    other = sim_of(seed=8, every=25)
    before = other.get_state()
    for bad in (np.zeros(P.N, int), np.arange(P.N - 1), np.arange(P.N) + 0.5,
                np.arange(P.N)[::-1] + 1):
        with pytest.raises(ValueError, match=r"state\['order'\] .*permutation of 0..399"):
            other.set_state({**st, "order": bad})
        now = other.get_state()
        assert all(np.array_equal(now[k], before[k], equal_nan=True) for k in before)
    older = {k: v for k, v in keep.items() if k != "order"}   # a checkpoint before orders
    other.set_state(older)
    assert "order" not in other.get_state()
    assert np.array_equal(other.unwrapped_positions, keep["x"] + keep["img"]
                          * np.asarray(other.box))


def test_setting_positions_returns_to_the_labels_order():
    sim = sim_of(every=25)
    sim.run(100)
    d, pos = sim.diameters, sim.unwrapped_positions
    assert sim.get_state().get("order") is not None
    sim.positions = pos
    assert "order" not in sim.get_state()
    assert np.array_equal(sim.diameters, d)
    np.testing.assert_allclose(sim.unwrapped_positions, pos, rtol=0, atol=1e-12)


@pytest.mark.parametrize("every", [0, 7])
@pytest.mark.parametrize("walls", [True, False])
def test_every_step_moves_each_disk_by_the_force_at_its_state(every, walls):
    """The fused move (plain Euler) against the separate force evaluation
    (Simulation.forces: compute_forces over the whole list), step by step, with the
    storage as the start left it and re-sorted every 7 steps (head and back of
    list_reach then nontrivial), in the channel and in the bulk box.  N = 4,000: the
    disks move in several stretches (of 1,024 or more: forces_and_move's mchunk)."""
    p = pyflow.Params(N=4000, phi=1.2, sigma_obs=6.0 if walls else 0.0, f_ext=0.1,
                      delta=0.2, walls=walls)
    sim = sim_of(p, every=every)
    sim.run(50)
    builds = sim.n_builds
    dtz = p.dt / p.zeta
    worst = 0.0
    for _ in range(120):
        f, x0 = sim.forces(), sim.unwrapped_positions
        sim.run(1)
        worst = max(worst, np.abs(sim.unwrapped_positions - (x0 + dtz * f)).max())
    assert worst < 1e-12
    assert sim.n_builds - builds >= 3                 # lists of several states
    m = sim.n_pairs
    back, head = cells.list_reach(n=p.N, np=m, pi=sim._list.pi, pj=sim._list.pj)
    assert back < 400 and head < 400                  # moves before the end (mchunk)


def test_list_reach_bounds_every_pair():
    """list_reach's (back, head) against the lists themselves: every pair reaching
    back satisfies one of the two bounds, and each bound is attained."""
    for every, walls in ((0, True), (5, True), (5, False)):
        p = pyflow.Params(N=900, phi=1.2, sigma_obs=3.0 if walls else 0.0, f_ext=0.1,
                          walls=walls)
        sim = sim_of(p, every=every)
        sim.run(40)
        n, m = p.N, sim.n_pairs
        pi, pj = sim._list.pi, sim._list.pj
        back, head = cells.list_reach(n=n, np=m, pi=pi, pj=pj)
        d = pi[:m].astype(int) - pj[:m].astype(int)
        far = d > n // 2
        assert np.all((d <= back) | (pj[:m] <= head))
        assert back == max(0, d[~far].max()) and head == (pj[:m][far].max() if far.any()
                                                          else 0)
        if every and walls:
            assert 0 < back < n // 4 and 0 < head < n // 4    # cell order: a few columns
    pi = np.array([3, 1, 2], np.int32)
    pj = np.array([1, 3, 1], np.int32)
    assert tuple(cells.list_reach(n=5, np=3, pi=pi, pj=pj)) == (5, 0)   # not ascending


@pytest.mark.parametrize("alpha", [2.5, 2.0])
@pytest.mark.parametrize("walls", [True, False])
def test_forces_of_many_blocks_match_brute_force(alpha, walls):
    """The pair pass at N = 900 (about ten blocks, an odd last one): the channel's
    pairs two by two with a shared division, the bulk box's one by one."""
    p = pyflow.Params(N=900, phi=1.2, alpha=alpha, delta=0.3, walls=walls,
                      sigma_obs=10.0 if walls else 0.0)
    sim = sim_of(p, every=0)
    sim.run(200)
    assert sim.n_pairs > 9 * 256
    f_ref, e_ref = forces_energy(sim.positions, sim.diameters, sim.box, p)
    np.testing.assert_allclose(sim.forces(), f_ref, rtol=1e-11, atol=1e-13)
    assert sim.energy_parts()["pair"] == pytest.approx(e_ref[0], rel=1e-12)
