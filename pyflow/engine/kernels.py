"""The kernel interface, defined once on the Python side.

fortran/layout.f90 defines the same constants once on the Fortran side, as module
parameters that f2py exposes as attributes of _kernels.pyflow_layout.  When this module
is imported it compares the two, name by name (python_constants against
kernel_constants), and refuses to load on any difference: a measurement added, moved
or renamed on one side only is an ImportError here, never shifted numbers.

- Status: the kernels' status codes, the message beside each code.
- MEAS (the measurements of one state), SAMPLE (one sample record: step, max_disp,
  then MEAS), CTR, EST, MON (the packed arrays the caller keeps between kernel calls),
  MODEL and SWITCHES (the model's real parameters and its switches, prm and sw, as
  the entry points take them): Layout tables; Packed gives named access to one such
  array.
- STATE and check_state (checkpoint.py): the arrays of a checkpoint
  (Simulation.get_state), their shapes and dtypes, validated before anything reaches
  the kernels.
- Samples (samples.py): the sample records as named arrays.

Sizes (n, maxpairs, npmax) and scratch arrays are hidden from the Python signatures by
!f2py lines beside the Fortran declarations; f2py then checks every array's shape.
"""
from __future__ import annotations

from enum import IntEnum

import numpy as np

from .. import _kernels

__all__ = ["Status", "SimulationError", "status_error", "Layout", "Packed", "PairList",
           "MEAS", "SAMPLE", "SAMPLE_COLUMNS", "CTR", "CONTACT_HASH_MOD", "EST", "MON",
           "MODEL", "SWITCHES", "WRAP_LOG2",
           "STATE", "Samples", "check_layout", "python_constants", "kernel_constants",
           "check_state", "check_positions", "cells", "forces", "friction", "integrate"]

cells = _kernels.pyflow_cells            # wrap_x, build_list
forces = _kernels.pyflow_forces          # sample_state
integrate = _kernels.pyflow_integrate    # run_steps
friction = _kernels.pyflow_friction      # friction_velocities, extrapolate; sweep_order_ranks,
#                                          rows_of_contacts (tests)

#: coordinates 2^WRAP_LOG2 box lengths or more from the box are refused (Status.RANGE):
#: their period count would overflow the kernels' default integers
WRAP_LOG2 = 30


class Status(IntEnum):
    """Status codes of the kernels (st_* of fortran/layout.f90) with their messages.

    The member name in lower case is SimulationError.cause.
    """

    def __new__(cls, code: int, message: str):
        member = int.__new__(cls, code)
        member._value_ = code
        member.message = message
        return member

    OK = 0, "no error"
    CAPACITY = 1, "internal: the neighbour list is full (it is grown and the call repeated)"
    NONFINITE = 2, "a position became NaN or infinite (the step is unstable: lower dt)"
    BOX = 3, "the box is too short in x for the neighbour cutoff"
    COINCIDENT = 4, "two particles sit at the same point (force direction undefined)"
    OBSTACLE_CENTRE = 5, ("a particle sits at the obstacle centre (force direction "
                          "undefined)")
    SAMPLES = 6, "internal: sample buffer too small"
    WALL = 8, ("a particle is beyond a wall's outer face by more than wall_tol (the wall "
               "could not hold it: K too small for the drive, or an unstable dt)")
    OBSTACLE = 9, ("a particle is deeper than obstacle_tol inside the obstacle (K too "
                   "small for f_ext, or an unstable dt)")
    ENERGY_JUMP = 10, ("the potential energy rose by more than energy_jump per particle "
                       "between two samples (an instability)")
    METHOD = 11, "boundary_substep needs method = 'euler'"
    LAYOUT = 12, "internal: a packed array has the wrong size for the kernels"
    RANGE = 13, (f"a position is 2^{WRAP_LOG2} or more box lengths from the box (its "
                 "period count would overflow)")
    CG = 14, ("the friction solve (conjugate gradients for (zeta I + b L) v = F) did not "
              "reach cg_tol within cg_maxiter iterations: raise cg_maxiter or cg_tol, or "
              "lower b / zeta")
    FRICTION_SUBSTEP = 15, ("friction (b > 0) with boundary_substep = True: the seed "
                            "code's sub-step scheme has no friction solve (allowed there: "
                            "b = 0)")

    @property
    def cause(self) -> str:
        return self.name.lower()


class SimulationError(RuntimeError):
    """The dynamics cannot go on (non-finite state, coincident particles, ...).

    Attributes: step (the step at which it was detected), particle (0-based index
    or None), cause (short code: the kernels' Status name in lower case).
    """

    def __init__(self, message: str, step: int, particle: int | None, cause: str):
        super().__init__(message)
        self.step, self.particle, self.cause = step, particle, cause


def status_error(status: int, bad: int, step: int) -> SimulationError:
    """The SimulationError for a kernel status (bad: the kernels' 1-based particle,
    0 for none) detected at step."""
    try:
        st = Status(status)
        cause, text = st.cause, st.message
    except ValueError:
        cause, text = "unknown", f"kernel status {status}"
    particle = bad - 1 if bad > 0 else None
    where = f" (particle {particle})" if particle is not None else ""
    return SimulationError(f"step {step}: {text}{where}", step, particle, cause)


class Layout:
    """The named slots of one packed kernel array, in the kernels' order (0-based
    here; the Fortran slot is index + 1).

    fortran: (prefix, size) of its parameters in fortran/layout.f90, slot k being the
    parameter prefix + k.lower() and the slot count the parameter size; None where
    the Fortran side names the slots otherwise (SAMPLE).
    """

    def __init__(self, name: str, names, dtype=np.float64,
                 fortran: tuple[str, str] | None = None):
        self.name, self.names, self.dtype = name, tuple(names), np.dtype(dtype)
        self.fortran = fortran
        self.index = {k: i for i, k in enumerate(self.names)}
        if len({k.lower() for k in self.names}) != len(self.names):   # Fortran ignores case
            raise ValueError(f"layout {name}: repeated slot names {self.names}")

    @property
    def size(self) -> int:
        return len(self.names)

    def new(self, **values) -> "Packed":
        return Packed(self, **values)

    def __repr__(self) -> str:
        return f"Layout({self.name!r}, {self.names})"


class Packed:
    """One packed array the kernels read (prm, sw, mon) or update in place (ctr, est),
    its slots by name: `ctr.step` reads slot 'step', `ctr.step = 3` writes it, and
    `ctr.array` is what the kernels get."""

    __slots__ = ("layout", "array")

    def __init__(self, layout: Layout, **values):
        object.__setattr__(self, "layout", layout)
        object.__setattr__(self, "array", np.zeros(layout.size, layout.dtype))
        for k, v in values.items():
            setattr(self, k, v)

    def _slot(self, name: str) -> int:
        try:
            return self.layout.index[name]
        except KeyError:
            raise AttributeError(f"{self.layout.name} has no slot {name!r}; its slots are "
                                 f"{list(self.layout.names)}") from None

    def __getattr__(self, name: str):
        return self.array[self._slot(name)].item()

    def __setattr__(self, name: str, value) -> None:
        self.array[self._slot(name)] = value

    def __repr__(self) -> str:
        items = ", ".join(f"{k}={v!r}" for k, v in zip(self.layout.names, self.array.tolist()))
        return f"{self.layout.name}({items})"


class PairList:
    """The Verlet half list the kernels fill (pairs pi, pj; x and y offsets; 1/s_ij),
    grown when the kernels ask for it (Status.CAPACITY), never truncated."""

    def __init__(self, needed: int):
        self.grow(needed)

    def grow(self, needed: int) -> None:
        cap = int(needed * 1.25) + 64
        self.pi = np.zeros(cap, dtype=np.int32)
        self.pj = np.zeros(cap, dtype=np.int32)
        self.shx, self.shy, self.ivs = np.zeros(cap), np.zeros(cap), np.zeros(cap)

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        """The list's arguments to build_list, run_steps and sample_state."""
        return dict(pi=self.pi, pj=self.pj, shx=self.shx, shy=self.shy, ivs=self.ivs)

    def __len__(self) -> int:
        return len(self.pi)


#: the measurements of one state (meas of fortran/forces.f90): potential energy parts,
#: force on the obstacle, sum of the forces, largest |f_i|, pair virial, contacts
MEAS = Layout("meas", ("e_pair", "e_wall", "e_obs", "drag_x", "drag_y", "sum_fx", "sum_fy",
                       "f_max", "W_xx", "W_xy", "W_yy", "contacts"),
              fortran=("m_", "nmeas"))
#: one sample record (a column of run_steps' samples): the step, the largest
#: displacement since the previous sample, the measurements, then the friction solve's
#: iterations per step since the previous sample (0 without friction)
SAMPLE = Layout("sample", ("step", "max_disp") + MEAS.names + ("cg_iters",))
SAMPLE_COLUMNS = SAMPLE.names
#: counters: step, step of the last sample (-1: none), list build needed (0/1),
#: builds so far, pairs in the current list, friction-solve iterations so far and that
#: count at the last sample, friction velocity levels held in the state's v (0 to 3),
#: the fingerprint of the last friction step's contacts (pyflow_friction
#: contact_set_hash, 0 <= h < CONTACT_HASH_MOD; -1: none) and whether they differed
#: from the step before's (0/1): the kernel shifts its history at such a change
CTR = Layout("ctr", ("step", "sampled", "rebuild", "builds", "pairs", "cg", "cg_mark",
                    "vhist", "contact_hash", "contact_jump"), np.int64,
             fortran=("c_", "nctr"))
#: the fingerprint's modulus (fortran/layout.f90 hash_mod: 2^31 - 1)
CONTACT_HASH_MOD = 2**31 - 1
#: estimates: energy of the previous sample (NaN: none), the skin in force after a Heun
#: predictor outran a fresh list (0: the nominal skin), an enlarged build pending (0/1)
EST = Layout("est", ("energy", "skin", "pending"), fortran=("e_", "nest"))
#: the run-time monitor tolerances (0 switches one off)
MON = Layout("mon", ("wall_tol", "obstacle_tol", "energy_jump"), fortran=("o_", "nmon"))
#: the model's real parameters (prm): the box L_x, L_y, the walls' width w, the
#: obstacle's diameter (its force's, Params.sigma_obs_eff), the stiffness K of walls and
#: obstacle, the pair law's alpha and eps, f_ext, zeta, dt, the list's nominal skin, the
#: friction b and its solve's cg_tol
MODEL = Layout("prm", ("lx", "ly", "w", "sigma_obs", "kw", "alpha", "eps", "f_ext", "zeta",
                       "dt", "skin", "b", "cg_tol"), fortran=("p_", "nprm"))
#: the switches (sw): the pair law (mode: Params.mode), walls and obstacle (0: that term
#: left out), periodic in y, pairs through the y boundary (pairy) and the boundary
#: sub-step (split, the seed-code scene), the method (1 Euler, 2 Heun) and the friction
#: solve's iteration bound (cg_maxit)
SWITCHES = Layout("sw", ("mode", "walls", "obstacle", "pery", "pairy", "split", "method",
                         "cg_maxit"), np.int32, fortran=("w_", "nsw"))


#: the layouts whose slots fortran/layout.f90 names one by one (Layout.fortran)
_NAMED = (MEAS, CTR, EST, MON, MODEL, SWITCHES)
#: SAMPLE's rows as fortran/layout.f90 names them: the first of the MEAS block only
_SAMPLE_ROWS = {"s_step": "step", "s_max_disp": "max_disp", "s_meas": MEAS.names[0],
                "s_cg_iters": "cg_iters"}


def python_constants() -> dict[str, tuple[int, str]]:
    """Every constant of fortran/layout.f90 by its Fortran name, as the Python tables
    define it, with where: {'m_e_pair': (1, 'meas.e_pair'), 'st_cg': (14, 'Status.CG'),
    ...}."""
    out = {f"st_{s.cause}": (int(s), f"Status.{s.name}") for s in Status}
    for lay in _NAMED:
        prefix, size = lay.fortran
        out.update({prefix + k.lower(): (i + 1, f"{lay.name}.{k}")
                    for k, i in lay.index.items()})
        out[size] = (lay.size, f"{lay.name} size")
    out.update({k: (SAMPLE.index[v] + 1, f"sample.{v}") for k, v in _SAMPLE_ROWS.items()})
    out.update(nsq=(SAMPLE.size, "sample size"), wrap_log2=(WRAP_LOG2, "WRAP_LOG2"),
               hash_mod=(CONTACT_HASH_MOD, "CONTACT_HASH_MOD"))
    return out


def kernel_constants() -> dict[str, int]:
    """The compiled constants: every parameter of fortran/layout.f90, as f2py exposes
    it on _kernels.pyflow_layout ({'m_e_pair': 1, ...})."""
    lay = _kernels.pyflow_layout
    return {k: int(getattr(lay, k)) for k in dir(lay)
            if not k.startswith("_") and isinstance(getattr(lay, k), np.ndarray)}


def check_layout(compiled: dict[str, int] | None = None) -> None:
    """Raise ImportError naming every constant on which Python and the compiled kernels
    (or the given {Fortran name: value}) differ, one present on one side only
    included."""
    kern = kernel_constants() if compiled is None else compiled
    mine = python_constants()
    bad = []
    for k in sorted(set(kern) | set(mine)):
        value, where = mine.get(k, ("absent", "no Python table"))
        if kern.get(k, "absent") != value:
            bad.append(f"{k} ({where}): Python {value}, kernels {kern.get(k, 'absent')}")
    if bad:
        raise ImportError("pyflow's kernel interface differs from the compiled kernels "
                          "(pyflow/engine/kernels.py against fortran/layout.f90): "
                          + "; ".join(bad) + ". Rebuild the kernels, or fix the table.")


check_layout()


# the checkpoint's arrays and the sample records, defined beside the tables they
# read (checkpoint.py, samples.py), and part of this interface
from .checkpoint import STATE, check_positions, check_state  # noqa: E402
from .samples import Samples  # noqa: E402
