"""Layer operators of the vesicle simulator against exact identities."""

import math

import numpy as np
import pytest

from rbcvision.sim import kernels, outline


def _circle(n, radius=1.3, center=(0.2, -0.1)):
    th = np.arange(n) * 2 * np.pi / n
    return np.stack([center[0] + radius * np.cos(th), center[1] + radius * np.sin(th)], 1)


def _ops(xy, k=0.0, dl=True):
    g = outline.geometry(xy)
    S, D = kernels.self_matrices(g.x, g.y, g.xt, g.yt, g.xtt, g.ytt, k, dl)
    return g, S, D


@pytest.mark.parametrize("n", [16, 64])
def test_circle_single_layer_identities(n):
    R = 1.3
    g, S, D = _ops(_circle(n, R))
    normal = np.concatenate([g.nx, g.ny])
    tangent = np.concatenate([g.tx, g.ty])
    assert np.abs(S @ normal).max() < 1e-13
    assert np.abs(S @ tangent - R / 2 * tangent).max() < 1e-13
    th = np.arange(n) * 2 * np.pi / n
    for m in (2, 3, 5):
        f = np.cos(m * th)
        v = S @ np.concatenate([f * g.nx, f * g.ny])
        vn = v[:n] * g.nx + v[n:] * g.ny
        assert np.allclose(vn, R * m / (4 * (m * m - 1)) * f, atol=1e-13)


def test_circle_double_layer_rigid_motions():
    g, _, D = _ops(_circle(48))
    for q in (np.r_[np.ones(48), np.zeros(48)], np.r_[np.zeros(48), np.ones(48)],
              np.r_[-g.y + g.y.mean(), g.x - g.x.mean()]):
        assert np.abs(D @ q + 0.5 * q).max() < 1e-12


def test_single_layer_converges_spectrally_on_an_ellipse():
    # a smooth density on an ellipse: the error halves its digits each time N doubles
    def velocity(n):
        xy = outline.ellipse(n, reduced=0.7, angle_deg=20)
        g, S, _ = _ops(xy, dl=False)
        s = np.cumsum(g.weights) - g.weights[0]
        f = np.concatenate([np.cos(2 * np.pi * s / g.length), np.sin(4 * np.pi * s / g.length)])
        return (S @ f)[[0, n]]  # node 0 is at the same place for every n

    ref = velocity(512)
    errs = np.array([np.abs(velocity(n) - ref).max() for n in (32, 64, 128, 256)])
    ratios = errs[:-1] / errs[1:]
    # faster than any power of N: each doubling gains more digits than the last
    assert np.all(np.diff(ratios) > 0) and ratios[0] > 10
    assert errs[-1] < 1e-10


def test_periodic_kernels_equal_their_image_sums():
    L = 20.0
    k = 2 * math.pi / L
    m = np.arange(-20000, 20001)
    r1, r2 = (0.3, -0.7), (1.1, 0.4)

    def image_sum(rx, ry):
        X, Y = rx + m * L, ry + 0 * m
        rr = X * X + Y * Y
        return np.array([(-0.5 * np.log(rr) + X * X / rr).sum(), (X * Y / rr).sum(),
                         (-0.5 * np.log(rr) + Y * Y / rr).sum()])

    # the Stokeslet sum diverges like log, differences converge
    diff = image_sum(*r1) - image_sum(*r2)
    per = (np.array(kernels._periodic_parts(*r1, k)[:3])
           - np.array(kernels._periodic_parts(*r2, k)[:3]))
    assert np.allclose(per, diff, atol=1e-6)
    X, Y = r1[0] + m * L, r1[1] + 0 * m
    c = -4 / (X * X + Y * Y) ** 2
    p = kernels._periodic_parts(*r1, k)
    assert p[3] == pytest.approx((c * X**3).sum(), abs=1e-5)
    assert p[10] == pytest.approx((c * Y**3).sum(), abs=1e-9)
    assert p[6] == pytest.approx((c * X * Y * Y).sum(), abs=1e-9)


def test_fast_apply_matches_the_direct_kernel():
    rng = np.random.default_rng(3)
    t = rng.uniform(-2, 2, (7, 2))
    s = rng.uniform(-2, 2, (11, 2)) + np.array([25.0, 0.0])
    f = rng.normal(size=(11, 2))
    n = rng.normal(size=(11, 2))
    n /= np.linalg.norm(n, axis=1)[:, None]
    w = rng.uniform(0.1, 0.2, 11)
    k = 2 * math.pi / 20
    ux, uy = kernels.sl_apply(t[:, 0], t[:, 1], s[:, 0], s[:, 1], f[:, 0], f[:, 1], w, k)
    dx, dy = kernels.dl_apply(t[:, 0], t[:, 1], s[:, 0], s[:, 1], n[:, 0], n[:, 1], f[:, 0],
                              f[:, 1], w, k)
    for i in range(7):
        ex = np.zeros(2)
        ed = np.zeros(2)
        for j in range(11):
            p = kernels._periodic_parts(t[i, 0] - s[j, 0], t[i, 1] - s[j, 1], k)
            ex += kernels.INV4PI * w[j] * np.array([[p[0], p[1]], [p[1], p[2]]]) @ f[j]
            b = kernels._dl_block(t[i, 0] - s[j, 0], t[i, 1] - s[j, 1], n[j, 0], n[j, 1], k)
            ed += w[j] * np.array([[b[0], b[1]], [b[2], b[3]]]) @ f[j]
        assert np.allclose([ux[i], uy[i]], ex, atol=1e-12)
        assert np.allclose([dx[i], dy[i]], ed, atol=1e-12)


def test_outline_geometry_of_an_ellipse():
    xy = outline.ellipse(128, reduced=0.65, radius=1.0, angle_deg=90)
    g = outline.geometry(xy)
    assert g.area == pytest.approx(math.pi, rel=1e-10)
    assert outline.reduced_area(xy) == pytest.approx(0.65, rel=1e-8)
    assert np.ptp(g.speed) / g.speed.mean() < 1e-3  # equal arclength (to the resolution)
    assert np.sum(g.curvature * g.weights) == pytest.approx(2 * math.pi, rel=1e-6)
    a, b = outline.ellipse_axes(0.65)
    assert np.ptp(xy[:, 1]) == pytest.approx(2 * a, rel=1e-6)  # long axis across (90 deg)
