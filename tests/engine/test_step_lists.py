"""The step loop's lists of the disks within reach of the walls and of the obstacle
(pyflow_cells boundary_list): every disk a wall or the obstacle pushes is on
them at every step, and a restored state rebuilds them from xref as the run had them."""
import numpy as np

import pyflow

# a fast drive through a small channel: disks hit the obstacle and the walls hard
P = pyflow.Params(N=200, phi=1.0, sigma_obs=3.0, f_ext=0.05, delta=0.2)


def _touching(sim):
    """(walls, obstacle): the disks the wall and obstacle forces act on now."""
    p = sim.params
    L_x, L_y = sim.box
    x = sim._x
    walls = np.nonzero((x[:, 1] < p.w) | (x[:, 1] > L_y - p.w))[0] + 1
    dx = (x[:, 0] - L_x / 2 + L_x / 2) % L_x - L_x / 2
    dy = x[:, 1] - L_y / 2
    obst = np.nonzero(np.hypot(dx, dy) < p.sigma_obs_eff / 2)[0] + 1
    return walls, obst


def test_every_pushed_disk_is_on_the_lists_at_every_step():
    sim = pyflow.Simulation(P, seed=3)
    seen = np.zeros(2, int)
    builds = sim.n_builds
    for _ in range(600):
        sim.run(1)
        nb, bnd = sim._nb, sim._bnd
        lists = (bnd[:nb[0], 0], bnd[:nb[1], 1])
        for k, touch in enumerate(_touching(sim)):
            assert np.all(np.diff(lists[k]) > 0)          # ascending, no repeats
            assert set(touch) <= set(lists[k]), (k, sim.step)
            seen[k] += len(touch)
    assert seen.min() > 100 and sim.n_builds - builds > 20    # the test has teeth
    assert 0 < nb[0] < P.N and 0 < nb[1] < P.N / 4


def test_a_restored_state_rebuilds_the_lists_from_xref():
    sim = pyflow.Simulation(P, seed=4)
    sim.run(137)
    again = pyflow.Simulation(P, seed=9)
    again.set_state(sim.get_state())
    assert list(again._nb) == [-1, -1]                   # not yet: the kernel builds them
    again.run(0)
    assert np.array_equal(again._nb, sim._nb)
    for k in range(2):
        n = sim._nb[k]
        assert np.array_equal(again._bnd[:n, k], sim._bnd[:n, k])
    sim.run(50)
    again.run(50)
    assert np.array_equal(again.unwrapped_positions, sim.unwrapped_positions)
