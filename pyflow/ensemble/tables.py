"""The config's tables as schema records (pyflow.schema): [model] is Params (plus
`scene`), [run] RunTable, [arrest] ArrestRule, [monitor] Monitor, [search]
SearchTable, [scan] ScanTable.  Each field's rule (type, range, unit, doc) is the one
definition that the parser checks, `pyflow config --explain` prints and the docs' key
table shows (pyflow.ensemble.keys)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..engine.numerics import Monitor, Numerics
from ..engine.params import SCENES, Params
from ..schema import REQUIRED, InvalidValue, Rule, check_record, key, rule
from .arrest import ArrestRule

__all__ = ["ConfigError", "ConfigWarning", "RunTable", "SearchTable", "ScanTable", "SCENE_RULE", "TABLES"]


class ConfigError(InvalidValue):
    """An invalid ensemble configuration; the message names the key, and table and key
    carry it (pyflow.schema.InvalidValue)."""


class ConfigWarning(UserWarning):
    """A valid configuration that is probably not what the user means."""


def _like(cls, name: str, **changes):
    """A field with the default and rule of cls's field `name` (changes: to the rule):
    one definition for a key that two records carry."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    return dataclasses.field(default=f.default,
                             metadata={"rule": dataclasses.replace(rule(f), **changes)})


_STEPS = "whole steps of dt"


@dataclass(frozen=True)
class RunTable:
    """[run]: the runs' lengths, sampling and seeds, and the numerical options
    (Numerics' skin, method, stability, cg_maxiter)."""

    realizations: int = key(REQUIRED, "int", lo=1, doc=(
        "realizations per parameter cell (not with [search]: a probe runs [search] runs)"))
    t_max: float = key(REQUIRED, lo=0.0, lo_open=True, allowed=f"> 0, {_STEPS}", unit="t0",
                       doc="the runs' length")
    seed: int = key(REQUIRED, "int", lo=0, doc="with each task's identity, seeds its "
                                               "realization")
    energy_every: float = key(REQUIRED, lo=0.0, lo_open=True, allowed=f"> 0, {_STEPS}",
                              unit="t0", doc="sampling interval of the traces (energy, "
                                             "drag, velocity, ...)")
    snapshot_times: list | None = key(
        None, "floats", optional=True, allowed=f"increasing times in [0, t_max], {_STEPS}",
        unit="t0", doc="positions stored at these times (give this or snapshot_every)",
        canon="never")
    snapshot_every: float | None = key(
        None, lo=0.0, lo_open=True, optional=True, allowed=f"> 0, {_STEPS}", unit="t0",
        doc="positions stored every this much time", canon="never")
    checkpoint_every: float = key(REQUIRED, lo=0.0, lo_open=True, allowed=f"> 0, {_STEPS}",
                                  unit="t0", doc="a running task's state is saved this often "
                                                 "(resume after a kill)")
    skin: float = _like(Numerics, "skin")
    method: str | list = _like(Numerics, "method", kind="choices", scannable=False)
    stability: str = _like(Numerics, "stability")
    cg_maxiter: int = _like(Numerics, "cg_maxiter")

    def __post_init__(self):
        check_record(self, "run")

    @property
    def methods(self) -> tuple[str, ...]:
        """[run] method as a tuple (a list is a scan)."""
        return tuple(self.method) if isinstance(self.method, list) else (self.method,)


@dataclass(frozen=True)
class SearchTable:
    """[search]: a drive search for f_c on every line of the [model] scan
    (pyflow.ensemble.search); its cross-checks are config's _search_spec."""

    f_ext: list = key(REQUIRED, "floats", allowed="[low, high], 0 < low < high",
                      unit="eps / sigma-bar", doc="the drive search's bracket (replaces "
                                                  "[model] f_ext)")
    rel_width: float = key(0.1, lo=0.0, hi=1.0, lo_open=True, hi_open=True, allowed=(
        "0 < rel_width < 1 (0.1: f_c to +-10%)"), doc=(
        "stop when f_c's 95% interval lies within f_c (1 +- rel_width)"))
    runs: int = key(12, "int", lo=1, doc="realizations at each probed drive")
    max_drives: int = key(12, "int", lo=2, allowed=">= 2 (the bracket's two ends)",
                          doc="the budget of probes per search")
    screen: int | None = key(None, "int", lo=1, optional=True, allowed="1 to runs", doc=(
        "a new drive gets this many runs first; the rest only near f_c or on mixed "
        "verdicts"))

    def __post_init__(self):
        check_record(self, "search")


@dataclass(frozen=True)
class ScanTable:
    """[scan]: how the [model] lists combine."""

    together: list | None = key(None, "names", optional=True, allowed=(
        "a list of [model] key names, scanned lists of one length (or a list of such "
        "groups)"), doc=(
        "step those lists as one instead of crossing them"))

    def __post_init__(self):
        check_record(self, "scan")

    @property
    def groups(self) -> list[list[str]]:
        """The groups (none: every list crossed)."""
        return self.together or []


#: [model] scene, the one [model] key that is not a Params field
SCENE_RULE = Rule("choices", choices=tuple(SCENES), allowed='"paper" or "seed_code" (or a '
                  'list)', doc="sets the three seed-code switches at once (docs/model.md)",
                  scannable=True)

#: every table and its record, in the order the docs list them
TABLES = {"model": Params, "run": RunTable, "arrest": ArrestRule, "monitor": Monitor,
          "search": SearchTable, "scan": ScanTable}
