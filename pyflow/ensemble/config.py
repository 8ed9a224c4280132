"""Ensemble configuration: a TOML file with [model], [run] and [arrest] tables.

[model]   any Params field; a list is a scan over its values (Cartesian product, in
          the order the keys are written).  scene = "paper" | "seed_code" (or a list)
          sets the three seed-code switches at once (pyflow.engine.params.SCENES).
[run]     realizations, t_max, seed, energy_every, snapshot_times | snapshot_every,
          checkpoint_every, skin (all times in t0 units; each must be a whole number
          of steps dt, for every dt of the scan).
          method ('euler' | 'heun', or a list of them: a scan, cells = model cells x
          methods, the method varying fastest; a model cell's tasks get the same seeds
          under every method), stability ('error' | 'warn' | 'off'), cg_maxiter
          (the friction solve's iteration bound, b > 0 only; default 1000).
[arrest]  window, energy_rtol, disp_tol, flow_vfrac (see pyflow/ensemble/arrest.py).
[monitor] wall_tol, obstacle_tol, energy_jump (run-time monitors, pyflow/engine/simulation.py).
[search]  f_ext = [low, high] (the bracket), rel_width, runs, max_drives, screen: a drive search
          for f_c on every line of the [model] scan instead of a fixed [model] f_ext
          (pyflow/ensemble/search.py); [run] realizations is then [search] runs.
[scan]    together = ["N", "sigma_obs"] (or a list of such groups): the [model] lists of
          a group are stepped together, value i with value i, instead of crossed (an
          obstacle-size scan at a fixed channel width pairs each sigma_obs with its N).

Unknown keys, wrong types and invalid values raise ConfigError naming the key; the
check runs before anything is written.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field, fields

import numpy as np

from .arrest import ArrestRule
from ..engine.geometry import channel_box
from ..engine.params import Params
from ..engine.simulation import CG_MAXITER, METHODS
from ..store.layout import task_id
from .search import SearchSpec

__all__ = ["ConfigError", "ConfigWarning", "EnsembleConfig", "Task", "DEFAULT_CONFIG", "load_config",
           "parse_config"]


class ConfigError(ValueError):
    """An invalid ensemble configuration; the message names the key."""


class ConfigWarning(UserWarning):
    """A valid configuration that is probably not what the user means."""


#: the embedded default: a small yield-drag scan at the paper's phi = 1.2 (smaller
#: t_max than the paper's study; its time on 2 ranks: docs/ensemble.md)
DEFAULT_CONFIG = """\
# pyflow default ensemble: a small yield-drag scan of the paper's system (N = 900,
# phi = 1.2, delta = 0.15, sigma_obs = 10, dt = 0.1) at three drives, four realizations
# each, up to t = 5e4 (the paper classifies at 1e5: runs/yield_drag_full.toml).
# Its time on 2 ranks: docs/ensemble.md (arrested runs stop early, flowing ones run to
# t_max).
[model]
phi = 1.2
f_ext = [1e-5, 1e-4, 1e-3]

[run]
realizations = 4
t_max = 50000.0
seed = 2024
energy_every = 10.0
snapshot_times = []
checkpoint_every = 10000.0

[arrest]
window = 1000.0
energy_rtol = 1e-10
disp_tol = 1e-7
flow_vfrac = 0.05
"""

_RUN_KEYS = {
    "realizations": int, "t_max": float, "seed": int, "energy_every": float,
    "snapshot_times": list, "snapshot_every": float, "checkpoint_every": float,
    "skin": float, "method": "method", "stability": str, "cg_maxiter": int,
}
_RUN_DEFAULTS = {"snapshot_times": None, "snapshot_every": None, "skin": 0.3,
                 "method": "euler", "stability": "error", "cg_maxiter": CG_MAXITER}
_MONITOR_KEYS = {"wall_tol": float, "obstacle_tol": float, "energy_jump": float}
_ARREST_KEYS = {"window": float, "energy_rtol": float, "disp_tol": float, "flow_vfrac": float}
_SEARCH_KEYS = {"f_ext": list, "rel_width": float, "runs": int, "max_drives": int,
                "screen": int}
_SEARCH_DEFAULTS = {"rel_width": 0.1, "runs": 12, "max_drives": 12}


@dataclass(frozen=True)
class Task:
    """One realization of one parameter cell."""

    index: int                 # position in the ensemble's task list
    cell: int                  # index of the parameter cell in the scan
    realization: int
    params: Params
    seed_entropy: int
    seed_key: tuple[int, int]  # SeedSequence spawn key: (cell hash, realization)
    method: str = "euler"      # the integrator ([run] method): not part of the seed

    @property
    def task_id(self) -> str:
        return task_id(self.cell, self.realization)

    def seed_sequence(self) -> np.random.SeedSequence:
        return np.random.SeedSequence(self.seed_entropy, spawn_key=self.seed_key)


@dataclass(frozen=True)
class EnsembleConfig:
    text: str                                   # the TOML text (stored with the results)
    scan: dict[str, list]                       # scanned model keys -> values
    fixed: dict[str, object]                    # other model keys given
    realizations: int
    t_max: float
    seed: int
    energy_every: float
    snapshot_times: tuple[float, ...]
    checkpoint_every: float
    skin: float
    arrest: ArrestRule
    cells: tuple[Params, ...] = field(repr=False)
    #: the method of every run; None with a method scan (then see cell_methods)
    method: str | None = "euler"
    stability: str = "error"
    monitor: dict = field(default_factory=dict)
    cg_maxiter: int = CG_MAXITER
    #: the methods of [run] method, in order, and whether they are a scan (a list)
    methods: tuple[str, ...] = ("euler",)
    method_scan: bool = False
    #: the drive search ([search]); None for a fixed scan.  With a search, `cells` are
    #: the searched lines (their f_ext is the bracket's low end, a placeholder) and a
    #: line's drives become its cells as the search picks them (search_task)
    search: SearchSpec | None = None

    @property
    def cell_methods(self) -> tuple[str, ...]:
        """The method of every cell (cells = model cells x methods, method fastest)."""
        return tuple(self.methods[c % len(self.methods)] for c in range(len(self.cells)))

    def tasks(self) -> list[Task]:
        """Every task of a fixed scan (a searched config's tasks are chosen as the
        search goes: search_task)."""
        if self.search is not None:
            return []
        out = []
        for c, (p, method) in enumerate(zip(self.cells, self.cell_methods)):
            key = _cell_hash(p)          # the model cell's: the same under every method
            for r in range(self.realizations):
                out.append(Task(len(out), c, r, p, self.seed, (key, r), method))
        return out

    def steps(self, p: Params, t: float) -> int:
        return int(round(t / p.dt))

    def search_cell(self, line: int, drive: int) -> int:
        """The cell index of a searched line's `drive`-th distinct drive."""
        return line * self.search.max_drives + drive

    def search_task(self, line: int, drive: int, i: int, r: int) -> Task:
        """Realization r at grid index i, the line's `drive`-th distinct drive: seeded
        as a fixed scan's task of the same parameters (cell hash, r)."""
        p = self.cells[line].replace(f_ext=self.search.drive(i))
        c = self.search_cell(line, drive)
        return Task(c * 100_000 + r, c, r, p, self.seed, (_cell_hash(p), r),
                    self.cell_methods[line])


#: the numerical choices a realization does not depend on: a cell's seed reads its
#: identity with these at their defaults, so a scan of dt (or cg_tol) runs the same
#: initial states (docs/convergence.md pairs verdicts across them).  dt = 0.1 is the
#: default, so stores made before this rule keep their seeds.
SEED_FREE = ("dt", "cg_tol")


def _cell_hash(p: Params) -> int:
    """A stable 32-bit identity of the physical parameters (for the seed): a task
    keeps its seed when other values are added to the scan, and under every dt,
    cg_tol and method (SEED_FREE)."""
    base = Params()
    p = p.replace(**{k: getattr(base, k) for k in SEED_FREE})
    text = json.dumps(p.identity(), sort_keys=True)
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


def _fails_almost_always(N: int, delta: float) -> bool:
    """A Gaussian sample of N diameters 1 + delta z has a diameter <= 0 with probability
    1 - Phi(1/delta)^N (pyflow.engine.geometry.diameters; its rescaling to exact moments
    moves this little): above 0.999 every task of a cell would fail."""
    return delta > _delta_max(N, 0.999)


def _delta_max(N: int, p_fail: float) -> float:
    """The delta at which a sample of N diameters fails with probability p_fail."""
    from scipy.special import ndtri
    return 1.0 / float(ndtri((1.0 - p_fail) ** (1.0 / N)))


def _together(data: dict, scan: dict) -> list[list[str]]:
    """The groups of [scan] together (ConfigError naming the key): each a list of at
    least two [model] keys that are scanned (lists) of one length; no key twice."""
    t = _table(data, "scan", {"together"})
    groups = t.get("together", [])
    if isinstance(groups, list) and groups and all(isinstance(g, str) for g in groups):
        groups = [groups]                       # one group written as a flat list
    if not isinstance(groups, list) or not all(
            isinstance(g, list) and all(isinstance(k, str) for k in g) for g in groups):
        raise ConfigError(f"[scan] together = {t.get('together')!r}: allowed a list of "
                          "[model] key names, or a list of such lists")
    seen = set()
    for g in groups:
        if len(g) < 2:
            raise ConfigError(f"[scan] together: the group {g!r} needs at least two keys")
        for k in g:
            if k not in scan:
                raise ConfigError(f"[scan] together: {k!r} is not a scanned [model] key "
                                  f"(a list); scanned keys are {sorted(scan)}")
            if k in seen:
                raise ConfigError(f"[scan] together: {k!r} is in more than one group")
            seen.add(k)
        lengths = {k: len(scan[k]) for k in g}
        if len(set(lengths.values())) > 1:
            raise ConfigError(f"[scan] together = {g!r}: the lists must have one length "
                              f"(value i goes with value i); their lengths are {lengths}")
    return groups


def _scan_combos(scan: dict, groups: list[list[str]]):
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


def _table(data: dict, name: str, allowed) -> dict:
    """An optional table of the config ({} when absent); ConfigError when it is not a
    table or has a key outside `allowed` (the message names the key)."""
    t = data.get(name, {})
    if not isinstance(t, dict):
        raise ConfigError(f"[{name}] must be a table")
    for key in t:
        if key not in allowed:
            raise ConfigError(f"[{name}] {key}: unknown key; allowed keys are "
                              f"{sorted(allowed)}")
    return t


def _typed(table: str, key: str, value, kind):
    where = f"[{table}] {key}"
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: expected an integer")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} = {value!r}: expected a number")
        if not math.isfinite(value):
            raise ConfigError(f"{where} = {value!r}: expected a finite number")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: expected a string")
        return value
    if kind == "method":                       # a string, or a list of them (a scan)
        names = value if isinstance(value, list) else [value]
        if not names or any(not isinstance(n, str) or n not in METHODS for n in names) \
                or len(set(names)) != len(names):
            raise ConfigError(f"{where} = {value!r}: allowed {', '.join(map(repr, METHODS))} "
                              "or a list of them without repeats")
        return value
    if kind is list:
        if not isinstance(value, list):
            raise ConfigError(f"{where} = {value!r}: expected a list of numbers")
        return [_typed(table, key, v, float) for v in value]
    raise AssertionError(kind)


def _multiple_of_dt(key: str, t: float, cells, allow_zero=False) -> None:
    for p in cells:
        n = t / p.dt
        if abs(n - round(n)) > 1e-9 * max(1.0, abs(n)) or (round(n) < 1 and not allow_zero):
            raise ConfigError(f"[run] {key} = {t!r} must be a positive whole number of steps "
                              f"dt = {p.dt!r}")


# Long on purpose: one block per table and key, read top to bottom as the config's
# specification (every check names its key); splitting it would hide that order.
def parse_config(text: str, warn: bool = False) -> EnsembleConfig:
    """The config of `text` (ConfigError naming the key if it is invalid); warn: emit a
    ConfigWarning for a valid config that is probably not what the user means (a run
    about to start; reading a stored config stays quiet)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config is not valid TOML: {exc}") from None
    unknown = sorted(set(data) - {"model", "run", "arrest", "monitor", "search", "scan"})
    if unknown:
        raise ConfigError(f"unknown table(s) {unknown}: allowed [model], [run], [arrest], "
                          "[monitor], [search], [scan]")
    for t in ("model", "run"):
        if not isinstance(data.get(t), dict):
            raise ConfigError(f"the config needs a [{t}] table")
    search = _parse_search(data)
    if search is not None:
        if "f_ext" in data["model"]:
            raise ConfigError("[model] f_ext and [search]: the search chooses the drives "
                              "within [search] f_ext = [low, high]; give one of them")
        if "realizations" in data["run"]:
            raise ConfigError("[run] realizations and [search]: a search runs [search] runs "
                              "realizations at each drive it probes; remove [run] "
                              "realizations")
        data["run"] = {**data["run"], "realizations": search.runs}
        # the lines are checked at the bracket's high end (the largest step dt f_ext)
        data["model"] = {**data["model"], "f_ext": search.f_hi}

    # [model]
    from ..engine.params import SCENES
    known = [f.name for f in fields(Params)] + ["scene"]
    model = data["model"]
    scan, fixed = {}, {}
    if "scene" in model:
        names = model["scene"] if isinstance(model["scene"], list) else [model["scene"]]
        bad = [n for n in names if not isinstance(n, str) or n not in SCENES]
        if bad:
            raise ConfigError(f"[model] scene = {model['scene']!r}: allowed "
                              f"{sorted(SCENES)} (or a list of them)")
        clash = sorted(set(model) & set(SCENES["paper"]))
        if clash:
            raise ConfigError(f"[model] scene and {', '.join(clash)}: give the scene or "
                              "its switches, not both")
    for key, value in model.items():
        if key not in known:
            raise ConfigError(f"[model] {key}: unknown key; allowed keys are {known}")
        if isinstance(value, list):
            if not value:
                raise ConfigError(f"[model] {key} = []: a scan needs at least one value")
            if len(set(map(repr, value))) != len(value):
                raise ConfigError(f"[model] {key} = {value!r}: repeated values")
            scan[key] = value
        else:
            fixed[key] = value
    cells = []
    for combo in _scan_combos(scan, _together(data, scan)):
        values = {**fixed, **combo}
        if "scene" in values:
            values.update(SCENES[values.pop("scene")])
        try:
            cells.append(Params(**values))
        except (ValueError, TypeError) as exc:
            key = str(exc).split(" ", 1)[0]
            raise ConfigError(f"[model] {key}: {exc}") from None

    seen = {}
    for p in cells:
        key = json.dumps(p.identity(), sort_keys=True)
        if key in seen:
            raise ConfigError(f"[model] the scan gives the same parameters twice ({key}): "
                              "values that differ only in type (1 and 1.0) are one value")
        seen[key] = p
        if p.delta > 0 and p.N < 2:
            raise ConfigError(f"[model] delta = {p.delta!r} needs N >= 2 (N = {p.N})")
        if p.delta > 0 and _fails_almost_always(p.N, p.delta):
            raise ConfigError(
                f"[model] delta = {p.delta!r}: at N = {p.N} almost every realization draws "
                "a non-positive diameter (a Gaussian sample of N diameters of mean 1 and "
                f"std delta), so every task would fail; allowed range delta <= "
                f"{_delta_max(p.N, 0.999):.3g} (more than 1 in 1000 samples valid), and "
                f"delta <= {_delta_max(p.N, 0.01):.3g} for fewer than 1% failed tasks")
        if p.f_ext < 0:
            raise ConfigError(f"[model] f_ext = {p.f_ext!r}: allowed range f_ext >= 0 (the "
                              "drive points along +x; every reduction reads the flow that "
                              "way)")
        # the box depends on the sample only through sum sigma^2 = N (1 + delta^2)
        try:
            box = channel_box(p, np.full(p.N, math.sqrt(1.0 + p.delta**2)))
        except ValueError as exc:
            raise ConfigError(f"[model] {exc}") from None
        gap = 0.5 * (box[1] - 2.0 * (p.w if p.walls else 0.0) - p.sigma_obs)
        if warn and p.sigma_obs > 0 and p.walls and gap < 1.0:
            import warnings
            warnings.warn(ConfigWarning(
                f"[model] sigma_obs = {p.sigma_obs!r} at N = {p.N}, phi = {p.phi!r}: the "
                f"obstacle leaves {gap:.2f} mean diameters to each wall (L_y = "
                f"{box[1]:.3g}): the flow past it is single file, not the paper's "
                "channel flow; raise N or lower sigma_obs"), stacklevel=2)

    # [run]
    run = data["run"]
    for key in run:
        if key not in _RUN_KEYS:
            raise ConfigError(f"[run] {key}: unknown key; allowed keys are {sorted(_RUN_KEYS)}")
    for key in ("realizations", "t_max", "seed", "energy_every", "checkpoint_every"):
        if key not in run:
            raise ConfigError(f"[run] {key}: missing (required)")
    r = {k: _typed("run", k, v, _RUN_KEYS[k]) for k, v in run.items()}
    r = {**_RUN_DEFAULTS, **r}
    if r["realizations"] < 1:
        raise ConfigError(f"[run] realizations = {r['realizations']}: allowed range >= 1")
    if r["seed"] < 0:
        raise ConfigError(f"[run] seed = {r['seed']}: allowed range >= 0")
    if r["cg_maxiter"] < 1:
        raise ConfigError(f"[run] cg_maxiter = {r['cg_maxiter']}: allowed range >= 1")
    for key in ("t_max", "energy_every", "checkpoint_every", "skin"):
        if not r[key] > 0:
            raise ConfigError(f"[run] {key} = {r[key]!r}: allowed range > 0")
    if r["snapshot_times"] is not None and r["snapshot_every"] is not None:
        raise ConfigError("[run] snapshot_times and snapshot_every: give one of them")
    if r["snapshot_every"] is not None:
        if not r["snapshot_every"] > 0:
            raise ConfigError(f"[run] snapshot_every = {r['snapshot_every']!r}: allowed "
                              "range > 0")
        _multiple_of_dt("snapshot_every", r["snapshot_every"], cells)
        k = int(math.floor(r["t_max"] / r["snapshot_every"] + 1e-9))
        snaps = [r["snapshot_every"] * i for i in range(1, k + 1)]
    else:
        snaps = r["snapshot_times"] or []
    for t in snaps:
        if not 0 <= t <= r["t_max"]:
            raise ConfigError(f"[run] snapshot_times: {t!r} outside the allowed range "
                              f"0 <= t <= t_max = {r['t_max']!r}")
        _multiple_of_dt("snapshot_times", t, cells, allow_zero=True)
    if sorted(set(snaps)) != list(snaps):
        raise ConfigError("[run] snapshot_times must be increasing without repeats")
    for key in ("t_max", "energy_every", "checkpoint_every"):
        _multiple_of_dt(key, r[key], cells)
    methods = tuple(r["method"]) if isinstance(r["method"], list) else (r["method"],)
    if r["stability"] not in ("error", "warn", "off"):
        raise ConfigError(f"[run] stability = {r['stability']!r}: allowed 'error', 'warn', "
                          "'off'")
    if any(m != "euler" for m in methods) and any(p.boundary_substep for p in cells):
        raise ConfigError(f"[run] method = {r['method']!r} with [model] boundary_substep = "
                          "true: the seed-code sub-step scheme is defined for method = "
                          "'euler' only")
    if r["stability"] == "error":
        for p in cells:
            harmonic = p.K > 0 and (p.walls or p.sigma_obs_eff > 0)
            bound = 2 * p.zeta / p.K if harmonic else math.inf
            if abs(p.f_ext) * p.dt / p.zeta > 0.5:
                raise ConfigError(
                    f"[model] dt = {p.dt!r}, f_ext = {p.f_ext!r}: a free disk moves "
                    f"{abs(p.f_ext) * p.dt / p.zeta:.3g} mean diameters per step (more than "
                    f"0.5: contacts are not resolved); a safe value is dt = "
                    f"{0.1 * p.zeta / abs(p.f_ext):.3g} ([run] stability = 'off' to run anyway)")
            if p.dt >= bound:
                raise ConfigError(
                    f"[model] dt = {p.dt!r} is at or above the stability bound of the "
                    f"harmonic walls and obstacle 2 zeta / K = {bound:.4g} (K = {p.K!r}); a "
                    f"safe value is {0.5 * bound:.3g} ([run] stability = 'off' to run anyway)")

    mon = _table(data, "monitor", _MONITOR_KEYS)
    for key, value in mon.items():
        v = _typed("monitor", key, value, float)
        if v < 0:
            raise ConfigError(f"[monitor] {key} = {v!r}: allowed range >= 0 (0: off)")
        mon[key] = v

    # [arrest]
    a = _table(data, "arrest", _ARREST_KEYS)
    a = {k: _typed("arrest", k, v, float) for k, v in a.items()}
    try:
        rule = ArrestRule(**a)
    except ValueError as exc:
        raise ConfigError(f"[arrest] {exc}") from None
    if rule.window < r["energy_every"] * 2:
        raise ConfigError(f"[arrest] window = {rule.window!r}: allowed range >= 2 energy_every "
                          f"= {2 * r['energy_every']!r} (the window needs samples)")
    samples_per_window = rule.window / r["energy_every"]
    if abs(samples_per_window - round(samples_per_window)) > 1e-9:
        raise ConfigError(f"[arrest] window = {rule.window!r} must be a whole number of "
                          f"energy_every = {r['energy_every']!r}")

    if search is not None:
        fixed.pop("f_ext")
        cells = [p.replace(f_ext=search.f_lo) for p in cells]
    return EnsembleConfig(text=text, scan=scan, fixed=fixed, realizations=r["realizations"],
                          t_max=r["t_max"], seed=r["seed"], energy_every=r["energy_every"],
                          snapshot_times=tuple(snaps), checkpoint_every=r["checkpoint_every"],
                          skin=r["skin"], arrest=rule,
                          cells=tuple(p for p in cells for _ in methods),
                          method=None if isinstance(r["method"], list) else methods[0],
                          stability=r["stability"], monitor=dict(mon),
                          cg_maxiter=r["cg_maxiter"], methods=methods,
                          method_scan=isinstance(r["method"], list), search=search)


def _parse_search(data) -> SearchSpec | None:
    """The [search] table (None without one); errors name the key and the range."""
    if "search" not in data:
        return None
    t = _table(data, "search", _SEARCH_KEYS)
    if "f_ext" not in t:
        raise ConfigError("[search] f_ext: missing (required): the bracket [low, high] of "
                          "drives to search, e.g. f_ext = [1e-6, 1e-2]")
    v = {**_SEARCH_DEFAULTS, **{k: _typed("search", k, x, _SEARCH_KEYS[k])
                                for k, x in t.items()}}
    br = v["f_ext"]
    if len(br) != 2:
        raise ConfigError(f"[search] f_ext = {t['f_ext']!r}: expected the bracket [low, high] "
                          "(two drives)")
    lo, hi = br
    if not lo > 0:
        raise ConfigError(f"[search] f_ext = {t['f_ext']!r}: allowed range 0 < low < high "
                          "(a log-axis search needs positive drives)")
    if not hi > lo:
        raise ConfigError(f"[search] f_ext = {t['f_ext']!r}: an empty or reversed bracket; "
                          "allowed range 0 < low < high")
    if not 0 < v["rel_width"] < 1:
        raise ConfigError(f"[search] rel_width = {v['rel_width']!r}: allowed range 0 < "
                          "rel_width < 1 (0.1: f_c to +-10%)")
    if v["runs"] < 1:
        raise ConfigError(f"[search] runs = {v['runs']!r}: allowed range >= 1")
    if v["max_drives"] < 2:
        raise ConfigError(f"[search] max_drives = {v['max_drives']!r}: allowed range >= 2 "
                          "(the bracket's two ends)")
    screen = v.get("screen")
    if screen is not None and not 1 <= screen <= v["runs"]:
        raise ConfigError(f"[search] screen = {screen!r}: allowed range 1 <= screen <= runs "
                          f"= {v['runs']!r} (the runs a new drive gets first)")
    spec = SearchSpec(float(lo), float(hi), v["rel_width"], v["runs"], v["max_drives"],
                      screen)
    if spec.top > 99_999:
        raise ConfigError(f"[search] f_ext = {t['f_ext']!r} with rel_width = "
                          f"{v['rel_width']!r}: {spec.top + 1} drive grid points; allowed "
                          "at most 100000 (a narrower bracket or a larger rel_width)")
    return spec


def load_config(path: str | None, warn: bool = True) -> EnsembleConfig:
    """The config of the file `path` (None: the default), as a run reads it."""
    if path is None:
        return parse_config(DEFAULT_CONFIG, warn)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise ConfigError(f"cannot read config {path}: {exc.strerror}") from None
    return parse_config(text, warn)
