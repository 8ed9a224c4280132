"""Guards: invalid parameters, states and positions are refused with a clear error,
in Python before any kernel call, and the kernels' wrap never takes floor() of a
non-finite or overflowing coordinate.  Then direct tests of the
ensemble rules that had none: every realization its own seed, the arrest
rule end to end, the Wilson bands of f_c."""
import math
import types

import numpy as np
import pytest

import pyflow
from pyflow.engine import simulation
from pyflow.engine.kernels import CTR, EST, MODEL, STATE, SWITCHES, Status, cells

P = pyflow.Params(N=60, phi=1.0, sigma_obs=3.0, f_ext=1e-2, delta=0.2)


@pytest.fixture
def no_kernels(monkeypatch):
    """arm(): from then on any kernel call from the Simulation fails the test."""
    def forbidden(*a, **k):
        raise AssertionError("a kernel was called")
    stub = types.SimpleNamespace(run_steps=forbidden, build_list=forbidden,
                                 wrap_x=forbidden, sample_state=forbidden)

    def arm():
        for name in ("cells", "forces", "integrate"):
            monkeypatch.setattr(simulation, name, stub)
    return arm


def _state():
    sim = pyflow.Simulation(P, seed=3)
    sim.run(20)
    return sim, sim.get_state()


# ---- parameters and positions ----------------------------------------------------

@pytest.mark.parametrize("field,value", [
    ("N", 0), ("N", 2.5), ("phi", 0.0), ("phi", -1.0), ("phi", float("nan")),
    ("delta", -0.1), ("dt", 0.0), ("dt", float("inf")), ("K", -1.0), ("alpha", 1.0),
    ("zeta", 0.0), ("gamma", -3.0), ("sigma_obs", -1.0), ("w", -0.5), ("f_ext", float("nan")),
    ("eps", 0.0), ("phi", "1.2"),
])
def test_invalid_parameters_name_field_and_range(field, value):
    with pytest.raises(ValueError, match=rf"^{field} = .*allowed range"):
        pyflow.Params(**{field: value})


def test_obstacle_that_does_not_fit():
    with pytest.raises(ValueError, match="sigma_obs = 10.0 does not fit the channel"):
        pyflow.Simulation(pyflow.Params(N=50), seed=0)


def test_positions_setter_validates():
    sim = pyflow.Simulation(pyflow.Params(N=120, phi=1.2, sigma_obs=3.0), seed=0)
    with pytest.raises(ValueError, match="shape"):
        sim.positions = np.zeros((3, 2))
    bad = sim.positions
    bad[4, 1] = np.nan
    with pytest.raises(ValueError, match="particle 4"):
        sim.positions = bad
    with pytest.raises(ValueError, match="nsteps"):
        sim.run(-1)


def test_negative_diameter_is_a_clear_error():
    with pytest.raises(ValueError, match="delta = 0.5 gives .* non-positive diameter"):
        pyflow.Simulation(pyflow.Params(delta=0.5), seed=0)


# ---- set_state: shapes, dtypes, values ---------------------------------------------

@pytest.mark.parametrize("key,bad,expect", [
    ("x", np.zeros((1, 2)), r"state\['x'\] is a float64 array of shape \(1, 2\): expected "
                            r"shape \(60, 2\)"),                       # broadcasts in numpy
    ("x", np.zeros(2), r"state\['x'\] .*shape \(2,\): expected shape \(60, 2\)"),
    ("xref", np.zeros((60, 1)), r"state\['xref'\] .*expected shape \(60, 2\)"),
    ("xs", np.zeros((2, 60)), r"state\['xs'\] .*expected shape \(60, 2\)"),
    ("img", np.zeros((60, 3), np.int32), r"state\['img'\] .*expected shape \(60, 2\)"),
    ("img", np.zeros((60, 2)), r"state\['img'\] is a float64 array .*\(int32\)"),
    ("ctr", np.zeros(4, np.int64), r"state\['ctr'\] .*expected shape \(10,\)"),
    ("ctr", np.zeros(9, np.int64), r"state\['ctr'\] .*expected shape \(10,\)"),
    ("v", np.zeros((60, 2)), r"state\['v'\] .*expected shape \(60, 2, 3\)"),
    ("v", np.full((60, 2, 3), np.nan), r"state\['v'\] must be finite: particle 0"),
    ("ctr", np.zeros(5), r"state\['ctr'\] is a float64 array"),
    ("est", np.zeros(4), r"state\['est'\] .*expected shape \(3,\)"),
    ("diameters", np.ones(61), r"state\['diameters'\] .*expected shape \(60,\)"),
    ("x", np.full((60, 2), "a"), r"state\['x'\] is a str"),
    ("img", np.full((60, 2), True), r"state\['img'\] is a bool array"),
    ("img", np.full((60, 2), 2**40, np.int64), r"state\['img'\] row 0 .*\|value\| < 1073741824"),
])
def test_set_state_refuses_wrong_shapes_and_dtypes(no_kernels, key, bad, expect):
    sim, state = _state()
    before = sim.get_state()
    no_kernels()
    with pytest.raises(ValueError, match=expect):
        sim.set_state({**state, key: bad})
    after = sim.get_state()
    assert all(np.array_equal(before[k], after[k], equal_nan=True) for k in STATE)


@pytest.mark.parametrize("key,row,value,expect", [
    ("x", 4, np.nan, r"state\['x'\] must be finite: particle 4"),
    ("x", 7, np.inf, r"state\['x'\] must be finite: particle 7"),
    ("xref", 2, -np.inf, r"state\['xref'\] must be finite: particle 2"),
    ("xs", 9, np.nan, r"state\['xs'\] must be finite: particle 9"),
    ("x", 5, 1e300, r"state\['x'\] of particle 5 .*allowed range \|x\| < 2\^30 L_x"),
    ("diameters", 3, np.nan, r"state\['diameters'\] must be finite and > 0: disk 3"),
    ("diameters", 3, -1.0, r"state\['diameters'\] must be finite and > 0: disk 3"),
])
def test_set_state_refuses_bad_values_before_any_kernel(no_kernels, key, row, value, expect):
    sim, state = _state()
    arr = np.array(state[key], dtype=np.float64)
    if arr.ndim == 2:
        arr[row, 1 if key == "xs" else 0] = value
    else:
        arr[row] = value
    no_kernels()
    with pytest.raises(ValueError, match=expect):
        sim.set_state({**state, key: arr})


def test_set_state_refuses_bad_counters_and_missing_keys(no_kernels):
    sim, state = _state()
    ctr = state["ctr"].copy()
    ctr[CTR.index["rebuild"]] = 2
    no_kernels()
    with pytest.raises(ValueError, match=r"state\['ctr'\] = .*'rebuild': 2.*rebuild 0 or 1"):
        sim.set_state({**state, "ctr": ctr})
    with pytest.raises(ValueError, match=r"state lacks 'xs': expected an array of shape "
                                         r"\(60, 2\)"):
        sim.set_state({k: v for k, v in state.items() if k != "xs"})


def test_set_state_still_takes_good_and_legacy_states():
    """A checkpoint continues bit for bit; older ones (img of x periods only, est of
    one slot) still load."""
    sim, state = _state()
    ref = pyflow.Simulation(P, seed=3)
    ref.run(50)
    other = pyflow.Simulation(P, seed=8)
    other.set_state(state)
    other.run(30)
    assert np.array_equal(other.unwrapped_positions, ref.unwrapped_positions)
    legacy = {**state, "img": state["img"][:, 0], "est": state["est"][:1]}
    other.set_state(legacy)
    assert other.step == 20 and np.array_equal(other.get_state()["img"][:, 1], np.zeros(60))


# ---- the positions setter ----------------------------------------------------------

@pytest.mark.parametrize("value,expect", [
    (np.nan, "positions must be finite: particle 6"),
    (np.inf, "positions must be finite: particle 6"),
    (1e300, r"positions of particle 6 .*allowed range"),     # floor() would overflow
    (-3e12, r"positions of particle 6 .*allowed range"),
])
def test_positions_setter_refuses_before_any_kernel(no_kernels, value, expect):
    sim = pyflow.Simulation(P, seed=3)
    no_kernels()
    for axis in (0, 1):
        pos = sim.positions
        pos[6, axis] = value
        with pytest.raises(ValueError, match=expect):
            sim.positions = pos
    with pytest.raises(ValueError, match="real"):
        sim.positions = np.full((60, 2), 1 + 1j)


# ---- the Fortran guards themselves ---------------------------------------------------

@pytest.mark.parametrize("value,status", [(np.nan, Status.NONFINITE),
                                          (np.inf, Status.NONFINITE),
                                          (1e300, Status.RANGE), (-2.0**31 * 40, Status.RANGE)])
def test_kernel_wrap_and_build_refuse_bad_coordinates(value, status):
    x = np.asfortranarray(np.tile([1.0, 2.0], (5, 1)))
    for axis in (0, 1):
        y = x.copy(order="F")
        y[3, axis] = value
        img = np.zeros((5, 2), np.int32, order="F")
        keep = y.copy(order="F")
        st, bad = cells.wrap_x(y, img, MODEL.new(lx=3.0, ly=4.0).array,
                               SWITCHES.new(pery=1).array)
        assert (st, bad) == (status, 4)
        assert np.array_equal(y, keep, equal_nan=True) and not img.any()   # untouched
        cap = 50
        lists = dict(pi=np.zeros(cap, np.int32), pj=np.zeros(cap, np.int32),
                     shx=np.zeros(cap), shy=np.zeros(cap), ivs=np.zeros(cap))
        npairs, st, bad = cells.build_list(
            xb=y, d=np.ones(5), prm=MODEL.new(lx=30.0, ly=40.0, skin=0.3).array,
            sw=SWITCHES.new().array, est=EST.new().array, **lists)
        assert (st, bad) == (status, 4)


def test_a_nonfinite_state_inside_the_run_is_a_clear_error():
    """A NaN that got into the kernel state (not through the checked setters) stops
    the next list build with the kernels' status, never a floor() of NaN."""
    sim = pyflow.Simulation(P, seed=3)
    sim._x[11, 0] = np.nan
    sim._ctr.rebuild = 1
    with pytest.raises(pyflow.SimulationError, match=r"NaN or infinite.*\(particle 11\)") as e:
        sim.run(3)
    assert e.value.cause == "nonfinite" and e.value.step == 0


# ---- direct tests of the ensemble's rules -------------------------
# (they sit here for now: the ensemble and analysis test files are being rewritten)

SEED_CONFIG = """
[model]
N = 60
phi = 1.3
sigma_obs = 3.0
f_ext = [1e-3, 1e-2]
[run]
realizations = 4
t_max = 100.0
seed = 7
energy_every = 1.0
checkpoint_every = 100.0
"""


def test_every_realization_of_a_cell_has_its_own_seed_and_sample():
    """Copies of one run would make every flow fraction 0 or 1: the realizations of
    a cell must differ in their seeds, diameters and initial positions."""
    from pyflow.ensemble.config import parse_config
    tasks = parse_config(SEED_CONFIG).tasks()
    assert len(tasks) == 8
    states, diams, starts = {}, {}, {}
    for t in tasks:
        states[t.task_id] = tuple(t.seed_sequence().generate_state(4))
        sim = pyflow.Simulation(t.params, seed=t.seed_sequence())
        diams[t.task_id], starts[t.task_id] = sim.diameters, sim.positions
    assert len(set(states.values())) == len(tasks)          # all seed sequences differ
    for cell in (0, 1):
        ids = [t.task_id for t in tasks if t.cell == cell]
        assert len(ids) == 4
        for a in ids:
            for b in ids:
                if a < b:
                    assert not np.array_equal(diams[a], diams[b]), (a, b)
                    assert not np.allclose(starts[a], starts[b]), (a, b)
    again = parse_config(SEED_CONFIG).tasks()               # and they are reproducible
    assert [tuple(t.seed_sequence().generate_state(4)) for t in again] == list(states.values())


ARREST_CONFIG = """
[model]
N = 60
phi = 1.3
sigma_obs = 3.0
f_ext = {f_ext}
[run]
realizations = 1
t_max = 5000.0
seed = 7
energy_every = 1.0
checkpoint_every = 5000.0
[arrest]
window = 50.0
energy_rtol = {energy_rtol}
disp_tol = {disp_tol}
"""


def _first_quiet_window(t, energy, max_disp, m, energy_rtol, disp_tol):
    """docs/arrest.md, by a plain loop: the first sample k closing a window of m
    intervals (samples k-m .. k) with max E - min E <= energy_rtol |mean E| and the
    summed largest displacements of its intervals <= disp_tol; None if there is none."""
    for k in range(m, len(t)):
        e = [float(v) for v in energy[k - m:k + 1]]
        spread = max(e) - min(e)
        moved = sum(float(v) for v in max_disp[k - m + 1:k + 1])
        if spread <= energy_rtol * abs(sum(e) / len(e)) and moved <= disp_tol:
            return k
    return None


@pytest.mark.parametrize("energy_rtol,disp_tol", [
    (1e-10, 1e-7),        # the displacement condition is met last (t ~ 3300)
    (1e-10, 1e-3),        # the energy condition is met last (t ~ 2700)
])
def test_arrest_time_is_the_first_quiet_window(energy_rtol, disp_tol):
    from pyflow.ensemble.config import parse_config
    from pyflow.ensemble.task import TaskRun, chunk_steps
    cfg = parse_config(ARREST_CONFIG.format(f_ext=0.0, energy_rtol=energy_rtol,
                                            disp_tol=disp_tol))
    task = cfg.tasks()[0]
    run = TaskRun(cfg, task)
    run.run_to_end()
    r = run.result()
    tr = r["traces"]
    energy = tr["e_pair"] + tr["e_wall"] + tr["e_obs"]
    k = _first_quiet_window(tr["t"], energy, tr["max_disp"], 50, energy_rtol, disp_tol)
    assert k is not None and r["status"] == "arrested"
    # one condition alone fires earlier (energy in the first case, displacement in
    # the second): the run must wait for both
    k_e = _first_quiet_window(tr["t"], energy, tr["max_disp"], 50, energy_rtol, 1e300)
    k_d = _first_quiet_window(tr["t"], energy, tr["max_disp"], 50, 1e300, disp_tol)
    assert max(k_e, k_d) == k and min(k_e, k_d) < k - 100
    assert r["detect_time"] == tr["t"][k] == pytest.approx(k * 1.0)
    assert r["arrest_time"] == pytest.approx(tr["t"][k] - 50.0, abs=1e-9)
    # it stopped at the end of the chunk in which the window closed
    chunk_t = chunk_steps(cfg, task.params) * task.params.dt
    assert r["detect_time"] <= r["t_end"] < r["detect_time"] + chunk_t + 1e-9
    assert r["t_end"] < cfg.t_max


def test_a_flowing_run_does_not_arrest():
    from pyflow.ensemble.config import parse_config
    from pyflow.ensemble.task import TaskRun
    cfg = parse_config(ARREST_CONFIG.format(f_ext=1e-2, energy_rtol=1e-10, disp_tol=1e-7))
    run = TaskRun(cfg, cfg.tasks()[0])
    run.run_to_end()
    r = run.result()
    tr = r["traces"]
    energy = tr["e_pair"] + tr["e_wall"] + tr["e_obs"]
    assert _first_quiet_window(tr["t"], energy, tr["max_disp"], 50, 1e-10, 1e-7) is None
    assert math.isnan(r["arrest_time"]) and math.isnan(r["detect_time"])
    assert r["t_end"] == cfg.t_max
    v = sum(float(x) for x in tr["v_x"][-51:]) / 51           # the last window
    assert v >= 0.05 * 1e-2 and r["status"] == "flowing"


def _wilson(k, n, z):
    """The Wilson score interval, closed form."""
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


def _half_crossing(f, y):
    """f where y first reaches 1/2 from below, linear in log10 f; None when y starts
    at or above 1/2 (open end) or never reaches it."""
    if y[0] >= 0.5:
        return None
    for a in range(len(y) - 1):
        if y[a] < 0.5 <= y[a + 1]:
            la, lb = math.log10(f[a]), math.log10(f[a + 1])
            return 10 ** (la + (0.5 - y[a]) / (y[a + 1] - y[a]) * (lb - la))
    return None


@pytest.mark.parametrize("f,k,n", [
    ([1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2], [0, 1, 3, 6, 9, 10], [10, 12, 8, 10, 9, 10]),
    ([1e-3, 1e-2, 1e-1], [1, 2, 4], [4, 4, 4]),             # the low end is open
])
def test_critical_force_bounds_are_the_wilson_band_crossings(f, k, n):
    from statistics import NormalDist
    from pyflow.analysis.flow import critical_force
    z = NormalDist().inv_cdf(0.975)
    bands = [_wilson(a, b, z) for a, b in zip(k, n)]
    frac = [a / b for a, b in zip(k, n)]
    want = {"f_c": _half_crossing(f, frac),
            "low": _half_crossing(f, [hi for _, hi in bands]),      # upper band: low end
            "high": _half_crossing(f, [lo for lo, _ in bands])}     # lower band: high end
    got = critical_force(f, k, n)
    for key, value in want.items():
        if value is None:
            assert math.isnan(got[key]), key
        else:
            assert got[key] == pytest.approx(value, rel=1e-12), key
    assert want["high"] is not None and want["f_c"] is not None
