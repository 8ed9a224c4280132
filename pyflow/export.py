"""Extended XYZ export for OVITO: ``python -m pyflow.export STORE.h5 TASK [-o OUT.xyz]
[--snapshots | --final]``.

One frame per snapshot (or the final state): the cell as Lattice (L_x, L_y, 1), pbc
"T F F" (periodic in x only), and per particle the species, the position (z = 0), the
radius (sigma_i / 2: OVITO draws particles by their Radius property) and the diameter.
x is wrapped into [0, L_x); the image counts are written too (unwrapped x = x + image L_x).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from . import store

__all__ = ["write_xyz", "export_task", "main"]


def write_xyz(fh, positions, diameters, box, time: float, image=None) -> None:
    """Append one extended-XYZ frame to an open text file."""
    pos = np.asarray(positions, dtype=np.float64)
    d = np.asarray(diameters, dtype=np.float64)
    n = len(pos)
    if pos.shape != (n, 2) or d.shape != (n,):
        raise ValueError(f"positions {pos.shape} and diameters {d.shape} do not match")
    L_x, L_y = (float(v) for v in box)
    img = np.zeros(n, dtype=np.int64) if image is None else np.asarray(image)
    x = np.mod(pos[:, 0], L_x)
    x[x >= L_x] = 0.0
    fh.write(f"{n}\n")
    fh.write(f'Lattice="{L_x!r} 0.0 0.0 0.0 {L_y!r} 0.0 0.0 0.0 1.0" '
             'Properties=species:S:1:pos:R:3:radius:R:1:diameter:R:1:image:I:1 '
             f'Time={time!r} pbc="T F F"\n')
    rows = np.column_stack([x, pos[:, 1], np.zeros(n), 0.5 * d, d])
    for r, k in zip(rows, img):
        fh.write(f"A {r[0]:.17g} {r[1]:.17g} 0 {r[3]:.17g} {r[4]:.17g} {int(k)}\n")


def export_task(store_path, task: str, out, final_only: bool = False) -> int:
    """Write a task's snapshots (or its final state) to `out`; returns the frames."""
    with store.open_ensemble(store_path) as ens:
        if task not in ens.tasks:
            raise KeyError(f"task {task!r} is not in {store_path}")
        g = ens.tasks[task]
        d, box = g["final/diameters"][()], g["final/box"][()]
        frames = []
        if not final_only:
            t = g["snapshots/t"][()]
            frames = [(g["snapshots/positions"][k], g["snapshots/image"][k], t[k])
                      for k in range(len(t))]
        if not frames:
            frames = [(g["final/positions"][()], g["final/image"][()],
                       float(g.attrs["t_end"]))]
        with open(out, "w", encoding="ascii") as fh:
            for pos, img, t in frames:
                write_xyz(fh, pos, d, box, float(t), img)
        return len(frames)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyflow.export", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("store")
    ap.add_argument("task", help="task id, e.g. c0000_r0000")
    ap.add_argument("-o", "--output", help="OUT.xyz (default: TASK.xyz)")
    ap.add_argument("--final", action="store_true", help="only the final state")
    a = ap.parse_args(argv)
    out = Path(a.output or f"{a.task}.xyz")
    try:
        n = export_task(a.store, a.task, out, final_only=a.final)
    except (KeyError, OSError, store.StoreError) as exc:
        print(f"pyflow.export: error: {exc}", file=sys.stderr)
        return 2
    print(f"{out}: {n} frame(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
