"""Extended XYZ export for OVITO: ``python -m pyflow.export STORE.h5 TASK [-o OUT.xyz]
[--final] [--no-scene] [--digits D]``; ``-o OUT.xyz.gz`` writes it gzip-compressed
(OVITO reads .gz directly).

One frame per snapshot (or the final state): the cell as Lattice (L_x, L_y, 1), and per
particle the species, the position (z = 0), the radius (sigma_i / 2: OVITO draws
particles by their Radius property), the diameter and the periods crossed. The channel
is periodic in x only: pbc "T F F", x wrapped into [0, L_x), one column `image`
(unwrapped x = x + image L_x). The bulk box (walls = false) is periodic in y too:
pbc "T T F", y wrapped into [0, L_y) as well, and a second column `image_y`
(unwrapped y = y + image_y L_y). OVITO takes the cell as 3D unless told
(docs/analysis.md, Export). Reads the store through pyflow.store.open only.

The scene rides along (unless --no-scene): after the N disks (species A, indices 0 to
N - 1 as in the store), the obstacle as one particle of species O at the centre with
the radius its force acts on, and each wall as a row of beads of species W, diameter
w, one every w along y = w/2 and L_y - w/2 (the layers in which the walls push).
--digits sets the significant digits of positions and sizes (17: exact round trip).
"""
from __future__ import annotations

import argparse
import gzip
import sys
from pathlib import Path

import numpy as np

from . import store

__all__ = ["write_xyz", "export_task", "scene_particles", "main"]


def _wrap(v: np.ndarray, img: np.ndarray, L: float) -> tuple[np.ndarray, np.ndarray]:
    """v wrapped into [0, L) and the image count moved by the periods taken off, so
    that v + img L is unchanged (a no-op, bit for bit, on values already inside)."""
    k = np.floor(v / L)
    w = v - k * L
    up = w >= L                     # v just below 0: v + L rounds to L itself
    w[up] -= L
    k[up] += 1
    return w, img + k.astype(np.int64)


def scene_particles(geo) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(species, positions (M, 2), diameters (M,)) of the obstacle and the walls."""
    L_x, L_y = geo.box
    species, pos, d = [], [], []
    if geo.sigma_obs > 0:
        species.append("O")
        pos.append(geo.centre)
        d.append(geo.sigma_obs)
    if not geo.periodic_y and geo.w > 0:
        k = max(1, int(round(L_x / geo.w)))
        xs = (np.arange(k) + 0.5) * (L_x / k)
        for y in (geo.w / 2, L_y - geo.w / 2):
            species += ["W"] * k
            pos += [(x, y) for x in xs]
            d += [geo.w] * k
    return species, np.asarray(pos, dtype=np.float64).reshape(-1, 2), np.asarray(d, float)


def write_xyz(fh, positions, diameters, box, time: float, image=None, image_y=None,
              periodic_y: bool = False, scene=None, digits: int = 17) -> None:
    """Append one extended-XYZ frame to an open text file. periodic_y (the bulk box):
    pbc "T T F", y wrapped and an image_y column; else pbc "T F F" (the channel).
    scene: (species, positions, diameters) of extra particles after the disks
    (scene_particles), image 0."""
    if not (isinstance(digits, int) and 3 <= digits <= 17):
        raise ValueError(f"digits = {digits!r}: allowed range 3 to 17")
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
    species = ["A"] * n
    if scene is not None and len(scene[0]):
        species = species + list(scene[0])
        x = np.concatenate([x, scene[1][:, 0]])
        y = np.concatenate([y, scene[1][:, 1]])
        d = np.concatenate([d, scene[2]])
        pad = np.zeros(len(scene[0]), dtype=np.int64)
        ix, iy = np.concatenate([ix, pad]), np.concatenate([iy, pad])
    fh.write(f"{len(species)}\n")
    fh.write(f'Lattice="{L_x!r} 0.0 0.0 0.0 {L_y!r} 0.0 0.0 0.0 1.0" '
             f'Properties=species:S:1:pos:R:3:radius:R:1:diameter:R:1:{cols} '
             f'Time={time!r} pbc="{"T T F" if periodic_y else "T F F"}"\n')
    g = f".{digits}g"
    for sp, xi, yi, di, kx, ky in zip(species, x, y, d, ix, iy):
        tail = f" {int(ky)}" if periodic_y else ""
        fh.write(f"{sp} {xi:{g}} {yi:{g}} 0 {0.5 * di:{g}} {di:{g}} {int(kx)}{tail}\n")


def export_task(store_path, task: str, out, final_only: bool = False, scene: bool = True,
                digits: int = 17) -> int:
    """Write a task's snapshots (or its final state) to `out` (gzip-compressed when it
    ends in .gz), with the scene's particles unless scene=False; returns the frames."""
    with store.open(store_path) as ens:
        rec = ens[task]                 # KeyError naming the store and some task ids
        fin = rec.final
        bulk = rec.geometry.periodic_y
        extra = scene_particles(rec.geometry) if scene else None
        frames = []
        if not final_only:
            s = rec.snapshots
            frames = [(s.positions[k], s.image[k], s.image_y[k], s.t[k])
                      for k in range(len(s))]
        if not frames:
            frames = [(fin.positions, fin.image, fin.image_y, rec.t_end)]
        opener = gzip.open if str(out).endswith(".gz") else open
        with opener(out, "wt", encoding="ascii") as fh:
            for pos, img, img_y, t in frames:
                write_xyz(fh, pos, fin.diameters, fin.box, float(t), img,
                          img_y if bulk else None, periodic_y=bulk, scene=extra,
                          digits=digits)
        return len(frames)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyflow.export", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("store")
    ap.add_argument("task", help="task id, e.g. c0000_r0000")
    ap.add_argument("-o", "--output", help="OUT.xyz (default: TASK.xyz)")
    ap.add_argument("--final", action="store_true", help="only the final state")
    ap.add_argument("--no-scene", action="store_true", help="the disks only (no obstacle "
                    "and wall particles)")
    ap.add_argument("--digits", type=int, default=17, help="significant digits (3 to 17; "
                    "17: exact)")
    a = ap.parse_args(argv)
    out = Path(a.output or f"{a.task}.xyz")
    try:
        n = export_task(a.store, a.task, out, final_only=a.final, scene=not a.no_scene,
                        digits=a.digits)
    except (KeyError, OSError, ValueError, store.StoreError) as exc:
        # a KeyError's str() quotes its message: print the message itself
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"pyflow.export: error: {msg}", file=sys.stderr)
        return 2
    print(f"{out}: {n} frame(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
