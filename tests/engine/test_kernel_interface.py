"""The kernel interface defined once: the Python tables against the
compiled kernels, the hidden sizes and scratch arrays, the named packed arrays, and
every sample column against an independent computation."""
import numpy as np
import pytest

import pyflow
from pyflow import _kernels
from pyflow.engine import kernels
from pyflow.engine.kernels import CTR, EST, MEAS, MODEL, MON, SAMPLE, SWITCHES, Status

from reference import contacts, forces_energy, pair_separations

ENTRY_POINTS = {"pyflow_layout": set(),
                "pyflow_cells": {"wrap_x", "build_list", "list_reach"},
                "pyflow_forces": {"sample_state"}, "pyflow_integrate": {"run_steps"}}
#: arguments a test-only entry point takes that no array's shape gives (list_reach:
#: the disk count, which its pair arrays do not hold)
EXPLICIT = {"list_reach": {"n"}}


def _routines(module):
    return {n for n in dir(module) if not n.startswith("_")
            and type(getattr(module, n)).__name__ == "fortran"}


def _signature(routine) -> tuple[list[str], list[str]]:
    """(arguments, results) from f2py's first docstring line 'r1,r2 = name(a,b,[c])'."""
    line = routine.__doc__.splitlines()[0]
    outs, call = line.split(" = ") if " = " in line else ("", line)
    args = call[call.index("(") + 1:call.rindex(")")].replace("[", "").replace("]", "")
    return [a for a in args.split(",") if a], [o for o in outs.split(",") if o]


def test_compiled_constants_equal_the_python_tables():
    compiled = kernels.kernel_constants()
    assert compiled == {k: v for k, (v, _) in kernels.python_constants().items()}
    assert compiled["nmeas"] == MEAS.size == 12 and compiled["nsq"] == SAMPLE.size
    m = compiled["s_meas"] - 1
    assert SAMPLE.names[m:m + MEAS.size] == MEAS.names
    assert SAMPLE.names[compiled["s_cg_iters"] - 1] == "cg_iters"
    assert compiled["st_cg"] == Status.CG == int(_kernels.pyflow_layout.st_cg) == 14


def test_every_compiled_parameter_is_known_to_python():
    """Every public parameter of fortran/layout.f90 (f2py's attributes of
    pyflow_layout) has its Python entry, and one Python does not know is refused."""
    lay = _kernels.pyflow_layout
    compiled = {n for n in dir(lay) if not n.startswith("_")}
    assert compiled == set(kernels.python_constants())
    assert not _routines(lay)                       # constants only
    planted = {**kernels.kernel_constants(), "st_new": 99}
    with pytest.raises(ImportError, match=r"st_new \(no Python table\): Python absent, "
                                          r"kernels 99"):
        kernels.check_layout(planted)


@pytest.mark.parametrize("change", [
    {"m_drag_x": 5, "m_drag_y": 4},                 # two columns swapped in Fortran
    {"nmeas": 13, "m_extra": 13},                   # a column added on one side only
    {"st_wall": 7},                                 # a status code renumbered
    {"c_builds": 5, "c_pairs": 4},                  # packed slots swapped
])
def test_a_differing_kernel_is_refused_naming_the_constant(change):
    compiled = {**kernels.kernel_constants(), **change}
    with pytest.raises(ImportError, match="differs from the compiled kernels") as exc:
        kernels.check_layout(compiled)
    for key in change:
        assert key in str(exc.value)
    missing = dict(kernels.kernel_constants())
    del missing["o_energy_jump"]
    with pytest.raises(ImportError, match=r"o_energy_jump \(mon.energy_jump\): Python 3, "
                                          "kernels absent"):
        kernels.check_layout(missing)


def test_only_entry_points_are_wrapped_and_no_size_or_scratch_is_visible():
    hidden = {"n", "maxpairs", "npmax", "nsmp", "work", "nsq", "nmeas", "xp", "fp"}
    for mod, names in ENTRY_POINTS.items():
        module = getattr(_kernels, mod)
        assert _routines(module) == names
        for name in names:
            args, outs = _signature(getattr(module, name))
            assert not (hidden - EXPLICIT.get(name, set())) & set(args), (name, args)
            assert not hidden & set(outs), (name, outs)
    args, outs = _signature(_kernels.pyflow_integrate.run_steps)
    assert {"ctr", "est", "mon", "samples"} <= set(args)
    assert outs == ["nsampled", "steps_done", "npairs", "status", "bad"]


def test_f2py_passes_float64_and_int32_exactly():
    """real(real64)-style kinds would be mapped to C float by f2py: a value that
    float32 cannot hold must come back exact."""
    k = _kernels.pyflow_cells
    x = np.asfortranarray([[1.0 + 2.0**-40 + 7.0 * 3.0, 0.5]])
    img = np.zeros((1, 2), np.int32, order="F")
    prm = MODEL.new(lx=3.0 + 2.0**-45, ly=1.0).array
    assert k.wrap_x(x, img, prm, SWITCHES.new().array) == (Status.OK, 0)
    # x - 7 L_x computed in float64 is exact here; float32 would lose 2^-40
    assert x[0, 0] == (1.0 + 2.0**-40 + 21.0) - 7 * (3.0 + 2.0**-45)
    assert img[0, 0] == 7 and img[0, 1] == 0
    for routine in (_kernels.pyflow_integrate.run_steps, _kernels.pyflow_forces.sample_state):
        doc = routine.__doc__
        assert "array('f')" not in doc and "array('d')" in doc
        assert "prm : input rank-1 array('d')" in doc
        assert "sw : input rank-1 array('i')" in doc
    doc = _kernels.pyflow_integrate.run_steps.__doc__       # int64 as C long long
    assert "ctr : in/output rank-1 array('q')" in doc and "nsteps : input long" in doc


def test_status_codes_have_messages_and_become_causes():
    assert len({int(s) for s in Status}) == len(Status)
    assert all(s.message and s.cause == s.name.lower() for s in Status)
    sim = pyflow.Simulation(pyflow.Params(N=60, phi=1.0, sigma_obs=3.0), seed=1)
    for st in Status:
        if st in (Status.OK, Status.CAPACITY):
            continue
        with pytest.raises(pyflow.SimulationError) as exc:
            sim._raise(int(st), 3)
        assert exc.value.cause == st.cause and st.message in str(exc.value)
        assert exc.value.particle == 2
    with pytest.raises(pyflow.SimulationError, match="kernel status 99"):
        sim._raise(99, 0)


def test_friction_with_the_substep_has_a_status_of_its_own():
    """Params refuses b > 0 with boundary_substep; the kernel refuses the pair too, with
    its own code (not the friction solve's non-convergence), before anything moves."""
    p = pyflow.Params(N=60, phi=1.0, sigma_obs=3.0, f_ext=0.02, boundary_substep=True)
    with pytest.raises(ValueError, match="b = 0.5 is invalid with boundary_substep"):
        p.replace(b=0.5)
    sim = pyflow.Simulation(p, seed=1)
    sw = sim._model()["sw"]
    prm = sim._model()["prm"].copy()
    prm[MODEL.index["b"]] = 0.5                       # the kernel's boundary, directly
    assert sw[SWITCHES.index["split"]] == 1
    x0, ctr0 = sim.unwrapped_positions, sim._ctr.array.copy()
    out = kernels.integrate.run_steps(
        x=sim._x, img=sim._img, xref=sim._xref, xs=sim._xs, d=sim._d, lab=sim._lab,
        prm=prm, sw=sw, v=sim._v, mon=sim._mon.array, est=sim._est.array, nb=sim._nb, bnd=sim._bnd,
        ctr=sim._ctr.array, nsteps=5, sample_every=1, f=sim._f,
        samples=np.zeros((SAMPLE.size, 6), order="F"), **sim._list.arrays)
    nsampled, done, _, status, bad = out
    assert status == Status.FRICTION_SUBSTEP == 15 and status != Status.CG
    assert (nsampled, done, bad) == (0, 0, 0)
    assert np.array_equal(sim.unwrapped_positions, x0)
    assert np.array_equal(sim._ctr.array, ctr0)
    with pytest.raises(pyflow.SimulationError,
                       match=r"step 0: friction \(b > 0\) with boundary_substep") as exc:
        sim._raise(int(status), int(bad))
    assert exc.value.cause == "friction_substep" and exc.value.particle is None


def test_packed_arrays_by_name():
    ctr = CTR.new(step=7, sampled=-1)
    assert ctr.array.dtype == np.int64
    assert ctr.array.tolist() == [7, -1, 0, 0, 0, 0, 0, 0, 0, 0]
    ctr.builds += 2
    assert ctr.builds == 2 and isinstance(ctr.step, int)
    with pytest.raises(AttributeError, match=r"ctr has no slot 'stepp'.*'step', 'sampled'"):
        ctr.stepp = 1
    est = EST.new(energy=np.nan)
    assert np.isnan(est.energy) and est.skin == 0.0 and est.array.shape == (EST.size,)
    assert MON.new(wall_tol=0.25).array.tolist() == [0.25, 0.0, 0.0]


def test_the_model_arrays_hold_the_simulation_and_follow_its_changes():
    p = pyflow.Params(N=60, phi=1.0, sigma_obs=3.0, f_ext=0.02, b=0.5)
    sim = pyflow.Simulation(p, seed=1, skin=0.4)
    model = sim._model()
    assert model["prm"].dtype == np.float64 and model["sw"].dtype == np.int32
    assert dict(zip(MODEL.names, model["prm"].tolist())) == dict(
        lx=sim.box[0], ly=sim.box[1], w=p.w, sigma_obs=p.sigma_obs, kw=p.K, alpha=p.alpha,
        eps=p.eps, f_ext=p.f_ext, zeta=p.zeta, dt=p.dt, skin=0.4, b=0.5, cg_tol=p.cg_tol)
    assert dict(zip(SWITCHES.names, model["sw"].tolist())) == dict(
        mode=1, walls=1, obstacle=1, pery=0, pairy=0, split=0, method=1,
        cg_maxit=sim.cg_maxiter)
    assert sim._model() is model                      # built once
    sim.params = p.replace(dt=0.05)
    sim.method, sim.cg_maxiter = "heun", 7
    again = sim._model()
    assert again["prm"][MODEL.index["dt"]] == 0.05
    assert again["sw"][SWITCHES.index["method"]] == 2
    assert again["sw"][SWITCHES.index["cg_maxit"]] == 7


def test_wrong_packed_sizes_are_refused_by_the_kernels():
    """The kernels check every packed array's size against their own (status 12):
    nothing is written out of bounds, nothing moves."""
    sim = pyflow.Simulation(pyflow.Params(N=60, phi=1.0, sigma_obs=3.0, f_ext=0.1), seed=2)
    x0 = sim.unwrapped_positions
    good = dict(mon=sim._mon.array, est=sim._est.array, ctr=sim._ctr.array,
                samples=np.zeros((SAMPLE.size, 4), order="F"), **sim._model())
    bad = {"mon": np.zeros(MON.size - 1), "est": np.zeros(EST.size + 1),
           "ctr": np.zeros(CTR.size - 1, np.int64),
           "samples": np.zeros((SAMPLE.size - 2, 4), order="F"),
           "prm": np.zeros(MODEL.size + 1), "sw": np.zeros(SWITCHES.size - 1, np.int32)}
    for key, arr in bad.items():
        out = kernels.integrate.run_steps(
            x=sim._x, img=sim._img, xref=sim._xref, xs=sim._xs, d=sim._d, lab=sim._lab,
            v=sim._v, nb=sim._nb, bnd=sim._bnd, nsteps=5, sample_every=1, f=sim._f,
            **{**good, key: arr}, **sim._list.arrays)
        assert out[3] == Status.LAYOUT and out[:3] == (0, 0, 0), key
    assert np.array_equal(sim.unwrapped_positions, x0) and sim.step == 0
    x, img = sim._x.copy(order="F"), sim._img.copy(order="F")
    for key in ("meas", "prm", "sw"):
        args = {"meas": np.zeros(MEAS.size), **sim._model(),
                key: bad.get(key, np.zeros(MEAS.size - 1))}
        f, status, bad_ = kernels.forces.sample_state(x=sim._x, npairs=sim.n_pairs, **args,
                                                      **sim._list.arrays)
        assert status == Status.LAYOUT, key
    for key in ("prm", "sw", "est"):
        model = {**sim._model(), "est": sim._est.array, key: bad[key]}
        assert kernels.cells.build_list(xb=sim._xref, d=sim._d, **model,
                                        **sim._list.arrays)[1] == Status.LAYOUT, key
    for key in ("prm", "sw"):
        model = {**sim._model(), key: bad[key]}
        assert kernels.cells.wrap_x(x, img, **model) == (Status.LAYOUT, 0), key
        assert kernels.friction.friction_velocities(
            x=sim._x, npairs=sim.n_pairs, f=sim._f, v=np.zeros((sim.N, 2), order="F"),
            **model, **sim._list.arrays)[2] == Status.LAYOUT, key
    assert np.array_equal(x, sim._x) and np.array_equal(img, sim._img)    # untouched


def test_every_sample_column_is_its_measurement():
    """A state with pair overlaps, wall and obstacle contacts: each Samples field
    against the all-pairs numpy reference (a column moved in either table fails)."""
    p = pyflow.Params(N=60, phi=1.0, sigma_obs=3.0, delta=0.2, f_ext=0.03, zeta=2.0)
    sim = pyflow.Simulation(p, seed=4)
    L_x, L_y = sim.box
    pos = sim.positions
    pos[0] = (3.0, 0.2)                          # in the bottom wall
    pos[1] = (3.6, 0.25)                         # in the wall, overlapping 0
    pos[2] = (7.0, L_y - 0.1)                    # in the top wall
    pos[3] = (L_x / 2 + 1.0, L_y / 2 + 0.3)      # inside the obstacle
    sim.positions = pos
    s = sim.run(0, sample_every=1)
    f_ref, (e_pair, e_wall, e_obs) = forces_energy(pos, sim.diameters, sim.box, p)
    assert e_pair > 0 and e_wall > 0 and e_obs > 0
    d = pair_separations(pos, L_x)
    r = np.sqrt((d * d).sum(-1))
    sig = sim.diameters
    sij = 0.5 * (sig[:, None] + sig[None, :])
    i, j = np.nonzero(np.triu(r < sij, 1))
    u = 1 - r[i, j] / sij[i, j]
    fij = (u**1.5 / sij[i, j] / r[i, j])[:, None] * d[i, j]
    W = np.einsum("ka,kb->ab", d[i, j], fij)
    c = pos[3] - (L_x / 2, L_y / 2)
    f_obs = -p.K * (np.hypot(*c) - p.sigma_obs / 2) * c / np.hypot(*c)
    want = {"step": 0, "max_disp": 0.0, "e_pair": e_pair, "e_wall": e_wall, "e_obs": e_obs,
            "drag_x": -f_obs[0], "drag_y": -f_obs[1],
            "v_x": f_ref[:, 0].sum() / (p.N * p.zeta), "v_y": f_ref[:, 1].sum() / (p.N * p.zeta),
            "f_max": np.hypot(f_ref[:, 0], f_ref[:, 1]).max(), "W_xx": W[0, 0],
            "W_xy": W[0, 1], "W_yy": W[1, 1],
            "contacts": len(contacts(pos, sig, L_x)), "t": 0.0, "cg_iters": 0.0}
    assert set(want) == {f for f in vars(s)}
    for name, value in want.items():
        got = getattr(s, name)
        assert len(got) == 1
        assert got[0] == pytest.approx(value, rel=1e-11, abs=1e-13), name
