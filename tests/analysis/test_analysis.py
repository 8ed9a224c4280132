"""Plasticity analysis against brute force and analytic cases."""
import math

import numpy as np
import pytest

from pyflow import analysis

BOX = (30.0, 12.0)


def lattice_gas(n=400, seed=0, box=BOX):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0, box[0], n), rng.uniform(1.0, box[1] - 1.0, n)])


def brute_d2min(r0, r1, box, r_cut):
    """Falk-Langer D2min by explicit least squares per particle (numpy lstsq)."""
    L_x = box[0]
    n = len(r0)
    out = np.full(n, np.nan)
    for i in range(n):
        d0 = r0 - r0[i]
        d0[:, 0] -= L_x * np.round(d0[:, 0] / L_x)
        nb = np.flatnonzero((np.hypot(*d0.T) < r_cut) & (np.arange(n) != i))
        if len(nb) < 3:
            continue
        u = r1 - r0
        u[:, 0] -= L_x * np.round(u[:, 0] / L_x)
        a = d0[nb]
        b = d0[nb] + u[nb] - u[i]
        Jt, *_ = np.linalg.lstsq(a, b, rcond=None)     # b ~ a J^T
        out[i] = np.mean(np.sum((b - a @ Jt) ** 2, axis=1))
    return out


def test_d2min_matches_brute_force():
    r0 = lattice_gas(300, 1)
    rng = np.random.default_rng(2)
    r1 = r0 + 0.05 * rng.standard_normal(r0.shape)
    got = analysis.d2min(r0, r1, BOX, 2.0)
    want = brute_d2min(r0, r1, BOX, 2.0)
    assert np.array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got[~np.isnan(got)], want[~np.isnan(want)], rtol=1e-9)
    assert np.nanmin(got) > 0


@pytest.mark.parametrize("F", [[[1.0, 0.3], [0.0, 1.0]],       # simple shear
                               [[1.1, 0.0], [0.05, 0.95]],      # stretch and shear
                               [[0.8, -0.6], [0.6, 0.8]]])      # rotation
def test_d2min_vanishes_for_affine_maps(F):
    """Any affine map r -> F r + c: zero wherever the neighbourhood does not straddle
    the seam (a general map is not periodic in x; the seam case is the next test)."""
    F = np.asarray(F)
    r0 = lattice_gas(400, 3)
    c = np.array([BOX[0] / 2, BOX[1] / 2])
    u = (r0 - c) @ (F - np.eye(2)).T + np.array([7.3, 0.2])
    img1 = np.floor((r0[:, 0] + u[:, 0]) / BOX[0]).astype(int)
    r1 = r0 + u
    r1[:, 0] -= img1 * BOX[0]                                     # stored wrapped
    got = analysis.d2min(r0, r1, BOX, 2.0, np.zeros(len(r0), int), img1)
    assert np.mean(np.isnan(got)) < 0.05
    seam = (r0[:, 0] < 2.0) | (r0[:, 0] > BOX[0] - 2.0)
    assert np.nanmax(got[~seam]) < 1e-20


def test_d2min_zero_for_translation_and_shear_through_the_seam():
    """A shear x -> x + g y (with any translation) is periodic-consistent in x, so
    D2min is zero for every particle, including those across x = 0."""
    r0 = lattice_gas(400, 4)
    g = 0.4
    u = np.column_stack([g * r0[:, 1] + 12.5, np.full(len(r0), 0.1)])
    r1 = r0 + u
    img1 = np.floor(r1[:, 0] / BOX[0]).astype(int)
    r1[:, 0] -= img1 * BOX[0]
    got = analysis.d2min(r0, r1, BOX, 2.0, np.zeros(len(r0), int), img1)
    seam = (r0[:, 0] < 2.0) | (r0[:, 0] > BOX[0] - 2.0)
    assert seam.sum() > 20
    assert np.nanmax(got) < 1e-20
    # a random perturbation is seen
    rng = np.random.default_rng(0)
    r2 = r1 + 1e-3 * rng.standard_normal(r1.shape)
    assert np.nanmin(analysis.d2min(r0, r2, BOX, 2.0, np.zeros(len(r0), int), img1)) > 0


def test_d2min_nan_where_undefined():
    r0 = np.array([[1.0, 5.0], [1.5, 5.0], [2.0, 5.0], [20.0, 5.0]])   # collinear + isolated
    got = analysis.d2min(r0, r0 + 0.01, BOX, 1.2)
    assert np.all(np.isnan(got))


def brute_neighbor_change(r0, r1, box, r_min, dr):
    L_x = box[0]

    def dist(r):
        d = r[:, None] - r[None]
        d[..., 0] -= L_x * np.round(d[..., 0] / L_x)
        x = np.hypot(d[..., 0], d[..., 1])
        np.fill_diagonal(x, np.inf)
        return x
    a, b = dist(r0), dist(r1)
    lo, hi = r_min - dr / 2, r_min + dr / 2
    broken = np.any((a < lo) & (b > hi), axis=1)
    formed = np.any((b < lo) & (a > hi), axis=1)
    return broken, formed


def test_neighbor_change_matches_brute_force_and_time_reversal_swaps():
    r0 = lattice_gas(300, 5)
    rng = np.random.default_rng(6)
    r1 = r0 + 0.3 * rng.standard_normal(r0.shape)
    r1[:, 0] %= BOX[0]
    br, fo, ch = analysis.neighbor_change(r0, r1, BOX, 1.4, 0.2)
    wb, wf = brute_neighbor_change(r0, r1, BOX, 1.4, 0.2)
    assert np.array_equal(br, wb) and np.array_equal(fo, wf)
    assert np.array_equal(ch, br | fo) and br.any() and fo.any()
    rb, rf, rc = analysis.neighbor_change(r1, r0, BOX, 1.4, 0.2)
    assert np.array_equal(rb, fo) and np.array_equal(rf, br) and np.array_equal(rc, ch)


def test_neighbor_change_none_for_rigid_translation():
    r0 = lattice_gas(300, 7)
    r1 = r0 + np.array([13.7, 0.3])
    r1[:, 0] %= BOX[0]
    br, fo, ch = analysis.neighbor_change(r0, r1, BOX, 1.4)
    assert not ch.any()


def test_displacements_min_image_and_images():
    r0 = np.array([[29.9, 5.0], [0.1, 5.0]])
    r1 = np.array([[0.2, 5.1], [29.8, 4.9]])
    np.testing.assert_allclose(analysis.displacements(r0, r1, BOX), [[0.3, 0.1], [-0.3, -0.1]],
                               atol=1e-12)
    # with image counts a displacement longer than L_x / 2 is exact
    d = analysis.displacements(r0, r1, BOX, image0=[0, 0], image1=[2, -1])
    np.testing.assert_allclose(d, [[0.3 + 30.0, 0.1], [29.7 - 30.0, -0.1]], atol=1e-12)


def test_anisotropy_analytic_cases():
    rng = np.random.default_rng(8)
    r0 = lattice_gas(2000, 9)
    s = rng.standard_normal(2000)
    line = np.column_stack([s, 0.5 * s])                   # all along one direction
    r1 = r0 + line + np.array([0.2, 0.0])
    assert analysis.anisotropy(r0, r1, BOX) == pytest.approx(1.0, abs=1e-12)
    iso = 0.1 * rng.standard_normal((2000, 2))
    A = analysis.anisotropy(r0, r0 + iso, BOX)
    assert A < 0.1                                         # ~ 1/sqrt(N) noise
    na = analysis.nonaffine(r0, r0 + iso + 0.7, BOX)
    np.testing.assert_allclose(na.mean(axis=0), 0, atol=1e-12)
    M = analysis.anisotropy_tensor(na)
    lam = np.linalg.eigvalsh(M)
    assert A == pytest.approx((lam[1] - lam[0]) / (lam[1] + lam[0]), rel=1e-12)


def test_mean_anisotropy_over_snapshot_pairs():
    rng = np.random.default_rng(10)
    S, N = 40, 200
    pos = np.cumsum(0.05 * rng.standard_normal((S, N, 2)), axis=0) + lattice_gas(N, 11)
    m, se, A = analysis.mean_anisotropy(pos, BOX, lag=3)
    want = [analysis.anisotropy(pos[k], pos[k + 3], BOX) for k in range(S - 3)]
    np.testing.assert_allclose(A, want, rtol=1e-12)
    assert m == pytest.approx(np.mean(want)) and se > 0


def test_local_flow_subtraction_removes_a_shear_profile():
    """A channel-like shear u_x(y) is anisotropic by the paper's global subtraction
    (A ~ 1) and nothing by a local one fine enough to resolve it; with random kicks
    on top the local A equals a brute-force per-cell subtraction."""
    rng = np.random.default_rng(13)
    S, N = 6, 3000
    L_x, L_y = BOX
    p0 = np.column_stack([rng.uniform(0, L_x, N), rng.uniform(0, L_y, N)])
    pos = np.empty((S, N, 2))
    for k in range(S):
        pos[k, :, 0] = (p0[:, 0] + 0.1 * k * np.floor(p0[:, 1] / (L_y / 4))) % L_x
        pos[k, :, 1] = p0[:, 1]
    img = np.zeros((S, N), dtype=np.int64)
    for k in range(1, S):
        img[k] = img[k - 1] + (pos[k, :, 0] < pos[k - 1, :, 0] - L_x / 2)
    g, _, _ = analysis.mean_anisotropy(pos, BOX, 1, image=img)
    assert g > 0.99
    # (without kicks the local residual is round-off, whose A means nothing: not tested)
    kick = pos + 0.01 * rng.standard_normal(pos.shape)
    m, _, A = analysis.mean_anisotropy(kick, BOX, 2, image=img, local_bins=(3, 4))
    want = []
    for k in range(S - 2):
        d = kick[k + 2] - kick[k]
        d[:, 0] += (img[k + 2] - img[k]) * L_x
        by = np.clip(np.floor(kick[k][:, 1] / L_y * 4), 0, 3)    # edge rows hold strays
        c = (np.floor((kick[k][:, 0] % L_x) / L_x * 3) * 4 + by).astype(int)
        for u in np.unique(c):
            d[c == u] -= d[c == u].mean(axis=0)
        lam = np.linalg.eigvalsh(d.T @ d / N)
        want.append((lam[1] - lam[0]) / (lam[1] + lam[0]))
    np.testing.assert_allclose(A, want, rtol=1e-9)
    assert m < 0.2                                          # isotropic kicks remain
    with pytest.raises(ValueError, match="local_bins"):
        analysis.mean_anisotropy(pos, BOX, 1, local_bins=(0, 4))


def test_rdf_of_ideal_gas_is_one():
    L_x, L_y, w, sig = 60.0, 40.0, 0.5, 10.0
    rng = np.random.default_rng(12)
    pts = []
    while len(pts) < 12000:
        p = np.column_stack([rng.uniform(0, L_x, 4000), rng.uniform(w, L_y - w, 4000)])
        keep = np.hypot(p[:, 0] - L_x / 2, p[:, 1] - L_y / 2) >= sig / 2
        pts.extend(p[keep])
    r = np.array(pts[:12000])
    centres, g = analysis.rdf(r, (L_x, L_y), r_max=3.0, bin_width=0.1, w=w, sigma_obs=sig)
    assert np.all(np.abs(g[5:] - 1) < 0.08) and abs(g[5:].mean() - 1) < 0.01
    d = rng.normal(1, 0.15, len(r))
    xs, gs = analysis.rdf(r, (L_x, L_y), r_max=2.0, bin_width=0.1, w=w, sigma_obs=sig,
                          diameters=d, scaled=True)
    assert abs(gs[5:].mean() - 1) < 0.02


def test_first_minimum_of_a_known_curve():
    r = np.arange(0.01, 3.0, 0.02)
    g = 1 + np.exp(-(r - 1.0) ** 2 / 0.02) * 2 - 0.6 * np.exp(-(r - 1.45) ** 2 / 0.02)
    assert analysis.first_minimum(r, g) == pytest.approx(1.45, abs=0.03)


def test_steady_window_of_a_relaxing_trace():
    tau = 300.0
    t = np.arange(0, 20000.0, 10.0)
    rng = np.random.default_rng(13)
    e = 4.0 + 100 * np.exp(-t / tau) + 0.01 * rng.standard_normal(len(t))
    w = analysis.steady_window(t, e)
    # the transient is cut where it is no longer above the noise: between the times
    # at which the excess 100 exp(-t/tau) equals 10 and 0.1 noise amplitudes
    assert tau * np.log(100 / 0.1) < w["t_start"] < tau * np.log(100 / 0.001)
    rest = e[w["index"]:]
    assert abs(rest.mean() - 4.0) < 3 * 0.01 / np.sqrt(len(rest)) + 1e-4
    assert w["stationary"]
    # brute force of the MSER criterion over the first half
    n = len(e)
    mser = [np.sum((e[d:] - e[d:].mean()) ** 2) / (n - d) ** 2 for d in range(n // 2 + 1)]
    assert w["index"] == int(np.argmin(mser))
    # a trace that keeps drifting is not stationary
    assert not analysis.steady_window(t, 4.0 - t * 1e-4 + 0.001 * rng.standard_normal(n))[
        "stationary"]


def test_critical_force_crossing_and_interval():
    f = [1e-5, 1e-4, 1e-3, 1e-2]
    flowing, total = [0, 10, 90, 100], [100, 100, 100, 100]
    r = analysis.critical_force(f, flowing, total)
    # fractions 0, 0.1, 0.9, 1: crossing halfway between 1e-4 and 1e-3 on the log axis
    assert r["f_c"] == pytest.approx(10 ** -3.5, rel=1e-9)
    assert 1e-4 < r["low"] < r["f_c"] < r["high"] < 1e-3
    assert math.isnan(analysis.critical_force(f, [100] * 4, total)["f_c"])


def test_bulk_box_analysis_uses_the_y_image():
    """Periodic y: a rigid translation across the y seam changes no neighbour and
    leaves D2min zero; without periodic_y the same data would show changes."""
    r0 = lattice_gas(400, 21)
    r0[:, 1] = np.random.default_rng(22).uniform(0, BOX[1], len(r0))
    r1 = r0 + np.array([0.4, 5.5])
    iy1 = np.floor(r1[:, 1] / BOX[1]).astype(int)
    r1[:, 1] -= iy1 * BOX[1]
    ix1 = np.floor(r1[:, 0] / BOX[0]).astype(int)
    r1[:, 0] -= ix1 * BOX[0]
    z = np.zeros(len(r0), int)
    _, _, ch = analysis.neighbor_change(r0, r1, BOX, 1.4, periodic_y=True)
    assert not ch.any()
    _, _, ch_wrong = analysis.neighbor_change(r0, r1, BOX, 1.4)
    assert ch_wrong.any()
    D = analysis.d2min(r0, r1, BOX, 2.0, z, ix1, periodic_y=True, image0_y=z, image1_y=iy1)
    assert np.nanmax(D) < 1e-20
    u = analysis.displacements(r0, r1, BOX, z, ix1, periodic_y=True, image0_y=z, image1_y=iy1)
    np.testing.assert_allclose(u, np.tile([0.4, 5.5], (len(r0), 1)), atol=1e-12)
    L = (40.0, 40.0)
    pts = np.random.default_rng(23).uniform(0, 40.0, (8000, 2))
    c, g = analysis.rdf(pts, L, r_max=3.0, bin_width=0.1, w=0.0, sigma_obs=0.0, periodic_y=True)
    assert abs(g[5:].mean() - 1) < 0.01


def test_fc_text_is_the_one_formatter_of_f_c():
    """docs/convergence.md's and docs/results.md's f_c texts come from one function,
    differing only in digits, brackets and the scan's name."""
    from pyflow.analysis.flow import critical_force, fc_text
    from pyflow.studies import convergence, results
    fc = critical_force([1e-4, 1e-3, 1e-2], [0, 3, 3], [3, 3, 3])
    assert fc_text(fc) == convergence.fc_text(fc)
    assert fc_text(fc).startswith(f"{fc['f_c']:.3g} (")
    assert results._fmt_fc(fc) == fc_text(fc, digits=2, brackets=True, scan="scanned range")
    below = critical_force([1e-4, 1e-3], [3, 3], [3, 3])
    assert below["below_range"] and fc_text(below) == "below the scan"
    assert results._fmt_fc(below) == "below the scanned range"
    above = critical_force([1e-4, 1e-3], [0, 0], [3, 3])
    assert fc_text(above, scan="scanned range") == "above the scanned range"
