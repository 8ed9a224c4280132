"""``python -m pyflow.ensemble check OUT.h5 [--set-aside] [--json]``: is every file of a
store intact (pyflow.store.integrity)?

Reads every file whole: the index, each finished task, each checkpoint segment and the
search record, verifying their digests and array checksums.  Prints one line per
damaged file and a count per kind; exit code 0 when nothing is damaged, 1 when anything
is (2: the store cannot be found).  --set-aside renames the damaged files to
NAME.damaged and rewrites the index without them: rerunning the run's command then
computes those tasks again (docs/store.md, "Integrity").
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .. import store

__all__ = ["check_parser", "check_command"]


def check_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m pyflow.ensemble check",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("store", help="OUT.h5")
    ap.add_argument("--set-aside", action="store_true",
                    help="rename the damaged files to NAME.damaged and drop them from the "
                         "index, so that a rerun of the run's command recomputes them")
    ap.add_argument("--json", action="store_true", help="one record per file, as JSON")
    return ap


def check_command(argv) -> int:
    a = check_parser().parse_args(argv)
    out = Path(a.store)
    if not out.exists():
        print(f"check: {out}: no such file", file=sys.stderr)
        return 2
    checks = store.check_store(out, full=True)
    bad = [c for c in checks if c.damaged]
    if a.json:
        print(json.dumps([{"file": str(c.file), "kind": c.kind, "problem": c.problem,
                           "checksummed": c.checksummed} for c in checks], indent=1))
    else:
        for c in bad:
            print(f"damaged {c.kind}: {c.file} ({c.problem})")
        kinds = {}
        for c in checks:
            k = kinds.setdefault(c.kind, [0, 0, 0])
            k[0] += 1
            k[1] += c.damaged
            k[2] += (not c.damaged) and not c.checksummed
        for kind, (n, nb, unver) in kinds.items():
            extra = f", {unver} without checksums (written before them: read, unverified)" \
                if unver else ""
            print(f"{kind}: {n} file(s), {nb} damaged{extra}")
        if not bad:
            print(f"{out}: every file intact")
    if bad and a.set_aside:
        index_bad = any(c.kind == "index" for c in bad)
        moved = store.set_aside(out, [c.file for c in bad if c.kind != "index"])
        print(f"set aside {len(moved)} file(s) as NAME.damaged; rerun the run's command to "
              "compute their tasks again" + ("; the index itself is damaged: restore it "
                                             "from a copy" if index_bad else ""))
    elif bad:
        print(f"rerun with --set-aside to drop them from the store, then rerun the run's "
              "command to compute their tasks again", file=sys.stderr)
    return 1 if bad else 0
