"""Simulation: owns the state arrays and drives the Fortran kernels.

No physics is computed here: forces, energies and the Euler steps are the kernels'
(fortran/forces.f90, fortran/integrate.f90); this class validates input, keeps the
arrays the kernels work on, grows the neighbour list when the kernels ask for it,
and turns the kernels' status codes into clear errors.  The interface to the kernels
(status codes, measurement columns, packed arrays, checkpoint arrays) is defined once
in pyflow/engine/kernels.py.
"""
from __future__ import annotations

import warnings

import numpy as np

from .geometry import accessible_area, channel_box, diameters, poisson_positions
from .kernels import (CTR, EST, MEAS, MODEL, MON, SAMPLE, SAMPLE_COLUMNS, SWITCHES,
                      PairList, Samples, SimulationError, Status, cells, check_positions,
                      check_state, forces, friction, integrate, status_error)
from .numerics import CG_MAXITER, METHODS, Monitor, Numerics  # noqa: F401 (re-exported)
from .observables import total_energy
from .order import cell_order, compose, sort_every, to_labels, to_storage
from .params import Params
from .stability import DRIVE_STEP_MAX, check_dt, stability_bound  # noqa: F401

__all__ = ["Simulation", "Samples", "SimulationError", "SAMPLE_COLUMNS"]


#: run-time monitor defaults (mean diameters; eps per particle); 0 switches one off
MONITOR_DEFAULTS = Monitor().as_dict()


class Simulation:
    """One realisation of the paper's model.

    Parameters
    ----------
    params : Params
    seed : int or numpy SeedSequence, seeds the numpy Generator that draws the
        diameters and then the Poisson initial positions.
    numerics : Numerics (skin, method, stability, cg_maxiter, monitor: see
        pyflow.engine.numerics), the defaults when absent.
    skin, method, stability, monitor, cg_maxiter : the same options one by one (each
        given one replaces the numerics' field; monitor: a dict of overrides).  A
        friction solve that does not reach params.cg_tol within cg_maxiter stops the
        run with SimulationError cause 'cg'.
    """

    def __init__(self, params: Params, seed=0, skin: float | None = None,
                 method: str | None = None, stability: str | None = None,
                 monitor: dict | None = None, cg_maxiter: int | None = None, *,
                 numerics: Numerics | None = None):
        if not isinstance(params, Params):
            raise TypeError(f"params must be a pyflow.Params, got {type(params).__name__}")
        num = numerics if numerics is not None else Numerics()
        if not isinstance(num, Numerics):
            raise TypeError(f"numerics must be a pyflow.Numerics, got {type(num).__name__}")
        given = {k: v for k, v in (("skin", skin), ("method", method),
                                   ("stability", stability), ("cg_maxiter", cg_maxiter))
                 if v is not None}
        if monitor is not None:
            given["monitor"] = Monitor.of({**num.monitor.as_dict(), **dict(monitor)})
        self.numerics = num = num.replace(**given) if given else num
        self.params = params
        self.skin, self.method, self.cg_maxiter = num.skin, num.method, num.cg_maxiter
        # the storage order (pyflow.engine.order): _order[s] the label of the disk in
        # slot s of every per-disk array below, None the identity
        self._order = None
        self._lab = np.arange(1, params.N + 1, dtype=np.int32)   # the kernels' (1-based)
        self._sort_every = sort_every(num.sort_every, params.N)
        self.monitor = mon = num.monitor.as_dict()
        self._mon = MON.new(**mon)
        self._est = EST.new(energy=np.nan)        # no previous sample yet
        rng = np.random.default_rng(seed)
        self._d = diameters(params.N, params.delta, rng)
        self._box = channel_box(params, self._d)
        self._set_switches()
        self.stability = stability_bound(params, self._d, bool(self._walls),
                                         bool(self._obstacle))
        if num.stability != "off":
            check_dt(params, self.stability, num.stability, stacklevel=3)
        n = params.N
        # kernel state, Fortran-ordered (N, 2): column 0 all x, column 1 all y
        self._x = np.asfortranarray(poisson_positions(params, self._box, rng))
        self._img = np.zeros((n, 2), dtype=np.int32, order="F")   # periods in x, y
        self._xref = np.zeros((n, 2), order="F")
        self._xs = self._x.copy(order="F")
        self._f = np.zeros((n, 2), order="F")
        # friction: the solve's history, the velocities of the last three steps (the
        # older moved where the contacts changed: the kernel's level_shift)
        self._v = np.zeros((n, 2, 3), order="F")
        self._ctr = CTR.new(sampled=-1, rebuild=1, contact_hash=-1)
        self._list = PairList(4 * n)
        # the disks within reach of the walls and of the obstacle, built by the kernel
        # with the list (from xref); counts -1: to be built from xref by the next call
        self._nb = np.full(2, -1, dtype=np.int32)
        self._bnd = np.zeros((n, 2), dtype=np.int32, order="F")
        self._model_key = None                    # prm and sw not built yet (_model)
        self._ensure_list()

    @classmethod
    def at(cls, params: Params, positions, diameters, **options) -> "Simulation":
        """A simulation of these disks (diameters (N,)) at these positions (N, 2), e.g.
        a stored snapshot, to measure its forces or velocities; the box follows from
        the diameters as in the run that stored them.  options: as for Simulation."""
        sim = cls(params, seed=0, **options)
        d = np.asarray(diameters, dtype=np.float64)
        if d.shape != (params.N,):
            raise ValueError(f"diameters must have shape ({params.N},), got {d.shape}")
        st = sim.get_state()
        box = channel_box(params, d) if np.all(d > 0) else sim.box
        pos = np.asarray(positions, dtype=np.float64)
        if pos.shape == (params.N, 2):
            pos = np.column_stack([np.mod(pos[:, 0], box[0]), pos[:, 1]])
        st.update(diameters=d, x=pos, xref=pos, xs=pos, v=np.zeros_like(st["v"]),
                  img=np.zeros_like(st["img"]))
        sim.set_state(st)
        sim.positions = pos
        return sim

    def _set_switches(self) -> None:
        """The kernels' scene switches from the params, checking that the box holds
        the minimum image wherever it is periodic."""
        params, mon = self.params, self.monitor
        L_x, L_y = self._box
        need = 2.0 * (float(self._d.max()) + self.skin)
        if L_x < need or (not params.walls and L_y < need):
            raise ValueError(
                f"the box is too small for the minimum image: L_x = {L_x:.4g}, L_y = "
                f"{L_y:.4g} but a periodic side needs >= 2 (sigma_max + skin) = {need:.4g}; "
                "raise N, or lower skin")
        self._pery = 0 if params.walls else 1
        self._walls = 1 if (params.K > 0.0 and params.walls) else 0
        sig_f = params.sigma_obs_eff
        self._obstacle = 1 if (sig_f > 0.0 and params.K > 0.0) else 0
        # seed-code scene switches (docs/model.md): the list sees y images; split step
        self._pairy = 1 if (params.pair_image_y and params.walls) else 0
        self._split = 1 if params.boundary_substep else 0
        if self._split and self.method != "euler":
            raise ValueError(f"method = {self.method!r} with boundary_substep = True: the "
                             "seed-code sub-step scheme is defined for method = 'euler' only")
        if self._pairy and L_y < need:
            raise ValueError(f"pair_image_y = True needs L_y >= 2 (sigma_max + skin) = "
                             f"{need:.4g}, L_y = {L_y:.4g}; raise N, or lower skin")
        if self._obstacle and mon["obstacle_tol"] >= sig_f / 2:
            warnings.warn(f"monitor obstacle_tol = {mon['obstacle_tol']!r} is not below the "
                          f"obstacle radius {sig_f / 2!r}: the obstacle-depth "
                          "monitor is off", RuntimeWarning, stacklevel=3)

    # ---- state -------------------------------------------------------------------
    @property
    def N(self) -> int:
        return self.params.N

    @property
    def box(self) -> tuple[float, float]:
        """(L_x, L_y): L_y from phi over the accessible area, L_x = gamma L_y."""
        return self._box

    @property
    def accessible_area(self) -> float:
        return accessible_area(self.params, *self._box)

    @property
    def diameters(self) -> np.ndarray:
        return to_labels(self._d, self._order)

    @property
    def sort_every(self) -> int:
        """Steps between re-sorts of the storage by cell (0: never; Numerics)."""
        return self._sort_every

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) float64 copy, x wrapped into [0, L_x) (and y into [0, L_y) in the
        bulk box)."""
        pos = np.ascontiguousarray(to_labels(self._x, self._order))
        for a in range(2 if self._pery else 1):
            L = self._box[a]
            v = np.mod(pos[:, a], L)
            v[v >= L] = 0.0         # mod can round up to L itself
            pos[:, a] = v
        return pos

    @positions.setter
    def positions(self, pos) -> None:
        raw = np.asarray(pos)
        if raw.dtype.kind not in "fiu":
            raise ValueError(f"positions must be a real (N, 2) array, got dtype {raw.dtype}")
        pos = np.array(raw, dtype=np.float64)
        if pos.shape != (self.N, 2):
            raise ValueError(f"positions must have shape ({self.N}, 2), got {pos.shape}")
        check_positions("positions", pos, self._box)     # before the floor() below
        if self._order is not None:           # the storage by label again
            self._d = to_labels(self._d, self._order)
            self._set_order(None)
        self._x[:] = pos
        self._img[:] = 0
        for a in range(2 if self._pery else 1):
            self._img[:, a] = np.floor(self._x[:, a] / self._box[a]).astype(np.int32)
            self._x[:, a] -= self._img[:, a] * self._box[a]
        self._xs[:] = self.unwrapped_positions
        self._ctr.rebuild = 1                 # positions changed: rebuild the list
        self._ctr.sampled = -1
        self._v[:] = 0.0                      # the friction solve's history too,
        self._ctr.vhist = 0                   # and the fingerprint of its contacts
        self._ctr.contact_hash = -1
        self._ctr.contact_jump = 0
        self._est.energy = np.nan             # no energy reference for the jump monitor
        self._ensure_list()

    def wrapped_with_images(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions wrapped as `positions`, (N, 2) int32 periods crossed) such that
        unwrapped = wrapped + image * (L_x, L_y) for every disk (the kernel's own counts
        lag between list builds, when x may sit just outside [0, L_x))."""
        un = self.unwrapped_positions
        wr = self.positions
        img = np.rint((un - wr) / np.asarray(self._box)).astype(np.int32)
        return wr, img

    @property
    def unwrapped_positions(self) -> np.ndarray:
        """(N, 2) positions with x unwrapped across the periodic seam since the start
        (or since positions were last set): for displacements over long lags."""
        pos = np.array(self._x, order="C")
        pos[:, 0] += self._img[:, 0] * self._box[0]
        pos[:, 1] += self._img[:, 1] * self._box[1]
        return np.ascontiguousarray(to_labels(pos, self._order))

    @property
    def step(self) -> int:
        return self._ctr.step

    @property
    def time(self) -> float:
        return self.step * self.params.dt

    @property
    def n_builds(self) -> int:
        """Neighbour-list builds so far (a diagnostic of the skin)."""
        return self._ctr.builds

    @property
    def n_pairs(self) -> int:
        """Pairs in the current Verlet list."""
        return self._ctr.pairs

    def neighbour_pairs(self) -> np.ndarray:
        """(M, 2) 0-based pairs of the current Verlet half list, each as (min, max)."""
        m = self.n_pairs
        p = np.column_stack([self._list.pi[:m] - 1, self._list.pj[:m] - 1])
        if self._order is not None:
            p = self._order[p]
        return np.sort(p, axis=1)

    # ---- checkpoints ---------------------------------------------------------------
    def get_state(self) -> dict[str, np.ndarray]:
        """Everything the continuation depends on, as plain arrays (a checkpoint).

        The Verlet list is not stored: it is a function of xref alone and is rebuilt
        from it bit for bit by set_state, so a restored run continues with the same
        bits as one never interrupted.  The per-disk arrays are by label; once the
        storage has been re-sorted (sort_every), "order" holds the storage order
        (pyflow.engine.order), which set_state restores with them.
        """
        o = self._order
        st = {"x": to_labels(self._x, o), "img": to_labels(self._img, o),
              "xref": to_labels(self._xref, o), "xs": to_labels(self._xs, o),
              "ctr": self._ctr.array.copy(), "est": self._est.array.copy(),
              "diameters": to_labels(self._d, o), "v": to_labels(self._v, o)}
        if o is not None:
            st["order"] = o.copy()
        return st

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore a state from get_state (same Params, same skin).

        Every array is checked first (kernels.STATE: shape and dtype; positions finite
        and within range), with a ValueError naming the key and what is expected;
        nothing changes unless all pass.
        """
        st = check_state(state, self.N)
        box = channel_box(self.params, st["diameters"])
        for key in ("x", "xref", "xs"):
            check_positions(f"state[{key!r}]", st[key], box)
        o = st["order"]
        self._d, self._box = to_storage(st["diameters"], o), box
        self._set_order(o)
        for key in ("x", "xref", "xs", "img", "v"):
            getattr(self, "_" + key)[:] = to_storage(st[key], o)
        self._ctr.array[:] = st["ctr"]
        self._est.array[:] = st["est"]
        self._nb[:] = -1                    # the kernel rebuilds them from xref
        if self._ctr.rebuild == 0:          # the list in force was built from xref
            self._build_from_xref()

    def _build_from_xref(self) -> None:
        while True:
            # (with the skin in force, est's as the kernel built it)
            npairs, status, bad = cells.build_list(
                xb=self._xref, d=self._d, est=self._est.array, **self._model(),
                **self._list.arrays)
            if status == Status.CAPACITY:
                self._list.grow(int(npairs))
                continue
            if status != Status.OK:
                self._raise(int(status), int(bad))
            self._ctr.pairs = npairs
            return

    # ---- kernels -----------------------------------------------------------------
    def _model(self) -> dict[str, np.ndarray]:
        """The model's arguments to the kernels: prm (MODEL) and sw (SWITCHES), built
        again only when what they hold changed (params, method, skin and cg_maxiter can
        be replaced on a Simulation, the box by set_state; the scene switches are those
        _set_switches made of the params at construction)."""
        key = (self.params, self._box, self.skin, self.method, self.cg_maxiter)
        if key != self._model_key:
            p = self.params
            prm = MODEL.new(lx=self._box[0], ly=self._box[1], w=p.w,
                            sigma_obs=p.sigma_obs_eff, kw=p.K, alpha=p.alpha, eps=p.eps,
                            f_ext=p.f_ext, zeta=p.zeta, dt=p.dt, skin=self.skin, b=p.b,
                            cg_tol=p.cg_tol)
            sw = SWITCHES.new(mode=p.mode, walls=self._walls, obstacle=self._obstacle,
                              pery=self._pery, pairy=self._pairy, split=self._split,
                              method=METHODS[self.method], cg_maxit=self.cg_maxiter)
            self._packed_model = dict(prm=prm.array, sw=sw.array)
            self._model_key = key
        return self._packed_model

    def _raise(self, status: int, bad: int) -> None:
        if bad > 0 and self._order is not None:     # the particle by its label
            bad = int(self._order[bad - 1]) + 1
        raise status_error(status, bad, self.step)

    def _resort(self) -> None:
        """Re-sort the storage by cell (pyflow.engine.order): every per-disk array
        moved alike, the list and the boundary lists rebuilt by the next call; nothing
        when the storage is in that order already."""
        p = cell_order(self._x, *self._box)
        if np.array_equal(p, np.arange(self.N)):
            return
        for name in ("_x", "_img", "_xref", "_xs", "_f", "_v"):
            a = getattr(self, name)
            a[:] = a[p]
        self._d = self._d[p]
        self._set_order(compose(self._order, p))
        self._ctr.rebuild = 1
        self._nb[:] = -1
        # (the friction's history moved with its disks, and the contacts' fingerprint
        # hashes labels: both stay valid)

    def _set_order(self, o: np.ndarray | None) -> None:
        self._order = o
        self._lab = np.arange(1, self.N + 1, dtype=np.int32) if o is None else \
            (o + 1).astype(np.int32)

    def _ensure_list(self) -> None:
        """Run zero steps: builds the list if needed (growing it until it fits)."""
        self._call(0, 0)

    def _call(self, nsteps: int, sample_every: int, nsmp: int = 1) -> list[np.ndarray]:
        samples = np.zeros((SAMPLE.size, nsmp), order="F")
        rows, left = [], int(nsteps)
        while True:
            nsampled, done, npairs, status, bad = integrate.run_steps(
                x=self._x, img=self._img, xref=self._xref, xs=self._xs, d=self._d,
                lab=self._lab, v=self._v, nb=self._nb, bnd=self._bnd, mon=self._mon.array,
                est=self._est.array, ctr=self._ctr.array, nsteps=left,
                sample_every=sample_every, f=self._f, samples=samples, **self._model(),
                **self._list.arrays)
            if nsampled:
                rows.append(samples[:, :nsampled].copy())
            left -= int(done)
            if status == Status.CAPACITY:
                self._list.grow(int(npairs))
                continue
            if status != Status.OK:
                self._raise(int(status), int(bad))
            return rows

    def _measure(self) -> tuple[np.ndarray, dict[str, float]]:
        """Forces and measurements (by MEAS name) of the current state."""
        self._ensure_list()
        meas = np.zeros(MEAS.size)
        f, status, bad = forces.sample_state(
            x=self._x, npairs=self.n_pairs, meas=meas, **self._model(),
            **self._list.arrays)
        if status != Status.OK:
            self._raise(int(status), int(bad))
        return f, dict(zip(MEAS.names, meas.tolist()))

    def forces(self) -> np.ndarray:
        """(N, 2) total force on each particle: pairs + walls + obstacle + (f_ext, 0).
        With boundary_substep (seed-code scene): the effective force of the next step,
        zeta (r(t + dt) - r(t)) / dt, walls and obstacle applied as the sub-step."""
        return np.ascontiguousarray(to_labels(self._measure()[0], self._order))

    def velocities(self) -> np.ndarray:
        """(N, 2) velocities dr/dt of the current state: F / zeta, or with friction
        (b > 0) the solution of zeta v_i + b sum_j (v_i - v_j) = F_i over the contacts
        j at these positions (to the relative residual cg_tol, from the last step's
        velocities)."""
        f = self._measure()[0]
        p = self.params
        if p.b == 0.0:
            return np.ascontiguousarray(to_labels(f, self._order)) / p.zeta
        v = np.asfortranarray(self._friction_start())
        iters, _, status = friction.friction_velocities(
            x=self._x, npairs=self.n_pairs, f=f, v=v, **self._model(), **self._list.arrays)
        if status != Status.OK:
            self._raise(int(status), 0)
        return np.ascontiguousarray(to_labels(v, self._order))

    def friction_start(self) -> np.ndarray:
        """(N, 2) the start of the next step's friction solve at this state: the
        kernels' extrapolation of the solve's history (its levels as the kernel left
        them, moved where the contacts changed)."""
        return to_labels(self._friction_start(), self._order)

    def _friction_start(self) -> np.ndarray:
        return friction.extrapolate(hist=self._v, h=self._ctr.vhist)

    def energy(self) -> float:
        """Total potential energy (pairs + walls + obstacle; not per particle)."""
        m = self._measure()[1]
        return total_energy(m)

    def energy_parts(self) -> dict[str, float]:
        """{'pair', 'wall', 'obstacle'} parts of the potential energy."""
        m = self._measure()[1]
        return {"pair": m["e_pair"], "wall": m["e_wall"], "obstacle": m["e_obs"]}

    def drag(self) -> np.ndarray:
        """(2,) total force the particles exert on the obstacle (with boundary_substep:
        minus the constraint force the next step's obstacle sub-step applies)."""
        m = self._measure()[1]
        return np.array([m["drag_x"], m["drag_y"]])

    def virial(self) -> np.ndarray:
        """(2, 2) pair virial W_ab = sum_{i<j} r_ij,a f_ij,b (stress tensor -W/A)."""
        m = self._measure()[1]
        return np.array([[m["W_xx"], m["W_xy"]], [m["W_xy"], m["W_yy"]]])

    def stress(self) -> np.ndarray:
        """(2, 2) pair (virial) stress -W / A over the accessible area A."""
        return -self.virial() / self.accessible_area

    def run(self, nsteps: int, sample_every: int = 0) -> Samples | None:
        """Advance nsteps steps of dt (Euler, or Heun) inside the kernels (one call,
        or with sort_every > 0 one per stretch between re-sorts, which fall on the
        global steps that are multiples of sort_every: the same bits however a run is
        split into calls); with b > 0 each step solves the friction model for the
        velocities.

        With sample_every = k > 0, measures every state whose global step is a
        multiple of k (the current one included if not yet sampled) and returns them
        as Samples; the trajectory is the same bits with or without sampling.

        >>> from pyflow import Params, Simulation
        >>> sim = Simulation(Params(N=100, sigma_obs=3.0), seed=1)
        >>> s = sim.run(1000, sample_every=100)
        >>> len(s.t), sim.step, bool(s.t[-1] == sim.time)
        (11, 1000, True)
        >>> bool(s.energy[-1] < s.energy[0])     # relaxing from the Poisson start
        True
        """
        nsteps = _count("nsteps", nsteps, 0)
        k = _count("sample_every", sample_every, 0)
        rows, left, every = [], nsteps, self._sort_every
        while True:
            part = left
            if every > 0 and left > 0:
                if self.step % every == 0:
                    # a sample due here first, in the storage it was reached in (as a
                    # stretch that ended here with sampling on took it): the same
                    # bits however the run was split
                    if k and self.step % k == 0 and self._ctr.sampled != self.step:
                        rows += self._call(0, k, 1)
                    self._resort()
                part = min(left, every - self.step % every)
            rows += self._call(part, k, self._sample_slots(part, k))
            left -= part
            if left == 0:
                break
        if k == 0:
            return None
        return Samples.from_records(rows, self.N, self.params.zeta, self.params.dt)

    def _sample_slots(self, nsteps: int, k: int) -> int:
        """The samples a call of nsteps steps from here takes (sample_every = k)."""
        if k == 0:
            return 1
        s0 = self.step
        first = s0 if (s0 % k == 0 and self._ctr.sampled != s0) else (s0 // k + 1) * k
        return max(1, (s0 + nsteps - first) // k + 1) if first <= s0 + nsteps else 1

    def __repr__(self) -> str:
        return (f"Simulation(N={self.N}, phi={self.params.phi}, delta={self.params.delta}, "
                f"f_ext={self.params.f_ext}, t={self.time:g})")


def _count(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} = {value!r} is invalid: allowed range integer >= {minimum}")
    if value < minimum:
        raise ValueError(f"{name} = {value!r} is invalid: allowed range integer >= {minimum}")
    return int(value)

