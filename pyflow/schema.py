"""One schema for every record the user writes: a frozen dataclass per TOML table
(and Params, the [model] table) whose fields carry their rule (type, range, unit,
doc) as field metadata, and one validator that reads them.

A field is declared with `key(...)`; `check_value` coerces and checks one value;
`check_record` runs every field of a constructed record (a __post_init__ calls it);
`read_table` builds a record from a TOML table, refusing unknown and missing keys.
Every error is an InvalidValue that carries the table and the key, so a caller
never parses a message to learn which key was wrong; `pyflow config --explain` and
the docs' key table read the same rules (pyflow.ensemble.keys).

>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class Window:
...     width: float = key(1.0, "float", lo=0.0, lo_open=True, unit="t0", doc="its width")
...     def __post_init__(self):
...         check_record(self, "window")
>>> read_table(Window, "window", {"width": 3})
Window(width=3.0)
>>> read_table(Window, "window", {"width": -3})
Traceback (most recent call last):
...
pyflow.schema.InvalidValue: [window] width = -3.0 is invalid: allowed range width > 0
"""
from __future__ import annotations

import math
from dataclasses import MISSING, Field, dataclass, field, fields
from typing import Any

__all__ = ["InvalidValue", "REQUIRED", "Rule", "key", "rule", "rules", "check_value",
           "check_record", "read_table", "toml_text"]


class InvalidValue(ValueError):
    """A value outside its rule; table and key name where it was given (table is ''
    for a record built in Python, e.g. Params(phi=-1))."""

    def __init__(self, message: str, table: str = "", key: str = ""):
        super().__init__(message)
        self.table, self.key = table, key


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: the default of a key the user must give
REQUIRED: Any = _Required()

_KINDS = ("int", "float", "bool", "str", "floats", "choice", "choices", "names")


@dataclass(frozen=True)
class Rule:
    """A key's rule.  kind: int, float, bool, str, floats (a list of numbers), choice
    (one of `choices`), choices (one of them or a list of distinct ones: a scan),
    names (a list of names, or a list of such lists).  lo / hi bound a number (open:
    excluded); optional: None is allowed (absent); allowed: the range as told to the
    user (made from lo, hi and choices when empty); scannable: a [model] list is a
    scan; canon: whether the resume check reads it ('always', 'changed': only when
    not at its default, 'never')."""

    kind: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()
    optional: bool = False
    allowed: str = ""
    unit: str = ""
    doc: str = ""
    scannable: bool = False
    canon: str = "always"

    def __post_init__(self):
        if self.kind not in _KINDS:
            raise ValueError(f"Rule kind {self.kind!r}: allowed {_KINDS}")

    def range_text(self, name: str) -> str:
        """The allowed range as the errors and the docs tell it."""
        if self.allowed:
            return self.allowed
        if self.choices:
            text = ", ".join(repr(c) for c in self.choices)
            return text + (" (or a list of them: a scan)" if self.kind == "choices" else "")
        parts = []
        if self.lo is not None:
            parts.append(f"{name} {'>' if self.lo_open else '>='} {self.lo:g}")
        if self.hi is not None:
            parts.append(f"{name} {'<' if self.hi_open else '<='} {self.hi:g}")
        if self.lo is not None and self.hi is not None:
            return (f"{self.lo:g} {'<' if self.lo_open else '<='} {name} "
                    f"{'<' if self.hi_open else '<='} {self.hi:g}")
        return parts[0] if parts else f"any {self.kind}"


def key(default=REQUIRED, kind: str = "float", **rule_fields) -> Field:
    """A dataclass field with its Rule (see Rule for the keywords)."""
    r = Rule(kind, **rule_fields)
    return field(default=default, metadata={"rule": r})


def rule(f: Field) -> Rule:
    return f.metadata["rule"]


def rules(cls) -> list[tuple[Field, Rule]]:
    """The fields of a schema record with their rules, in the table's order."""
    return [(f, rule(f)) for f in fields(cls) if "rule" in f.metadata]


def _where(table: str, name: str) -> str:
    return f"[{table}] {name}" if table else name


def check_value(table: str, name: str, value, r: Rule):
    """The value coerced to the rule's kind (int to float, ...); InvalidValue naming
    [table] name, the value and the allowed range otherwise."""
    where, allowed = _where(table, name), r.range_text(name)

    def bad(why: str = ""):
        return InvalidValue(f"{where} = {value!r} is invalid: allowed range {allowed}"
                            + (f" ({why})" if why else ""), table, name)

    if value is None and r.optional:
        return None
    if r.kind == "bool":
        if not isinstance(value, bool):
            raise bad()
        return value
    if r.kind in ("int", "float"):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad("an integer" if r.kind == "int" else "a real number")
        if r.kind == "int":
            if isinstance(value, float):
                if not value.is_integer():
                    raise bad("an integer")
                value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise bad("finite")
        if r.lo is not None and (value < r.lo or (r.lo_open and value == r.lo)):
            raise bad()
        if r.hi is not None and (value > r.hi or (r.hi_open and value == r.hi)):
            raise bad()
        return value
    if r.kind in ("str", "choice"):
        if not isinstance(value, str) or (r.choices and value not in r.choices):
            raise bad()
        return value
    if r.kind == "choices":
        items = value if isinstance(value, list) else [value]
        if not items or any(not isinstance(v, str) or v not in r.choices for v in items) \
                or len(set(items)) != len(items):
            raise bad("a list without repeats" if isinstance(value, list) else "")
        return value
    if r.kind == "floats":
        if not isinstance(value, (list, tuple)):
            raise bad("a list of numbers")
        item = Rule("float", r.lo, r.hi, r.lo_open, r.hi_open)
        return [check_value(table, name, v, item) for v in value]
    if r.kind == "names":
        groups = value
        if isinstance(groups, list) and groups and all(isinstance(g, str) for g in groups):
            groups = [groups]                      # one group written as a flat list
        if not isinstance(groups, list) or not all(
                isinstance(g, list) and all(isinstance(k, str) for k in g) for g in groups):
            raise bad()
        return groups
    raise AssertionError(r.kind)


def check_record(record, table: str = "") -> None:
    """Check and coerce every field of a frozen record in place (its __post_init__)."""
    for f, r in rules(type(record)):
        value = getattr(record, f.name)
        if value is REQUIRED:
            raise InvalidValue(f"{_where(table, f.name)}: missing (required)", table, f.name)
        object.__setattr__(record, f.name, check_value(table, f.name, value, r))


def read_table(cls, table: str, data):
    """The record of a TOML table (a dict; None or absent: every default), refusing
    a non-table, unknown keys and missing required keys, each naming the key."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise InvalidValue(f"[{table}] must be a table", table)
    names = [f.name for f, _ in rules(cls)]
    for k in data:
        if k not in names:
            raise InvalidValue(f"[{table}] {k}: unknown key; allowed keys are "
                               f"{sorted(names)}", table, k)
    for f, _ in rules(cls):
        if f.default is REQUIRED and f.name not in data:
            raise InvalidValue(f"[{table}] {f.name}: missing (required)", table, f.name)
    try:
        return cls(**data)
    except InvalidValue as exc:
        if exc.table or not exc.key:
            raise
        raise InvalidValue(f"[{table}] {exc}", table, exc.key) from None


def toml_text(value) -> str:
    """A default as written in TOML ('-' for none, 'required')."""
    if value is REQUIRED:
        return "required"
    if value is None or value is MISSING:
        return "-"
    if isinstance(value, bool):
        return "true" if value else "false"
    return f'"{value}"' if isinstance(value, str) else repr(value)
