"""Drawing helpers of the figures: a figure without pyplot (so importing or using
pyflow.plot never switches a notebook's backend), the channel and disks to scale.
Lengths in mean diameters (sigma-bar), times in t0 = zeta sigma^2 / eps."""
from __future__ import annotations

import numpy as np

__all__ = ["L_UNIT", "T_UNIT", "new_axes", "channel", "disks", "line_label", "tidy_ticks"]

from ..analysis.ensemble import line_label  # noqa: E402  (the labels of the figures)

L_UNIT = r"[$\bar\sigma$]"
T_UNIT = r"[$t_0$]"


def new_axes(ax=None, wide: bool = True):
    """(figure, axes): the given Axes and its figure, or a new Figure of its own
    (matplotlib.figure.Figure: no pyplot, no backend change)."""
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure
    fig = Figure(figsize=(9, 3.6) if wide else (5, 3.8), dpi=150)
    return fig, fig.add_subplot()


def channel(ax, geo, zorder: float = 0) -> None:
    """Walls and the obstacle's force disk (geo: pyflow.engine.geometry.Geometry),
    beneath the particles (zorder 0) or over a map (a higher zorder)."""
    from matplotlib.patches import Circle, Rectangle
    L_x, L_y = geo.box
    if not geo.periodic_y and geo.w > 0:
        for y0 in (0.0, L_y - geo.w):
            ax.add_patch(Rectangle((0, y0), L_x, geo.w, color="0.6", zorder=zorder, lw=0))
    if geo.sigma_obs > 0:
        ax.add_patch(Circle(geo.centre, geo.sigma_obs / 2, color="0.45", zorder=zorder))
    ax.set_xlim(0, L_x)
    ax.set_ylim(0, L_y)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x {L_UNIT}")
    ax.set_ylabel(f"y {L_UNIT}")


def disks(ax, pos, d, box, values=None, colors=None, cmap="viridis", **kw):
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


def tidy_ticks(ax, n_linear: int = 5) -> None:
    """Tick labels that do not overlap: on a log axis, labels at the decades only when the
    view spans two or more (matplotlib otherwise labels minor ticks too, which collide
    on a short axis), else at 1, 2 and 5 times the decades; on a linear axis at most
    n_linear labels in scientific notation.  Call after the data are drawn."""
    import math
    from matplotlib.ticker import (LogFormatterSciNotation, LogLocator, MaxNLocator,
                                   NullFormatter, ScalarFormatter)
    for axis in (ax.xaxis, ax.yaxis):
        if axis.get_scale() == "log":
            lo, hi = sorted(axis.get_view_interval())
            if lo > 0 and math.log10(hi / lo) < 2:
                axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
                axis.set_major_formatter(LogFormatterSciNotation(labelOnlyBase=False))
            else:
                axis.set_major_locator(LogLocator())
            axis.set_minor_formatter(NullFormatter())
        elif axis.get_scale() == "linear":
            axis.set_major_locator(MaxNLocator(n_linear))
            f = ScalarFormatter(useMathText=True)
            f.set_powerlimits((-3, 3))
            axis.set_major_formatter(f)
