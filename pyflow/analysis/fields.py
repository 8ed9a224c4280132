"""Coarse-grained fields of the flow around the obstacle, as the foam experiments
measure them (Dollet and Graner, J. Fluid Mech. 585, 2007), in the obstacle's frame.

    fields = cell_fields(records, spacing=1.0)   # records: one cell's TaskRecords

On a grid of boxes over the channel (x periodic), each run's steady snapshots
(the energy's steady window, pyflow.analysis.steady) give, per box:

- density n/A and area fraction sum(pi d^2/4)/A of the centres in the box, with A the
  box's open area (the part of it open to centres: outside the walls' layers y < w,
  y > L_y - w and the obstacle's disk): boxes cut by a boundary are divided by what
  is open in them, not diluted; boxes less than `min_open` open are NaN;
- velocity: the displacements between consecutive snapshots (unwrapped with the
  stored image counts) over their time, at the displacement's midpoint, averaged over
  the disks;
- texture M = <l (x) l> over the contact links (r < s_ij) whose midpoint lies in the
  box, and the statistical elastic strain U = (log M - log M0)/2 of Graner, Dollet,
  Raufaste and Marmottant (Eur. Phys. J. E 25, 2008) with the isotropic reference
  M0 = sqrt(det M) I: the deviatoric strain, traceless (a run's U is that of its
  mean M; NaN where the box has fewer than min_links links a snapshot);
- t1_rate: topological rearrangements per area and time, from the links that break
  or form between consecutive snapshots by the rule of pyflow.analysis.neighbors
  (r_min, dr; each link counted at its midpoint where it existed); a T1 breaks one
  link and forms one, so the rate is (broken + formed) / 2 / (A dt);
- d2min_rate: the D2min of pyflow.analysis.d2min of each disk between consecutive
  snapshots (at its position at the first), summed, per area and time;
- stress: the contacts' virial over the box, sigma = -(1/A) sum r_ij (x) f_ij (the
  engine's sign: Simulation.stress; compression negative), pressure P = -tr(sigma)/2
  and the deviatoric stress sigma + P I;
  stress_friction the same of the friction forces -b (v_i - v_j) of the contacts when
  b > 0 (velocities solved at the snapshot as the run solves them).  Each contact
  counts in the box of its midpoint; the walls' and the obstacle's forces are not in it.

Each field is averaged over runs (flowing ones: pyflow.analysis.ensemble.FLOWING) with
equal weight, and <name>_err is the standard error over the runs that have data in
the box (NaN with fewer than two).  docs/analysis.md defines each one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..engine.observables import pair_force
from ._geometry import as_positions, min_image, pairs_within, separations
from .grid import Grid, open_area
from .d2min import d2min_of_pairs
from .neighbors import broken_links, link_cutoffs

__all__ = ["Grid", "Fields", "RunSums", "open_area", "run_sums", "combine", "cell_fields",
           "FIELD_NAMES", "strain_of_texture"]

#: the fields of a Fields record (each also as <name>_err)
FIELD_NAMES = ("density", "area_fraction", "velocity", "texture", "strain", "t1_rate",
               "d2min_rate", "stress", "pressure", "deviatoric", "stress_friction",
               "pressure_friction", "deviatoric_friction")


def strain_of_texture(M: np.ndarray) -> np.ndarray:
    """U = (log M - log(sqrt(det M)) I) / 2 of symmetric positive (..., 2, 2) textures
    (NaN where M is not positive definite).

    >>> import numpy as np
    >>> U = strain_of_texture(np.diag([1.21, 1 / 1.21]))    # a stretch by 1.1 along x
    >>> np.allclose(U, np.diag([np.log(1.1), -np.log(1.1)]))
    True
    >>> np.allclose(strain_of_texture(3.0 * np.eye(2)), 0)   # isotropic: no strain
    True
    """
    M = np.asarray(M, dtype=np.float64)
    out = np.full(M.shape, np.nan)
    ok = np.all(np.isfinite(M), axis=(-2, -1))
    if np.any(ok):
        lam, vec = np.linalg.eigh(M[ok])
        good = np.all(lam > 0, axis=-1)
        loglam = np.log(np.where(lam > 0, lam, 1.0))
        loglam -= loglam.mean(axis=-1, keepdims=True)               # minus log sqrt(det)
        U = 0.5 * np.einsum("kab,kb,kcb->kac", vec, loglam, vec)
        U[~good] = np.nan
        out[ok] = U
    return out


@dataclass
class RunSums:
    """One run's sums per box (flat index): what cell_fields averages."""

    nb: int
    snapshots: int = 0
    pair_time: float = 0.0
    count: np.ndarray = field(default=None)
    area: np.ndarray = field(default=None)
    links: np.ndarray = field(default=None)
    ll: np.ndarray = field(default=None)
    virial: np.ndarray = field(default=None)
    virial_friction: np.ndarray = field(default=None)
    moved: np.ndarray = field(default=None)
    displacement: np.ndarray = field(default=None)
    changes: np.ndarray = field(default=None)
    d2min: np.ndarray = field(default=None)

    def __post_init__(self):
        for k, shape in (("count", ()), ("area", ()), ("links", ()), ("ll", (2, 2)),
                         ("virial", (2, 2)), ("virial_friction", (2, 2)), ("moved", ()),
                         ("displacement", (2,)), ("changes", ()), ("d2min", ())):
            if getattr(self, k) is None:
                setattr(self, k, np.zeros((self.nb,) + shape))


def _bin(idx, nb, w):
    """Sums of w (k,) or (k, ...) per box index."""
    w = np.asarray(w, dtype=np.float64)
    flat = w.reshape(len(w), -1)
    out = np.stack([np.bincount(idx, weights=flat[:, c], minlength=nb)
                    for c in range(flat.shape[1])], axis=1)
    return out.reshape((nb,) + w.shape[1:])


class _Frame:
    """One snapshot's pairs within r_big (i < j), their separations r_j - r_i."""

    def __init__(self, pos, box, r_big, periodic_y):
        self.pos = pos
        self.pairs = pairs_within(pos, box, r_big, periodic_y)
        self.d = separations(pos, self.pairs, box, periodic_y)
        self.r2 = np.sum(self.d * self.d, axis=1)

    def within(self, r):
        return self.pairs[self.r2 < r * r]

    def midpoints(self, sel):
        return self.pos[self.pairs[sel, 0]] + 0.5 * self.d[sel]


def run_sums(snaps, keep, diameters, geo, params, grid: Grid, r_cut: float, r_min: float,
             dr: float = 0.2, velocities=None) -> RunSums:
    """The sums of one run over its snapshots `keep` (indices into snaps, consecutive
    pairs of them for the pair fields).  velocities(positions) -> (N, 2): the disks'
    velocities at a snapshot (for the friction's stress; None: no friction)."""
    box, pery = geo.box, geo.periodic_y
    nb = grid.size
    d = np.asarray(diameters, dtype=np.float64)
    lo, hi = link_cutoffs(r_min, dr)
    r_big = max(r_cut, lo, float(d.max()))
    out = RunSums(nb)
    prev = None
    for k in keep:
        pos = as_positions(snaps.positions[k], "positions")
        fr = _Frame(pos, box, r_big, pery)
        _add_snapshot(out, fr, pos, d, params, grid, velocities, box, pery)
        if prev is not None and k == prev[0] + 1:
            _add_pair(out, prev[1], fr, snaps, prev[0], k, grid, box, pery, r_cut, lo, hi)
        prev = (k, fr)
    return out


def _add_snapshot(out, fr, pos, d, params, grid, velocities, box, pery):
    nb = grid.size
    idx = grid.index(pos)
    out.snapshots += 1
    out.count += np.bincount(idx, minlength=nb)
    out.area += np.bincount(idx, weights=np.pi * d * d / 4, minlength=nb)
    i, j = fr.pairs[:, 0], fr.pairs[:, 1]
    s = 0.5 * (d[i] + d[j])
    c = fr.r2 < s * s                                         # contacts
    if not np.any(c):
        return
    l, r = fr.d[c], np.sqrt(fr.r2[c])
    mid = grid.index(fr.midpoints(c))
    out.links += np.bincount(mid, minlength=nb)
    ll = l[:, :, None] * l[:, None, :]
    out.ll += _bin(mid, nb, ll)
    # f on i from j along r_ij = -l (repulsion), so r_ij (x) f_ij = mag/r l (x) l
    out.virial += _bin(mid, nb, (pair_force(r, s[c], params) / r)[:, None, None] * ll)
    if velocities is not None and params.b > 0:
        v = velocities(pos)
        dv = v[i[c]] - v[j[c]]                                # friction on i: -b dv
        out.virial_friction += _bin(mid, nb, -params.b * (-l)[:, :, None] * dv[:, None, :])


def _add_pair(out, f0, f1, snaps, k0, k1, grid, box, pery, r_cut, lo, hi):
    nb = grid.size
    L_x, L_y = box
    dt = float(snaps.t[k1] - snaps.t[k0])
    u = f1.pos - f0.pos
    u[:, 0] += (snaps.image[k1] - snaps.image[k0]) * L_x
    if pery:
        u[:, 1] += (snaps.image_y[k1] - snaps.image_y[k0]) * L_y
    out.pair_time += dt
    mid = grid.index(f0.pos + 0.5 * u)
    out.moved += np.bincount(mid, minlength=nb)
    out.displacement += _bin(mid, nb, u / dt)
    # links that break (within lo at k0, beyond hi at k1) and form (the reverse)
    broken = broken_links(f0.within(lo), f1.pos, box, hi, pery)
    formed = broken_links(f1.within(lo), f0.pos, box, hi, pery)
    for pr, pos in ((broken, f0.pos), (formed, f1.pos)):
        if len(pr):
            sep = min_image(pos[pr[:, 1]] - pos[pr[:, 0]], box, pery)
            out.changes += np.bincount(grid.index(pos[pr[:, 0]] + 0.5 * sep), minlength=nb)
    sel = f0.r2 < r_cut * r_cut
    D = d2min_of_pairs(len(f0.pos), f0.pairs[sel], f0.d[sel], u)
    ok = np.isfinite(D)
    out.d2min += np.bincount(grid.index(f0.pos[ok]), weights=D[ok], minlength=nb)


@dataclass(frozen=True)
class Fields:
    """Fields on a grid (see the module docstring): box centres x (nx,), y (ny,);
    arrays (ny, nx), (ny, nx, 2) or (ny, nx, 2, 2), each with <name>_err; runs: the
    runs averaged, snapshots: their steady snapshots in all; open_fraction: each box's
    open area over its area; area: the open area (ny, nx); per_run: {name: (runs, ny,
    nx, ...)}, each run's own field (for quantities derived run by run)."""

    x: np.ndarray
    y: np.ndarray
    spacing: tuple
    open_fraction: np.ndarray
    runs: int
    snapshots: int
    values: dict
    errors: dict
    area: np.ndarray = None
    per_run: dict = None

    def __getattr__(self, name):
        vals, errs = self.__dict__.get("values", {}), self.__dict__.get("errors", {})
        if name in vals:
            return vals[name]
        if name.endswith("_err") and name[:-4] in errs:
            return errs[name[:-4]]
        raise AttributeError(name)


def _per_run(s: RunSums, area: np.ndarray, min_links: float = 1.0) -> dict:
    """The fields of one run, flat (nb, ...), NaN where it has no data (the texture
    and strain where the box has fewer than min_links contact links a snapshot)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(area > 0, area, np.nan)
        snap = s.snapshots if s.snapshots else np.nan
        tpair = s.pair_time if s.pair_time > 0 else np.nan
        enough = (s.links > 0) & (s.links >= min_links * snap)
        tex = s.ll / np.where(enough, s.links, np.nan)[:, None, None]
        sig = -s.virial / (a * snap)[:, None, None]
        sig_f = -s.virial_friction / (a * snap)[:, None, None]
        return {
            "density": s.count / (a * snap),
            "area_fraction": s.area / (a * snap),
            "velocity": s.displacement / np.where(s.moved > 0, s.moved, np.nan)[:, None],
            "texture": tex,
            "strain": strain_of_texture(tex),
            "t1_rate": 0.5 * s.changes / (a * tpair),
            "d2min_rate": s.d2min / (a * tpair),
            "stress": sig,
            "pressure": -0.5 * (sig[:, 0, 0] + sig[:, 1, 1]),
            "deviatoric": _deviatoric(sig),
            "stress_friction": sig_f,
            "pressure_friction": -0.5 * (sig_f[:, 0, 0] + sig_f[:, 1, 1]),
            "deviatoric_friction": _deviatoric(sig_f),
        }


def _deviatoric(sig):
    """sigma - (tr sigma / 2) I of (..., 2, 2) tensors."""
    tr = 0.5 * (sig[..., 0, 0] + sig[..., 1, 1])
    out = sig.copy()
    out[..., 0, 0] -= tr
    out[..., 1, 1] -= tr
    return out


def combine(sums: list, grid: Grid, geo, min_open: float = 0.25,
            min_links: float = 1.0) -> Fields:
    """Fields from the runs' sums: the mean over runs with equal weight and its
    standard error; boxes less than min_open open are NaN, and the texture and
    strain where a run has fewer than min_links contact links a snapshot in the box
    (a box of an emptied wake: a texture of one or two links is degenerate)."""
    if not (0.0 <= min_open <= 1.0):
        raise ValueError(f"min_open = {min_open!r}: allowed range 0 <= min_open <= 1")
    if not (isinstance(min_links, (int, float)) and 0.0 <= min_links < math.inf):
        raise ValueError(f"min_links = {min_links!r}: allowed range min_links >= 0")
    area = open_area(grid, geo)
    frac = area / (grid.dx * grid.dy)
    flat_area = np.where(frac.ravel() >= max(min_open, 1e-12), area.ravel(), 0.0)
    runs = [_per_run(s, flat_area, min_links) for s in sums]
    values, errors, per_run = {}, {}, {}
    shape = (grid.ny, grid.nx)
    for name in FIELD_NAMES:
        stack = np.stack([r[name] for r in runs]) if runs else np.full((1, grid.size), np.nan)
        per_run[name] = stack.reshape((len(stack),) + shape + stack.shape[2:])
        n = np.sum(np.isfinite(stack), axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.nansum(stack, axis=0) / np.where(n > 0, n, np.nan)
            dev = np.where(np.isfinite(stack), stack - mean, 0.0)
            var = np.sum(dev * dev, axis=0) / np.where(n > 1, n - 1, np.nan)
            err = np.sqrt(var / np.where(n > 1, n, np.nan))
        values[name] = mean.reshape(shape + mean.shape[1:])
        errors[name] = err.reshape(shape + err.shape[1:])
    return Fields(grid.x, grid.y, (grid.dx, grid.dy), frac, len(sums),
                  sum(s.snapshots for s in sums), values, errors,
                  np.where(frac >= max(min_open, 1e-12), area, 0.0), per_run)


def _velocity_solver(params, diameters):
    """velocities(positions) at a snapshot, solved by the engine as the run solves
    them (friction b > 0: from rest, to cg_tol), or None without friction."""
    if params.b <= 0:
        return None
    from ..engine.simulation import Simulation
    sim = {}

    def velocities(pos):
        # one Simulation per run (its diameters and box); each snapshot sets positions
        # (which also clears the solve's history: every solve starts from rest)
        if "s" not in sim:
            sim["s"] = Simulation.at(params, pos, diameters, stability="off")
        else:
            sim["s"].positions = pos
        return sim["s"].velocities()
    return velocities


def cell_fields(records, spacing: float = 1.0, r_cut: float | None = None,
                dr: float = 0.2, min_open: float = 0.25, statuses=None,
                min_links: float = 1.0) -> Fields:
    """The fields of one cell's runs (TaskRecords of one parameter set, from
    pyflow.store.open): each flowing run's steady snapshots; r_cut (D2min's
    neighbourhood) and r_min (the neighbour-change distance) default to the first
    minimum of g(r) of the first run's first steady snapshot, as the figures take it."""
    from .ensemble import FLOWING, steady_snapshots
    from .rdf import neighbour_distance
    recs = list(records)
    if not recs:
        raise ValueError("cell_fields: no records")
    p0 = recs[0].params
    for r in recs[1:]:
        if r.params != p0.replace(f_ext=r.params.f_ext) or r.params.f_ext != p0.f_ext:
            raise ValueError(f"cell_fields: records of one cell only; {r.task_id} has "
                             f"other parameters than {recs[0].task_id}")
    statuses = tuple(statuses) if statuses is not None else FLOWING
    geo = recs[0].geometry
    grid = Grid.over(geo.box, spacing, geo.periodic_y)
    sums = []
    for rec in recs:
        if rec.status not in statuses:
            continue
        keep, snaps = steady_snapshots(rec)
        if len(keep) == 0:
            continue
        d = rec.final.diameters
        if r_cut is None:
            r_cut = float(neighbour_distance(snaps.positions[keep[0]], geo))
        sums.append(run_sums(snaps, keep, d, geo, rec.params, grid, r_cut, r_cut, dr,
                             _velocity_solver(rec.params, d)))
    if not sums:
        raise ValueError("cell_fields: no run of these records has steady snapshots "
                         f"with a status in {statuses}")
    return combine(sums, grid, geo, min_open, min_links)
