"""The wake behind the obstacle (the drive-maps study of pyflow.results): the density
of disk centres just downstream of the obstacle relative to the mean (paper: an empty
region at f_ext = 1e-1)."""
from __future__ import annotations

import numpy as np

from .. import store
from ..analysis import ensemble as red
from .errors import ResultsError

__all__ = ["wake_density", "wake_report", "wake_checks", "format_wake"]


def _error(msg):
    return ResultsError(msg)


# ---- the wake behind the obstacle ----------------------------------------------------

def wake_density(positions, box, sigma_obs, depth=2.0) -> tuple[float, float, int]:
    """Number densities of centres (wake, upstream) in two boxes of height R (|y - c_y|
    < R/2) and length `depth`, just downstream (x in [c_x + R, c_x + R + depth]) and
    just upstream of the obstacle, averaged over the snapshots, and N.
    positions: (S, N, 2) wrapped snapshots; box (L_x, L_y)."""
    L_x, L_y = box
    R = sigma_obs / 2
    cx, cy = L_x / 2, L_y / 2
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, np.shape(positions)[-2], 2)
    n = pos.shape[1]
    dx = (pos[..., 0] - cx + L_x / 2) % L_x - L_x / 2
    band = np.abs(pos[..., 1] - cy) < R / 2
    area = depth * R
    return (float(np.mean(np.sum(band & (dx > R) & (dx < R + depth), axis=1))) / area,
            float(np.mean(np.sum(band & (dx < -R) & (dx > -R - depth), axis=1))) / area,
            n)


def _run_wake(rec, depth) -> tuple | None:
    """(wake / mean, upstream / mean, snapshots) of one run's steady snapshots."""
    from ..engine.geometry import accessible_area
    keep, snaps = red.steady_snapshots(rec)
    if len(keep) == 0:
        return None
    p, geo = rec.params, rec.geometry
    wake, up, n = wake_density(snaps.positions[keep[0]:], geo.box, geo.sigma_obs, depth)
    # the area the forces leave open (sigma_obs_force in the seed-code scene)
    mean = n / accessible_area(p.replace(sigma_obs=geo.sigma_obs, sigma_obs_force=None),
                               *geo.box)
    return wake / mean, up / mean, len(keep)


def wake_report(path, depth=2.0) -> dict:
    """{f_ext: (wake / mean density, upstream / mean density, snapshots)} over the
    snapshots in each run's steady window, runs pooled."""
    out: dict = {}
    with store.open(path) as ens:
        recs = list(ens)
        other = red.other_varying(recs, "f_ext")
        if other:
            raise _error(f"{path}: the wake table pools the runs of one f_ext value, "
                               f"but the tasks also differ in {', '.join(other)}")
        for rec in recs:
            w = _run_wake(rec, depth)
            if w is not None:
                out.setdefault(rec.params.f_ext, []).append(w)
    if not out:
        raise _error(f"{path}: no task with snapshots in its steady window "
                           "(set [run] snapshot_every)")
    return {f: (float(np.mean([a for a, _, _ in v])), float(np.mean([b for _, b, _ in v])),
                int(sum(c for _, _, c in v))) for f, v in sorted(out.items())}


def wake_checks(rep) -> list[tuple[str, bool, str]]:
    fs = sorted(rep)
    if not (fs[0] <= 1e-3 and fs[-1] >= 1e-1):
        raise _error(f"the wake check needs f_ext <= 1e-3 and >= 1e-1; the store has "
                           f"{fs}")
    lo, hi = rep[fs[0]], rep[fs[-1]]
    return [(f"an empty region downstream of the obstacle at f_ext = {fs[-1]:g} (wake "
             "density below half the mean)", hi[0] < 0.5, f"wake/mean = {hi[0]:.2f}"),
            (f"no such region at f_ext = {fs[0]:g} (wake density above half the mean)",
             lo[0] > 0.5, f"wake/mean = {lo[0]:.2f}")]


def format_wake(rep) -> str:
    out = ["| f_ext | wake density / mean | upstream density / mean | snapshots |",
           "| --- | --- | --- | --- |"]
    for f, (a, b, c) in rep.items():
        out.append(f"| {f:g} | {a:.2f} | {b:.2f} | {c} |")
    return "\n".join(out)


