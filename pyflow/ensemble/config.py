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
[monitor] wall_tol, obstacle_tol, energy_jump (run-time monitors, pyflow/engine/numerics.py).
[search]  f_ext = [low, high] (the bracket), rel_width, runs, max_drives, screen: a drive search
          for f_c on every line of the [model] scan instead of a fixed [model] f_ext
          (pyflow/ensemble/search.py); [run] realizations is then [search] runs.
[scan]    together = ["N", "sigma_obs"] (or a list of such groups): the [model] lists of
          a group are stepped together, value i with value i, instead of crossed (an
          obstacle-size scan at a fixed channel width pairs each sigma_obs with its N).

Each table is a schema record (pyflow/ensemble/tables.py: every key's type, range,
unit and meaning; `pyflow config --explain KEY` prints them), the [model] scan's cells
are made and checked in pyflow/ensemble/scan.py, and this module joins them: the
checks across keys and the EnsembleConfig.  Unknown keys, wrong types and invalid
values raise ConfigError, whose table and key attributes name the key; the check runs
before anything is written.
"""
from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field

import numpy as np

from ..engine.numerics import CG_MAXITER, Monitor, Numerics
from ..engine.params import Params
from ..engine.stability import check_dt, wall_bound
from ..schema import InvalidValue, read_table
from ..store.layout import task_id
from .arrest import ArrestRule
from .search import SearchSpec
from .scan import check_cells, check_together, scan_cells, split_scan
from .tables import TABLES, ConfigError, ConfigWarning, RunTable, ScanTable, SearchTable

__all__ = ["ConfigError", "ConfigWarning", "EnsembleConfig", "Task", "DEFAULT_CONFIG", "load_config",
           "parse_config"]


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

    def numerics(self, method: str | None = None) -> Numerics:
        """The numerical options of a run with this method (None: the config's single
        method): [run] skin, stability, cg_maxiter and [monitor]."""
        return Numerics(skin=self.skin, method=method or self.method or self.methods[0],
                        stability=self.stability, cg_maxiter=self.cg_maxiter,
                        monitor=Monitor.of(self.monitor))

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


def _multiple_of_dt(key: str, t: float, cells, allow_zero=False) -> None:
    for p in cells:
        n = t / p.dt
        if abs(n - round(n)) > 1e-9 * max(1.0, abs(n)) or (round(n) < 1 and not allow_zero):
            raise ConfigError(f"[run] {key} = {t!r} must be a positive whole number of steps "
                              f"dt = {p.dt!r}", "run", key)


def parse_config(text: str, warn: bool = False) -> EnsembleConfig:
    """The config of `text` (ConfigError naming the key if it is invalid); warn: emit a
    ConfigWarning for a valid config that is probably not what the user means (a run
    about to start; reading a stored config stays quiet).

    Each table is read by its schema record (pyflow.ensemble.tables: every key's type
    and range), then the checks that join keys run: the scan's cells, the run's times
    against every dt, the stability of dt, the arrest window against the sampling.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config is not valid TOML: {exc}") from None
    unknown = sorted(set(data) - set(TABLES))
    if unknown:
        raise ConfigError(f"unknown table(s) {unknown}: allowed "
                          + ", ".join(f"[{t}]" for t in TABLES))
    for t in ("model", "run"):
        if not isinstance(data.get(t), dict):
            raise ConfigError(f"the config needs a [{t}] table", t)
    try:
        return _parse(text, data, warn)
    except ConfigError:
        raise
    except InvalidValue as exc:                  # a record's rule: it names the key
        table = exc.table or "model"
        msg = str(exc) if exc.table else f"[model] {exc}"
        raise ConfigError(msg, table, exc.key) from None


def _parse(text: str, data: dict, warn: bool) -> EnsembleConfig:
    search = _search_spec(data)
    model, run_data = dict(data["model"]), dict(data["run"])
    if search is not None:
        _search_clashes(model, run_data)
        run_data["realizations"] = search.runs
        # the lines are checked at the bracket's high end (the largest step dt f_ext)
        model["f_ext"] = search.f_hi
    run = read_table(RunTable, "run", run_data)
    scan, fixed = split_scan(model)
    groups = check_together(read_table(ScanTable, "scan", data.get("scan")).groups, scan)
    cells = scan_cells(scan, fixed, groups)
    check_cells(cells, warn)
    snaps = _snapshots(run, cells)
    _check_numerics(run, cells)
    given = data.get("monitor", {})
    mon = read_table(Monitor, "monitor", given)
    rule = read_table(ArrestRule, "arrest", data.get("arrest"))
    _check_window(rule, run.energy_every)
    if search is not None:
        fixed.pop("f_ext")
        cells = [p.replace(f_ext=search.f_lo) for p in cells]
    methods = run.methods
    scanned = isinstance(run.method, list)
    return EnsembleConfig(text=text, scan=scan, fixed=fixed, realizations=run.realizations,
                          t_max=run.t_max, seed=run.seed, energy_every=run.energy_every,
                          snapshot_times=tuple(snaps), checkpoint_every=run.checkpoint_every,
                          skin=run.skin, arrest=rule,
                          cells=tuple(p for p in cells for _ in methods),
                          method=None if scanned else methods[0], stability=run.stability,
                          monitor={k: getattr(mon, k) for k in given},
                          cg_maxiter=run.cg_maxiter, methods=methods, method_scan=scanned,
                          search=search)


def _snapshots(run: RunTable, cells) -> list[float]:
    """The snapshot times (snapshot_every resolved), checked against t_max and dt."""
    if run.snapshot_times is not None and run.snapshot_every is not None:
        raise ConfigError("[run] snapshot_times and snapshot_every: give one of them", "run",
                          "snapshot_every")
    if run.snapshot_every is not None:
        _multiple_of_dt("snapshot_every", run.snapshot_every, cells)
        k = int(math.floor(run.t_max / run.snapshot_every + 1e-9))
        snaps = [run.snapshot_every * i for i in range(1, k + 1)]
    else:
        snaps = run.snapshot_times or []
    for t in snaps:
        if not 0 <= t <= run.t_max:
            raise ConfigError(f"[run] snapshot_times: {t!r} outside the allowed range "
                              f"0 <= t <= t_max = {run.t_max!r}", "run", "snapshot_times")
        _multiple_of_dt("snapshot_times", t, cells, allow_zero=True)
    if sorted(set(snaps)) != list(snaps):
        raise ConfigError("[run] snapshot_times must be increasing without repeats", "run",
                          "snapshot_times")
    for key in ("t_max", "energy_every", "checkpoint_every"):
        _multiple_of_dt(key, getattr(run, key), cells)
    return snaps


def _check_numerics(run: RunTable, cells) -> None:
    """The method against the seed-code sub-step, and dt's stability (the same check
    Simulation makes, pyflow.engine.stability.check_dt, before any task runs)."""
    if any(m != "euler" for m in run.methods) and any(p.boundary_substep for p in cells):
        raise ConfigError(f"[run] method = {run.method!r} with [model] boundary_substep = "
                          "true: the seed-code sub-step scheme is defined for method = "
                          "'euler' only", "run", "method")
    if run.stability == "error":
        for p in cells:
            try:
                check_dt(p, {"dt_wall": wall_bound(p)}, "error", soft=False,
                         hint=" ([run] stability = 'off' to run anyway)")
            except InvalidValue as exc:
                raise ConfigError(f"[model] {exc}", "model", exc.key) from None


def _check_window(rule: ArrestRule, energy_every: float) -> None:
    if rule.window < energy_every * 2:
        raise ConfigError(f"[arrest] window = {rule.window!r}: allowed range >= 2 energy_every "
                          f"= {2 * energy_every!r} (the window needs samples)", "arrest",
                          "window")
    samples_per_window = rule.window / energy_every
    if abs(samples_per_window - round(samples_per_window)) > 1e-9:
        raise ConfigError(f"[arrest] window = {rule.window!r} must be a whole number of "
                          f"energy_every = {energy_every!r}", "arrest", "window")


def _search_clashes(model: dict, run: dict) -> None:
    if "f_ext" in model:
        raise ConfigError("[model] f_ext and [search]: the search chooses the drives "
                          "within [search] f_ext = [low, high]; give one of them", "model",
                          "f_ext")
    if "realizations" in run:
        raise ConfigError("[run] realizations and [search]: a search runs [search] runs "
                          "realizations at each drive it probes; remove [run] "
                          "realizations", "run", "realizations")


def _search_spec(data) -> SearchSpec | None:
    """The [search] table (None without one): its record, then the bracket and the
    budget checked together (errors name the key and the range)."""
    if "search" not in data:
        return None
    t = read_table(SearchTable, "search", data["search"])
    br = t.f_ext
    bad = f"[search] f_ext = {data['search']['f_ext']!r}"
    if len(br) != 2:
        raise ConfigError(f"{bad}: expected the bracket [low, high] (two drives)", "search",
                          "f_ext")
    lo, hi = br
    if not lo > 0:
        raise ConfigError(f"{bad}: allowed range 0 < low < high (a log-axis search needs "
                          "positive drives)", "search", "f_ext")
    if not hi > lo:
        raise ConfigError(f"{bad}: an empty or reversed bracket; allowed range 0 < low < "
                          "high", "search", "f_ext")
    if t.screen is not None and not t.screen <= t.runs:
        raise ConfigError(f"[search] screen = {t.screen!r}: allowed range 1 <= screen <= runs "
                          f"= {t.runs!r} (the runs a new drive gets first)", "search", "screen")
    spec = SearchSpec(float(lo), float(hi), t.rel_width, t.runs, t.max_drives, t.screen)
    if spec.top > 99_999:
        raise ConfigError(f"{bad} with rel_width = {t.rel_width!r}: {spec.top + 1} drive grid "
                          "points; allowed at most 100000 (a narrower bracket or a larger "
                          "rel_width)", "search", "f_ext")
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
