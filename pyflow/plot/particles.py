"""Figures of one task: displacement arrows, D2min, neighbour change, the non-affine
scatter (two snapshots) and the energy trace.  Each takes a store (pyflow.store
Ensemble), the Options and an optional matplotlib Axes; data come from the store's
reader and pyflow.analysis, the functions only draw."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import analysis
from ..analysis.ensemble import steady_snapshots
from ..analysis.rdf import neighbour_distance
from .draw import L_UNIT, T_UNIT, channel, disks, new_axes
from .errors import PlotError

__all__ = ["fig_displacement", "fig_d2min", "fig_neighbor_change", "fig_nonaffine",
           "fig_energy", "pick_task", "snapshot_pair"]


#: the default task's preference: a run that moves shows displacements, D2min and
#: neighbour changes; an arrested one shows round-off
_PREFERENCE = ("flowing", "undecided", "arrested", "unstable", "failed")


def task_label(rec) -> str:
    """A task's id as figure titles show it, with its verdict unless it flowed."""
    if rec.status == "flowing":
        return rec.task_id
    if rec.status == "arrested":
        return f"{rec.task_id} (arrested at t = {rec.arrest_time:g})"
    return f"{rec.task_id} ({rec.status})"


def pick_task(ens, opt, need_snapshots: int = 0):
    """The record of --task, or the first flowing task with enough snapshots (then
    undecided, then any other: an arrested run's maps are round-off)."""
    hint = "(set [run] snapshot_times or snapshot_every)"
    if opt.task is not None:
        if opt.task not in ens:
            raise PlotError(f"task {opt.task!r} is not in {ens.path} (it has {len(ens)} "
                            f"tasks, e.g. {ens.task_ids[:3]})")
        rec = ens[opt.task]
        have = len(rec.snapshot_times)
        if have < need_snapshots:
            raise PlotError(f"task {opt.task} has {have} snapshots; this figure needs "
                            f"{need_snapshots} {hint}")
        return rec
    if not len(ens):
        raise PlotError(f"{ens.path} holds no finished task")
    best = None
    for rec in ens:
        if len(rec.snapshot_times) >= need_snapshots:
            rank = _PREFERENCE.index(rec.status) if rec.status in _PREFERENCE else 9
            if best is None or rank < best[0]:
                best = (rank, rec)
            if rank == 0:
                break
    if best is not None:
        return best[1]
    raise PlotError(f"no task in {ens.path} has {need_snapshots} snapshots, which this "
                    f"figure needs {hint}")


def _index_of(t, value, name, what) -> int:
    k = np.flatnonzero(np.isclose(t, value, rtol=0, atol=1e-9 * max(1.0, abs(value))))
    if k.size == 0:
        raise PlotError(f"task {name}: no snapshot at {what} = {value:g}; snapshots at "
                        f"{', '.join(f'{x:g}' for x in t[:6])}{' ...' if len(t) > 6 else ''}")
    return int(k[0])


def _default_start(rec, t, lag) -> int:
    """The first snapshot inside the energy's steady window whose partner exists."""
    keep, _ = steady_snapshots(rec)
    for k in keep:
        if lag is None and k + 1 < len(t):
            return int(k)
        if lag is not None and np.any(np.isclose(t, t[k] + lag, rtol=0, atol=1e-9)):
            return int(k)
    return 0


@dataclass
class Pair:
    """A task's snapshot pair (k0, k1) as the particle figures use it."""

    name: str
    geo: object
    d: np.ndarray
    r0: np.ndarray
    r1: np.ndarray
    i0: np.ndarray
    i1: np.ndarray
    iy0: np.ndarray
    iy1: np.ndarray
    t0: float
    t1: float

    @property
    def images(self) -> dict:
        """Image keywords of the analysis (y images in the bulk box only)."""
        kw = {"image0": self.i0, "image1": self.i1}
        if self.geo.periodic_y:
            kw.update(image0_y=self.iy0, image1_y=self.iy1)
        return kw


def snapshot_pair(ens, opt) -> Pair:
    rec = pick_task(ens, opt, 2)
    s = rec.snapshots
    t = s.t
    k0 = _default_start(rec, t, opt.lag) if opt.t0 is None else _index_of(t, opt.t0,
                                                                          rec.task_id, "--t0")
    if opt.lag is None:
        k1 = k0 + 1
    else:
        k = np.flatnonzero(np.isclose(t, t[k0] + opt.lag, rtol=0,
                                      atol=1e-9 * max(1.0, abs(t[k0] + opt.lag))))
        if k.size == 0:
            spacing = float(np.median(np.diff(t))) if len(t) > 1 else float("nan")
            start = (f"--t0 = {t[k0]:g}" if opt.t0 is not None else
                     f"the start t = {t[k0]:g} (the first snapshot in the steady window)")
            raise PlotError(f"--lag = {opt.lag:g}: task {rec.task_id} has no snapshot "
                            f"{opt.lag:g} after {start}; its snapshots are {spacing:g} "
                            f"apart ({t[0]:g} ... {t[-1]:g}): give a --lag that is a "
                            "multiple of that")
        k1 = int(k[0])
    if k1 >= len(t):
        raise PlotError(f"task {rec.task_id}: no snapshot after t = {t[k0]:g} (snapshots at "
                        f"{t[0]:g} ... {t[-1]:g})")
    return Pair(task_label(rec), rec.geometry, rec.final.diameters, s.positions[k0],
                s.positions[k1], s.image[k0], s.image[k1], s.image_y[k0], s.image_y[k1],
                float(t[k0]), float(t[k1]))


def _r_min(pair: Pair, opt) -> float:
    """--r-cut, or the first minimum of g(r) (walls and the obstacle's force disk
    excluded as the Geometry says)."""
    if opt.r_cut is not None:
        return opt.r_cut
    return neighbour_distance(pair.r0, pair.geo)


def _particle_axes(ens, opt, ax):
    pair = snapshot_pair(ens, opt)
    fig, ax = new_axes(ax)
    channel(ax, pair.geo)
    return pair, fig, ax


def fig_displacement(ens, opt, ax=None):
    """Displacement arrows over a lag (one task, two snapshots)."""
    pair, fig, ax = _particle_axes(ens, opt, ax)
    box = pair.geo.box
    u = analysis.displacements(pair.r0, pair.r1, pair.geo, **pair.images)
    disks(ax, pair.r0, pair.d, box, colors=["#dde6f0"] * len(pair.d))
    x = np.mod(pair.r0[:, 0], box[0])
    ax.quiver(x, pair.r0[:, 1], u[:, 0] * opt.scale, u[:, 1] * opt.scale, angles="xy",
              scale_units="xy", scale=1, width=0.0015, color="k")
    ax.set_title(opt.title or rf"$\Delta\mathbf{{r}}$, $\Delta t$ = {pair.t1 - pair.t0:g} "
                 f"$t_0$ (t = {pair.t0:g}; arrows x {opt.scale:g}), {pair.name}", fontsize=9)
    return fig


def fig_d2min(ens, opt, ax=None):
    """D2min colour map with a colour bar."""
    pair, fig, ax = _particle_axes(ens, opt, ax)
    rc = _r_min(pair, opt)
    D = analysis.d2min(pair.r0, pair.r1, pair.geo, rc, **pair.images)
    import matplotlib
    cmap = matplotlib.colormaps["magma"].with_extremes(bad="0.8")
    coll = disks(ax, pair.r0, pair.d, pair.geo.box, values=np.log10(np.maximum(D, 1e-12)),
                 cmap=cmap)
    cb = fig.colorbar(coll, ax=ax, fraction=0.03, pad=0.01)
    cb.set_label(r"$\log_{10} D^2_{\rm min}$ [$\bar\sigma^2$]")
    undefined = int(np.count_nonzero(~np.isfinite(D)))   # < 3 neighbours (analysis.d2min)
    note = f"; grey: {undefined} undefined (< 3 neighbours)" if undefined else ""
    ax.set_title(opt.title or rf"$D^2_{{\rm min}}$, $\Delta t$ = {pair.t1 - pair.t0:g} $t_0$, "
                 f"$r_{{\\rm cut}}$ = {rc:.3g}, {pair.name}{note}", fontsize=9)
    return fig


def fig_neighbor_change(ens, opt, ax=None):
    """Neighbour-change map: red changed, blue not."""
    pair, fig, ax = _particle_axes(ens, opt, ax)
    rm = _r_min(pair, opt)
    _, _, changed = analysis.neighbor_change(pair.r0, pair.r1, pair.geo, rm, opt.dr)
    disks(ax, pair.r0, pair.d, pair.geo.box, colors=np.where(changed, "#d62728", "#1f77b4"))
    ax.set_title(opt.title or f"neighbour change (red), $\\Delta t$ = {pair.t1 - pair.t0:g} "
                 f"$t_0$, $r_{{\\rm min}}$ = {rm:.3g}, $\\delta r$ = {opt.dr:g}, {pair.name}",
                 fontsize=9)
    return fig


def fig_nonaffine(ens, opt, ax=None):
    """Scatter of the non-affine displacements with the ellipse of M."""
    from matplotlib.patches import Ellipse
    pair = snapshot_pair(ens, opt)
    na = analysis.nonaffine(pair.r0, pair.r1, pair.geo, **pair.images)
    M = analysis.anisotropy_tensor(na)
    A = analysis.anisotropy(pair.r0, pair.r1, pair.geo, **pair.images)
    lam, vec = np.linalg.eigh(M)
    fig, ax = new_axes(ax, wide=False)
    ax.scatter(na[:, 0], na[:, 1], s=3, alpha=0.6)
    ang = math.degrees(math.atan2(vec[1, 1], vec[0, 1]))
    for k in (1, 2):   # 1 and 2 standard deviations along the principal axes
        ax.add_patch(Ellipse((0, 0), 2 * k * math.sqrt(lam[1]), 2 * k * math.sqrt(lam[0]),
                             angle=ang, fill=False, color="C3", lw=1.2))
    lim = 1.05 * float(np.max(np.abs(na))) or 1.0
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel(rf"$\Delta x^{{\rm NA}}$ {L_UNIT}")
    ax.set_ylabel(rf"$\Delta y^{{\rm NA}}$ {L_UNIT}")
    ax.set_title(opt.title or rf"$\Delta t$ = {pair.t1 - pair.t0:g} $t_0$, A = {A:.3f}, "
                 f"{pair.name}", fontsize=9)
    return fig


def fig_energy(ens, opt, ax=None):
    """Energy trace with the detected steady-state window and the arrest time."""
    rec = pick_task(ens, opt, 0)
    t = rec.traces["t"]
    if len(t) < 8:
        raise PlotError(f"task {rec.task_id} has {len(t)} energy samples; the energy figure "
                        "needs at least 8")
    e = rec.energy / rec.params.N
    fig, ax = new_axes(ax, wide=False)
    ax.plot(t, e, lw=0.8)
    w = analysis.steady_window(t, rec.energy)
    ax.axvspan(w["t_start"], w["t_end"], color="C2", alpha=0.15, label="steady window")
    if rec.status == "arrested":
        ax.axvline(rec.arrest_time, color="C3", ls="--", label="arrest time")
    if np.all(e > 0):
        ax.set_yscale("log")
    ax.set_xlabel(f"t {T_UNIT}")
    ax.set_ylabel(r"$E/N$ [$\epsilon$]")
    ax.legend(fontsize=8)
    ax.set_title(opt.title or f"{rec.task_id}: {rec.status}", fontsize=9)
    return fig
