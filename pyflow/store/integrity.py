"""Is every file of a store intact?  (`python -m pyflow.ensemble check OUT.h5`, and the
quick check a resume makes.)

A file is damaged when it does not open as HDF5 (truncated: a node lost power on a file
system that did not honour fsync), when an attribute set or a text dataset fails its
SHA-256 digest, or when an array fails its fletcher32 checksum on reading (flipped bytes:
bit rot, a bad copy).  Files written before checksums existed open and read as before
and are reported as unverified, not as damaged.

A damaged file is never read as data.  set_aside() renames it to NAME.damaged (kept for
inspection, no longer part of the store) and rewrites the index without it, so the next
run of the same command computes it again: a finished task from its start, a task in
flight from its last intact checkpoint segment (the damaged segment and the later ones
are set aside together).  The search record is derived from the task files and is
rewritten at the search's next decision.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import h5py

from .layout import DIGEST, DamagedFile, StoreError, parts_dir, verify_attrs
from .writer import merge

__all__ = ["FileCheck", "check_file", "check_store", "set_aside", "set_aside_damaged"]

_SEGMENT = re.compile(r"^ckpt_(c\d{4,}_r\d{4,})\.(\d+)\.h5$")


@dataclass(frozen=True)
class FileCheck:
    """One file of a store: its kind ('index', 'task', 'checkpoint', 'search'), what is
    wrong with it (None: intact) and whether it carries checksums (False: written before
    they existed, read but unverified)."""

    file: Path
    kind: str
    problem: str | None
    checksummed: bool

    @property
    def damaged(self) -> bool:
        return self.problem is not None


def _kind(f: Path, index: Path) -> str:
    if f == index:
        return "index"
    if f.name == "search.h5":
        return "search"
    return "checkpoint" if f.name.startswith("ckpt_") else "task"


def check_file(f, kind: str = "task", full: bool = True) -> FileCheck:
    """Open f, verify every digest and (full) read every array (which checks its
    fletcher32 sum); external links (the index's tasks) are not followed."""
    f = Path(f)
    sums = [False]

    def visit(name, obj):
        verify_attrs(obj, f)
        sums[0] = sums[0] or DIGEST in obj.attrs
        if isinstance(obj, h5py.Dataset):
            sums[0] = sums[0] or obj.fletcher32
            if full:
                obj[()]
    try:
        with h5py.File(f, "r") as fh:
            verify_attrs(fh, f)
            sums[0] = DIGEST in fh.attrs
            if kind == "task" and "task" not in fh:
                raise DamagedFile(f, "no /task group")
            fh.visititems(visit)
    except DamagedFile as exc:
        return FileCheck(f, kind, str(exc).split(" is damaged ", 1)[-1].strip("()"), sums[0])
    except (OSError, KeyError, ValueError, StoreError) as exc:
        return FileCheck(f, kind, f"{type(exc).__name__}: {exc}", sums[0])
    return FileCheck(f, kind, None, sums[0])


def check_store(path, full: bool = True) -> list[FileCheck]:
    """Every file of the store: the index, then the parts folder's task, checkpoint
    and search files, each checked (full: every array read)."""
    path = Path(path)
    out = []
    if path.exists():
        out.append(check_file(path, "index", full))
    d = parts_dir(path)
    for f in sorted(d.glob("*.h5")) if d.exists() else []:
        out.append(check_file(f, _kind(f, path), full))
    return out


def set_aside(path, files) -> list[Path]:
    """Rename each file to NAME.damaged (NAME.damaged.1, ... if taken) and rewrite the
    index without them; a checkpoint segment takes the later segments of its task with
    it (they continue the damaged one).  Returns the files set aside."""
    path = Path(path)
    todo = {Path(f) for f in files}
    for f in list(todo):
        m = _SEGMENT.match(f.name)
        if m:
            for g in parts_dir(path).glob(f"ckpt_{m.group(1)}.*.h5"):
                gm = _SEGMENT.match(g.name)
                if gm and int(gm.group(2)) > int(m.group(2)):
                    todo.add(g)
    moved = []
    for f in sorted(todo):
        if f == path or not f.exists():
            continue
        dst = f.with_name(f.name + ".damaged")
        k = 0
        while dst.exists():
            k += 1
            dst = f.with_name(f"{f.name}.damaged.{k}")
        f.rename(dst)
        moved.append(f)
    if moved and path.exists():
        merge(path, rewrite=True)
    return moved


def set_aside_damaged(path) -> list[FileCheck]:
    """The check a resume makes before it reads the store: every task file opened and
    its attributes verified (its arrays are verified when read, and by check), every
    checkpoint segment and the search record read whole; the damaged ones are set
    aside.  Returns their checks (the index is not touched: a damaged index is
    reported by the reader)."""
    d = parts_dir(path)
    bad = []
    for f in sorted(d.glob("*.h5")) if d.exists() else []:
        kind = _kind(f, Path(path))
        c = check_file(f, kind, full=kind != "task")
        if c.damaged:
            bad.append(c)
    set_aside(path, [c.file for c in bad])
    return bad
