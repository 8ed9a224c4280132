"""The [model] scan: its lists, how they combine ([scan] together), the parameter
cells they make, and what about a cell would make every one of its tasks fail,
refused before anything runs (errors: ConfigError naming the key)."""
from __future__ import annotations

import itertools
import json
import math
import warnings
from dataclasses import fields

import numpy as np

from ..engine.geometry import channel_box
from ..engine.params import SCENES, Params
from ..schema import check_value
from .tables import SCENE_RULE, ConfigError, ConfigWarning

__all__ = ["split_scan", "check_together", "scan_combos", "scan_cells", "check_cells"]


def _fails_almost_always(N: int, delta: float) -> bool:
    """A Gaussian sample of N diameters 1 + delta z has a diameter <= 0 with probability
    1 - Phi(1/delta)^N (pyflow.engine.geometry.diameters; its rescaling to exact moments
    moves this little): above 0.999 every task of a cell would fail."""
    return delta > _delta_max(N, 0.999)


def _delta_max(N: int, p_fail: float) -> float:
    """The delta at which a sample of N diameters fails with probability p_fail."""
    from scipy.special import ndtri
    return 1.0 / float(ndtri((1.0 - p_fail) ** (1.0 / N)))


def check_together(groups: list[list[str]], scan: dict) -> list[list[str]]:
    """Check the groups of [scan] together against the [model] scan: each at least two
    scanned keys (lists) of one length; no key twice (ConfigError naming the key)."""
    seen = set()
    for g in groups:
        if len(g) < 2:
            raise ConfigError(f"[scan] together: the group {g!r} needs at least two keys",
                              "scan", "together")
        for k in g:
            if k not in scan:
                raise ConfigError(f"[scan] together: {k!r} is not a scanned [model] key "
                                  f"(a list); scanned keys are {sorted(scan)}", "scan",
                                  "together")
            if k in seen:
                raise ConfigError(f"[scan] together: {k!r} is in more than one group",
                                  "scan", "together")
            seen.add(k)
        lengths = {k: len(scan[k]) for k in g}
        if len(set(lengths.values())) > 1:
            raise ConfigError(f"[scan] together = {g!r}: the lists must have one length "
                              f"(value i goes with value i); their lengths are {lengths}",
                              "scan", "together")
    return groups


def scan_combos(scan: dict, groups: list[list[str]]):
    """The cells' scanned values, {key: value}: the Cartesian product over the axes, an
    axis being a key alone or a [scan] together group (stepped as one), in the order
    the keys are written, the last varying fastest."""
    axes, grouped = [], {k: g for g in groups for k in g}
    for k in scan:                       # a group sits where its first-written key is
        g = grouped.get(k, [k])
        if g not in axes:
            axes.append(g)
    for idx in itertools.product(*(range(len(scan[g[0]])) for g in axes)):
        yield {k: scan[k][i] for g, i in zip(axes, idx) for k in g}


def split_scan(model: dict) -> tuple[dict, dict]:
    """[model] as (scan: the keys given as lists, fixed: the others), refusing unknown
    keys, empty or repeating lists and a scene beside its own switches."""
    known = [f.name for f in fields(Params)] + ["scene"]
    scan, fixed = {}, {}
    for key, value in model.items():
        if key not in known:
            raise ConfigError(f"[model] {key}: unknown key; allowed keys are {known}",
                              "model", key)
        if isinstance(value, list):
            if not value:
                raise ConfigError(f"[model] {key} = []: a scan needs at least one value",
                                  "model", key)
            if len(set(map(repr, value))) != len(value):
                raise ConfigError(f"[model] {key} = {value!r}: repeated values", "model", key)
            scan[key] = value
        else:
            fixed[key] = value
    if "scene" in model:
        check_value("model", "scene", model["scene"], SCENE_RULE)
        clash = sorted(set(model) & set(SCENES["paper"]))
        if clash:
            raise ConfigError(f"[model] scene and {', '.join(clash)}: give the scene or "
                              "its switches, not both", "model", "scene")
    return scan, fixed


def scan_cells(scan: dict, fixed: dict, groups) -> list[Params]:
    """The scan's parameter cells, in order; the same parameters twice are refused."""
    cells, seen = [], set()
    for combo in scan_combos(scan, groups):
        values = {**fixed, **combo}
        if "scene" in values:
            values.update(SCENES[values.pop("scene")])
        p = Params(**values)
        ident = json.dumps(p.identity(), sort_keys=True)
        if ident in seen:
            raise ConfigError(f"[model] the scan gives the same parameters twice ({ident}): "
                              "values that differ only in type (1 and 1.0) are one value",
                              "model")
        seen.add(ident)
        cells.append(p)
    return cells


def check_cells(cells, warn: bool) -> None:
    """What would make every task of a cell fail, refused before any runs: too wide a
    size distribution, a drive against -x, an obstacle that does not fit; a warning
    for a channel the obstacle leaves single file."""
    for p in cells:
        if p.delta > 0 and p.N < 2:
            raise ConfigError(f"[model] delta = {p.delta!r} needs N >= 2 (N = {p.N})",
                              "model", "delta")
        if p.delta > 0 and _fails_almost_always(p.N, p.delta):
            raise ConfigError(
                f"[model] delta = {p.delta!r}: at N = {p.N} almost every realization draws "
                "a non-positive diameter (a Gaussian sample of N diameters of mean 1 and "
                f"std delta), so every task would fail; allowed range delta <= "
                f"{_delta_max(p.N, 0.999):.3g} (more than 1 in 1000 samples valid), and "
                f"delta <= {_delta_max(p.N, 0.01):.3g} for fewer than 1% failed tasks",
                "model", "delta")
        if p.f_ext < 0:
            raise ConfigError(f"[model] f_ext = {p.f_ext!r}: allowed range f_ext >= 0 (the "
                              "drive points along +x; every reduction reads the flow that "
                              "way)", "model", "f_ext")
        # the box depends on the sample only through sum sigma^2 = N (1 + delta^2)
        try:
            box = channel_box(p, np.full(p.N, math.sqrt(1.0 + p.delta**2)))
        except ValueError as exc:
            raise ConfigError(f"[model] {exc}", "model", "sigma_obs") from None
        gap = 0.5 * (box[1] - 2.0 * (p.w if p.walls else 0.0) - p.sigma_obs)
        if warn and p.sigma_obs > 0 and p.walls and gap < 1.0:
            warnings.warn(ConfigWarning(
                f"[model] sigma_obs = {p.sigma_obs!r} at N = {p.N}, phi = {p.phi!r}: the "
                f"obstacle leaves {gap:.2f} mean diameters to each wall (L_y = "
                f"{box[1]:.3g}): the flow past it is single file, not the paper's "
                "channel flow; raise N or lower sigma_obs"), stacklevel=4)
