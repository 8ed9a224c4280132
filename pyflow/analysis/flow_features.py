"""The features of the flow around the obstacle that the foam experiments report
(Dollet and Graner, J. Fluid Mech. 585, 2007), measured on averaged fields
(pyflow.analysis.fields.Fields), each with its standard error over runs.

- overshoot: the largest v_x / v_far - 1 on the centre line downstream of the
  obstacle (the "negative wake"; within half the way to the periodic image), v_far
  the centre line's velocity farthest from the obstacle (the analogue of the velocity
  the experiments impose upstream), and its distance from the obstacle's edge; also
  over the open area's mean velocity <v_x> (overshoot_vs_mean);
- fore_aft: the asymmetry (down - up) / (down + up) of a field between the boxes
  of a ring around the obstacle downstream (x > x_obs) and their mirror images
  upstream (the strain as its magnitude |U| = sqrt(U_xx^2 + U_xy^2), U traceless);
- t1_concentration: the share of the T1s within a ring around the obstacle, and the
  downstream share of those; t1_half_distance: the distance from the obstacle's edge
  within which half of the T1s occur;
- strain_level: the mean |U| over the ring around the obstacle; t1_per_travel: the
  T1s per area and per mean diameter of travel (the T1 rate over <v_x>): in a
  quasi-static regime both are independent of the drive;
- perturbed_extent: how far up- and downstream of the obstacle's edge the centre
  line's v_x / v_far differs from 1 by more than tol (and by 2 standard errors);
  plug_fraction: the share of the open area where the velocity is within tol of the
  plug's (v_x / <v_x> within 1 +- tol, |v_y| / <v_x> below tol).

<v_x> is each run's mean over the open area; far_field is v_far / <v_x>.  Run by run where the feature is a
mean (fore_aft, t1_concentration); on the runs' mean profile where it is an extreme
(overshoot, perturbed_extent: the extreme of each run's noisy profile would be
biased).  docs/results.md, "The flow as the experiments see it", uses these."""
from __future__ import annotations

import warnings

import numpy as np

__all__ = ["features", "overshoot", "fore_aft", "t1_concentration", "perturbed_extent",
           "plug_fraction", "strain_level", "t1_per_travel", "t1_half_distance",
           "centre_profile", "centre_rows",
           "FEATURES"]

#: the keys of features(), in the order the tables show them
FEATURES = ("far_field", "overshoot", "overshoot_at", "overshoot_vs_mean", "strain_fore_aft", "t1_fore_aft",
            "t1_near", "t1_near_downstream", "extent_up", "extent_down", "plug_fraction",
            "strain_level", "t1_per_travel", "t1_half_distance")


def _mean_se(v):
    v = np.asarray(v, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan")
    return float(v.mean()), float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else float("nan")


def _run_means_vx(F):
    """<v_x> of each run: its mean over the open area (boxes with data)."""
    vx = F.per_run["velocity"][..., 0]
    a = np.broadcast_to(F.area, vx.shape)
    ok = np.isfinite(vx) & (a > 0)
    return np.sum(np.where(ok, vx * a, 0), axis=(1, 2)) / np.sum(np.where(ok, a, 0), axis=(1, 2))


def centre_rows(F, geo):
    """The row(s) of boxes whose centre is nearest y = L_y / 2 (two when it lies on
    an edge between rows)."""
    dist = np.abs(F.y - geo.centre[1])
    return np.flatnonzero(dist <= dist.min() + 1e-9 * max(1.0, geo.box[1]))


def centre_profile(F, geo, far: float = 2.0) -> dict:
    """v_x along the centre line over its far-field value: each run's v_x in the
    centre row(s) divided by that run's mean over the boxes within `far` of the point
    farthest from the obstacle (|x - x_obs| >= L_x/2 - far: midway between the
    obstacle and its periodic image, the analogue of the experiments' velocity
    imposed upstream); the runs' mean and its standard error at the distances
    x - x_obs of the boxes' centres (NaN where fewer than half the runs, or fewer than
    two, have disks in the box: an emptied wake).  'far' is that far-field v_x over
    <v_x>, the mean over the open area, and 'v_far' the far-field v_x itself (each
    with its mean and standard error)."""
    rows = centre_rows(F, geo)
    line = F.per_run["velocity"][..., 0][:, rows, :].mean(axis=1)       # (runs, nx)
    x = F.x - geo.centre[0]
    ends = np.abs(x) >= geo.box[0] / 2 - far
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)      # boxes closed in every run
        v_far = np.nanmean(line[:, ends], axis=1)
        rel = line / v_far[:, None]
        n = np.sum(np.isfinite(rel), axis=0)
        enough = n >= max(2, (len(rel) + 1) // 2)
        mean = np.where(enough, np.nanmean(rel, axis=0), np.nan)
        se = np.nanstd(rel, axis=0, ddof=1) / np.sqrt(np.where(n > 1, n, np.nan))
        rel_m = line / _run_means_vx(F)[:, None]
        mean_m = np.where(enough, np.nanmean(rel_m, axis=0), np.nan)
        se_m = np.nanstd(rel_m, axis=0, ddof=1) / np.sqrt(np.where(n > 1, n, np.nan))
    return {"x": x, "v": mean, "v_err": se, "far": _mean_se(v_far / _run_means_vx(F)),
            "v_far": _mean_se(v_far), "v_mean": mean_m, "v_mean_err": se_m}


def overshoot(F, geo, over: str = "far") -> dict:
    """The largest v_x / v_far - 1 downstream of the obstacle on the centre line (v_far:
    the far-field centre-line velocity, centre_profile), within half the way from the
    obstacle's edge to the point farthest from it (beyond, the line runs towards the
    next image's upstream side), its standard error and its distance from the
    obstacle's edge.  over="mean": v_x / <v_x> - 1 instead (<v_x> the open area's
    mean velocity, the issue's first definition; in a narrow channel the fast gaps
    raise <v_x> above the centre line's far field)."""
    p = centre_profile(F, geo)
    v, e = (p["v"], p["v_err"]) if over == "far" else (p["v_mean"], p["v_mean_err"])
    R = geo.sigma_obs / 2
    reach = R + 0.5 * (geo.box[0] / 2 - R)
    down = (p["x"] > R) & (p["x"] <= reach) & np.isfinite(v)
    if not np.any(down):
        return {"value": float("nan"), "err": float("nan"), "at": float("nan")}
    k = np.flatnonzero(down)[np.argmax(v[down])]
    return {"value": float(v[k] - 1), "err": float(e[k]), "at": float(p["x"][k] - R)}


def _ring(F, geo, width):
    X, Y = np.meshgrid(F.x - geo.centre[0], F.y - geo.centre[1])
    r = np.hypot(X, Y)
    R = geo.sigma_obs / 2
    return (r > R) & (r < R + width), X


def _field(F, name):
    if name == "strain":
        U = F.per_run["strain"]
        return np.hypot(U[..., 0, 0], U[..., 0, 1])
    return F.per_run[name]


def fore_aft(F, geo, name: str, ring: float = 3.0) -> dict:
    """(down - up) / (down + up) of field `name` (strain: |U|) over the boxes of the
    ring R < r < R + ring downstream against their mirror images upstream; the mean
    and standard error over runs."""
    inring, X = _ring(F, geo, ring)
    f = _field(F, name)
    mirror = f[:, :, ::-1]                    # x -> L_x - x: boxes are symmetric about x_obs
    a = F.area
    down = inring & (X > 0)
    ok = np.isfinite(f) & np.isfinite(mirror) & down & (a > 0) & (a[:, ::-1] > 0)
    d = np.sum(np.where(ok, f * a, 0), axis=(1, 2))
    u = np.sum(np.where(ok, mirror * a[:, ::-1], 0), axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        asym = (d - u) / (d + u)
    m, e = _mean_se(asym)
    return {"value": m, "err": e}


def t1_concentration(F, geo, ring: float = 2.0) -> dict:
    """Per run the share of its T1s (rate x area) within R + ring of the obstacle's
    centre, and the downstream share of those; means and standard errors."""
    inring, X = _ring(F, geo, ring)
    t = np.where(np.isfinite(F.per_run["t1_rate"]), F.per_run["t1_rate"] * F.area, 0.0)
    total = t.sum(axis=(1, 2))
    near = np.where(inring, t, 0).sum(axis=(1, 2))
    down = np.where(inring & (X > 0), t, 0).sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        share, dshare = near / total, down / near
    return {"near": _mean_se(share), "downstream": _mean_se(dshare)}


def perturbed_extent(F, geo, tol: float = 0.1) -> dict:
    """How far from the obstacle's edge, upstream and downstream, the centre line's
    mean v_x / v_far (centre_profile) differs from 1 by more than tol and by 2
    standard errors (0 when nowhere; the distance of the farthest such box centre)."""
    p = centre_profile(F, geo)
    R = geo.sigma_obs / 2
    off = np.isfinite(p["v"]) & (np.abs(p["v"] - 1) > np.maximum(tol, 2 * np.nan_to_num(
        p["v_err"], nan=np.inf)))
    out = {}
    for side, sel in (("up", p["x"] < -R), ("down", p["x"] > R)):
        k = np.flatnonzero(off & sel)
        out[side] = float(np.max(np.abs(p["x"][k])) - R) if k.size else 0.0
    return out


def plug_fraction(F, geo, tol: float = 0.1) -> float:
    """The share of the open area where the mean velocity is the plug's: v_x / <v_x>
    within 1 +- tol and |v_y| / <v_x> below tol."""
    v = F.velocity
    vbar = float(np.nanmean(_run_means_vx(F)))
    ok = np.isfinite(v[..., 0]) & (F.area > 0)
    plug = ok & (np.abs(v[..., 0] / vbar - 1) < tol) & (np.abs(v[..., 1] / vbar) < tol)
    return float(F.area[plug].sum() / F.area[ok].sum())


def strain_level(F, geo, ring: float = 3.0) -> tuple:
    """Per run the area-weighted mean |U| over the ring R < r < R + ring; the mean and
    standard error over runs."""
    inring, _ = _ring(F, geo, ring)
    f = _field(F, "strain")
    ok = np.isfinite(f) & inring & (F.area > 0)
    a = np.broadcast_to(F.area, f.shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        lvl = np.sum(np.where(ok, f * a, 0), axis=(1, 2)) / np.sum(np.where(ok, a, 0), axis=(1, 2))
    return _mean_se(lvl)


def t1_half_distance(F, geo) -> tuple:
    """Per run the distance from the obstacle's edge within which half of its T1s
    (rate x area, boxes by their centres) occur; the mean and standard error."""
    X, Y = np.meshgrid(F.x - geo.centre[0], F.y - geo.centre[1])
    dist = np.hypot(X, Y).ravel() - geo.sigma_obs / 2
    order = np.argsort(dist, kind="stable")
    out = []
    for t in F.per_run["t1_rate"]:
        w = np.where(np.isfinite(t), t * F.area, 0.0).ravel()[order]
        if w.sum() <= 0:
            out.append(np.nan)
            continue
        c = np.cumsum(w)
        out.append(float(dist[order][np.searchsorted(c, 0.5 * c[-1])]))
    return _mean_se(out)


def t1_per_travel(F, geo) -> tuple:
    """Per run the T1s per area of the open channel and per mean diameter travelled:
    sum(t1_rate A) / (sum A <v_x>); the mean and standard error over runs."""
    t = np.where(np.isfinite(F.per_run["t1_rate"]), F.per_run["t1_rate"] * F.area, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        v = t.sum(axis=(1, 2)) / (F.area.sum() * _run_means_vx(F))
    return _mean_se(v)


def features(F, geo) -> dict:
    """{FEATURES key: (value, standard error)} (errors NaN where a feature has none)."""
    o = overshoot(F, geo)
    om = overshoot(F, geo, over="mean")
    t1 = t1_concentration(F, geo)
    ext = perturbed_extent(F, geo)
    sa, ta = fore_aft(F, geo, "strain"), fore_aft(F, geo, "t1_rate")
    nan = float("nan")
    return {"far_field": centre_profile(F, geo)["far"],
            "overshoot": (o["value"], o["err"]), "overshoot_at": (o["at"], nan),
            "overshoot_vs_mean": (om["value"], om["err"]),
            "strain_fore_aft": (sa["value"], sa["err"]), "t1_fore_aft": (ta["value"], ta["err"]),
            "t1_near": t1["near"], "t1_near_downstream": t1["downstream"],
            "extent_up": (ext["up"], nan), "extent_down": (ext["down"], nan),
            "plug_fraction": (plug_fraction(F, geo), nan),
            "strain_level": strain_level(F, geo), "t1_per_travel": t1_per_travel(F, geo),
            "t1_half_distance": t1_half_distance(F, geo)}
