"""The paper's figures from an ensemble file:
``python -m pyflow.plot FIGURE STORE.h5 [options] -o OUT.png|pdf``
(``python -m pyflow.plot --list`` names them).

Particles are drawn as disks of their real diameters, with the walls and the obstacle
to scale; lengths are in mean diameters (sigma-bar) and times in t0 = zeta sigma^2/eps.
A store that lacks what a figure needs raises PlotError naming what is missing.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import analysis, store

__all__ = ["FIGURES", "PlotError", "render", "main"]

L_UNIT = r"[$\bar\sigma$]"
T_UNIT = r"[$t_0$]"


class PlotError(ValueError):
    """The store lacks what the figure needs (the message says what)."""


@dataclass
class Options:
    task: str | None = None
    t0: float | None = None
    lag: float | None = None
    scale: float = 1.0
    r_cut: float | None = None
    dr: float = 0.2
    lags: tuple[float, ...] | None = None
    title: str | None = None
    labels: tuple[str, ...] | None = None
    select: dict | None = None          # {parameter: allowed values} for ensemble figures
    pool: bool = False                  # merge the cells of several stores
    dpi: float = 150.0


# ---- data access -------------------------------------------------------------------

def _params(g) -> dict:
    """The task's parameters with every key present (stores leave the seed-code
    switches out at their defaults: Params.identity)."""
    from ..engine.params import SCENE_DEFAULTS
    return {**SCENE_DEFAULTS, **json.loads(store._str(g.attrs["params"]))}


def _pick_task(ens, opt: Options, need_snapshots: int = 0):
    if opt.task is not None:
        if opt.task not in ens.tasks:
            raise PlotError(f"task {opt.task!r} is not in {ens.path} (it has "
                            f"{len(ens.tasks)} tasks, e.g. {sorted(ens.tasks)[:3]})")
        g = ens.tasks[opt.task]
        if len(g["snapshots/t"]) < need_snapshots:
            raise PlotError(f"task {opt.task} has {len(g['snapshots/t'])} snapshots; this "
                            f"figure needs {need_snapshots} (set [run] snapshot_times or "
                            "snapshot_every)")
        return opt.task, g
    if not ens.tasks:
        raise PlotError(f"{ens.path} holds no finished task")
    for name in sorted(ens.tasks):
        g = ens.tasks[name]
        if len(g["snapshots/t"]) >= need_snapshots:
            return name, g
    raise PlotError(f"no task in {ens.path} has {need_snapshots} snapshots, which this "
                    "figure needs (set [run] snapshot_times or snapshot_every)")


def _default_start(g, t, lag) -> int:
    """The first snapshot inside the energy's steady window whose partner exists."""
    tr = g["traces"]
    if len(tr["t"]) >= 8:
        w = analysis.steady_window(tr["t"][()], tr["e_pair"][()] + tr["e_wall"][()] +
                                   tr["e_obs"][()])
        for k in np.flatnonzero(t >= w["t_start"]):
            if lag is None and k + 1 < len(t):
                return int(k)
            if lag is not None and np.any(np.isclose(t, t[k] + lag, rtol=0, atol=1e-9)):
                return int(k)
    return 0


def _snapshot_pair(g, name, opt: Options):
    t = g["snapshots/t"][()]
    k0 = _default_start(g, t, opt.lag) if opt.t0 is None else _index_of(t, opt.t0, name,
                                                                         "--t0")
    if opt.lag is None:
        k1 = k0 + 1
    else:
        k1 = _index_of(t, t[k0] + opt.lag, name, "--t0 + --lag")
    if k1 >= len(t):
        raise PlotError(f"task {name}: no snapshot after t = {t[k0]:g} (snapshots at "
                        f"{t[0]:g} ... {t[-1]:g})")
    pos, img = g["snapshots/positions"], g["snapshots/image"]
    return (pos[k0], pos[k1], img[k0], img[k1], float(t[k0]), float(t[k1]))


def _index_of(t, value, name, what):
    k = np.flatnonzero(np.isclose(t, value, rtol=0, atol=1e-9 * max(1.0, abs(value))))
    if k.size == 0:
        raise PlotError(f"task {name}: no snapshot at {what} = {value:g}; snapshots at "
                        f"{', '.join(f'{x:g}' for x in t[:6])}{' ...' if len(t) > 6 else ''}")
    return int(k[0])


@dataclass
class _Scene:
    name: str
    p: dict
    box: tuple
    d: np.ndarray
    r0: np.ndarray
    r1: np.ndarray
    i0: np.ndarray
    i1: np.ndarray
    t0: float
    t1: float
    periodic_y: bool = False
    iy0: np.ndarray | None = None
    iy1: np.ndarray | None = None

    def core(self) -> tuple:
        """(name, p, box, d, r0, r1, i0, i1, t0, t1): what the particle figures use."""
        return (self.name, self.p, self.box, self.d, self.r0, self.r1, self.i0, self.i1,
                self.t0, self.t1)

    @property
    def geo(self) -> dict:
        """Keywords for the analysis: the bulk box is periodic in y."""
        if not self.periodic_y:
            return {}
        return {"periodic_y": True, "image0_y": self.iy0, "image1_y": self.iy1}


def _scene(ens, opt) -> _Scene:
    """The task, its parameters and the snapshot pair a particle figure shows."""
    name, g = _pick_task(ens, opt, 2)
    p = _params(g)
    sc = _Scene(name, p, tuple(g["final/box"][()]), g["final/diameters"][()],
                *_snapshot_pair(g, name, opt))
    if not p.get("walls", True):
        t = g["snapshots/t"][()]
        iy = g["snapshots/image_y"]
        sc.periodic_y = True
        sc.iy0 = iy[_index_of(t, sc.t0, name, "t0")]
        sc.iy1 = iy[_index_of(t, sc.t1, name, "t1")]
    return sc


def _particle_figure(ens, opt):
    """The scene of a particle figure and a wide figure with the channel drawn."""
    sc = _scene(ens, opt)
    fig, ax = _fig()
    _channel(ax, sc.box, sc.p)
    return sc, fig, ax


def _r_min(r0, box, p, opt):
    if opt.r_cut is not None:
        return opt.r_cut
    bulk = not p.get("walls", True)
    c, gr = analysis.rdf(r0, box, r_max=min(3.0, box[1] / 2 - (0 if bulk else p["w"]) - 0.5),
                         bin_width=0.02, w=p["w"], sigma_obs=p["sigma_obs"],
                         periodic_y=bulk)
    return analysis.first_minimum(c, gr)


# ---- drawing helpers ---------------------------------------------------------------

def _channel(ax, box, p):
    from matplotlib.patches import Circle, Rectangle
    L_x, L_y = box
    for y0 in ((0.0, L_y - p["w"]) if p.get("walls", True) else ()):
        ax.add_patch(Rectangle((0, y0), L_x, p["w"], color="0.6", zorder=0, lw=0))
    sig = p["sigma_obs"]                # the disk the force acts on:
    if p.get("sigma_obs_force") is not None:
        sig = p["sigma_obs_force"]
    if sig > 0:
        ax.add_patch(Circle((L_x / 2, L_y / 2), sig / 2, color="0.45", zorder=0))
    ax.set_xlim(0, L_x)
    ax.set_ylim(0, L_y)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x {L_UNIT}")
    ax.set_ylabel(f"y {L_UNIT}")


def _disks(ax, pos, d, box, values=None, colors=None, cmap="viridis", **kw):
    """Disks at their real diameters; copies across the periodic seam."""
    from matplotlib.collections import EllipseCollection
    L_x = box[0]
    x = np.mod(pos[:, 0], L_x)
    xy = [np.column_stack([x, pos[:, 1]])]
    idx = [np.arange(len(x))]
    for shift, sel in ((L_x, x < d), (-L_x, x > L_x - d)):
        xy.append(np.column_stack([x[sel] + shift, pos[sel, 1]]))
        idx.append(np.flatnonzero(sel))
    xy, idx = np.concatenate(xy), np.concatenate(idx)
    coll = EllipseCollection(d[idx], d[idx], np.zeros(len(idx)), units="xy", offsets=xy,
                             offset_transform=ax.transData, linewidths=0.2,
                             edgecolors="k", **kw)
    if values is not None:
        coll.set_array(np.asarray(values)[idx])
        coll.set_cmap(cmap)
    elif colors is not None:
        coll.set_facecolors(np.asarray(colors, dtype=object)[idx].tolist())
    ax.add_collection(coll)
    return coll


def _fig(wide=True):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(9, 3.6) if wide else (5, 3.8), dpi=150)
    return fig, ax


# ---- figures -----------------------------------------------------------------------

def fig_displacement(ens, opt):
    """Displacement arrows over a lag (one task, two snapshots)."""
    sc, fig, ax = _particle_figure(ens, opt)
    name, p, box, d, r0, r1, i0, i1, t0, t1 = sc.core()
    u = analysis.displacements(r0, r1, box, i0, i1, **sc.geo)
    _disks(ax, r0, d, box, colors=["#dde6f0"] * len(d))
    x = np.mod(r0[:, 0], box[0])
    ax.quiver(x, r0[:, 1], u[:, 0] * opt.scale, u[:, 1] * opt.scale, angles="xy",
              scale_units="xy", scale=1, width=0.0015, color="k")
    ax.set_title(opt.title or rf"$\Delta\mathbf{{r}}$, $\Delta t$ = {t1 - t0:g} $t_0$ "
                 f"(t = {t0:g}; arrows x {opt.scale:g}), {name}", fontsize=9)
    return fig


def fig_d2min(ens, opt):
    """D2min colour map with a colour bar."""
    sc, fig, ax = _particle_figure(ens, opt)
    name, p, box, d, r0, r1, i0, i1, t0, t1 = sc.core()
    rc = _r_min(r0, box, p, opt)
    D = analysis.d2min(r0, r1, box, rc, i0, i1, **sc.geo)
    coll = _disks(ax, r0, d, box, values=np.log10(np.maximum(D, 1e-12)), cmap="magma")
    cb = fig.colorbar(coll, ax=ax, fraction=0.03, pad=0.01)
    cb.set_label(r"$\log_{10} D^2_{\rm min}$ [$\bar\sigma^2$]")
    ax.set_title(opt.title or rf"$D^2_{{\rm min}}$, $\Delta t$ = {t1 - t0:g} $t_0$, "
                 f"$r_{{\\rm cut}}$ = {rc:.3g}, {name}", fontsize=9)
    return fig


def fig_neighbor_change(ens, opt):
    """Neighbour-change map: red changed, blue not."""
    sc, fig, ax = _particle_figure(ens, opt)
    name, p, box, d, r0, r1, i0, i1, t0, t1 = sc.core()
    rm = _r_min(r0, box, p, opt)
    _, _, changed = analysis.neighbor_change(r0, r1, box, rm, opt.dr,
                                             periodic_y=sc.periodic_y)
    _disks(ax, r0, d, box, colors=np.where(changed, "#d62728", "#1f77b4"))
    ax.set_title(opt.title or f"neighbour change (red), $\\Delta t$ = {t1 - t0:g} $t_0$, "
                 f"$r_{{\\rm min}}$ = {rm:.3g}, $\\delta r$ = {opt.dr:g}, {name}", fontsize=9)
    return fig


def fig_nonaffine(ens, opt):
    """Scatter of the non-affine displacements with the ellipse of M."""
    from matplotlib.patches import Ellipse
    sc = _scene(ens, opt)
    name, box, r0, r1, i0, i1, t0, t1 = (sc.name, sc.box, sc.r0, sc.r1, sc.i0, sc.i1,
                                         sc.t0, sc.t1)
    na = analysis.nonaffine(r0, r1, box, i0, i1, **sc.geo)
    M = analysis.anisotropy_tensor(na)
    lam, vec = np.linalg.eigh(M)
    A = (lam[1] - lam[0]) / (lam[1] + lam[0]) if lam.sum() > 0 else float("nan")
    fig, ax = _fig(wide=False)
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
    ax.set_title(opt.title or rf"$\Delta t$ = {t1 - t0:g} $t_0$, A = {A:.3f}, {name}",
                 fontsize=9)
    return fig


def anisotropy_table(ens, lags, select=None, local_bins=None) -> dict:
    """{delta: {lag: (A-bar, standard error, number of pairs, number of runs, runs
    left out), "left": runs left out, "failed": failed or unstable runs}} from the
    snapshots in each flowing task's steady window, pooled over realizations (a delta
    whose runs all stopped has only the two counts).  The standard error is that of the per-run means across runs
    (consecutive pairs of one run are correlated, so the pooled-pair error would be too
    small); with a single run it is the pooled-pair error.  Runs that are not flowing
    (arrested or undecided) are left out: A of a state that does not move is the
    anisotropy of round-off, not of plastic rearrangements."""
    out: dict = {}
    left: dict = {}
    failed: dict = {}
    names = [n for n in sorted(ens.tasks) if _selected(_params(ens.tasks[n]), select)]
    _one_line_but(ens, "delta", "A-bar", names)
    for name in names:
        g = ens.tasks[name]
        t = g["snapshots/t"][()]
        if len(t) < 2:
            continue
        p = _params(g)
        st = store._str(g.attrs["status"])
        if st != "flowing":
            bucket = failed if st in ("failed", "unstable") else left
            bucket[p["delta"]] = bucket.get(p["delta"], 0) + 1
            continue
        tr = g["traces"]
        w = analysis.steady_window(tr["t"][()], tr["e_pair"][()] + tr["e_wall"][()] +
                                   tr["e_obs"][()])
        keep = np.flatnonzero(t >= w["t_start"])
        if len(keep) < 2:
            continue
        spacing = float(np.median(np.diff(t)))
        if not np.allclose(np.diff(t[keep]), spacing, rtol=1e-9, atol=1e-9):
            raise PlotError(f"task {name}: A-bar needs equally spaced snapshots "
                            "(snapshot_every); this task's are irregular")
        pos = g["snapshots/positions"][keep[0]:]
        img = g["snapshots/image"][keep[0]:]
        box = tuple(g["final/box"][()])
        for lag in lags:
            m = int(round(lag / spacing))
            if m < 1 or m >= len(pos) or not math.isclose(m * spacing, lag, rel_tol=1e-6):
                continue
            bulk = not p.get("walls", True)
            _, _, A = analysis.mean_anisotropy(
                pos, box, m, image=img, periodic_y=bulk,
                image_y=g["snapshots/image_y"][keep[0]:] if bulk else None,
                local_bins=local_bins)
            out.setdefault(p["delta"], {}).setdefault(lag, []).append(A)
    table = {}
    for delta in sorted(set(out) | set(left) | set(failed)):
        table[delta] = {"left": left.get(delta, 0), "failed": failed.get(delta, 0)}
        for lag, arrs in out.get(delta, {}).items():
            A = np.concatenate(arrs)
            runs = np.array([a.mean() for a in arrs])
            if len(runs) > 1:
                se = runs.std(ddof=1) / math.sqrt(len(runs))
            else:
                se = A.std(ddof=1) / math.sqrt(len(A)) if len(A) > 1 else float("nan")
            table[delta][lag] = (float(A.mean()), float(se), int(len(A)), len(runs),
                                 left.get(delta, 0))
    return table


def varying_keys(params, but: str) -> list[str]:
    """Sorted parameter names other than `but` whose values differ between the
    parameter dicts `params` (all keys present, as from _params)."""
    return sorted(k for k in (params[0] if params else {}) if k != but and
                  len({json.dumps(p[k]) for p in params}) > 1)


def _one_line_but(ens, key, what, names=None):
    """Refuse a store whose tasks (or those named) differ in any parameter but `key`
    (they would be pooled silently)."""
    params = [_params(ens.tasks[n]) for n in (sorted(ens.tasks) if names is None else names)]
    other = varying_keys(params, key)
    if other:
        raise PlotError(f"{ens.path}: {what} pools the runs of one {key} value, but the "
                        f"tasks also differ in {', '.join(other)}; use a store that scans "
                        f"{key} only, or --select")


def fig_anisotropy(ens, opt):
    """A-bar against delta for several lags (an anisotropy ensemble)."""
    snaps = [n for n, g in ens.tasks.items() if len(g["snapshots/t"]) >= 2]
    if not snaps:
        raise PlotError(f"no task in {ens.path} has snapshots; A-bar needs snapshot series "
                        "(set [run] snapshot_every)")
    t = ens.tasks[snaps[0]]["snapshots/t"][()]
    spacing = float(np.median(np.diff(t)))
    lags = opt.lags or tuple(spacing * m for m in (1, 4, 16) if m < len(t))
    table = anisotropy_table(ens, lags, opt.select)
    if not any(lag in per for per in table.values() for lag in lags):
        raise PlotError(f"no snapshot pair at lags {lags} inside the steady windows of "
                        f"{ens.path}")
    fig, ax = _fig(wide=False)
    deltas = sorted(table)
    for lag in lags:
        pts = [(dl, *table[dl][lag][:2]) for dl in deltas if lag in table[dl]]
        if pts:
            x, y, e = np.array(pts).T
            ax.errorbar(x, y, yerr=e, marker="o", capsize=3, label=rf"$\Delta t$ = {lag:g}")
    ax.set_xlabel(r"polydispersity $\delta$")
    ax.set_ylabel(r"$\overline{A}$")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    ax.set_title(opt.title or r"anisotropy of non-affine displacements", fontsize=9)
    return fig


def _selected(p, select) -> bool:
    if not select:
        return True
    for k, vals in select.items():
        if k not in p:
            raise PlotError(f"--select {k}: no such parameter in the store (one of "
                            f"{', '.join(sorted(p))})")
        v = p[k]
        if not any(v == u or (isinstance(v, float) and isinstance(u, float)
                              and math.isclose(v, u, rel_tol=1e-9)) for u in vals):
            return False
    return True


def _cells(ens, select=None):
    """{(line key, f_ext): [task groups]}: one curve per combination of every parameter
    but f_ext (labelled by phi and whatever else varies), one point per f_ext."""
    groups = [g for g in ens.tasks.values() if _selected(_params(g), select)]
    return _cells_of(groups)


def _cells_of(groups):
    params = [_params(g) for g in groups]
    varies = varying_keys(params, "f_ext")
    cells: dict = {}
    for g, p in zip(groups, params):
        line = tuple((k, p[k]) for k in (["phi"] + [k for k in varies if k != "phi"]))
        cells.setdefault((line, p["f_ext"]), []).append(g)
    return cells


def _line_label(line) -> str:
    """'phi = 1.2, delta = 0.1, ...'; seed-code switches that match a named scene
    (pyflow.engine.params.SCENES) are shown as that name."""
    from ..engine.params import SCENE_DEFAULTS, SCENES
    names = {"phi": r"$\phi$", "delta": r"$\delta$"}
    items = list(line)
    sw = {k: v for k, v in items if k in SCENE_DEFAULTS}
    if set(sw) == set(SCENE_DEFAULTS):          # a name only when all three are known
        scene = next((n for n, s in SCENES.items() if s == sw), None)
        if scene is not None:
            items = [(k, v) for k, v in items if k not in SCENE_DEFAULTS]
            items.append(("scene", scene.replace("_", "-")))

    def fmt(k, v):
        if isinstance(v, bool) or v is None or not isinstance(v, (int, float)):
            return f"{k} = {v}"
        return f"{names.get(k, k)} = {v:g}"
    return ", ".join(fmt(k, v) for k, v in items)


def _stores(enss, opt):
    """(label prefix, cells) per store; prefixes only when several stores are drawn."""
    if opt.labels is not None and len(opt.labels) != (1 if opt.pool else len(enss)):
        raise PlotError(f"--labels gives {len(opt.labels)} label(s) for {len(enss)} store(s)")
    if opt.pool:                        # one model scanned in several files
        groups = [g for ens in enss for g in ens.tasks.values()
                  if _selected(_params(g), opt.select)]
        if not groups:
            raise PlotError("the stores hold no finished task (after --select)")
        return [(opt.labels[0] + ": " if opt.labels else "", _cells_of(groups))]
    out = []
    for i, ens in enumerate(enss):
        cells = _cells(ens, opt.select)
        if not cells:
            raise PlotError(f"{ens.path} holds no finished task (after --select)")
        pre = opt.labels[i] if opt.labels else (Path(ens.path).stem if len(enss) > 1 else "")
        out.append((pre + ": " if pre else "", cells))
    return out


def fig_flow_fraction(enss, opt):
    """Flow fraction against f_ext (log axis) per phi, Wilson intervals, f_c."""
    fig, ax = _fig(wide=False)
    for pre, cells in _stores(enss, opt):
        _flow_lines(ax, pre, cells)
    ax.set_xscale("log")
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel(r"$f^{\rm ext}$ [$\epsilon/\bar\sigma$]")
    ax.set_ylabel("flow fraction (95% Wilson)")
    ax.legend(fontsize=7)
    ax.set_title(opt.title or "fraction of flowing runs", fontsize=9)
    return fig


def _flow_lines(ax, pre, cells):
    for phi in sorted({k[0] for k in cells}):
        fs = sorted(f for (ph, f) in cells if ph == phi)
        if any(f <= 0 for f in fs):
            raise PlotError(f"{_line_label(phi)}: the flow-fraction figure needs f_ext > 0 "
                            "(log axis)")
        k, n = [], []
        for f in fs:
            st = [store._str(g.attrs["status"]) for g in cells[(phi, f)]]
            k.append(sum(s in ("flowing", "undecided") for s in st))
            n.append(sum(s in ("flowing", "undecided", "arrested") for s in st))
        f, frac, lo, hi = analysis.flow_curve(fs, k, n)
        fc = analysis.critical_force(fs, k, n)
        lab = pre + _line_label(phi)
        if math.isfinite(fc["f_c"]):
            lab += rf", $f_c \approx$ {fc['f_c']:.2g}"
        ax.errorbar(f, frac, yerr=[frac - lo, hi - frac], marker="o", capsize=3, label=lab)


def fig_energy(ens, opt):
    """Energy trace with the detected steady-state window and the arrest time."""
    name, g = _pick_task(ens, opt, 0)
    tr = g["traces"]
    t = tr["t"][()]
    if len(t) < 8:
        raise PlotError(f"task {name} has {len(t)} energy samples; the energy figure needs "
                        "at least 8")
    n = _params(g)["N"]
    e = (tr["e_pair"][()] + tr["e_wall"][()] + tr["e_obs"][()]) / n
    fig, ax = _fig(wide=False)
    ax.plot(t, e, lw=0.8)
    w = analysis.steady_window(t, e)
    ax.axvspan(w["t_start"], w["t_end"], color="C2", alpha=0.15, label="steady window")
    st = store._str(g.attrs["status"])
    if st == "arrested":
        ax.axvline(float(g.attrs["arrest_time"]), color="C3", ls="--", label="arrest time")
    if np.all(e > 0):
        ax.set_yscale("log")
    ax.set_xlabel(f"t {T_UNIT}")
    ax.set_ylabel(r"$E/N$ [$\epsilon$]")
    ax.legend(fontsize=8)
    ax.set_title(opt.title or f"{name}: {st}", fontsize=9)
    return fig


def fig_drag(enss, opt):
    """Mean drag on the obstacle against f_ext per phi (second half of each run)."""
    fig, ax = _fig(wide=False)
    ns = set()
    frs = set()
    for pre, cells in _stores(enss, opt):
        frs |= {k[1] for k in cells}
        _drag_lines(ax, pre, cells, ns)
    if not ns:
        raise PlotError(f"no task in {', '.join(str(e.path) for e in enss)} has drag samples")
    fr = np.array(sorted(frs))
    for n in sorted(ns):
        ax.plot(fr, n * fr, "k:", lw=0.8, label=rf"$N f^{{\rm ext}}$ (N = {n})")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(r"$f^{\rm ext}$ [$\epsilon/\bar\sigma$]")
    ax.set_ylabel(r"drag $F_x$ [$\epsilon/\bar\sigma$]")
    ax.legend(fontsize=7)
    ax.set_title(opt.title or "force of the particles on the obstacle", fontsize=9)
    return fig


def _run_means(g):
    """(status, drag_x, v_x) of one task, or None: second-half means, or for an
    arrested run the values of its arrested state (the last sample)."""
    dx = g["traces/drag_x"][()]
    if not len(dx):
        return None
    st = store._str(g.attrs["status"])
    h = len(dx) - 1 if st == "arrested" else len(dx) // 2
    return (st, float(dx[h:].mean()), float(g["traces/v_x"][h:].mean()))


def fig_drag_velocity(enss, opt):
    """Drag against mean velocity per phi: flowing runs, arrested ones at v = 0."""
    fig, ax = _fig(wide=False)
    drawn = 0
    for si, (pre, cells) in enumerate(_stores(enss, opt)):
        for li, line in enumerate(sorted({k[0] for k in cells})):
            color = f"C{(si * 4 + li) % 10}"
            pts, held = [], []
            for f in sorted(f for (ln, f) in cells if ln == line):
                runs = [m for m in (_run_means(g) for g in cells[(line, f)]) if m]
                flow = [(v, d) for st, d, v in runs if st in ("flowing", "undecided")]
                held += [d for st, d, v in runs if st == "arrested"]
                if flow:
                    v, d = np.array(flow).T
                    ax.plot(v, d, ".", color=color, alpha=0.3, ms=3)
                    if len(flow) == len(runs):      # a cell where every run flows
                        pts.append((v.mean(), d.mean()))
                drawn += len(runs)
            if pts:
                v, d = np.array(pts).T
                ax.plot(v, d, "o-", color=color, label=pre + _line_label(line))
            if held:
                ax.plot(np.zeros(len(held)), held, "x", color=color, ms=5,
                        label=pre + _line_label(line) + " arrested (v = 0)")
    if not drawn:
        raise PlotError(f"no task in {', '.join(str(e.path) for e in enss)} has drag samples")
    ax.set_xlim(left=-2e-4)
    ax.set_ylim(bottom=0)
    ax.set_xlabel(r"mean velocity $\langle v_x \rangle$ [$\bar\sigma/t_0$]")
    ax.set_ylabel(r"drag $F_x$ [$\epsilon/\bar\sigma$]")
    ax.legend(fontsize=7)
    ax.set_title(opt.title or "drag against velocity (second half of each run)", fontsize=9)
    return fig


def _drag_lines(ax, pre, cells, ns):
    for phi in sorted({k[0] for k in cells}):
        rows = []
        for f in sorted(f for (ph, f) in cells if ph == phi):
            vals = []
            for g in cells[(phi, f)]:
                dx = g["traces/drag_x"][()]
                if len(dx):
                    vals.append(dx[len(dx) // 2:].mean())
                    ns.add(_params(g)["N"])
            if vals:
                v = np.array(vals)
                rows.append((f, v.mean(), v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else 0))
        if rows:
            f, m, e = np.array(rows).T
            ax.errorbar(f, m, yerr=e, marker="o", capsize=3, label=pre + _line_label(phi))


FIGURES = {
    "displacement": fig_displacement,
    "d2min": fig_d2min,
    "neighbor-change": fig_neighbor_change,
    "nonaffine": fig_nonaffine,
    "anisotropy": fig_anisotropy,
    "flow-fraction": fig_flow_fraction,
    "energy": fig_energy,
    "drag": fig_drag,
    "drag-velocity": fig_drag_velocity,
}
#: figures drawn from whole ensembles; they accept several stores (one set of lines each)
MULTI = {"flow-fraction", "drag", "drag-velocity"}


def render(figure: str, store_path, out, **options) -> Path:
    """Draw `figure` from the ensemble file (or, for the MULTI figures, a list of
    them) into `out` (.png or .pdf)."""
    if figure not in FIGURES:
        raise PlotError(f"unknown figure {figure!r}: one of {', '.join(FIGURES)}")
    out = Path(out)
    if out.suffix.lower() not in (".png", ".pdf"):
        raise PlotError(f"-o {out}: the output must end in .png or .pdf")
    opt = Options(**options)
    if not (isinstance(opt.dpi, (int, float)) and math.isfinite(opt.dpi)
            and 20 <= opt.dpi <= 1200):
        raise PlotError(f"--dpi {opt.dpi!r}: allowed range 20 to 1200")
    paths = list(store_path) if isinstance(store_path, (list, tuple)) else [store_path]
    if len(paths) > 1 and figure not in MULTI:
        raise PlotError(f"figure {figure!r} draws one store; several are allowed only for "
                        f"{', '.join(sorted(MULTI))}")
    enss = []
    for sp in paths:
        try:
            enss.append(store.open_ensemble(sp))
        except (OSError, store.StoreError) as exc:
            for e in enss:
                e.close()
            raise PlotError(f"cannot read {sp}: {exc}") from None
    import matplotlib.pyplot as plt
    from contextlib import ExitStack
    with ExitStack() as stack:
        for e in enss:
            stack.enter_context(e)
        try:
            fig = FIGURES[figure](enss if figure in MULTI else enss[0], opt)
        except (ValueError, KeyError) as exc:     # e.g. too few samples for an analysis
            if isinstance(exc, PlotError):
                raise
            raise PlotError(f"figure {figure!r} cannot be drawn from {store_path}: {exc}") \
                from None
    fig.tight_layout()
    fig.savefig(out, dpi=opt.dpi)
    plt.close(fig)
    return out


def _parse_select(items):
    if not items:
        return None
    out = {}
    for it in items:
        key, sep, vals = it.partition("=")
        if not sep or not key or not vals:
            raise SystemExit(f"pyflow.plot: error: --select {it!r}: expected KEY=V1,V2")
        parsed = []
        for v in vals.split(","):
            low = v.strip().lower()
            if low in ("true", "false"):
                parsed.append(low == "true")
            else:
                try:
                    parsed.append(float(v))
                except ValueError:
                    parsed.append(v.strip())
        out[key.strip()] = parsed
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyflow.plot", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("figure", nargs="?", help="figure name (--list)")
    ap.add_argument("store", nargs="*", help="ensemble file OUT.h5 (several for "
                    f"{', '.join(sorted(MULTI))})")
    ap.add_argument("-o", "--output", help="OUT.png or OUT.pdf")
    ap.add_argument("--list", action="store_true", help="name the figures")
    ap.add_argument("--task", help="task id, e.g. c0000_r0003 (default: the first that fits)")
    ap.add_argument("--t0", type=float, help="start snapshot time (default: the first in "
                    "the steady window of the energy)")
    ap.add_argument("--lag", type=float, help="lag in t0 (default: the next snapshot)")
    ap.add_argument("--scale", type=float, default=1.0, help="arrow scale factor")
    ap.add_argument("--r-cut", type=float, dest="r_cut",
                    help="neighbour cutoff of D2min / r_min of neighbour change (default: "
                         "first minimum of g(r))")
    ap.add_argument("--dr", type=float, default=0.2, help="neighbour-change margin")
    ap.add_argument("--lags", type=float, nargs="+", help="lags of the anisotropy figure")
    ap.add_argument("--title")
    ap.add_argument("--labels", help="legend prefix per store, comma-separated (several "
                    "stores)")
    ap.add_argument("--select", action="append", metavar="KEY=V1,V2",
                    help="ensemble figures: only cells with these parameter values")
    ap.add_argument("--dpi", type=float, default=150.0, help="PNG resolution (default 150)")
    ap.add_argument("--pool", action="store_true",
                    help="ensemble figures: merge the cells of several stores of one model")
    a = ap.parse_intermixed_args(argv)
    if a.list:
        for k, fn in FIGURES.items():
            print(f"{k:16s} {fn.__doc__.strip().splitlines()[0]}")
        return 0
    if not (a.figure and a.store and a.output):
        ap.error("FIGURE STORE.h5 -o OUT.png|pdf are required (or --list)")
    try:
        out = render(a.figure, a.store, a.output, task=a.task, t0=a.t0, lag=a.lag,
                     scale=a.scale, r_cut=a.r_cut, dr=a.dr,
                     lags=tuple(a.lags) if a.lags else None, title=a.title,
                     labels=tuple(x.strip() for x in a.labels.split(",")) if a.labels
                     else None,
                     select=_parse_select(a.select), pool=a.pool, dpi=a.dpi)
    except PlotError as exc:
        print(f"pyflow.plot: error: {exc}", file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
