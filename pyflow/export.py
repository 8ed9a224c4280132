"""Extended XYZ export for OVITO: ``python -m pyflow.export STORE.h5 TASK [-o OUT.xyz]
[--final]``.

One frame per snapshot (or the final state): the cell as Lattice (L_x, L_y, 1), and per
particle the species, the position (z = 0), the radius (sigma_i / 2: OVITO draws
particles by their Radius property), the diameter and the periods crossed. The channel
is periodic in x only: pbc "T F F", x wrapped into [0, L_x), one column `image`
(unwrapped x = x + image L_x). The bulk box (walls = false) is periodic in y too:
pbc "T T F", y wrapped into [0, L_y) as well, and a second column `image_y`
(unwrapped y = y + image_y L_y). OVITO takes the cell as 3D unless told
(docs/analysis.md, Export). Reads the store through pyflow.store.open only.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from . import store

__all__ = ["write_xyz", "export_task", "main"]


def _wrap(v: np.ndarray, img: np.ndarray, L: float) -> tuple[np.ndarray, np.ndarray]:
    """v wrapped into [0, L) and the image count moved by the periods taken off, so
    that v + img L is unchanged (a no-op, bit for bit, on values already inside)."""
    k = np.floor(v / L)
    w = v - k * L
    up = w >= L                     # v just below 0: v + L rounds to L itself
    w[up] -= L
    k[up] += 1
    return w, img + k.astype(np.int64)


def write_xyz(fh, positions, diameters, box, time: float, image=None, image_y=None,
              periodic_y: bool = False) -> None:
    """Append one extended-XYZ frame to an open text file. periodic_y (the bulk box):
    pbc "T T F", y wrapped and an image_y column; else pbc "T F F" (the channel)."""
    pos = np.asarray(positions, dtype=np.float64)
    d = np.asarray(diameters, dtype=np.float64)
    n = len(pos)
    if pos.shape != (n, 2) or d.shape != (n,):
        raise ValueError(f"positions {pos.shape} and diameters {d.shape} do not match")
    if image_y is not None and not periodic_y:
        raise ValueError("image_y is given but periodic_y is False: the channel has no "
                         "periods in y")
    L_x, L_y = (float(v) for v in box)
    zeros = np.zeros(n, dtype=np.int64)
    x, ix = _wrap(pos[:, 0].copy(), zeros if image is None else np.asarray(image), L_x)
    y, iy = pos[:, 1], zeros
    if periodic_y:
        y, iy = _wrap(pos[:, 1].copy(), zeros if image_y is None else np.asarray(image_y),
                      L_y)
    cols = "image:I:1:image_y:I:1" if periodic_y else "image:I:1"
    fh.write(f"{n}\n")
    fh.write(f'Lattice="{L_x!r} 0.0 0.0 0.0 {L_y!r} 0.0 0.0 0.0 1.0" '
             f'Properties=species:S:1:pos:R:3:radius:R:1:diameter:R:1:{cols} '
             f'Time={time!r} pbc="{"T T F" if periodic_y else "T F F"}"\n')
    for xi, yi, di, kx, ky in zip(x, y, d, ix, iy):
        tail = f" {int(ky)}" if periodic_y else ""
        fh.write(f"A {xi:.17g} {yi:.17g} 0 {0.5 * di:.17g} {di:.17g} {int(kx)}{tail}\n")


def export_task(store_path, task: str, out, final_only: bool = False) -> int:
    """Write a task's snapshots (or its final state) to `out`; returns the frames."""
    with store.open(store_path) as ens:
        rec = ens[task]                 # KeyError naming the store and some task ids
        fin = rec.final
        bulk = rec.geometry.periodic_y
        frames = []
        if not final_only:
            s = rec.snapshots
            frames = [(s.positions[k], s.image[k], s.image_y[k], s.t[k])
                      for k in range(len(s))]
        if not frames:
            frames = [(fin.positions, fin.image, fin.image_y, rec.t_end)]
        with open(out, "w", encoding="ascii") as fh:
            for pos, img, img_y, t in frames:
                write_xyz(fh, pos, fin.diameters, fin.box, float(t), img,
                          img_y if bulk else None, periodic_y=bulk)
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
        # a KeyError's str() quotes its message: print the message itself
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"pyflow.export: error: {msg}", file=sys.stderr)
        return 2
    print(f"{out}: {n} frame(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
