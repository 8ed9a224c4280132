"""The flow features of pyflow.analysis.flow_features on fields made by hand, where
each answer is known."""
import numpy as np
import pytest

from pyflow.analysis import fields as fl
from pyflow.analysis import flow_features as ff
from pyflow.engine.geometry import Geometry

GEO = Geometry((40.0, 12.0), w=0.0, sigma_obs=4.0)      # boxes of 1 x 1, rows at y = k + 1/2
NY, NX, RUNS = 12, 40, 5


def make_fields(vx, t1=None, strain=None, seed=1):
    """Fields with these per-run arrays ((RUNS, NY, NX) each), the rest filled."""
    grid = fl.Grid(NX, NY, *GEO.box)
    area = fl.open_area(grid, GEO)
    area = np.where(area / 1.0 >= 0.25, area, 0.0)
    closed = area == 0
    rng = np.random.default_rng(seed)
    vel = np.zeros((RUNS, NY, NX, 2))
    vel[..., 0] = vx
    vel[..., 1] = 1e-3 * rng.normal(size=(RUNS, NY, NX))
    vel[:, closed] = np.nan
    per = {"velocity": vel,
           "t1_rate": np.where(closed, np.nan, np.zeros((RUNS, NY, NX)) if t1 is None else t1),
           "strain": np.zeros((RUNS, NY, NX, 2, 2)) if strain is None else strain}
    per["strain"][:, closed] = np.nan
    with np.errstate(invalid="ignore"):
        values = {k: np.mean(v, axis=0) for k, v in per.items()}
    return fl.Fields(grid.x, grid.y, (1.0, 1.0), area, RUNS, 100, values, {}, area, per), area


def test_overshoot_extent_and_plug_of_a_prescribed_bump():
    # v_x = 1 (+ run noise) with a bump of +0.3 on the centre line 3.5 downstream of the
    # obstacle's edge; the centre line lies between rows 5 and 6 (two rows averaged)
    rng = np.random.default_rng(2)
    vx = 1 + 0.005 * rng.normal(size=(RUNS, 1, 1)) * np.ones((RUNS, NY, NX))
    ix = int(20 + 2 + 3)                  # box centre x = 25.5: 3.5 from the edge at 22
    vx[:, 5:7, ix] += 0.3
    F, area = make_fields(vx)
    # the far field: the centre rows' boxes within 2 of x - x_obs = +-20 (4 boxes)
    far = np.array([v[5:7][:, [0, 1, NX - 2, NX - 1]].mean() for v in vx])
    expect = np.mean(vx[:, 5, ix] / far) - 1
    o = ff.overshoot(F, GEO)
    assert o["value"] == pytest.approx(expect, rel=1e-12)
    means = np.array([np.sum(np.where(area > 0, v * area, 0)) / area.sum() for v in vx])
    om = ff.overshoot(F, GEO, over="mean")
    assert om["value"] == pytest.approx(np.mean(vx[:, 5, ix] / means) - 1, rel=1e-12)
    assert o["at"] == pytest.approx(3.5)
    assert o["err"] < 0.01
    ext = ff.perturbed_extent(F, GEO)
    assert ext == {"up": 0.0, "down": pytest.approx(3.5)}
    plug = ff.plug_fraction(F, GEO)
    assert plug == pytest.approx(1 - 2 * area[5, ix] / area.sum(), rel=1e-9)


def test_fore_aft_and_t1_concentration_of_prescribed_rates():
    X, Y = np.meshgrid(np.arange(NX) + 0.5 - 20, np.arange(NY) + 0.5 - 6)
    r = np.hypot(X, Y)
    ring = (r > 2) & (r < 4)
    t1 = np.where(ring, np.where(X > 0, 2.0, 1.0), 0.0) * np.ones((RUNS, 1, 1))
    F, area = make_fields(np.ones((RUNS, NY, NX)), t1=t1)
    fa = ff.fore_aft(F, GEO, "t1_rate")
    assert fa["value"] == pytest.approx(1 / 3, rel=1e-12)
    c = ff.t1_concentration(F, GEO)
    assert c["near"][0] == pytest.approx(1.0)
    down = np.sum(np.where(ring & (X > 0), 2 * area, 0))
    up = np.sum(np.where(ring & (X < 0), area, 0))
    assert c["downstream"][0] == pytest.approx(down / (down + up), rel=1e-12)


def test_strain_fore_aft_uses_the_strain_magnitude():
    X, _ = np.meshgrid(np.arange(NX) + 0.5 - 20, np.arange(NY))
    U = np.zeros((RUNS, NY, NX, 2, 2))
    mag = np.where(X > 0, 0.3, 0.1)
    U[..., 0, 0], U[..., 1, 1] = 0.6 * mag, -0.6 * mag    # |U| = hypot(U_xx, U_xy)
    U[..., 0, 1] = U[..., 1, 0] = 0.8 * mag
    F, _ = make_fields(np.ones((RUNS, NY, NX)), strain=U)
    assert ff.fore_aft(F, GEO, "strain")["value"] == pytest.approx(0.5, rel=1e-12)
    f = ff.features(F, GEO)
    assert set(f) == set(ff.FEATURES)


def test_strain_level_and_t1_per_travel():
    X, Y = np.meshgrid(np.arange(NX) + 0.5 - 20, np.arange(NY) + 0.5 - 6)
    U = np.zeros((RUNS, NY, NX, 2, 2))
    U[..., 0, 0], U[..., 1, 1] = 0.2, -0.2                  # |U| = 0.2 everywhere
    t1 = np.full((RUNS, NY, NX), 0.01)
    vx = np.full((RUNS, NY, NX), 0.5)
    F, area = make_fields(vx, t1=t1, strain=U)
    assert ff.strain_level(F, GEO)[0] == pytest.approx(0.2, rel=1e-12)
    # a uniform rate 0.01 over a uniform flow 0.5: 0.02 T1s per area and diameter
    assert ff.t1_per_travel(F, GEO)[0] == pytest.approx(0.02, rel=1e-12)


def test_t1_half_distance_of_two_rings():
    # equal T1 counts at distance ~1 and ~5 from the edge (R = 2): half lie within the
    # first ring's boxes
    X, Y = np.meshgrid(np.arange(NX) + 0.5 - 20, np.arange(NY) + 0.5 - 6)
    d = np.hypot(X, Y) - 2
    near, far = (d > 0.5) & (d < 1.5), (d > 4.5) & (d < 5.5)
    t1 = np.where(near, 1.0 / near.sum(), 0) + np.where(far, 1.0 / far.sum(), 0)
    F, area = make_fields(np.ones((RUNS, NY, NX)), t1=t1 * np.ones((RUNS, 1, 1)))
    w = np.where(np.isfinite(F.per_run["t1_rate"][0]), F.per_run["t1_rate"][0] * area, 0)
    inner = w[near].sum() / w.sum()
    h = ff.t1_half_distance(F, GEO)[0]
    assert (0.5 < h < 1.5) if inner >= 0.5 else (4.5 < h < 5.5)
