"""The averaged fields of one cell (pyflow.analysis.fields) as the experiments show
them: velocity arrows over its magnitude, strain ellipses, T1-rate and pressure
maps with the walls and the obstacle, and the profiles along the centre line and
across the channel at the obstacle.  Each map draws alone into a matplotlib Axes:
draw_velocity(ax, F, geo), draw_strain(ax, F, geo), draw_map(ax, F, geo, name),
draw_profiles(ax_along, ax_across, F, geo)."""
from __future__ import annotations

import numpy as np

from ..analysis import fields as fl
from ..analysis.ensemble import FLOWING
from .draw import L_UNIT, T_UNIT, channel, line_label
from .errors import PlotError

__all__ = ["fig_fields", "cell_records", "draw_velocity", "draw_strain", "draw_map",
           "draw_profiles", "profiles"]

_LABELS = {"t1_rate": r"T1 rate [$\bar\sigma^{-2} t_0^{-1}$]",
           "pressure": r"pressure $P = -{\rm tr}\,\sigma/2$ [$\epsilon/\bar\sigma^2$]",
           "d2min_rate": r"$D^2_{\rm min}$ rate [$t_0^{-1}$]",
           "density": r"number density [$\bar\sigma^{-2}$]",
           "area_fraction": "area fraction",
           "pressure_friction": r"friction's pressure [$\epsilon/\bar\sigma^2$]"}


_CAP = 2.0


def cell_records(ens, opt) -> list:
    """The records of the cell --cell (its number), or of the cell with the most
    flowing runs that have snapshots (among those --select leaves)."""
    recs = [r for r in ens if len(r.snapshot_times) >= 2]
    if opt.select:
        recs = [r for r in recs if r.matches(**opt.select)]
    if opt.cell is not None:
        cells = sorted({r.cell for r in ens})
        recs = [r for r in recs if r.cell == opt.cell]
        if not recs:
            raise PlotError(f"--cell {opt.cell}: no task of that cell with 2 snapshots or "
                            f"more in {ens.path} (its cells: {cells})")
    by_cell: dict = {}
    for r in recs:
        by_cell.setdefault(r.cell, []).append(r)
    ranked = sorted(by_cell.items(), key=lambda kv: -sum(r.status in FLOWING for r in kv[1]))
    if not ranked or not any(r.status in FLOWING for r in ranked[0][1]):
        raise PlotError(f"no flowing task with 2 snapshots or more in {ens.path}: the "
                        "fields average flowing runs (set [run] snapshot_every)")
    return ranked[0][1]


def _masked(a):
    return np.ma.masked_invalid(a)


def _boundaries(ax, geo):
    """The walls and the obstacle over the maps (their closed boxes blank beneath)."""
    channel(ax, geo, zorder=3)


def draw_velocity(ax, F, geo, scale=None):
    """Arrows of the mean velocity over a map of its magnitude."""
    v = F.velocity
    speed = np.hypot(v[..., 0], v[..., 1])
    X, Y = np.meshgrid(F.x, F.y)
    im = ax.pcolormesh(_edges(F.x, F.spacing[0]), _edges(F.y, F.spacing[1]), _masked(speed),
                       cmap="viridis", shading="flat")
    ax.quiver(X, Y, _masked(v[..., 0]), _masked(v[..., 1]), angles="xy", color="w",
              scale_units="xy", scale=scale or 1.2 * np.nanmax(speed) / min(F.spacing),
              width=0.002)
    _boundaries(ax, geo)
    ax.figure.colorbar(im, ax=ax, fraction=0.03, pad=0.01).set_label(
        rf"$|\langle v\rangle|$ [$\bar\sigma/t_0$]")
    return im


def draw_strain(ax, F, geo, gain=None):
    """Ellipses of the elastic strain: a circle stretched by exp(gain U) (default gain:
    the 95th percentile of |U|'s eigenvalues makes a 40% stretch; no axis drawn beyond
    _CAP times the circle's), coloured by the largest eigenvalue of U on that
    percentile's scale."""
    from matplotlib.collections import EllipseCollection
    U = F.strain
    ok = np.all(np.isfinite(U), axis=(-2, -1))
    lam, vec = np.linalg.eigh(np.where(ok[..., None, None], U, 0.0))
    umax = float(np.percentile(np.abs(lam[ok]), 95)) if np.any(ok) else 0.0
    gain = gain or (np.log(1.4) / umax if umax > 0 else 1.0)
    size = 0.8 * min(F.spacing)
    X, Y = np.meshgrid(F.x, F.y)
    # drawn stretch capped at CAP (boxes of few links near the obstacle are noisy);
    # the colour carries the value
    w = size * np.minimum(np.exp(gain * lam[..., 1]), _CAP)
    h = size * np.maximum(np.exp(gain * lam[..., 0]), 1 / _CAP)
    ang = np.degrees(np.arctan2(vec[..., 1, 1], vec[..., 0, 1]))
    coll = EllipseCollection(w[ok], h[ok], ang[ok], units="xy",
                             offsets=np.column_stack([X[ok], Y[ok]]),
                             offset_transform=ax.transData, cmap="coolwarm",
                             edgecolors="k", linewidths=0.3)
    coll.set_array(lam[..., 1][ok])
    coll.set_clim(-umax or -1, umax or 1)
    ax.add_collection(coll)
    _boundaries(ax, geo)
    ax.figure.colorbar(coll, ax=ax, fraction=0.03, pad=0.01).set_label(
        f"larger eigenvalue of U (ellipses exp({gain:.2g} U))")
    return coll


def draw_map(ax, F, geo, name: str, cmap="magma"):
    """A colour map of the scalar field `name` (t1_rate, pressure, d2min_rate, ...)."""
    a = getattr(F, name)
    if a.ndim != 2:
        raise PlotError(f"field {name!r} is not a scalar map")
    im = ax.pcolormesh(_edges(F.x, F.spacing[0]), _edges(F.y, F.spacing[1]), _masked(a),
                       cmap=cmap, shading="flat")
    _boundaries(ax, geo)
    ax.figure.colorbar(im, ax=ax, fraction=0.03, pad=0.01).set_label(_LABELS.get(name, name))
    return im


def _edges(c, step):
    return np.concatenate([c - step / 2, [c[-1] + step / 2]])


def profiles(F, geo) -> dict:
    """The profiles the figure draws: v_x over the far-field centre-line velocity
    v_far (pyflow.analysis.flow_features.centre_profile: the same numbers as the
    comparison's) along the centre line, and across the channel (the column holding
    the obstacle's centre x = L_x / 2) over the same v_far; U_xx along both, with the
    errors, NaN where a box is closed."""
    from ..analysis.flow_features import centre_profile, centre_rows
    p = centre_profile(F, geo)
    v_far = p["v_far"][0]
    rows = centre_rows(F, geo)
    ix = min(int(geo.centre[0] / F.spacing[0]), len(F.x) - 1)
    vx, vxe = F.velocity[..., 0], F.velocity_err[..., 0]
    uxx, uxxe = F.strain[..., 0, 0], F.strain_err[..., 0, 0]
    return {"v_far": v_far,
            "along": {"x": p["x"], "v": p["v"], "v_err": p["v_err"],
                      "uxx": uxx[rows].mean(axis=0), "uxx_err": uxxe[rows].max(axis=0)},
            "across": {"y": F.y, "v": vx[:, ix] / v_far, "v_err": vxe[:, ix] / abs(v_far),
                       "uxx": uxx[:, ix], "uxx_err": uxxe[:, ix]}}


def draw_profiles(ax_along, ax_across, F, geo):
    """v_x / v_far (left axis) and U_xx (right axis) along the centre line and
    across the channel at the obstacle."""
    pr = profiles(F, geo)
    for ax, key, coord, label in ((ax_along, "along", "x", f"x - x_obs {L_UNIT}"),
                                  (ax_across, "across", "y", f"y {L_UNIT}")):
        p = pr[key]
        ax.errorbar(p[coord], p["v"], yerr=p["v_err"], fmt="o-", ms=3, color="C0",
                    label=r"$v_x/v_{\rm far}$")
        ax.axhline(1.0, color="C0", lw=0.6, ls=":")
        ax.set_xlabel(label)
        ax.set_ylabel(r"$v_x / v_{\rm far}$", color="C0")
        tw = ax.twinx()
        tw.errorbar(p[coord], p["uxx"], yerr=p["uxx_err"], fmt="s--", ms=3, color="C3")
        tw.set_ylabel(r"$U_{xx}$", color="C3")
        tw.axhline(0.0, color="C3", lw=0.6, ls=":")
    ax_along.set_title("centre line (flow from left to right)", fontsize=9)
    ax_across.set_title("across the channel at the obstacle", fontsize=9)
    return pr


def fig_fields(ens, opt, ax=None):
    """The averaged fields of one cell (--cell, --spacing): velocity, strain, T1 rate
    and pressure maps, and the velocity and strain profiles."""
    if ax is not None:
        raise PlotError("the fields figure draws six panels; for one Axes use "
                        "pyflow.plot.fields_figs.draw_velocity / draw_strain / draw_map")
    recs = cell_records(ens, opt)
    try:
        F = fl.cell_fields(recs, spacing=opt.spacing, r_cut=opt.r_cut, dr=opt.dr)
    except ValueError as exc:
        raise PlotError(str(exc)) from None
    geo = recs[0].geometry
    from matplotlib.figure import Figure
    L_x, L_y = geo.box
    fig = Figure(figsize=(13, 4 * 3 * max(0.45, min(1.0, 3 * L_y / L_x))), dpi=150)
    axs = fig.subplots(3, 2)
    draw_velocity(axs[0, 0], F, geo)
    draw_strain(axs[0, 1], F, geo)
    draw_map(axs[1, 0], F, geo, "t1_rate")
    draw_map(axs[1, 1], F, geo, "pressure", cmap="cividis")
    draw_profiles(axs[2, 0], axs[2, 1], F, geo)
    axs[0, 0].set_title("velocity", fontsize=9)
    axs[0, 1].set_title("elastic strain (texture)", fontsize=9)
    axs[1, 0].set_title("T1 rate", fontsize=9)
    axs[1, 1].set_title("pressure (contacts)", fontsize=9)
    par = recs[0].params
    keys = tuple((k, getattr(par, k)) for k in ("phi", "delta", "f_ext", "b", "N"))
    fig.suptitle(opt.title or f"{line_label(keys)}: "
                 f"{F.runs} flowing runs, {F.snapshots} steady snapshots, boxes "
                 f"{F.spacing[0]:.3g} x {F.spacing[1]:.3g}, lengths {L_UNIT}, times {T_UNIT}",
                 fontsize=9)
    return fig
