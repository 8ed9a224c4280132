"""Bubble-bubble viscous friction: zeta v_i + b sum_j (v_i - v_j) = F_i over
the contacts j of disk i, solved by the kernels' conjugate gradients.

Every check compares with an independent computation: numpy's Euler step from the
kernels' forces (bit for bit at b = 0), a dense numpy solve with the contacts found
here by brute force, analytic growth factors of a compressed ring and of a layer inside
a wall, and the power balance of the model's own equations.
"""
import json
import math
import warnings

import numpy as np
import pytest

from pyflow import Params, Simulation
from pyflow.engine.kernels import (CONTACT_HASH_MOD, CTR, MODEL, SWITCHES, SimulationError,
                                   friction)
from pyflow.engine.stability import (LAM_EFF, friction_matrix, hessian, rate_max,
                                     stability_bound)
from reference import forces_energy, pair_separations
from configs import config, tables



def solve(zeta, b, tol, maxit) -> dict:
    """friction_velocities' model arrays for one solve (the slots it does not read 0)."""
    return dict(prm=MODEL.new(zeta=zeta, b=b, cg_tol=tol).array,
                sw=SWITCHES.new(cg_maxit=maxit).array)


def compressed(b=1.0, seed=3, steps=400, **kw):
    """A channel at phi = 1.3 with the obstacle, relaxed a little: contacts between
    disks, across the periodic seam, with the walls and with the obstacle."""
    p = Params(**{"N": 300, "phi": 1.3, "sigma_obs": 5.0, "f_ext": 1e-3, "b": b,
                  "cg_tol": 1e-12, **kw})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        sim = Simulation(p, seed=seed)
    sim.run(steps)
    return sim


def brute_contacts(sim):
    """(i, j) with i < j and r_ij < s_ij, all pairs, minimum image as the model's box."""
    pos, sig = sim.positions, sim.diameters
    L_x, L_y = sim.box
    d = pair_separations(pos, L_x, None if sim.params.walls else L_y)
    r = np.hypot(d[..., 0], d[..., 1])
    s = 0.5 * (sig[:, None] + sig[None, :])
    i, j = np.nonzero(np.triu(r < s, 1))
    return i, j, d


def dense_matrix(sim, i, j):
    """zeta I + b L over the contacts (i, j), dense (the same for both components)."""
    n, p = sim.N, sim.params
    lap = np.zeros((n, n))
    np.add.at(lap, (i, i), 1.0)
    np.add.at(lap, (j, j), 1.0)
    np.add.at(lap, (i, j), -1.0)
    np.add.at(lap, (j, i), -1.0)
    return p.zeta * np.eye(n) + p.b * lap


def dense_velocities(sim, F, i, j):
    """numpy's solve of (zeta I + b L) v = F."""
    return np.linalg.solve(dense_matrix(sim, i, j), F)


def relative_residual(sim, F, i, j, v):
    """||F - A v|| / ||F|| with numpy's A: the quantity cg_tol bounds."""
    return np.linalg.norm(F - dense_matrix(sim, i, j) @ v) / np.linalg.norm(F)


# ---- b = 0 is today's model ---------------------------------------------------------

def test_frictionless_step_is_the_plain_step_bit_for_bit():
    """b = 0 never enters the solve: each step is x + (dt / zeta) F(x) exactly as numpy
    computes it from the kernels' forces (a solve would differ in the last bits), and
    no iteration is counted."""
    sim = compressed(b=0.0, zeta=2.5)
    dtz = sim.params.dt / sim.params.zeta
    for _ in range(5):
        sim.run(0)                       # a pending list build (and wrap) happens first
        x0 = sim.get_state()["x"]
        F = sim.forces()
        s = sim.run(1, sample_every=1)
        assert np.array_equal(sim.get_state()["x"], x0 + dtz * F)
        assert not s.cg_iters.any()
    heun = compressed(b=0.0, steps=0)
    heun.method = "heun"
    assert not heun.run(20, sample_every=5).cg_iters.any()


def test_b_zero_ignores_the_solver_settings():
    a = compressed(b=0.0, steps=300)
    c = Simulation(a.params.replace(cg_tol=0.5), seed=3, cg_maxiter=1, stability="off")
    c.run(300)
    assert np.array_equal(a.unwrapped_positions, c.unwrapped_positions)


# ---- the solve against numpy ---------------------------------------------------------

@pytest.mark.parametrize("b", [0.1, 1.0, 10.0])
@pytest.mark.parametrize("walls", [True, False])
def test_cg_velocities_equal_a_dense_solve(b, walls):
    """The kernels' velocities against numpy's dense solve with the contacts found
    here over all pairs; the scene has pairs across the periodic seam(s), disks in the
    walls and inside the obstacle.  ||A (v - v_dense)|| <= cg_tol ||F|| bounds the
    difference by cg_tol ||F|| / zeta."""
    sim = compressed(b=b, walls=walls, sigma_obs=5.0 if walls else 0.0)
    F = sim.forces()
    F_ref, _ = forces_energy(sim.positions, sim.diameters, sim.box, sim.params)
    assert np.allclose(F, F_ref, atol=1e-12)
    i, j, d = brute_contacts(sim)
    pos, (L_x, L_y) = sim.positions, sim.box
    assert np.any(np.abs(pos[i, 0] - pos[j, 0]) > L_x / 2)              # across x's seam
    if walls:
        assert np.any(pos[:, 1] < sim.params.w)                         # in a wall
        c = np.hypot(pos[:, 0] - L_x / 2, pos[:, 1] - L_y / 2)
        assert np.any(c < sim.params.sigma_obs / 2)                     # in the obstacle
    else:
        assert np.any(np.abs(pos[i, 1] - pos[j, 1]) > L_y / 2)          # across y's seam
    v = sim.velocities()
    want = dense_velocities(sim, F, i, j)
    err = np.linalg.norm(v - want)
    assert err <= 1.1 * sim.params.cg_tol * np.linalg.norm(F) / sim.params.zeta
    assert relative_residual(sim, F, i, j, v) <= 1.1 * sim.params.cg_tol
    assert np.linalg.norm(want - F / sim.params.zeta) > 1e3 * err       # friction matters


def random_graph(rng, n, m):
    """A random contact graph handed to the kernel as a pair list: every listed pair
    overlaps (1/s_ij large), x holds arbitrary positions."""
    pi = rng.integers(1, n + 1, m)
    pj = rng.integers(1, n + 1, m)
    keep = pi != pj
    pi, pj = pi[keep], pj[keep]
    x = np.asfortranarray(rng.random((n, 2)))
    lst = dict(pi=pi.astype(np.int32), pj=pj.astype(np.int32), shx=np.zeros(len(pi)),
               shy=np.zeros(len(pi)), ivs=np.full(len(pi), 1e-3))
    return x, lst, pi - 1, pj - 1


def hub_graph(rng, n, hubs, spokes):
    """Random edges plus `hubs` disks in the middle of the numbering, each in contact
    with `spokes` disks on both sides of it: more contacts per disk, below and above it
    in index order, than the solver's rows hold in place (its overflow rows)."""
    x, lst, i, j = random_graph(rng, n, 2 * n)
    hi, hj = [], []
    for h in rng.choice(np.arange(n // 4, 3 * n // 4), hubs, replace=False):
        others = rng.choice(np.delete(np.arange(n), h), spokes, replace=False)
        hi += [h] * spokes
        hj += list(others)
    pi = np.concatenate([lst["pi"], np.array(hi, np.int32) + 1])
    pj = np.concatenate([lst["pj"], np.array(hj, np.int32) + 1])
    lst = dict(pi=pi, pj=pj, shx=np.zeros(len(pi)), shy=np.zeros(len(pi)),
               ivs=np.full(len(pi), 1e-3))
    return x, lst, pi - 1, pj - 1


@pytest.mark.parametrize("seed", range(4))
def test_cg_on_random_contact_graphs(seed):
    """Random graphs (repeated edges and isolated disks included) and random forces:
    the kernel's solve equals numpy's to the tolerance, from a zero and a random
    start; a uniform velocity field feels no friction.  n even and odd (some of the
    solve's passes take the disks two at a time)."""
    rng = np.random.default_rng(seed)
    n, zeta, b, tol = 60 + seed % 2, 0.7, 3.0, 1e-11
    x, lst, i, j = random_graph(rng, n, 150) if seed < 2 else hub_graph(rng, n, 3, 20)
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    if seed >= 2:       # some disk has more than 4 contacts above and below it
        assert np.bincount(lo).max() > 8 and np.bincount(hi).max() > 8
    F = np.asfortranarray(rng.normal(size=(n, 2)))

    class Box:
        N, params = n, Params(zeta=zeta, b=b)
    want = dense_velocities(Box, F, i, j)
    for start in (np.zeros((n, 2)), rng.normal(size=(n, 2))):
        v = np.asfortranarray(start)
        it, res, status = friction.friction_velocities(x=x, npairs=len(i), f=F, v=v,
                                                       **solve(zeta, b, tol, 500), **lst)
        assert status == 0 and it > 0
        assert np.linalg.norm(v - want) <= 1.1 * tol * np.linalg.norm(F) / zeta
        assert relative_residual(Box, F, i, j, v) <= 1.1 * tol
    c = rng.normal(size=2)
    v = np.asfortranarray(np.zeros((n, 2)))
    friction.friction_velocities(x=x, npairs=len(i),
                                 f=np.asfortranarray(np.tile(zeta * c, (n, 1))), v=v,
                                 **solve(zeta, b, tol, 500), **lst)
    assert np.allclose(v, c, rtol=0, atol=1e-10)


def test_the_stop_is_on_the_true_residual():
    """cg_tol bounds ||F - A v|| / ||F|| of the original system, whatever the
    preconditioned iteration's own residual says: over 200 random graphs (hubs with
    more contacts than a row holds in place among them), zeta, b, tolerances from 1e-2
    to 1e-11 and zero or random starts, numpy's residual of the returned velocities
    stays within the tolerance (the drift allowance of 10% included), and the residual
    the kernel reports as its stop is numpy's."""
    worst = 0.0
    for seed in range(200):
        rng = np.random.default_rng(1000 + seed)
        n = int(rng.integers(20, 200))
        zeta, b, tol = 10 ** rng.uniform(-1, 0.5), 10 ** rng.uniform(-1, 1.5), \
            10 ** rng.uniform(-11, -2)
        if seed % 2:
            x, lst, i, j = random_graph(rng, n, int(n * rng.uniform(0.5, 3)))
        else:
            x, lst, i, j = hub_graph(rng, n, 2, 15)

        class Box:
            N, params = n, Params(zeta=zeta, b=b)
        F = np.asfortranarray(rng.normal(size=(n, 2)))
        v = np.asfortranarray(rng.normal(size=(n, 2)) if seed % 3 == 0 else np.zeros((n, 2)))
        it, res, status = friction.friction_velocities(x=x, npairs=len(i), f=F, v=v,
                                                       **solve(zeta, b, tol, 2000), **lst)
        assert status == 0
        true = relative_residual(Box, F, i, j, v)
        worst = max(worst, true / tol)
        # the residual the solve reports is numpy's, to the recurrence's drift
        assert abs(res - true) <= 1e-5 * true + 1e-14
    assert worst <= 1.1


@pytest.mark.parametrize("cg_tol", [1e-4, 1e-8])
def test_friction_forces_cancel_pairwise(cg_tol):
    """zeta sum_i v_i = sum_i F_i to rounding, whatever cg_tol: the friction is
    internal, and the solve removes its residual's sum exactly (so the sampled mean
    velocity, sum F / (N zeta), is the mean velocity).  Along a trajectory the centre
    of mass then moves by dt sum F / (N zeta) per step."""
    sim = compressed(b=3.0, cg_tol=cg_tol)
    F, v = sim.forces(), sim.velocities()
    scale = np.abs(F).sum()
    assert np.allclose(sim.params.zeta * v.sum(axis=0), F.sum(axis=0), rtol=0,
                       atol=1e-13 * scale)
    s = sim.run(1, sample_every=1)
    assert np.isclose(s.v_x[0], v[:, 0].mean(), rtol=1e-9)
    x0, moved = sim.unwrapped_positions.mean(axis=0), np.zeros(2)
    for _ in range(20):
        moved += sim.params.dt * sim.forces().sum(axis=0) / (sim.N * sim.params.zeta)
        sim.run(1)
    assert np.allclose(sim.unwrapped_positions.mean(axis=0) - x0, moved, rtol=0,
                       atol=1e-8 * np.abs(moved).max())


def test_zero_forces_give_zero_velocities_from_any_guess():
    """||F|| = 0 (or below the square's underflow) is solved without iterating: v = 0,
    whatever the guess held."""
    sim = compressed(b=1.0, steps=50)
    for scale in (0.0, 1e-170):
        v = np.asfortranarray(np.ones((sim.N, 2)))
        f = np.asfortranarray(np.full((sim.N, 2), scale))
        iters, res, status = friction.friction_velocities(
            x=sim._x, npairs=sim.n_pairs, f=f, v=v, **solve(1.0, 1.0, 1e-8, 100),
            **sim._list.arrays)
        assert status == 0 and iters == 0 and res == 0.0 and not v.any(), scale


def test_an_unconverged_solve_stops_the_run_with_a_named_error():
    sim = compressed(b=10.0, steps=50)
    slow = Simulation(sim.params, seed=3, cg_maxiter=2, stability="off")
    before = sim.get_state()
    slow.set_state(before)
    with pytest.raises(SimulationError, match="cg_tol within cg_maxiter") as err:
        slow.run(10)
    assert err.value.cause == "cg" and slow.step == 50
    # the failed step left the state as it was: positions and the solve's history
    # (which the kernel holds in its own order during a call and writes back)
    after = slow.get_state()
    for key in ("x", "v"):
        assert np.array_equal(after[key], before[key]), key
    # and when steps were taken in the failing call before it failed, the state is
    # that of those steps, bit for bit (the bound chosen so that one step fails later)
    sim = compressed(b=1.0, steps=400)
    start = sim.get_state()
    for maxiter in range(2, 60):
        slow = Simulation(sim.params, seed=3, cg_maxiter=maxiter, stability="off")
        slow.set_state(start)
        try:
            slow.run(100)
        except SimulationError as e:
            assert e.cause == "cg", e
            # steps taken, and not a whole turn of run_steps' four history slots
            # (three levels and the step's solution), so that a level written back out of
            # place shows
            if slow.step > 401 and (slow.step - 400) % 4:
                break
    assert 401 < slow.step < 500 and (slow.step - 400) % 4, slow.step
    ref = Simulation(sim.params, seed=3, stability="off")
    ref.set_state(start)
    ref.run(slow.step - 400)
    failed, want = slow.get_state(), ref.get_state()
    for key in ("x", "v", "img", "xref"):
        assert np.array_equal(failed[key], want[key]), key
    with pytest.raises(ValueError, match="cg_maxiter = 0 is invalid: allowed range"):
        Simulation(sim.params, cg_maxiter=0)


# ---- the dynamics --------------------------------------------------------------------

def power_mismatch(dt, b=1.0, steps=60):
    """The largest |P_diss - P_in| / P_diss over a trajectory at step dt: P_diss =
    zeta sum |v|^2 + b sum over contacts |v_i - v_j|^2 at the step's state, P_in =
    -(E(t + dt) - E(t)) / dt + f_ext sum v_x."""
    sim = compressed(b=b, steps=0, f_ext=3e-3)
    sim.run(int(round(20.0 / 0.1)))                  # leave the Poisson transient
    sim.params = sim.params.replace(dt=dt)
    p, worst = sim.params, 0.0
    for _ in range(steps):
        v, e0 = sim.velocities(), sim.energy()
        i, j, _ = brute_contacts(sim)
        diss = p.zeta * np.sum(v * v) + p.b * np.sum((v[i] - v[j]) ** 2)
        sim.run(1)
        inj = -(sim.energy() - e0) / dt + p.f_ext * v[:, 0].sum()
        worst = max(worst, abs(diss - inj) / diss)
    return worst


def test_dissipated_power_balances_the_forces_power_to_order_dt():
    m1, m2 = power_mismatch(0.04), power_mismatch(0.02)
    # the leading mismatch is (dt / 2) v.H.v / P_diss: at most first order (measured
    # 3e-3 at dt = 0.04 and a 4.5 times smaller one at 0.02)
    assert m1 < 0.05 and m2 < 0.6 * m1, (m1, m2)


def trajectory(dt, method, t=6.0, b=1.0):
    sim = compressed(b=b, steps=100)
    sim.method = method
    sim.params = sim.params.replace(dt=dt)
    sim.run(int(round(t / dt)))
    return sim.unwrapped_positions


@pytest.mark.parametrize("b", [0.0, 1.0])
def test_euler_and_heun_converge_with_friction(b):
    """Euler's error halves with dt; Heun's falls faster (4x without friction; with
    friction the mobility jumps when a contact forms, which costs Heun part of its
    second order: measured 2.9x at b = zeta over these windows)."""
    ref = trajectory(0.0125, "heun", b=b)
    ratio = {}
    for method in ("euler", "heun"):
        e = [np.abs(trajectory(dt, method, b=b) - ref).max() for dt in (0.1, 0.05)]
        ratio[method] = e[0] / e[1]
    assert 1.6 < ratio["euler"] < 2.5, ratio
    assert (3.0 if b == 0 else 2.5) < ratio["heun"] < 4.8, ratio


@pytest.mark.parametrize("method", ["euler", "heun"])
def test_a_friction_run_split_into_calls_is_one_run_bit_for_bit(method):
    """The solve's history is part of the state: a run in one call, the same steps in
    calls of 70, 1 and 129 steps, and sampled differently, give the same bits (the
    kernel keeps the history in its sweeps' order during a call and rotates it, so a
    level written back out of place or in the wrong order would show here)."""
    a = compressed(b=1.0, steps=100)
    state = a.get_state()
    runs = []
    for calls, every in (((200,), 0), ((70, 1, 129), 0), ((200,), 9)):
        c = Simulation(a.params, seed=3, stability="off", method=method)
        c.set_state(state)
        for k in calls:
            c.run(k, sample_every=every)
        runs.append((c.unwrapped_positions, c.get_state()["v"]))
    for pos, v in runs[1:]:
        assert np.array_equal(pos, runs[0][0]) and np.array_equal(v, runs[0][1])
    assert not np.array_equal(runs[0][1][:, :, 0], runs[0][1][:, :, 1])


@pytest.mark.parametrize("method", ["euler", "heun"])
def test_a_friction_run_in_one_step_calls_is_one_run_bit_for_bit(method):
    """Every step its own call: the kernel learns whether a step's contacts changed
    from the state's fingerprint of the step before's (ctr contact_hash), not from
    flags of its own, so a change at the first step of a call shifts the history as
    it does mid-call (level_shift); and each call builds the solve's rows afresh,
    where the one call keeps them up to date across the changes (rows_update).  The
    run is the one-call run bit for bit."""
    a = compressed(b=1.0, steps=100)
    state = a.get_state()
    one = Simulation(a.params, seed=3, stability="off", method=method)
    one.set_state(state)
    one.run(150)
    each = Simulation(a.params, seed=3, stability="off", method=method)
    each.set_state(state)
    jumps = quiet_list = 0
    for _ in range(150):
        builds = each.get_state()["ctr"][CTR.index["builds"]]
        each.run(1)
        ctr = each.get_state()["ctr"]
        jumps += int(ctr[CTR.index["contact_jump"]])
        quiet_list += int(ctr[CTR.index["contact_jump"]] == 1
                          and ctr[CTR.index["builds"]] == builds)
    assert jumps >= 2, jumps                  # the window holds contact changes,
    assert quiet_list >= 2, quiet_list        # on an unchanged list (rows_update)
    assert np.array_equal(one.unwrapped_positions, each.unwrapped_positions)
    for key in ("v", "ctr"):
        assert np.array_equal(one.get_state()[key], each.get_state()[key]), key


def contact_hash(i, j):
    """fortran/friction.f90 contact_set_hash of the contacts (i, j) (0-based), here."""
    lo, hi = np.minimum(i, j) + 1, np.maximum(i, j) + 1
    m = CONTACT_HASH_MOD
    h = ((lo * 48271 + 11) % m) * ((hi * 69621 + 7) % m) % m
    return int(np.sum(h.astype(object)) % m)


def numpy_start(H, h):
    """The extrapolation of h history levels (newest first), numpy's weights."""
    if h >= 3:
        return 3.0 * (H[:, :, 0] - H[:, :, 1]) + H[:, :, 2]
    return {2: 2.0 * H[:, :, 0] - H[:, :, 1], 1: H[:, :, 0]}.get(h, 0.0 * H[:, :, 0])


@pytest.mark.parametrize("method", ["euler", "heun"])
def test_the_history_is_shifted_where_the_contacts_change(method):
    """A contact that forms or breaks switches b on or off at once, and the velocities
    jump near it. Step by step from a history emptied by setting the positions, with
    contacts found by brute force at each step's positions (Heun: the main solve's,
    not the predictor's): the state's fingerprint is that of the step's contacts,
    contact_jump says whether they differ from the step before's; at a change the
    older levels move by the step's error err = v - start (start: numpy's
    extrapolation of the levels before the step), the step after a change the oldest
    level that stays moves by -err, and otherwise the levels only age."""
    c = compressed(b=1.0, steps=100, cg_tol=1e-10)
    a = Simulation(c.params, seed=3, stability="off", method=method)
    a.set_state(c.get_state())
    a.positions = a.positions                 # the history and its fingerprint emptied
    prev, seen, depths = None, {"shift": 0, "slope": 0, "plain": 0}, set()
    for _ in range(120):
        st = a.get_state()
        ctr = dict(zip(CTR.names, st["ctr"].tolist()))
        h, H = ctr["vhist"], st["v"]
        i, j, _ = brute_contacts(a)
        cs = set(zip(i.tolist(), j.tolist()))
        a.run(1)
        new = a.get_state()
        nctr = dict(zip(CTR.names, new["ctr"].tolist()))
        assert nctr["contact_hash"] == contact_hash(i, j)
        if prev is None:                      # the step before: its fingerprint
            changed = h >= 1 and ctr["contact_hash"] >= 0 and \
                ctr["contact_hash"] != nctr["contact_hash"]
        else:
            changed = h >= 1 and cs != prev
        assert nctr["contact_jump"] == int(changed)
        v = new["v"][:, :, 0]
        err = v - numpy_start(H, h)
        tol = 1e-12 * max(np.abs(H).max(), np.abs(v).max())
        if changed:
            want1, want2, kind = H[:, :, 0] + err, H[:, :, 1] + err, "shift"
        elif ctr["contact_jump"] == 1 and h >= 2:
            want1, want2, kind = H[:, :, 0], H[:, :, 1] - err, "slope"
        else:
            want1, want2, kind = H[:, :, 0], H[:, :, 1], "plain"
        depths.add(min(h, 3))
        if h >= 1:
            assert np.allclose(new["v"][:, :, 1], want1, rtol=0, atol=tol), (kind, h)
        if h >= 2:
            assert np.allclose(new["v"][:, :, 2], want2, rtol=0, atol=tol), (kind, h)
            if kind != "plain":
                assert np.abs(err).max() > 1e3 * tol      # a shift that shows
            seen[kind] += 1
        prev = cs
    assert min(seen.values()) >= 2 and depths == {0, 1, 2, 3}, (seen, depths)


def test_a_friction_run_survives_a_list_growth_mid_call():
    """The list outgrows its capacity at a rebuild after steps were taken in the call:
    the kernel returns, writing the history back, and Python grows the list and calls
    again. The run is the run with room to spare, bit for bit."""
    p = Params(N=300, phi=1.2, f_ext=3e-3, sigma_obs=5.0)
    relax = Simulation(p, seed=5)
    relax.run(6000)
    state = relax.get_state()
    roomy = Simulation(p.replace(b=1.0), seed=5, stability="off")
    roomy.set_state(state)
    counts = []                          # the list's size step by step (one-step calls)
    for _ in range(2000):
        roomy.run(1)
        counts.append(roomy.n_pairs)
    up = next(t for t in range(2, len(counts)) if counts[t] > counts[t - 1])
    tight = Simulation(p.replace(b=1.0), seed=5, stability="off")
    tight.set_state(state)
    tight.run(up - 1)                    # the list as it is just before it grows
    m = tight.n_pairs
    for k in ("pi", "pj", "shx", "shy", "ivs"):
        setattr(tight._list, k, getattr(tight._list, k)[:m].copy())
    grown, grow = [], tight._list.grow
    tight._list.grow = lambda needed: (grown.append(tight.step), grow(needed))
    tight.run(2000 - (up - 1))
    assert grown and grown[0] > up - 1, (grown, up)     # in the call, after steps
    assert np.array_equal(tight.unwrapped_positions, roomy.unwrapped_positions)
    assert np.array_equal(tight.get_state()["v"], roomy.get_state()["v"])


def test_a_friction_run_resumes_bit_for_bit():
    a = compressed(b=1.0, steps=200)
    state = a.get_state()
    a.run(300)
    c = Simulation(a.params, seed=3, stability="off")
    c.set_state(state)
    c.run(300)
    assert np.array_equal(a.unwrapped_positions, c.unwrapped_positions)
    old = {k: v for k, v in state.items() if k != "v"}              # before friction
    old["ctr"] = old["ctr"][:5]
    Simulation(Params(N=300, phi=1.3, sigma_obs=5.0), seed=3).set_state(old)
    # before the contacts' fingerprint (8 slots): unknown (-1), so the first step
    # cannot see a change, and the run goes on from the history as it was
    eight = {**state, "ctr": state["ctr"][:8]}
    d = Simulation(a.params, seed=3, stability="off")
    d.set_state(eight)
    assert d.get_state()["ctr"][CTR.index["contact_hash"]] == -1
    assert d.get_state()["ctr"][CTR.index["contact_jump"]] == 0
    d.run(1)                                # no shift: the levels only age
    assert np.array_equal(d.get_state()["v"][:, :, 1:], state["v"][:, :, :2])
    d.run(300)
    assert np.all(np.isfinite(d.unwrapped_positions))
    for bad in (-2, CONTACT_HASH_MOD):
        wrong = {**state, "ctr": state["ctr"].copy()}
        wrong["ctr"][CTR.index["contact_hash"]] = bad
        with pytest.raises(ValueError, match="contact_hash"):
            d.set_state(wrong)


# ---- the stability bound with friction ------------------------------------------------

def ring(b, dt, n=16):
    """n equal harmonic disks on a line of length 15 < n, periodic (a compressed ring,
    every contact alike): H and L share the staggered mode, so the largest rate of
    A^-1 H is 4 k / (zeta + 4 b), k = eps / s^2."""
    p = Params(N=n, delta=0.0, phi=n * math.pi / 4 / 45.0, gamma=5.0, walls=False,
               sigma_obs=0.0, alpha=2.0, f_ext=0.0, b=b, dt=dt, cg_tol=1e-13)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        sim = Simulation(p, stability="warn")
    assert np.allclose(sim.box, (15.0, 3.0))
    x0 = (np.arange(n) + 0.5) * 15.0 / n
    stag = (-1.0) ** np.arange(n)
    sim.positions = np.column_stack([x0 + 1e-7 * stag, np.full(n, 1.5)])
    return sim, x0, stag


@pytest.mark.parametrize("b", [0.0, 1.0, 10.0])
def test_contact_bound_with_friction_at_its_edge(b):
    lam = 4.0 / (1.0 + 4.0 * b)
    edge = 2.0 / lam
    for factor, grows in ((0.97, False), (1.03, True)):
        sim, x0, stag = ring(b, factor * edge)
        assert math.isclose(rate_max(sim)["lambda_max"], lam, rel_tol=1e-8)
        amp = []
        for _ in range(40):
            amp.append(np.dot(sim.positions[:, 0] - x0, stag) / len(x0))
            sim.run(1)
        ratio = np.array(amp[1:]) / np.array(amp[:-1])
        assert np.allclose(ratio, 1.0 - factor * edge * lam, rtol=1e-5)
        assert (abs(amp[-1]) > abs(amp[0])) == grows
    est = stability_bound(sim.params, sim.diameters, walls=False, obstacle=False)
    assert est["dt_contact"] <= edge * (1 + 1e-12)        # the estimate is on the safe side
    assert math.isclose(est["dt_contact"], 2 * (1 + LAM_EFF * b) / LAM_EFF)


@pytest.mark.parametrize("b", [0.0, 10.0])
def test_wall_bound_is_not_relaxed_by_friction(b):
    """A compressed layer of disks inside the bottom wall, moving together in y, feels
    no friction: its step multiplies the depth by 1 - dt K / zeta at any b (one step:
    a layer thrown out of the wall leaves the linear regime), so dt < 2 zeta / K holds
    with friction, and a dt above it is refused with the bound in the error."""
    n = 16
    p = Params(N=n, delta=0.0, phi=n * math.pi / 4 / 30.0, gamma=5.0, sigma_obs=0.0,
               f_ext=0.0, b=b, cg_tol=1e-13)
    for factor in (0.97, 1.03):
        q = p.replace(dt=factor * 2 * p.zeta / p.K)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            sim = Simulation(q, stability="off", monitor={"wall_tol": 0.0})
        assert np.allclose(sim.box, (15.0, 3.0))
        x = (np.arange(n) + 0.5) * 15.0 / n
        sim.positions = np.column_stack([x, np.full(n, 0.3)])
        before = sim.positions[:, 1] - p.w
        sim.run(1)
        ratio = (sim.positions[:, 1] - p.w) / before
        assert np.allclose(ratio, 1.0 - q.dt * q.K / q.zeta, rtol=1e-9)
        assert (abs(ratio[0]) > 1) == (factor > 1)
    with pytest.raises(ValueError, match=r"2 zeta / K = 0\.2 .*friction does not relax it"):
        Simulation(p.replace(dt=0.21))


def test_hessian_is_the_derivative_of_the_forces():
    """hessian() (used by rate_max) against central differences of the kernels' forces
    in a scene with pair, wall and obstacle contacts."""
    sim = compressed(b=1.0)
    H = hessian(sim).toarray()
    pos = sim.positions
    rng = np.random.default_rng(1)
    for k in rng.choice(2 * sim.N, 12, replace=False):
        i, a = divmod(int(k), 2)
        h = 1e-6
        col = []
        for sgn in (1, -1):
            q = pos.copy()
            q[i, a] += sgn * h
            sim.positions = q
            col.append(sim.forces().ravel())
        sim.positions = pos
        assert np.allclose(-(col[0] - col[1]) / (2 * h), H[:, k], atol=1e-5)
    i, j, _ = brute_contacts(sim)
    lap = np.zeros((sim.N, sim.N))
    np.add.at(lap, (i, i), 1.0)
    np.add.at(lap, (j, j), 1.0)
    np.add.at(lap, (i, j), -1.0)
    np.add.at(lap, (j, i), -1.0)
    want = sim.params.zeta * np.eye(2 * sim.N) + sim.params.b * np.kron(lap, np.eye(2))
    assert np.array_equal(friction_matrix(sim).toarray(), want)


# ---- parameters ----------------------------------------------------------------------

def test_b_and_cg_tol_are_validated_and_out_of_the_paper_identity():
    for bad, msg in (({"b": -1.0}, "b = -1.0 is invalid: allowed range b >= 0"),
                     ({"b": math.nan}, "b = nan is invalid"),
                     ({"cg_tol": 0.0}, "cg_tol = 0.0 is invalid: allowed range 0 < cg_tol"),
                     ({"cg_tol": 1.0}, "cg_tol = 1.0 is invalid"),
                     ({"b": 1.0, "boundary_substep": True}, "b = 1.0 is invalid with "
                                                            "boundary_substep")):
        with pytest.raises(ValueError, match=msg):
            Params(**bad)
    assert "b" not in Params().identity() and "cg_tol" not in Params().identity()
    assert Params(b=0.5).identity()["b"] == 0.5


# ---- b through the ensemble: run, store, summary, figures -------------------------------

#: b scanned with two drives (one arrests, one flows), 2 realizations to t = 1e4
SCAN_B = tables(model={"N": 120, "b": [0.0, 0.5], "f_ext": [1e-6, 3e-3]},
                run={"realizations": 2, "t_max": 10000.0, "seed": 5, "energy_every": 10.0,
                     "checkpoint_every": 2000.0}, arrest={"window": 100.0})


@pytest.fixture(scope="module")
def b_scan(tmp_path_factory):
    from pyflow.ensemble.driver import run_ensemble
    d = tmp_path_factory.mktemp("fric")
    (d / "b.toml").write_text(config(SCAN_B))
    assert run_ensemble(str(d / "b.toml"), str(d / "b.h5"), quiet=True) == 0
    (d / "b1.toml").write_text(config(SCAN_B, model={"b": [0.5, 2.0], "f_ext": 3e-3}))
    assert run_ensemble(str(d / "b1.toml"), str(d / "b1.h5"), quiet=True) == 0
    return d


@pytest.mark.slow
def test_b_is_scanned_through_run_store_summary_and_figures(b_scan):
    """b scanned with f_ext, and alone: every task ran its own b (the solve's
    iterations are in its traces exactly when b > 0), the summary has one row per
    (b, f_ext) whose numbers are the traces' (recomputed here with h5py), and the
    figures draw one line per b with those numbers."""
    import h5py
    from pyflow import plot, store
    from pyflow.ensemble.summary import summary_table
    path = b_scan / "b.h5"
    hand = {}
    with h5py.File(path) as fh:
        for name in fh["tasks"]:
            g = fh["tasks"][name]
            p = json.loads(g.attrs["params"])
            it = g["traces/cg_iters"][()]
            assert (it[1:] > 0).all() if p.get("b", 0.0) > 0 else not it.any()
            dx = g["traces/drag_x"][()]
            h = len(dx) - 1 if g.attrs["status"] == "arrested" else len(dx) // 2
            hand.setdefault((p.get("b", 0.0), p["f_ext"]), []).append(dx[h:].mean())
    with store.open(path) as ens:
        assert sorted({r.params.b for r in ens}) == [0.0, 0.5]
    rows = summary_table(path)
    assert {(r["b"], r["f_ext"]) for r in rows} == set(hand)
    for r in rows:
        assert r["mean_drag"] == pytest.approx(np.mean(hand[(r["b"], r["f_ext"])]),
                                               rel=1e-12)
    fig = plot.draw("drag", path)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert len(fig.axes[0].containers) == 2 and any("b = 0.5" in t for t in labels), labels
    for cont, b in zip(fig.axes[0].containers, sorted({k[0] for k in hand})):
        xs, ys = cont.lines[0].get_data()
        for f, y in zip(xs, ys):
            assert y == pytest.approx(np.mean(hand[(b, f)]), rel=1e-12)
    fig = plot.draw("flow-fraction", path)
    assert len(fig.axes[0].containers) == 2
    rows = summary_table(b_scan / "b1.h5")                        # b scanned alone
    assert sorted(r["b"] for r in rows) == [0.5, 2.0]
    assert all(r["flow_fraction"] == 1.0 for r in rows)
    with store.open(b_scan / "b1.h5") as ens:
        its = {r.params.b: r.traces["cg_iters"][1:].mean() for r in ens}
    assert its[2.0] > its[0.5] > 0                 # more friction, more iterations
    fig = plot.draw("drag-velocity", b_scan / "b1.h5")
    assert len(fig.axes[0].lines) + len(fig.axes[0].containers) >= 2


def test_the_solve_starts_from_the_extrapolated_history():
    """In a slowly creeping packing the velocities are smooth in time: started from the
    quadratic extrapolation of the last three steps, the solve needs a fraction of the
    iterations of a cold start at the same state (a lost or stale history, or a
    lower-order guess, costs iterations, not accuracy: only a count sees it).  Measured
    here: 2.2 iterations per step against 16 cold (4.4 against 34 with the diagonal
    preconditioner used before), and the per-step count of the samples equals the
    steps' own."""
    sim = compressed(b=1.0, steps=20000, f_ext=1e-5)
    sim.params = sim.params.replace(cg_tol=1e-10)
    s = sim.run(400, sample_every=100)
    warm = s.cg_iters[1:].mean()
    v = np.asfortranarray(np.zeros((sim.N, 2)))
    cold, _, status = friction.friction_velocities(
        x=sim._x, npairs=sim.n_pairs, f=sim.forces(), v=v, **solve(1.0, 1.0, 1e-10, 1000),
        **sim._list.arrays)
    assert status == 0 and warm < 0.25 * cold, (warm, cold)
    steps1 = Simulation(sim.params, seed=3, stability="off")
    steps1.set_state(sim.get_state())
    one = [steps1.run(1, sample_every=1).cg_iters[-1] for _ in range(10)]
    assert sim.run(10, sample_every=10).cg_iters[-1] == pytest.approx(np.mean(one))
    # Heun's two solves per step (the corrector's from the history one level ahead,
    # the predictor's velocities first): warm as well.  Measured 8.2 per step, 2.2 of
    # them the predictor's (the corrector's state x + dt v is O(dt^2) from the
    # trajectory, so its start is only that close); above 0.6 x cold with the
    # corrector's history one level off (checked by breaking it)
    heun = Simulation(sim.params, seed=3, stability="off", method="heun")
    heun.set_state(sim.get_state())
    heun.run(20)
    warm2 = heun.run(400, sample_every=100).cg_iters[1:].mean()
    assert warm2 < 0.6 * cold, (warm2, cold)


def test_the_sweep_order_and_its_inverse():
    """The solve works in the strided order of pyflow_friction sweep_order and writes
    its velocities back through sweep_position's arithmetic inverse: both checked
    against numpy's order (the start study's) for sizes around and below the stride."""
    from pyflow.studies.friction_starts import sweep_order
    for n in (1, 5, 15, 16, 17, 31, 300, 901, 14400):
        perm, rank = friction.sweep_order_ranks(n)
        assert np.array_equal(perm - 1, sweep_order(n)), n
        assert np.array_equal(perm[rank - 1], np.arange(1, n + 1)), n


def numpy_rows(n, pi, pj, flag, zeta, b, slots):
    """The friction solve's rows of the contacts flag (pairs pi, pj, 1-based), built
    here as fortran/friction.f90 contact_rows documents them: in the sweeps' order,
    each disk's contacts above it (up) and below it (dn) ascending, the first `slots`
    padded with n + 1, the rest in overflow arrays with 1-based offsets."""
    _, rank = friction.sweep_order_ranks(n)
    up, dn = [[] for _ in range(n)], [[] for _ in range(n)]
    for k in np.flatnonzero(flag):
        lo, hi = sorted((rank[pi[k] - 1], rank[pj[k] - 1]))
        up[lo - 1].append(hi)
        dn[hi - 1].append(lo)

    def ell(rows):
        slot = np.full((slots, n), n + 1)
        over, offs = [], [1]
        for i, row in enumerate(rows):
            row = sorted(row)
            slot[:min(len(row), slots), i] = row[:slots]
            over += row[slots:]
            offs.append(offs[-1] + len(row[slots:]))
        return slot, np.array(offs), np.array(over, dtype=int)

    deg = np.array([len(u) + len(d) for u, d in zip(up, dn)])
    dg = zeta + b * deg
    return {"up": ell(up), "dn": ell(dn), "deg": deg, "dg": dg, "di": 1.0 / dg,
            "sd": np.sqrt(dg), "dgmax": dg.max(), "nc": int(np.sum(flag))}


def rows_after(n, pi, pj, sets, zeta, b, slots=5):
    """fortran/friction.f90 rows_of_contacts: the rows after the contact sets `sets`
    (a list of boolean arrays over the pairs), one step each, as a dict."""
    flags = np.asfortranarray(np.stack(sets, axis=1).astype(np.int8))
    out = friction.rows_of_contacts(n=n, pi=pi, pj=pj, flags=flags, zeta=zeta, b=b,
                                    slots=slots)
    keys = ("up", "dn", "ous", "ou", "ods", "od", "deg", "dg", "di", "sd", "dgmax", "nc",
            "ok")
    return dict(zip(keys, out))


def assert_rows_equal(got, ref):
    for key, offs, over in (("up", "ous", "ou"), ("dn", "ods", "od")):
        slot, ref_offs, ref_over = ref[key]
        assert np.array_equal(got[key], slot), key
        assert np.array_equal(got[offs], ref_offs), offs
        assert np.array_equal(got[over][:ref_offs[-1] - 1], ref_over), over
    assert got["nc"] == ref["nc"] and np.array_equal(got["deg"], ref["deg"])
    for key in ("dg", "di", "sd"):
        assert np.array_equal(got[key], ref[key]), key
    assert got["dgmax"] == ref["dgmax"]


@pytest.mark.parametrize("n, npairs, nflip", [
    (40, 90, 6),         # sparse: rows mostly within their slots, a few changes a step
    (40, 400, 60),       # dense: rows with overflow, grown and shrunk by the changes
    (30, 435, 200),      # every pair a candidate, most flags changed at each step
])
def test_rows_kept_up_to_date_are_the_rows_built_afresh(n, npairs, nflip):
    """run_steps builds the solve's rows once per list and then, step after step,
    inserts and removes the pairs whose contact flag changed (rows_update), which must
    leave them exactly as a fresh build (the solve's sums in the same order: a run
    split into calls is the one-call run bit for bit).  After every step of a chain of
    random changes, against the layout built in numpy, for random contact sets with
    pairs in either order, including rows with overflow; and a disk whose row is
    longer than rows_update takes (the fresh build then)."""
    rng = np.random.default_rng(npairs)
    zeta, b, slots = 0.7, 1.3, 5
    cand = np.array([(i, j) for i in range(1, n + 1) for j in range(i + 1, n + 1)])
    grown = shrunk = 0
    for trial in range(3):
        pairs = cand[rng.choice(len(cand), size=npairs, replace=False)]
        swap = rng.random(npairs) < 0.5
        pi = np.where(swap, pairs[:, 1], pairs[:, 0]).astype(np.int32)
        pj = np.where(swap, pairs[:, 0], pairs[:, 1]).astype(np.int32)
        sets = [rng.random(npairs) < 0.5]
        for step in range(6):
            flag = sets[-1].copy()
            flip = rng.choice(npairs, size=nflip, replace=False)
            flag[flip] = ~flag[flip]
            sets.append(flag)
        for k in range(1, len(sets) + 1):         # after k - 1 updates in a row
            got = rows_after(n, pi, pj, sets[:k], zeta, b, slots)
            assert got["ok"] and got["nc"] >= 0, (trial, k, got["ok"], got["nc"])
            ref = numpy_rows(n, pi, pj, sets[k - 1], zeta, b, slots)
            assert_rows_equal(got, ref)
            if k >= 2:
                before = numpy_rows(n, pi, pj, sets[k - 2], zeta, b, slots)
                for key in ("up", "dn"):
                    d = np.diff(ref[key][1]) - np.diff(before[key][1])
                    grown, shrunk = grown + int(np.any(d > 0)), shrunk + int(np.any(d < 0))
    if npairs >= 400:                 # the overflow moved both ways, in both directions
        assert grown >= 10 and shrunk >= 10, (grown, shrunk)
    # a hub: disk 1 in contact with all 79 others, one more pair forming at it (a row
    # longer than rows_update takes: refused, and the fresh build's rows returned)
    n = 80
    pi = np.ones(n - 1, dtype=np.int32)
    pj = np.arange(2, n + 1, dtype=np.int32)
    was = np.ones(n - 1, dtype=bool)
    was[-1] = False
    flag = np.ones(n - 1, dtype=bool)
    got = rows_after(n, pi, pj, [was, flag], zeta, b, slots)
    assert not got["ok"]
    assert_rows_equal(got, numpy_rows(n, pi, pj, flag, zeta, b, slots))
    # a width other than the kernel's is refused, not read past
    assert rows_after(n, pi, pj, [was, flag], zeta, b, slots=4)["nc"] == -1


def test_the_start_is_the_polynomial_through_the_history():
    """extrapolate is the polynomial through the h newest levels (one step apart),
    evaluated one step ahead: exact for polynomials of degree h - 1 in time, not for
    degree h (a wrong coefficient or a lost level fails one of the two)."""
    rng = np.random.default_rng(5)
    n = 7
    for h in range(4):
        for deg, exact in ((h - 1, True), (h, False)):
            if deg < 0:
                continue
            c = rng.normal(size=(deg + 1, n, 2))       # P(t) = sum_k c_k t^k
            P = lambda t: sum(c[k] * t**k for k in range(deg + 1))
            hist = np.zeros((n, 2, 3), order="F")
            for lev in range(h):                       # newest first: t = 0, -1, ...
                hist[:, :, lev] = P(-lev)
            sol = friction.extrapolate(hist=hist, h=h)
            err = np.abs(sol - P(1)).max() / np.abs(P(1)).max()
            assert (err < 1e-12) == exact, (h, deg, err)
    assert np.array_equal(friction.extrapolate(hist=np.ones((n, 2, 3), order="F"), h=0),
                          np.zeros((n, 2)))


@pytest.mark.slow
def test_quick_facts_that_hold_whatever_the_dissipation(b_scan):
    """The --quick facts of the friction study (runs/results_friction.toml at CI size):
    far below the threshold every run arrests and far above every run flows, with and
    without friction (b / zeta = 0.5: with more friction a packing relaxes more slowly,
    about as zeta + b z, and arrests later than this short t_max); an arrested state is force balanced (the dissipation cannot hold
    a force), checked on the stored final positions with the all-pairs reference; and
    in every sample the friction is internal: zeta N v_x + drag_x = N f_ext."""
    from pyflow import store
    with store.open(b_scan / "b.h5") as ens:
        for rec in ens:
            p = rec.params
            assert rec.status == ("arrested" if p.f_ext < 1e-4 else "flowing"), rec
            tr = rec.traces
            assert np.allclose(p.zeta * p.N * tr["v_x"] + tr["drag_x"], p.N * p.f_ext,
                               rtol=0, atol=1e-9 * p.N * p.f_ext + 1e-12)
            if rec.status == "arrested":
                fin = rec.final
                F, _ = forces_energy(fin.positions, fin.diameters, tuple(fin.box), p)
                assert np.abs(F).max() < 1e-3 * p.f_ext + 1e-6, (p.b, np.abs(F).max())


def test_the_start_study_counts_the_kernels_iterations():
    """pyflow.studies.friction_starts (docs/benchmarks.md's account of where the
    iterations go): its numpy solve (the same preconditioned conjugate gradients,
    written independently, on stability.friction_matrix) started from the kernel's
    start takes the kernel's iterations step by step (the kernel checks its true
    residual only when its estimate says so, so it may take one more); a diagonal
    matrix takes one iteration (symmetric Gauss-Seidel is exact there) and the solution
    none; the starts are the polynomials through the history where it is smooth, and
    the limited start keeps the newest level where a disk's history jumps in its
    newest interval and the linear through the two newest where it jumps before."""
    import scipy.sparse as sp
    from pyflow.studies import friction_starts as fs
    rec = fs.start_study(N=300, steps=40, relax=3000, settle=300, sigma_obs=5.0)
    k, q = np.array(rec["kernel"]), np.array(rec["numpy"][fs.KERNEL])
    assert len(k) == len(q) == 40 and np.all(k >= q) and np.mean(k == q) >= 0.8, (k, q)
    assert np.all(k - q <= 1)
    n = 20
    rng = np.random.default_rng(2)
    A = sp.identity(2 * n, format="csr") * 3.0
    F = rng.normal(size=(n, 2))
    assert fs.pcg_iterations(A, F, np.zeros((n, 2)), 1e-12) == 1
    assert fs.pcg_iterations(A, F, F / 3.0, 1e-12) == 0
    t = -np.arange(4.0)                                 # newest first
    c = rng.normal(size=(3, n, 2)) * np.array([1.0, 1.0, 0.05])[:, None, None]
    hist = [c[0] + c[1] * s + c[2] * s * s for s in t]   # smooth: small curvature
    want = c[0] + c[1] + c[2]                           # P(1)
    out = fs.starts(hist, kernel=want)
    assert set(out) == {fs.KERNEL, fs.QUADRATIC, fs.LIMITED, *fs.STARTS}
    for name, start in out.items():
        assert np.allclose(start, want, rtol=0, atol=1e-12), name
    jump = [h.copy() for h in hist]
    jump[0][3] += 10.0                                  # disk 3: in the newest interval
    jump[0][5] += 10.0                                  # disk 5: in the one before
    jump[1][5] += 10.0
    lim = fs.starts(jump)[fs.LIMITED]
    assert np.array_equal(lim[3], jump[0][3])
    assert np.array_equal(lim[5], 2 * jump[0][5] - jump[1][5])
    keep = np.delete(np.arange(n), [3, 5])
    assert np.allclose(lim[keep], want[keep], rtol=0, atol=1e-12)


def test_the_friction_benchmark_records():
    """pyflow.studies.bench_friction (docs/benchmarks.md's friction table) at a small
    size: one record per (b / zeta, cg_tol), its ratio the two timings' quotient, and its
    iterations per step those of the same steps run here one at a time from the same
    state, every repeat the same 30 steps from the settled state (the timing itself is
    the benchmark's business, not a test's); the iterations do not fall as cg_tol
    tightens."""
    from pyflow.studies import bench_friction as bf
    recs = bf.friction_costs(N=900, steps=30, relax=300, settle=30, repeats=2)
    assert [(r["b_over_zeta"], r["cg_tol"]) for r in recs] == \
        [(b, t) for b in bf.B_OVER_ZETA for t in bf.CG_TOLS]
    for r in recs:
        assert r["ratio"] == pytest.approx(r["us_per_step"] / r["frictionless_us_per_step"])
    base = Params(N=900)
    sim = Simulation(base, seed=1)
    sim.run(300)
    fr = Simulation(base.replace(b=1.0, cg_tol=1e-8), seed=1)
    fr.set_state(sim.get_state())
    fr.run(30)
    per_step = fr.run(30, sample_every=1).cg_iters[1:]         # (the next 30 differ)
    assert per_step.mean() != pytest.approx(fr.run(30, sample_every=1).cg_iters[1:].mean(),
                                            rel=1e-12)
    rec = next(r for r in recs if r["b_over_zeta"] == 1.0 and r["cg_tol"] == 1e-8)
    assert rec["cg_iters_per_step"] == pytest.approx(per_step.mean(), rel=1e-12)
    for b in bf.B_OVER_ZETA:
        its = [r["cg_iters_per_step"] for r in recs if r["b_over_zeta"] == b]
        assert its == sorted(its), (b, its)


def test_the_params_cg_tol_reaches_the_solve():
    """Params.cg_tol is the tolerance the step loop solves to: from one state, 200
    steps at b = 1 take several times the iterations at 1e-12 that they take at 1e-3
    (measured 2.3 against 14.3 per step), and the looser solve moves the disks
    differently (a fixed tolerance inside the kernel call would give equal counts and
    equal positions)."""
    base = compressed(b=1.0, steps=400)
    state = base.get_state()
    its, pos = {}, {}
    for tol in (1e-3, 1e-12):
        sim = Simulation(base.params.replace(cg_tol=tol), seed=3, stability="off")
        sim.set_state(state)
        its[tol] = sim.run(200, sample_every=10).cg_iters[1:].mean()
        pos[tol] = sim.positions.copy()
    assert its[1e-3] >= 1 and its[1e-12] > 3 * its[1e-3], its
    assert not np.array_equal(pos[1e-3], pos[1e-12])
