"""Coarse-grained fields (pyflow.analysis.fields): answers known beforehand, and the
fields of one snapshot pair against the single-pair analyses."""
import subprocess
import sys

import numpy as np
import pytest
from scipy.linalg import logm

from pyflow import Params, analysis, store
from pyflow.analysis import fields as fl
from pyflow.analysis.neighbors import link_changes
from pyflow.engine.geometry import Geometry
from pyflow.engine.simulation import Simulation

from configs import config

from pyflow.store.reader import Snapshots

A_LAT = 1.0


def lattice(nx, ny, a=A_LAT, offset=(0.123, 0.0567)):
    """A triangular lattice of nx x ny sites (ny even) filling a periodic box."""
    h = a * np.sqrt(3) / 2
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    x = (i + 0.5 * (j % 2)) * a + offset[0]
    y = j * h + offset[1]
    return np.column_stack([x.ravel(), y.ravel()]), (nx * a, ny * h)


def snaps_of(frames, t, box, pery=True):
    """Snapshots of unwrapped frames (S, N, 2): wrapped positions and image counts."""
    frames = np.asarray(frames, dtype=float)
    L = np.asarray(box)
    img = np.floor(frames / L).astype(np.int64)
    pos = frames - img * L
    return Snapshots(np.asarray(t, float), pos, img[..., 0],
                     img[..., 1] if pery else np.zeros_like(img[..., 0]))


def bulk(box):
    return Geometry(box, periodic_y=True, w=0.0, sigma_obs=0.0)


def commensurate_grid(box, bx, by):
    """bx x by boxes: each box holds whole rectangular cells (a x a sqrt 3) of the
    lattice, so every box has the lattice's isotropic texture."""
    return fl.Grid(bx, by, box[0], box[1], periodic_y=True)


def test_uniform_translation_gives_its_velocity_and_zero_strain():
    r, box = lattice(12, 12)
    v = np.array([0.37, -0.11])
    t = np.arange(6) * 2.5
    frames = [r + v * tk for tk in t]
    geo = bulk(box)
    grid = commensurate_grid(box, 3, 3)             # boxes of 4 a x 2 (a sqrt 3)
    d = np.full(len(r), 1.2 * A_LAT)
    s = fl.run_sums(snaps_of(frames, t, box), np.arange(6), d, geo, Params(N=len(r)),
                    grid, r_cut=1.5, r_min=1.5, dr=0.2)
    F = fl.combine([s], grid, geo, min_open=0.0)
    assert np.allclose(F.velocity, v, rtol=0, atol=1e-12)
    assert np.allclose(F.strain, 0.0, atol=1e-12)
    assert np.all(F.t1_rate == 0) and np.allclose(F.d2min_rate, 0.0, atol=1e-20)
    # 144 sites in 9 equal boxes of area box/9: 16 a box
    assert np.allclose(F.density, 144 / (box[0] * box[1]), rtol=1e-12)
    assert np.allclose(F.area_fraction, 144 * np.pi * 1.44 / 4 / (box[0] * box[1]))


@pytest.mark.parametrize("lam", [1.1, 0.87])
def test_an_affine_stretch_of_a_lattice_gives_the_strain_it_imposes(lam):
    r, box = lattice(12, 12)
    Fm = np.diag([lam, 1 / lam])                       # area preserving
    rd, boxd = r @ Fm.T, (box[0] * lam, box[1] / lam)
    geo = bulk(boxd)
    grid = commensurate_grid(boxd, 3, 3)
    d = np.full(len(r), 1.3 * A_LAT)                  # nearest links only in contact
    s = fl.run_sums(snaps_of([rd], [0.0], boxd), [0], d, geo, Params(N=len(r)), grid,
                    r_cut=1.5, r_min=1.5, dr=0.2)
    F = fl.combine([s], grid, geo, min_open=0.0)
    U = 0.5 * logm(Fm @ Fm.T).real
    U -= 0.5 * np.trace(U) * np.eye(2)
    assert np.allclose(F.strain, U, atol=1e-12)
    assert np.allclose(U, np.diag([np.log(lam), -np.log(lam)]))


def test_strain_of_a_general_texture_is_the_deviatoric_matrix_log():
    rng = np.random.default_rng(4)
    for _ in range(20):
        B = rng.normal(size=(2, 2))
        M = B @ B.T + 0.1 * np.eye(2)
        L = 0.5 * logm(M).real
        assert np.allclose(fl.strain_of_texture(M), L - 0.5 * np.trace(L) * np.eye(2),
                           atol=1e-12)
    assert np.all(np.isnan(fl.strain_of_texture(np.diag([1.0, -1.0]))))


def test_a_prescribed_neighbour_swap_gives_one_t1():
    # a rhombus with its short diagonal (0, 2) linked, then the same rhombus with the
    # diagonals' lengths exchanged, (1, 3) short: one link breaks and one forms, the
    # sides (1.17 long) stay
    box = (20.0, 20.0)
    c = np.array([10.3, 9.7])
    q = np.array([[0.6, 0.0], [0.0, 1.0], [-0.6, 0.0], [0.0, -1.0]])
    r0, r1 = c + q, c + q[:, ::-1][[1, 0, 3, 2]]
    geo = bulk(box)
    grid = fl.Grid(4, 4, *box, periodic_y=True)
    d = np.full(4, 1.0)
    snaps = snaps_of([r0, r1], [0.0, 5.0], box)
    s = fl.run_sums(snaps, [0, 1], d, geo, Params(N=4), grid, r_cut=1.5, r_min=1.5,
                    dr=0.2)
    F = fl.combine([s], grid, geo, min_open=0.0)
    A = box[0] * box[1] / 16
    assert np.nansum(F.t1_rate) * A * 5.0 == pytest.approx(1.0, rel=1e-12)
    # the T1 sits at the rhombus' centre: its box alone
    ix, iy = int(c[0] // 5), int(c[1] // 5)
    assert F.t1_rate[iy, ix] * A * 5.0 == pytest.approx(1.0, rel=1e-12)
    b, f = link_changes(r0, r1, geo, 1.5, 0.2)
    assert [tuple(p) for p in b] == [(0, 2)] and [tuple(p) for p in f] == [(1, 3)]


def test_a_two_disk_contact_gives_its_stress():
    box = (10.0, 10.0)
    p = Params(N=2)                                   # Hertz, eps = 1
    d = np.array([1.0, 1.4])
    r = np.array([[4.2, 5.1], [5.1, 5.5]])
    geo = bulk(box)
    grid = fl.Grid(1, 1, *box, periodic_y=True)
    s = fl.run_sums(snaps_of([r], [0.0], box), [0], d, geo, p, grid, r_cut=1.5,
                    r_min=1.5, dr=0.2)
    F = fl.combine([s], grid, geo, min_open=0.0)
    rij = r[0] - r[1]
    dist = np.hypot(*rij)
    sij = 1.2
    mag = (1.0 / sij) * (1 - dist / sij) ** 1.5        # -dv/dr of (1/2.5)(1 - r/s)^2.5
    fij = mag * rij / dist                           # on 0 from 1: repulsive
    expect = -np.outer(rij, fij) / (box[0] * box[1])
    assert np.allclose(F.stress[0, 0], expect, rtol=1e-12, atol=0)
    assert F.pressure[0, 0] == pytest.approx(-0.5 * np.trace(expect), rel=1e-12)
    assert F.pressure[0, 0] > 0
    dev = expect - 0.5 * np.trace(expect) * np.eye(2)
    assert np.allclose(F.deviatoric[0, 0], dev, rtol=1e-12, atol=1e-18)
    assert np.allclose(F.deviatoric_friction[0, 0], 0.0)          # b = 0


@pytest.fixture(scope="module")
def relaxed():
    p = Params(N=300, sigma_obs=4.0, f_ext=1e-2)
    sim = Simulation(p, seed=5)
    sim.run(3000)
    return sim


def test_stress_summed_over_boxes_is_the_kernels_virial(relaxed):
    sim = relaxed
    geo = Geometry.of(sim.params, sim.box)
    grid = fl.Grid.over(geo.box, 1.0)
    pos = sim.positions
    s = fl.run_sums(snaps_of([pos], [0.0], sim.box, pery=False), [0], sim.diameters, geo,
                    sim.params, grid, r_cut=1.5, r_min=1.5, dr=0.2)
    F = fl.combine([s], grid, geo, min_open=0.0)
    area = fl.open_area(grid, geo)
    total = np.nansum(F.stress * area[..., None, None], axis=(0, 1))
    assert np.allclose(total, -sim.virial(), rtol=1e-10, atol=1e-14)


def test_open_area_is_exact_for_the_walls_and_the_obstacle():
    geo = Geometry((30.0, 12.0), w=0.5, sigma_obs=4.0)
    grid = fl.Grid(30, 12, 30.0, 12.0)
    A = fl.open_area(grid, geo)
    assert A.sum() == pytest.approx(30 * 11 - np.pi * 4, rel=2e-5)
    assert np.allclose(A[0], 0.5) and np.allclose(A[-1], 0.5)          # half in the wall
    assert np.allclose(A[1:-1, :12], 1.0)                            # far from the disk
    assert np.allclose(A[5:7, 14:16], 0.0)                           # inside the disk


def test_density_in_boxes_cut_by_boundaries_is_not_diluted():
    # independent uniform centres in the open region: every box's density is the
    # mean density, cut boxes included (within the standard error over runs)
    p = Params(N=200, sigma_obs=4.0)
    geo = Geometry((24.0, 8.0), w=0.5, sigma_obs=4.0)
    grid = fl.Grid(12, 4, 24.0, 8.0)
    rng = np.random.default_rng(8)
    n_open = 24 * 7 - np.pi * 4
    sums = []
    for _ in range(12):
        frames = []
        for _ in range(40):
            xy = np.column_stack([rng.uniform(0, 24, 4 * p.N), rng.uniform(0.5, 7.5, 4 * p.N)])
            xy = xy[np.hypot(xy[:, 0] - 12, xy[:, 1] - 4) >= 2][:p.N]
            frames.append(xy)
        s = fl.run_sums(snaps_of(frames, np.arange(40.0), geo.box, pery=False),
                        np.arange(40)[::2], np.full(p.N, 0.1), geo, p, grid, r_cut=0.5,
                        r_min=0.5, dr=0.1)
        sums.append(s)
    F = fl.combine(sums, grid, geo, min_open=0.2)
    n0 = p.N / n_open
    ok = np.isfinite(F.density)
    z = (F.density[ok] - n0) / F.density_err[ok]
    assert np.all(np.abs(z) < 5), z
    cut = ok & (F.open_fraction < 0.9)
    assert cut.sum() >= 8                               # walls' rows and the disk's edge
    assert abs(np.mean(F.density[cut]) / n0 - 1) < 0.05
    assert np.all(np.isnan(F.density[F.open_fraction < 0.2]))


#: one flowing drive, 3 realizations to t = 1000, snapshots every 10
FLOW = config(model={"N": 300, "sigma_obs": 4.0, "f_ext": [1e-2]},
              run={"t_max": 1000.0, "seed": 3, "snapshot_every": 10.0,
                   "checkpoint_every": 500.0}, arrest={"window": 100.0})


@pytest.fixture(scope="module")
def flow_store(ensemble_store):
    return ensemble_store(FLOW)


def test_one_snapshot_pair_equals_the_single_pair_analyses(flow_store):
    with store.open(flow_store) as ens:
        rec = list(ens)[1]
        snaps = rec.snapshots
        geo, d, p = rec.geometry, rec.final.diameters, rec.params
    k = 60
    grid = fl.Grid.over(geo.box, 1.0)
    r_cut, r_min = 1.4, 1.3
    s = fl.run_sums(snaps, [k, k + 1], d, geo, p, grid, r_cut, r_min, dr=0.2)
    F = fl.combine([s], grid, geo, min_open=0.0)
    area = fl.open_area(grid, geo).ravel()
    dt = snaps.t[k + 1] - snaps.t[k]
    r0, r1 = snaps.positions[k], snaps.positions[k + 1]
    kw = {"image0": snaps.image[k], "image1": snaps.image[k + 1]}
    # D2min: today's function, binned by hand at r0
    D = analysis.d2min(r0, r1, geo, r_cut, **kw)
    ok = np.isfinite(D)
    idx = grid.index(r0[ok])
    per_box = np.bincount(idx, weights=D[ok], minlength=grid.size)
    with np.errstate(invalid="ignore"):
        got = F.d2min_rate.ravel() * area * dt
    m = area > 0
    assert np.allclose(got[m], per_box[m], rtol=1e-10, atol=1e-15)
    # neighbour changes: the links the analysis finds, each end marked by it
    b, f = link_changes(r0, r1, geo, r_min, 0.2)
    assert np.nansum(F.t1_rate.ravel() * area) * dt == pytest.approx(0.5 * (len(b) + len(f)))
    _, _, changed = analysis.neighbor_change(r0, r1, geo, r_min, 0.2)
    assert set(np.concatenate([b.ravel(), f.ravel()])) == set(np.flatnonzero(changed))
    # velocity: the displacements over dt at their midpoints
    u = analysis.displacements(r0, r1, geo, **kw)
    mid = grid.index(r0 + 0.5 * u)
    cnt = np.bincount(mid, minlength=grid.size)
    vx = np.bincount(mid, weights=u[:, 0] / dt, minlength=grid.size)
    has = cnt > 0
    assert np.allclose(F.velocity[..., 0].ravel()[has], vx[has] / cnt[has], rtol=1e-12)


def test_cell_fields_of_a_store(flow_store):
    with store.open(flow_store) as ens:
        recs = list(ens)
        F = fl.cell_fields(recs, spacing=1.0)
    assert F.runs == 3
    ny, nx = len(F.y), len(F.x)
    assert F.velocity.shape == (ny, nx, 2) and F.stress.shape == (ny, nx, 2, 2)
    for name in fl.FIELD_NAMES:
        assert getattr(F, name).shape[:2] == (ny, nx)
        assert getattr(F, name + "_err").shape == getattr(F, name).shape
    # the flow goes along x: the mean velocity is near f_ext / zeta away from the
    # obstacle, and the drag balance holds: mean v_x below f_ext
    vx = np.nanmean(F.velocity[..., 0])
    assert 0 < vx < 1e-2
    # the number of disks: density times open area, summed, is N
    area = fl.open_area(fl.Grid.over(recs[0].geometry.box, 1.0), recs[0].geometry)
    with np.errstate(invalid="ignore"):
        total = np.nansum(F.density * area)
    assert total < 300 and total > 200            # the boxes below min_open left out
    F0 = fl.cell_fields(recs, spacing=1.0, min_open=0.0)
    assert np.nansum(F0.density * area) == pytest.approx(300, rel=1e-9)


def test_bad_requests_name_the_parameter(flow_store):
    with store.open(flow_store) as ens:
        recs = list(ens)
        with pytest.raises(ValueError, match="spacing"):
            fl.cell_fields(recs, spacing=0.0)
        with pytest.raises(ValueError, match="spacing"):
            fl.cell_fields(recs, spacing=1e6)
        with pytest.raises(ValueError, match="min_open"):
            fl.cell_fields(recs, min_open=1.5)
        with pytest.raises(ValueError, match="no records"):
            fl.cell_fields([])
        with pytest.raises(ValueError, match="dr"):
            fl.cell_fields(recs, dr=5.0)
        with pytest.raises(ValueError, match="min_links"):
            fl.cell_fields(recs, min_links=-1)


def test_texture_needs_enough_links():
    # one link in the box: its texture is rank one; with min_links = 1 a snapshot it
    # counts, with 2 it is left out (NaN), and the strain with it
    box = (10.0, 10.0)
    r = np.array([[4.6, 5.2], [5.4, 5.2]])
    geo = bulk(box)
    grid = fl.Grid(1, 1, *box, periodic_y=True)
    s = fl.run_sums(snaps_of([r], [0.0], box), [0], np.ones(2), geo, Params(N=2), grid,
                    r_cut=1.5, r_min=1.5, dr=0.2)
    F1 = fl.combine([s], grid, geo, min_open=0.0, min_links=1.0)
    assert np.allclose(F1.texture[0, 0], [[0.64, 0], [0, 0]])
    assert np.all(np.isnan(F1.strain[0, 0]))                 # rank one: no log
    F2 = fl.combine([s], grid, geo, min_open=0.0, min_links=2.0)
    assert np.all(np.isnan(F2.texture[0, 0]))


def test_friction_stress_is_the_contacts_friction_virial():
    p = Params(N=200, sigma_obs=4.0, f_ext=1e-2, b=1.0)
    sim = Simulation(p, seed=6)
    sim.run(500)
    pos, d = sim.positions, sim.diameters
    geo = Geometry.of(p, sim.box)
    grid = fl.Grid.over(geo.box, 1.0)
    solve = fl._velocity_solver(p, d)
    v = solve(pos)
    # the velocities solve (zeta I + b L) v = F over the contacts (brute force)
    dd = pos[None, :, :] - pos[:, None, :]
    dd[..., 0] -= sim.box[0] * np.round(dd[..., 0] / sim.box[0])
    r = np.hypot(dd[..., 0], dd[..., 1])
    s = 0.5 * (d[:, None] + d[None, :])
    c = (r < s) & ~np.eye(p.N, dtype=bool)
    lap_v = c.sum(1)[:, None] * v - c.astype(float) @ v
    F = Simulation.at(p, pos, d, stability="off").forces()
    assert np.abs(p.zeta * v + p.b * lap_v - F).max() < 1e-6 * np.abs(F).max()
    sums = fl.run_sums(snaps_of([pos], [0.0], sim.box, pery=False), [0], d, geo, p, grid,
                       r_cut=1.5, r_min=1.5, dr=0.2, velocities=solve)
    Fl = fl.combine([sums], grid, geo, min_open=0.0)
    area = fl.open_area(grid, geo)
    total = np.nansum(Fl.stress_friction * area[..., None, None], axis=(0, 1))
    ii, jj = np.nonzero(np.triu(c))
    rij = -dd[ii, jj]                                   # r_i - r_j
    fij = -p.b * (v[ii] - v[jj])
    assert np.allclose(total, -np.einsum("ka,kb->ab", rij, fij), rtol=1e-10, atol=1e-16)
    assert np.abs(total).max() > 0


def _axes_titled(fig, title):
    return next(ax for ax in fig.axes if ax.get_title() == title)


def test_the_fields_figure_draws_the_fields(flow_store):
    from matplotlib.collections import QuadMesh
    from matplotlib.quiver import Quiver

    from pyflow import plot
    from pyflow.plot.fields_figs import profiles
    fig = plot.draw("fields", flow_store, spacing=1.5)
    with store.open(flow_store) as ens:
        recs = list(ens)
        F = fl.cell_fields(recs, spacing=1.5)
        geo = recs[0].geometry
    ax = _axes_titled(fig, "velocity")
    q = next(c for c in ax.collections if isinstance(c, Quiver))
    ok = np.isfinite(F.velocity[..., 0]).ravel()
    assert np.allclose(np.ma.filled(q.U, np.nan).ravel()[ok], F.velocity[..., 0].ravel()[ok])
    ax = _axes_titled(fig, "T1 rate")
    mesh = next(c for c in ax.collections if isinstance(c, QuadMesh))
    assert np.allclose(np.ma.filled(mesh.get_array(), np.nan).ravel(), F.t1_rate.ravel(),
                       equal_nan=True)
    ax = _axes_titled(fig, "pressure (contacts)")
    mesh = next(c for c in ax.collections if isinstance(c, QuadMesh))
    assert np.allclose(np.ma.filled(mesh.get_array(), np.nan).ravel(), F.pressure.ravel(),
                       equal_nan=True)
    pr = profiles(F, geo)
    ax = _axes_titled(fig, "centre line (flow from left to right)")
    line = ax.get_lines()[0]
    assert np.allclose(line.get_xdata(), pr["along"]["x"])
    assert np.allclose(line.get_ydata(), pr["along"]["v"], equal_nan=True)
    # far from the obstacle the centre line's flow is the mean flow within 20%
    far = np.abs(pr["along"]["x"]) > 8
    assert np.all(np.abs(pr["along"]["v"][far] - 1) < 0.2)


def test_the_fields_command_line(flow_store, tmp_path):
    out = tmp_path / "f.png"
    r = subprocess.run([sys.executable, "-m", "pyflow.plot", "fields", str(flow_store),
                        "--cell", "0", "--spacing", "2", "-o", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8].startswith(b"\x89PNG")
    r = subprocess.run([sys.executable, "-m", "pyflow.plot", "fields", str(flow_store),
                        "--cell", "7", "-o", str(out)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2 and "--cell 7" in r.stderr and "[0]" in r.stderr
    r = subprocess.run([sys.executable, "-m", "pyflow.plot", "fields", str(flow_store),
                        "--spacing", "-1", "-o", str(out)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2 and "spacing" in r.stderr


# ---- movies ---------------------------------------------------------------------------

def _probe(path):
    out = subprocess.run(["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0",
                          "-show_entries", "stream=nb_read_frames,duration",
                          "-of", "default=nw=1", str(path)], capture_output=True, text=True,
                         check=True).stdout
    kv = dict(line.split("=") for line in out.split())
    return int(kv["nb_read_frames"]), float(kv["duration"])


def _decoded_frame(path, n, tmp_path):
    from PIL import Image
    png = tmp_path / f"frame{n}.png"
    subprocess.run(["ffmpeg", "-loglevel", "error", "-y", "-i", str(path), "-vf",
                    f"select=eq(n\\,{n})", "-vframes", "1", str(png)], check=True)
    return np.asarray(Image.open(png).convert("RGB"))


def test_snapshot_chunks_stream_the_snapshots(flow_store):
    with store.open(flow_store) as ens:
        rec = list(ens)[0]
        whole = rec.snapshots
        parts = list(rec.snapshot_chunks(chunk=7))
    assert [len(p) for p in parts[:-1]] == [7] * (len(parts) - 1)
    assert np.array_equal(np.concatenate([p.positions for p in parts]), whole.positions)
    assert np.array_equal(np.concatenate([p.t for p in parts]), whole.t)


@pytest.mark.slow
def test_the_movie_has_a_frame_per_snapshot_and_draws_the_scene(flow_store, tmp_path):
    out = tmp_path / "flow.mp4"
    r = subprocess.run([sys.executable, "-m", "pyflow.plot", "movie", str(flow_store),
                        "c0000_r0001", "-o", str(out), "--fps", "20"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "frame" in r.stderr                          # the progress bar
    with store.open(flow_store) as ens:
        n = len(ens["c0000_r0001"].snapshot_times)
        geo = ens["c0000_r0001"].geometry
    frames, duration = _probe(out)
    assert frames == n and duration == pytest.approx(n / 20, abs=0.06)
    assert f"{n} frames at 20 a second" in r.stdout
    # the data of a frame: the obstacle's grey at its centre, the disks coloured
    img = _decoded_frame(out, n // 2, tmp_path)
    h, w, _ = img.shape
    # the axes span x 0.07 .. 0.89 and y 0.12 .. 0.88 of the figure (movie.py)
    cx = int(round((0.07 + 0.82 * geo.centre[0] / geo.box[0]) * w))
    cy = int(round((1 - (0.12 + 0.76 * geo.centre[1] / geo.box[1])) * h))
    assert np.allclose(img[cy, cx], 115, atol=12), img[cy, cx]        # 0.45 grey
    # upstream of it, disks in the speed colours (viridis): many distinct colours
    patch = img[cy - 40:cy + 40:4, 5 + cx // 4:cx // 2:4].reshape(-1, 3)
    assert len({tuple(c // 32) for c in patch}) > 3


def test_movie_colours_and_the_pillow_gif_without_ffmpeg(flow_store, tmp_path, monkeypatch):
    from PIL import Image

    from pyflow.plot import movie as mv
    monkeypatch.setattr(mv.shutil, "which", lambda name: None)
    out = tmp_path / "flow.gif"
    r = mv.movie(flow_store, "c0000_r0000", out, color="d2min", fps=10, every=3,
                 progress=False)
    with store.open(flow_store) as ens:
        n = len(ens["c0000_r0000"].snapshot_times)
    im = Image.open(out)
    assert r["encoder"] == "Pillow" and im.n_frames == r["frames"] == (n + 2) // 3
    assert im.info["duration"] == 100
    with pytest.raises(mv.PlotError, match="ffmpeg was not found.*gif"):
        mv.movie(flow_store, "c0000_r0000", tmp_path / "x.mp4", progress=False)
    monkeypatch.setattr(mv, "GIF_MEMORY", 1000)
    with pytest.raises(mv.PlotError, match="--every"):
        mv.movie(flow_store, "c0000_r0000", tmp_path / "y.gif", progress=False)
    for kw, msg in (({"color": "pink"}, "--color"), ({"fps": 0}, "--fps"),
                    ({"every": 0}, "--every")):
        with pytest.raises(mv.PlotError, match=msg):
            mv.movie(flow_store, "c0000_r0000", tmp_path / "z.gif", progress=False, **kw)


def test_the_comparison_table_and_figure_show_the_same_numbers(flow_store):
    from pyflow.analysis import flow_features as ff
    from pyflow.studies import fields_comparison as fc
    rows = fc.comparison_rows([flow_store])
    assert len(rows) == 1 and rows[0]["runs"] == 3
    with store.open(flow_store) as ens:
        recs = list(ens)
        direct = ff.features(fl.cell_fields(recs), recs[0].geometry)
    assert set(rows[0]["features"]) == set(direct)
    for k, v in direct.items():
        assert np.allclose(rows[0]["features"][k], v, rtol=0, atol=0, equal_nan=True), k
    table = fc.format_rows(rows)
    v, e = direct["strain_fore_aft"]
    assert f"{v:.3g} +- {e:.2g}" in table
    fig = fc.draw_comparison(rows)
    for ax, name in zip(fig.axes, ff.FEATURES):
        assert ax.get_title() == name
        y = ax.get_lines()[0].get_ydata()
        assert np.allclose(y, [direct[name][0]], equal_nan=True)


def test_the_centre_line_figure_draws_centre_profile(flow_store):
    from pyflow.analysis import flow_features as ff
    from pyflow.studies import fields_comparison as fc
    lines = fc.centre_lines([flow_store], {"b": 0.0})
    (geom,) = lines
    fig = fc.draw_centre_lines(lines)
    with store.open(flow_store) as ens:
        recs = list(ens)
        p = ff.centre_profile(fl.cell_fields(recs), recs[0].geometry)
    drawn = fig.axes[0].get_lines()[0]
    assert np.allclose(drawn.get_xdata(), p["x"])
    assert np.allclose(drawn.get_ydata(), p["v"], equal_nan=True)
    assert fc.centre_lines([flow_store], {"b": 5.0}) == {}


def test_the_movie_command_says_when_the_gif_goes_through_pillow(flow_store, tmp_path):
    # a PATH without ffmpeg: the command says so before it starts, and still writes it
    import os
    from pathlib import Path
    from PIL import Image
    bindir = tmp_path / "bin"
    bindir.mkdir()
    env = dict(os.environ, PATH=f"{bindir}:{Path(sys.executable).parent}")
    out = tmp_path / "p.gif"
    r = subprocess.run([sys.executable, "-m", "pyflow.plot", "movie", str(flow_store),
                        "c0000_r0000", "-o", str(out), "--every", "10", "--quiet"],
                       capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr
    assert "ffmpeg was not found: writing the .gif through Pillow" in r.stderr
    assert "encoded by Pillow" in r.stdout and Image.open(out).n_frames == 10
