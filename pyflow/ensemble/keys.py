"""What every key of CONFIG.toml means: `pyflow config --explain KEY` and the key
table of docs/ensemble.md read it.  Every key, its type, default, range, unit and
meaning come from the rule its table's record declares (pyflow/ensemble/tables.py,
Params for [model]): the parser checks the same rules."""
from __future__ import annotations

from dataclasses import dataclass

from ..schema import Rule, rules, toml_text
from .tables import SCENE_RULE, TABLES

__all__ = ["Key", "KEYS", "explain", "find", "key_table"]


@dataclass(frozen=True)
class Key:
    table: str
    name: str
    kind: str            # int, float, bool, str, list
    default: str         # as written in TOML ("required", "-" when absent by default)
    allowed: str
    unit: str
    doc: str
    scannable: bool = False

    @property
    def full(self) -> str:
        return f"[{self.table}] {self.name}"


#: how the docs name each rule kind
_KIND = {"int": "int", "float": "float", "bool": "bool", "str": "str", "choice": "str",
         "choices": "str", "floats": "list", "names": "list"}


def _key(table: str, name: str, default, r: Rule, scannable: bool = False) -> Key:
    return Key(table, name, _KIND[r.kind], toml_text(default), r.range_text(name), r.unit,
               r.doc, scannable or r.scannable)


def _keys() -> list[Key]:
    out = []
    for table, cls in TABLES.items():
        for f, r in rules(cls):
            out.append(_key(table, f.name, f.default, r, scannable=table == "model"))
        if table == "model":
            out.append(_key("model", "scene", None, SCENE_RULE))
    return out


#: every key of CONFIG.toml
KEYS: tuple[Key, ...] = tuple(_keys())


def find(query: str) -> list[Key]:
    """The keys a query names: "phi", "t_max", "run.t_max", "[run] t_max"."""
    q = query.strip().replace("[", "").replace("]", " ").replace(".", " ").split()
    if len(q) == 2:
        return [k for k in KEYS if (k.table, k.name) == (q[0], q[1])]
    if len(q) == 1:
        return [k for k in KEYS if k.name == q[0]]
    return []


def explain(query: str) -> str:
    """The text `pyflow config --explain` prints; ValueError naming the known keys.

    >>> print(explain("run.t_max"))
    [run] t_max  (float)
      the runs' length
      allowed: > 0, whole steps of dt
      default: required    unit: t0
    """
    hits = find(query)
    if not hits:
        names = ", ".join(sorted({k.name for k in KEYS}))
        raise ValueError(f"no config key {query!r}; the keys: {names}")
    blocks = []
    for k in hits:
        blocks.append("\n".join([
            f"{k.full}  ({k.kind}{', scannable: a list is a scan' if k.scannable else ''})",
            f"  {k.doc}",
            f"  allowed: {k.allowed}",
            f"  default: {k.default}" + (f"    unit: {k.unit}" if k.unit else "")]))
    return "\n\n".join(blocks)


def key_table() -> str:
    """The markdown table of every key (docs/ensemble.md carries it)."""
    rows = ["| key | type | default | allowed | unit | meaning |",
            "| --- | --- | --- | --- | --- | --- |"]
    for k in KEYS:
        rows.append(f"| `{k.full}` | {k.kind} | {k.default} | {k.allowed} | {k.unit} | "
                    f"{k.doc} |")
    return "\n".join(rows)
