"""Simulation: owns the state arrays and drives the Fortran kernels.

No physics is computed here: forces, energies and the Euler steps are the kernels'
(fortran/forces.f90, fortran/integrate.f90); this class validates input, keeps the
arrays the kernels work on, grows the neighbour list when the kernels ask for it,
and turns the kernels' status codes into clear errors.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from .. import _kernels
from .geometry import accessible_area, channel_box, diameters, poisson_positions
from .params import Params
from .stability import stability_bound

__all__ = ["Simulation", "Samples", "SimulationError", "SAMPLE_COLUMNS"]

_K = _kernels.pyflow_integrate
_C = _kernels.pyflow_cells
_F = _kernels.pyflow_forces

#: columns of the kernels' sample records (fortran/integrate.f90, forces.f90)
SAMPLE_COLUMNS = ("step", "max_disp", "e_pair", "e_wall", "e_obs", "drag_x", "drag_y",
                  "sum_fx", "sum_fy", "f_max", "W_xx", "W_xy", "W_yy", "contacts")
_MEAS = SAMPLE_COLUMNS[2:]


class SimulationError(RuntimeError):
    """The dynamics cannot go on (non-finite state, coincident particles, ...).

    Attributes: step (the step at which it was detected), particle (0-based index
    or None), cause (short code).
    """

    def __init__(self, message: str, step: int, particle: int | None, cause: str):
        super().__init__(message)
        self.step, self.particle, self.cause = step, particle, cause


@dataclass
class Samples:
    """Measurements at sampled steps, one entry per sample (arrays of equal length).

    t: time; step; max_disp: largest particle displacement since the previous sample;
    e_pair, e_wall, e_obs: potential energy parts (total: energy); drag_x, drag_y:
    force of the particles on the obstacle; v_x, v_y: mean particle velocity
    (sum of forces / (N zeta)); f_max: largest |f_i|; W_xx, W_xy, W_yy: pair virial
    sum_{i<j} r_ij,a f_ij,b (stress = -W/A; pressure (W_xx + W_yy)/(2A)); contacts:
    number of overlapping pairs.
    """

    t: np.ndarray
    step: np.ndarray
    max_disp: np.ndarray
    e_pair: np.ndarray
    e_wall: np.ndarray
    e_obs: np.ndarray
    drag_x: np.ndarray
    drag_y: np.ndarray
    v_x: np.ndarray
    v_y: np.ndarray
    f_max: np.ndarray
    W_xx: np.ndarray
    W_xy: np.ndarray
    W_yy: np.ndarray
    contacts: np.ndarray

    @property
    def energy(self) -> np.ndarray:
        return self.e_pair + self.e_wall + self.e_obs

    def __len__(self) -> int:
        return len(self.t)


_STATUS = {
    2: ("nonfinite", "a position became NaN or infinite (the step is unstable: lower dt)"),
    3: ("box", "the box is too short in x for the neighbour cutoff"),
    4: ("coincident", "two particles sit at the same point (force direction undefined)"),
    5: ("obstacle_centre", "a particle sits at the obstacle centre (force direction "
                           "undefined)"),
    6: ("samples", "internal: sample buffer too small"),
    8: ("wall", "a particle is beyond a wall's outer face by more than wall_tol (the wall "
                "could not hold it: K too small for the drive, or an unstable dt)"),
    9: ("obstacle", "a particle is deeper than obstacle_tol inside the obstacle (K too small "
                    "for f_ext, or an unstable dt)"),
    10: ("energy_jump", "the potential energy rose by more than energy_jump per particle "
                        "between two samples (an instability)"),
    11: ("method", "boundary_substep needs method = 'euler'"),
}

#: run-time monitor defaults (mean diameters; eps per particle); 0 switches one off
MONITOR_DEFAULTS = {"wall_tol": 0.25, "obstacle_tol": 1.0, "energy_jump": 1.0}
METHODS = {"euler": 1, "heun": 2}
#: largest drive step f_ext dt / zeta (mean diameters) a run accepts under stability="error"
DRIVE_STEP_MAX = 0.5


class Simulation:
    """One realisation of the paper's model.

    Parameters
    ----------
    params : Params
    seed : int or numpy SeedSequence, seeds the numpy Generator that draws the
        diameters and then the Poisson initial positions.
    skin : Verlet-list skin (numerical only: the trajectory is the same physics for
        any skin; the default is the fastest measured for the paper's case).
    method : 'euler' (the paper's) or 'heun' (second order, two force evaluations).
    stability : 'error' (default) refuses a dt above the wall/obstacle bound 2 zeta/K
        and warns above the contact estimate; 'warn' only warns; 'off' checks nothing.
        See pyflow/stability.py.
    monitor : overrides of MONITOR_DEFAULTS (wall_tol, obstacle_tol, energy_jump),
        checked at every sampled state; 0 switches one off.
    """

    def __init__(self, params: Params, seed=0, skin: float = 0.3, method: str = "euler",
                 stability: str = "error", monitor: dict | None = None):
        if not isinstance(params, Params):
            raise TypeError(f"params must be a pyflow.Params, got {type(params).__name__}")
        if not (isinstance(skin, (int, float)) and math.isfinite(skin) and skin > 0):
            raise ValueError(f"skin = {skin!r} is invalid: allowed range skin > 0")
        if method not in METHODS:
            raise ValueError(f"method = {method!r}: allowed {sorted(METHODS)}")
        if stability not in ("error", "warn", "off"):
            raise ValueError(f"stability = {stability!r}: allowed 'error', 'warn', 'off'")
        mon = {**MONITOR_DEFAULTS, **(monitor or {})}
        for k, v in mon.items():
            if k not in MONITOR_DEFAULTS:
                raise ValueError(f"monitor key {k!r}: allowed {sorted(MONITOR_DEFAULTS)}")
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"monitor {k} = {v!r}: allowed range >= 0 (0: off)")
        self.params = params
        self.skin = float(skin)
        self.method = method
        self.monitor = mon
        self._mon = np.array([mon["wall_tol"], mon["obstacle_tol"], mon["energy_jump"]])
        # previous sampled energy, Heun skin in force, enlarged build pending
        self._est = np.array([np.nan, 0.0, 0.0])
        rng = np.random.default_rng(seed)
        self._d = diameters(params.N, params.delta, rng)
        self._box = channel_box(params, self._d)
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
        if self._split and method != "euler":
            raise ValueError(f"method = {method!r} with boundary_substep = True: the "
                             "seed-code sub-step scheme is defined for method = 'euler' only")
        if self._pairy and L_y < need:
            raise ValueError(f"pair_image_y = True needs L_y >= 2 (sigma_max + skin) = "
                             f"{need:.4g}, L_y = {L_y:.4g}; raise N, or lower skin")
        if self._obstacle and mon["obstacle_tol"] >= sig_f / 2:
            warnings.warn(f"monitor obstacle_tol = {mon['obstacle_tol']!r} is not below the "
                          f"obstacle radius {sig_f / 2!r}: the obstacle-depth "
                          "monitor is off", RuntimeWarning, stacklevel=2)
        self.stability = stability_bound(params, self._d, bool(self._walls),
                                         bool(self._obstacle))
        if stability != "off":
            self._check_dt(stability)
        n = params.N
        # kernel state, Fortran-ordered (N, 2): column 0 all x, column 1 all y
        self._x = np.asfortranarray(poisson_positions(params, self._box, rng))
        self._img = np.zeros((n, 2), dtype=np.int32, order="F")   # periods in x, y
        self._xref = np.zeros((n, 2), order="F")
        self._xs = self._x.copy(order="F")
        self._f = np.zeros((n, 2), order="F")
        # step, last sampled step, build needed, builds so far, pairs in the list
        self._ctr = np.array([0, -1, 1, 0, 0], dtype=np.int64)
        self._grow(4 * n)
        self._ensure_list()

    def _check_dt(self, mode: str) -> None:
        p, b = self.params, self.stability
        if p.dt >= b["dt_wall"]:
            msg = (f"dt = {p.dt!r} is at or above the stability bound of the harmonic walls "
                   f"and obstacle, 2 zeta / K = {b['dt_wall']:.4g} (K = {p.K!r}); a safe "
                   f"value is dt = {0.5 * b['dt_wall']:.3g}")
            if mode == "error":
                raise ValueError(msg)
            warnings.warn(msg, RuntimeWarning, stacklevel=3)
        step = abs(p.f_ext) * p.dt / p.zeta
        if step > DRIVE_STEP_MAX:
            msg = (f"dt = {p.dt!r} with f_ext = {p.f_ext!r}: a free disk moves "
                   f"f_ext dt / zeta = {step:.3g} mean diameters per step, more than "
                   f"{DRIVE_STEP_MAX}: contacts and the obstacle are not resolved (disks can "
                   f"step through the obstacle); a safe value is dt = "
                   f"{0.1 * p.zeta / abs(p.f_ext):.3g}")
            if mode == "error":
                raise ValueError(msg)
            warnings.warn(msg, RuntimeWarning, stacklevel=3)
        elif step > 0.1:
            warnings.warn(f"dt = {p.dt!r} with f_ext = {p.f_ext!r}: a free disk moves "
                          f"{step:.3g} mean diameters per step; errors of order dt are large "
                          "(docs/accuracy.md)", RuntimeWarning, stacklevel=3)
        if p.dt >= b["dt_contact"]:
            warnings.warn(
                f"dt = {p.dt!r} is above the estimated contact stability bound "
                f"{b['dt_contact']:.4g} (overlap {b['u_max']:.2f}, smallest contact "
                f"{0.5 * (self._d.min() + 1):.3f}, see pyflow/stability.py); a safe value "
                f"is dt = {0.5 * b['dt_contact']:.3g}", RuntimeWarning, stacklevel=3)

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
        return self._d.copy()

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) float64 copy, x wrapped into [0, L_x) (and y into [0, L_y) in the
        bulk box)."""
        pos = np.array(self._x, order="C")
        for a in range(2 if self._pery else 1):
            L = self._box[a]
            v = np.mod(pos[:, a], L)
            v[v >= L] = 0.0         # mod can round up to L itself
            pos[:, a] = v
        return pos

    @positions.setter
    def positions(self, pos) -> None:
        pos = np.array(pos, dtype=np.float64)
        if pos.shape != (self.N, 2):
            raise ValueError(f"positions must have shape ({self.N}, 2), got {pos.shape}")
        if not np.all(np.isfinite(pos)):
            bad = int(np.argwhere(~np.isfinite(pos))[0, 0])
            raise ValueError(f"positions must be finite: particle {bad} is {pos[bad]}")
        self._x[:] = pos
        self._img[:] = 0
        for a in range(2 if self._pery else 1):
            self._img[:, a] = np.floor(self._x[:, a] / self._box[a]).astype(np.int32)
            self._x[:, a] -= self._img[:, a] * self._box[a]
        self._xs[:] = self.unwrapped_positions
        self._ctr[2] = 1                      # positions changed: rebuild the list
        self._ctr[1] = -1
        self._est[0] = np.nan                 # no energy reference for the jump monitor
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
        return pos

    @property
    def step(self) -> int:
        return int(self._ctr[0])

    @property
    def time(self) -> float:
        return self.step * self.params.dt

    @property
    def n_builds(self) -> int:
        """Neighbour-list builds so far (a diagnostic of the skin)."""
        return int(self._ctr[3])

    @property
    def n_pairs(self) -> int:
        """Pairs in the current Verlet list."""
        return int(self._ctr[4])

    def neighbour_pairs(self) -> np.ndarray:
        """(M, 2) 0-based pairs of the current Verlet half list, each as (min, max)."""
        m = self.n_pairs
        p = np.column_stack([self._pi[:m] - 1, self._pj[:m] - 1])
        return np.sort(p, axis=1)

    # ---- checkpoints ---------------------------------------------------------------
    def get_state(self) -> dict[str, np.ndarray]:
        """Everything the continuation depends on, as plain arrays (a checkpoint).

        The Verlet list is not stored: it is a function of xref alone and is rebuilt
        from it bit for bit by set_state, so a restored run continues with the same
        bits as one never interrupted.
        """
        return {"x": np.array(self._x), "img": self._img.copy(), "xref": np.array(self._xref),
                "xs": np.array(self._xs), "ctr": self._ctr.copy(), "est": self._est.copy(),
                "diameters": self._d.copy()}

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore a state from get_state (same Params, same skin)."""
        n = self.N
        d = np.asarray(state["diameters"], dtype=np.float64)
        if d.shape != (n,):
            raise ValueError(f"state has {d.shape[0]} particles, this simulation {n}")
        self._d = d.copy()
        self._box = channel_box(self.params, self._d)
        for name in ("x", "xref", "xs"):
            getattr(self, "_" + name)[:] = np.asarray(state[name], dtype=np.float64)
        img = np.asarray(state["img"], dtype=np.int32)
        if img.ndim == 1:                      # x periods only
            self._img[:, 0], self._img[:, 1] = img, 0
        else:
            self._img[:] = img
        self._ctr[:] = np.asarray(state["ctr"], dtype=np.int64)
        est = np.asarray(state.get("est", [np.nan, 0.0, 0.0]), dtype=np.float64)
        self._est[:] = np.concatenate([est, np.zeros(3 - len(est))])
        if self._ctr[2] == 0:               # the list in force was built from xref
            self._build_from_xref()

    def _build_from_xref(self) -> None:
        L_x, L_y = self._box
        while True:
            skin = self._est[1] if self._est[1] > 0 else self.skin   # as the kernel built it
            npairs, status, bad = _C.build_list(
                xb=self._xref, d=self._d, lx=L_x, ly=L_y, skin=skin,
                pery=max(self._pery, self._pairy),
                pi=self._pi, pj=self._pj, shx=self._shx, shy=self._shy, ivs=self._ivs)
            if status == 1:
                self._grow(int(npairs))
                continue
            if status != 0:
                self._raise(int(status), int(bad))
            self._ctr[4] = npairs
            return

    # ---- kernels -----------------------------------------------------------------
    def _kernel_args(self):
        p = self.params
        L_x, L_y = self._box
        return (L_x, L_y, p.w, p.sigma_obs_eff, p.K, p.alpha, p.eps, p.f_ext)

    def _raise(self, status: int, bad: int) -> None:
        cause, text = _STATUS.get(status, ("unknown", f"kernel status {status}"))
        particle = bad - 1 if bad > 0 else None
        where = f" (particle {particle})" if particle is not None else ""
        raise SimulationError(f"step {self.step}: {text}{where}", self.step, particle, cause)

    def _grow(self, needed: int) -> None:
        cap = int(needed * 1.25) + 64
        self._pi = np.zeros(cap, dtype=np.int32)
        self._pj = np.zeros(cap, dtype=np.int32)
        self._shx = np.zeros(cap)
        self._shy = np.zeros(cap)
        self._ivs = np.zeros(cap)

    def _ensure_list(self) -> None:
        """Run zero steps: builds the list if needed (growing it until it fits)."""
        self._call(0, 0)

    def _call(self, nsteps: int, sample_every: int, nsmp: int = 1):
        p = self.params
        L_x, L_y, w, sigma_obs, K, alpha, eps, f_ext = self._kernel_args()
        rows, left = [], int(nsteps)
        while True:
            samples, nsampled, done, npairs, status, bad = _K.run_steps(
                x=self._x, img=self._img, xref=self._xref, xs=self._xs, d=self._d,
                lx=L_x, ly=L_y, w=w, sigma_obs=sigma_obs, kw=K, alpha=alpha, eps=eps,
                f_ext=f_ext, zeta=p.zeta, dt=p.dt, skin=self.skin, mode=p.mode,
                walls=self._walls, obstacle=self._obstacle, pery=self._pery,
                pairy=self._pairy, split=self._split, method=METHODS[self.method], mon=self._mon, est=self._est, pi=self._pi,
                pj=self._pj, shx=self._shx, shy=self._shy, ivs=self._ivs, ctr=self._ctr,
                nsteps=left,
                sample_every=sample_every, nsmp=nsmp, f=self._f)
            if nsampled:
                rows.append(samples[:, :nsampled].copy())
            left -= int(done)
            if status == 1:
                self._grow(int(npairs))
                continue
            if status != 0:
                self._raise(int(status), int(bad))
            return rows

    def _measure(self) -> np.ndarray:
        """Forces and measurements of the current state (one kernel call)."""
        L_x, L_y, w, sigma_obs, K, alpha, eps, f_ext = self._kernel_args()
        self._ensure_list()
        f, meas, status, bad = _F.measure_state(
            x=self._x, npairs=self.n_pairs, pi=self._pi, pj=self._pj, shx=self._shx,
            shy=self._shy, ivs=self._ivs, lx=L_x, ly=L_y, w=w, sigma_obs=sigma_obs, kw=K,
            alpha=alpha, eps=eps, f_ext=f_ext, mode=self.params.mode, walls=self._walls,
            obstacle=self._obstacle, pery=self._pery, split=self._split,
            dtz=self.params.dt / self.params.zeta)
        if status != 0:
            self._raise(int(status), int(bad))
        return f, meas

    def forces(self) -> np.ndarray:
        """(N, 2) total force on each particle: pairs + walls + obstacle + (f_ext, 0).
        With boundary_substep (seed-code scene): the effective force of the next step,
        zeta (r(t + dt) - r(t)) / dt, walls and obstacle applied as the sub-step."""
        return np.array(self._measure()[0], order="C")

    def energy(self) -> float:
        """Total potential energy (pairs + walls + obstacle; not per particle)."""
        m = self._measure()[1]
        return float(m[0] + m[1] + m[2])

    def energy_parts(self) -> dict[str, float]:
        """{'pair', 'wall', 'obstacle'} parts of the potential energy."""
        m = self._measure()[1]
        return {"pair": float(m[0]), "wall": float(m[1]), "obstacle": float(m[2])}

    def drag(self) -> np.ndarray:
        """(2,) total force the particles exert on the obstacle (with boundary_substep:
        minus the constraint force the next step's obstacle sub-step applies)."""
        return self._measure()[1][3:5].copy()

    def virial(self) -> np.ndarray:
        """(2, 2) pair virial W_ab = sum_{i<j} r_ij,a f_ij,b (stress tensor -W/A)."""
        m = self._measure()[1]
        return np.array([[m[8], m[9]], [m[9], m[10]]])

    def stress(self) -> np.ndarray:
        """(2, 2) pair (virial) stress -W / A over the accessible area A."""
        return -self.virial() / self.accessible_area

    def run(self, nsteps: int, sample_every: int = 0) -> Samples | None:
        """Advance nsteps Euler steps of dt inside the kernels (one call).

        With sample_every = k > 0, measures every state whose global step is a
        multiple of k (the current one included if not yet sampled) and returns them
        as Samples; the trajectory is the same bits with or without sampling.
        """
        nsteps = _count("nsteps", nsteps, 0)
        k = _count("sample_every", sample_every, 0)
        if k == 0:
            self._call(nsteps, 0)
            return None
        s0 = self.step
        first = s0 if (s0 % k == 0 and self._ctr[1] != s0) else (s0 // k + 1) * k
        nsmp = max(1, (s0 + nsteps - first) // k + 1) if first <= s0 + nsteps else 1
        rows = self._call(nsteps, k, nsmp)
        data = np.concatenate(rows, axis=1) if rows else np.zeros((len(SAMPLE_COLUMNS), 0))
        cols = dict(zip(SAMPLE_COLUMNS, data))
        step = cols["step"].astype(np.int64)
        scale = 1.0 / (self.N * self.params.zeta)
        return Samples(t=step * self.params.dt, step=step, max_disp=cols["max_disp"],
                       e_pair=cols["e_pair"], e_wall=cols["e_wall"], e_obs=cols["e_obs"],
                       drag_x=cols["drag_x"], drag_y=cols["drag_y"],
                       v_x=cols["sum_fx"] * scale, v_y=cols["sum_fy"] * scale,
                       f_max=cols["f_max"], W_xx=cols["W_xx"], W_xy=cols["W_xy"],
                       W_yy=cols["W_yy"], contacts=cols["contacts"].astype(np.int64))

    def __repr__(self) -> str:
        return (f"Simulation(N={self.N}, phi={self.params.phi}, delta={self.params.delta}, "
                f"f_ext={self.params.f_ext}, t={self.time:g})")


def _count(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} = {value!r} is invalid: allowed range integer >= {minimum}")
    if value < minimum:
        raise ValueError(f"{name} = {value!r} is invalid: allowed range integer >= {minimum}")
    return int(value)

