"""Extended XYZ export of the bulk box: periodic in x and y, so pbc
"T T F" and image counts in both directions. The XYZ is parsed here by its own header
(Properties), independently of the writer."""
import shlex
import subprocess
import sys

import numpy as np
import pytest

from pyflow import store
from pyflow.export import export_task, write_xyz

from configs import config, tables


#: one flowing run of the bulk box (no walls), snapshots every 100 to t = 1000
BULK = tables(model={"N": 100, "walls": False, "f_ext": 1e-2},
              run={"realizations": 1, "t_max": 1000.0, "seed": 5, "energy_every": 10.0,
                   "snapshot_every": 100.0, "checkpoint_every": 500.0}, arrest=None)
TASK = "c0000_r0000"


def parse_xyz(text: str) -> list[dict]:
    """Frames of an extended XYZ file: header keys, and each column by its name in
    Properties (name:type:count triplets)."""
    lines, frames, i = text.splitlines(), [], 0
    while i < len(lines):
        n = int(lines[i])
        head = dict(kv.split("=", 1) for kv in shlex.split(lines[i + 1]))
        rows = [ln.split() for ln in lines[i + 2:i + 2 + n]]
        assert len(rows) == n and all(len(r) == len(rows[0]) for r in rows)
        spec = head["Properties"].split(":")
        cols, c = {}, 0
        for name, kind, count in zip(spec[0::3], spec[1::3], spec[2::3]):
            k = int(count)
            conv = {"S": str, "R": float, "I": int}[kind]
            cols[name] = np.array([[conv(r[c + j]) for j in range(k)] for r in rows])
            c += k
        assert c == len(rows[0]), "Properties must describe every column"
        frames.append({"head": head, "cols": cols})
        i += 2 + n
    return frames


@pytest.fixture(scope="module")
def bulk_store(ensemble_store):
    return ensemble_store(config(BULK))


def test_bulk_box_export_is_periodic_in_x_and_y(bulk_store, tmp_path):
    out = tmp_path / "b.xyz"
    n = export_task(bulk_store, TASK, out)
    with store.open(bulk_store) as ens:
        rec = ens[TASK]
        assert rec.params.walls is False
        snap, fin = rec.snapshots, rec.final
    frames = parse_xyz(out.read_text())
    assert n == len(frames) == len(snap) > 2
    L = np.asarray(fin.box, dtype=float)
    crossed = np.zeros(2, dtype=bool)
    for k, fr in enumerate(frames):
        head = fr["head"]
        N = len(fin.diameters)                    # the disks first, then the scene
        cols = {k: v[:N] for k, v in fr["cols"].items()}
        assert list(fr["cols"]["species"][N:, 0]) == ["O"]   # bulk box: no walls
        assert head["pbc"] == "T T F"
        lat = np.array(head["Lattice"].split(), dtype=float)
        np.testing.assert_array_equal(lat, [L[0], 0, 0, 0, L[1], 0, 0, 0, 1])
        assert float(head["Time"]) == snap.t[k]
        pos = cols["pos"]
        img = np.column_stack([cols["image"][:, 0], cols["image_y"][:, 0]])
        assert np.all((pos[:, :2] >= 0) & (pos[:, :2] < L)), "wrapped into the box"
        np.testing.assert_array_equal(pos[:, 2], 0.0)
        np.testing.assert_array_equal(cols["radius"][:, 0], 0.5 * fin.diameters)
        # unwrapped = wrapped + image * box, in x and in y, against the store's snapshot
        want = snap.positions[k] + np.column_stack([snap.image[k], snap.image_y[k]]) * L
        np.testing.assert_allclose(pos[:, :2] + img * L, want, rtol=0, atol=1e-9)
        crossed |= np.any(img != 0, axis=0)
    assert crossed.all(), "the run must cross the seams in x and in y to test them"


def test_bulk_box_unwrapped_trajectory_is_continuous(bulk_store, tmp_path):
    """Independent of the store's counts: between snapshots no disk moves half a box,
    so the unwrapped positions must change little where the wrapped ones jump."""
    out = tmp_path / "c.xyz"
    export_task(bulk_store, TASK, out)
    frames = parse_xyz(out.read_text())
    with store.open(bulk_store) as ens:
        L = np.asarray(ens[TASK].final.box, dtype=float)
    un = [fr["cols"]["pos"][:-1, :2] + np.column_stack(
        [fr["cols"]["image"][:-1, 0], fr["cols"]["image_y"][:-1, 0]]) * L for fr in frames]
    wr = [fr["cols"]["pos"][:-1, :2] for fr in frames]      # (the last: the obstacle)
    jumps = max(np.abs(b - a).max(axis=0)[1] for a, b in zip(wr, wr[1:]))
    steps = np.max([np.abs(b - a).max(axis=0) for a, b in zip(un, un[1:])], axis=0)
    assert jumps > L[1] / 2, "some wrapped y jumps across the seam"
    assert np.all(steps < L / 2), (steps, L)


def test_bulk_box_final_state_export(bulk_store, tmp_path):
    out = tmp_path / "f.xyz"
    assert export_task(bulk_store, TASK, out, final_only=True) == 1
    (fr,) = parse_xyz(out.read_text())
    with store.open(bulk_store) as ens:
        rec = ens[TASK]
        fin, t_end = rec.final, rec.t_end
    L = np.asarray(fin.box, dtype=float)
    assert fr["head"]["pbc"] == "T T F" and float(fr["head"]["Time"]) == t_end
    N = len(fin.diameters)
    img = np.column_stack([fr["cols"]["image"][:N, 0], fr["cols"]["image_y"][:N, 0]])
    want = fin.positions + np.column_stack([fin.image, fin.image_y]) * L
    np.testing.assert_allclose(fr["cols"]["pos"][:N, :2] + img * L, want, rtol=0, atol=1e-9)


def test_write_xyz_wraps_and_moves_the_images_in_both_directions(tmp_path):
    box = (10.0, 4.0)
    pos = np.array([[-0.5, 4.5], [10.25, -0.75], [3.0, 2.0], [-1e-18, 1.0]])
    img = np.array([0, 2, -1, 0])
    img_y = np.array([1, 0, 0, -3])
    out = tmp_path / "w.xyz"
    with open(out, "w") as fh:
        write_xyz(fh, pos, np.ones(4), box, 1.5, img, img_y, periodic_y=True)
    (fr,) = parse_xyz(out.read_text())
    p = fr["cols"]["pos"][:, :2]
    k = np.column_stack([fr["cols"]["image"][:, 0], fr["cols"]["image_y"][:, 0]])
    np.testing.assert_allclose(p, [[9.5, 0.5], [0.25, 3.25], [3.0, 2.0], [0.0, 1.0]])
    np.testing.assert_array_equal(k, [[-1, 2], [3, -1], [-1, 0], [0, -3]])
    np.testing.assert_allclose(p + k * box, pos + np.column_stack([img, img_y]) * box,
                               atol=1e-12)


def test_write_xyz_channel_keeps_y_and_refuses_y_images(tmp_path):
    out = tmp_path / "ch.xyz"
    with open(out, "w") as fh:
        write_xyz(fh, [[11.0, 1.0]], [1.0], (10.0, 4.0), 0.0, [0])
    (fr,) = parse_xyz(out.read_text())
    assert fr["head"]["pbc"] == "T F F" and "image_y" not in fr["cols"]
    np.testing.assert_allclose(fr["cols"]["pos"][0, :2], [1.0, 1.0])
    assert fr["cols"]["image"][0, 0] == 1
    with open(out, "w") as fh, pytest.raises(ValueError, match="image_y"):
        write_xyz(fh, [[1.0, 1.0]], [1.0], (10.0, 4.0), 0.0, [0], [1])


CHANNEL = tables(BULK, model={"walls": None, "N": 120})


@pytest.fixture(scope="module")
def channel_store(ensemble_store):
    return ensemble_store(config(CHANNEL))


def test_the_export_carries_the_walls_and_the_obstacle(channel_store, tmp_path):
    out = tmp_path / "c.xyz"
    export_task(channel_store, TASK, out)
    with store.open(channel_store) as ens:
        rec = ens[TASK]
        geo, N, pos = rec.geometry, len(rec.final.diameters), rec.snapshots.positions
    fr = parse_xyz(out.read_text())[-1]
    sp = fr["cols"]["species"][:, 0]
    assert list(sp[:N]) == ["A"] * N
    np.testing.assert_array_equal(fr["cols"]["pos"][:N, :2], pos[-1])
    (o,) = np.flatnonzero(sp == "O")
    np.testing.assert_allclose(fr["cols"]["pos"][o, :2], geo.centre, rtol=1e-15)
    assert fr["cols"]["radius"][o, 0] == geo.sigma_obs / 2
    walls = fr["cols"]["pos"][sp == "W"]
    L_x, L_y = geo.box
    k = int(round(L_x / geo.w))
    assert len(walls) == 2 * k
    assert set(np.round(walls[:, 1], 12)) == {round(geo.w / 2, 12), round(L_y - geo.w / 2, 12)}
    # the beads cover each wall's length: spaced L_x / k, within [0, L_x)
    xs = np.sort(walls[walls[:, 1] < L_y / 2, 0])
    np.testing.assert_allclose(np.diff(xs), L_x / k)
    assert np.all(fr["cols"]["radius"][sp == "W", 0] == geo.w / 2)
    plain = tmp_path / "n.xyz"
    export_task(channel_store, TASK, plain, scene=False)
    assert set(parse_xyz(plain.read_text())[0]["cols"]["species"][:, 0]) == {"A"}


def test_gzip_and_digits(channel_store, tmp_path):
    import gzip
    full, gz, short = tmp_path / "a.xyz", tmp_path / "a.xyz.gz", tmp_path / "s.xyz"
    export_task(channel_store, TASK, full)
    export_task(channel_store, TASK, gz)
    assert gzip.decompress(gz.read_bytes()).decode() == full.read_text()
    assert gz.stat().st_size < full.stat().st_size / 2
    r = subprocess.run([sys.executable, "-m", "pyflow.export", str(channel_store), TASK,
                        "-o", str(short), "--digits", "6"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    a, b = parse_xyz(full.read_text())[-1], parse_xyz(short.read_text())[-1]
    np.testing.assert_allclose(b["cols"]["pos"], a["cols"]["pos"], rtol=1e-5, atol=1e-5)
    assert short.stat().st_size < 0.7 * full.stat().st_size
    r = subprocess.run([sys.executable, "-m", "pyflow.export", str(channel_store), TASK,
                        "-o", str(short), "--digits", "40"], capture_output=True, text=True)
    assert r.returncode == 2 and "digits = 40: allowed range 3 to 17" in r.stderr
