"""Coverage rasteriser and bright-field optics (rbcvision.render.optics)."""

import numpy as np
import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.geometry import polygon_area, polygon_centroid
from rbcvision.render.optics import Microscope, Optics, rasterise, render_frame
from rbcvision.render.shapes import default_shape

UM_PER_PX = 0.25


def _cell_px(kind="parachute", at=(40.0, 32.0), angle=0.0):
    xy = default_shape(kind).outline() / UM_PER_PX
    c, s = np.cos(angle), np.sin(angle)
    return xy @ np.array([[c, s], [-s, c]]) + at


def _moments(img):
    yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    m = img.sum()
    return m, (img * xx).sum() / m, (img * yy).sum() / m


@pytest.mark.parametrize("supersample", [2, 4, 8])
def test_coverage_area_and_centroid_are_unbiased(supersample):
    rng = np.random.default_rng(3)
    area_err, cen_err = [], []
    for kind in ("parachute", "slipper", "bullet", "round"):
        for _ in range(6):
            xy = _cell_px(kind, rng.uniform(28, 36, 2), rng.uniform(0, 2 * np.pi))
            m, cx, cy = _moments(rasterise([xy], (64, 64), supersample=supersample))
            area_err.append(m / abs(polygon_area(xy)) - 1)
            cen_err.append(np.hypot(cx - polygon_centroid(xy)[0], cy - polygon_centroid(xy)[1]))
    # measured: bias -0.4 % (ss=2) to -0.1 % (ss=8); centroid within 0.11 / 0.045 / 0.02 px,
    # i.e. a small fraction of a sub-pixel
    assert abs(np.mean(area_err)) < 0.005
    assert max(cen_err) < 0.25 / supersample


def test_coverage_is_a_fraction_and_clipped_at_the_border():
    xy = _cell_px(at=(3.0, 10.0))  # half outside on the left
    cov = rasterise([xy], (40, 60))
    assert cov.dtype == np.float32 and cov.min() >= 0 and cov.max() <= 1
    inside_part = cov.sum()
    assert 0.2 * abs(polygon_area(xy)) < inside_part < 0.8 * abs(polygon_area(xy))
    assert rasterise([], (5, 6)).sum() == 0
    assert rasterise([xy + 500], (40, 60)).sum() == 0


@pytest.mark.parametrize("motion", [(20.0, 0.0), (-15.0, 4.0)])
def test_motion_blur_keeps_area_and_centre_and_smears_along_the_motion(motion):
    xy = _cell_px(at=(60.0, 30.0))
    still = rasterise([xy], (64, 128))
    moving = rasterise([xy], (64, 128), motion_px=[motion])
    m0, cx0, cy0 = _moments(still)
    m1, cx1, cy1 = _moments(moving)
    assert m1 == pytest.approx(m0, rel=0.005)
    assert (cx1, cy1) == pytest.approx((cx0, cy0), abs=0.05)
    # wider along x by about the motion
    cols = lambda c: np.ptp(np.nonzero(c.sum(0) > 0.01)[0])  # noqa: E731
    assert cols(moving) - cols(still) == pytest.approx(abs(motion[0]), abs=2)


@pytest.mark.parametrize(("bit_depth", "dtype", "top"),
                         [(8, np.uint8, 255), (12, np.uint16, 4095), (16, np.uint16, 65535),
                          (32, np.float32, 1.0)])
def test_bit_depths_and_bright_field_look(bit_depth, dtype, top):
    optics = Optics(bit_depth=bit_depth, dust=0, gradient=0.0, drift=0.0)
    img = render_frame([_cell_px(at=(60.0, 32.0))], (64, 120), optics=optics, seed=1)
    assert img.dtype == dtype and img.shape == (64, 120)
    assert img.max() <= top
    f = img.astype(float) / top
    bg = np.median(f)
    assert bg == pytest.approx(optics.background, abs=0.01)
    cov = rasterise([_cell_px(at=(60.0, 32.0))], (64, 120))
    interior = f[cov > 0.99].mean()
    assert interior < bg - 0.5 * optics.contrast * bg  # absorbing interior
    # bright halo just outside the edge, dark rim just inside
    from scipy import ndimage

    mask = cov > 0.5
    ring_out = ndimage.binary_dilation(mask, iterations=3) & ~ndimage.binary_dilation(mask)
    ring_in = ndimage.binary_erosion(mask) & ~ndimage.binary_erosion(mask, iterations=3)
    assert f[ring_out].mean() > bg + 0.01
    assert f[ring_in].mean() < interior


def test_noise_level_matches_read_and_shot_noise():
    optics = Optics(dust=0, gradient=0.0, drift=0.0, bit_depth=32, noise=0.01, photons=2000)
    mic = Microscope((200, 300), optics=optics, rng=np.random.default_rng(0))
    frames = np.stack([mic.frame([]) for _ in range(4)])
    expect = np.sqrt(0.01**2 + optics.background / 2000)
    assert frames.std() == pytest.approx(expect, rel=0.05)
    # frames differ (fresh noise each frame), pixels independent of their neighbours
    assert not np.allclose(frames[0], frames[1])
    d = frames[0] - optics.background
    assert abs(np.corrcoef(d[:, 1:].ravel(), d[:, :-1].ravel())[0, 1]) < 0.05


def test_walls_dust_gradient_and_drift():
    wall = np.array([[-5, 20], [130, 20], [130, 24], [-5, 24]], float)
    optics = Optics(noise=0.0, photons=0.0, bit_depth=32, dust=5, gradient=0.1,
                    gradient_angle_deg=0.0, drift=0.05, drift_period_s=4.0)
    mic = Microscope((60, 120), optics=optics, walls=[wall], rng=np.random.default_rng(2))
    a = mic.clean([], t_s=0.0)
    b = mic.clean([], t_s=1.0)  # a quarter period: +5 %
    assert np.median(b / a) == pytest.approx(1.05, rel=1e-4)
    assert a[22, 60] < 0.8 * a[40, 60]  # the wall line is dark
    assert a[40, 110] > a[40, 10]  # illumination ramp along +x
    flat = Microscope((60, 120), optics=Optics(noise=0, photons=0, bit_depth=32, dust=0,
                                               gradient=0.0), rng=np.random.default_rng(2))
    speck = flat.clean([]) - Microscope(
        (60, 120), optics=Optics(noise=0, photons=0, bit_depth=32, dust=5, gradient=0.0),
        rng=np.random.default_rng(2)).clean([])
    assert speck.max() > 0.02  # dust darkens a few spots


def test_optics_are_validated():
    with pytest.raises(RbcVisionError, match="bit_depth"):
        Optics(bit_depth=10)
    with pytest.raises(RbcVisionError, match="noise"):
        Optics(noise=-1)
    with pytest.raises(RbcVisionError, match="background"):
        Optics(background=1.5)


def test_optics_round_trip_through_a_config_table():
    from rbcvision.config import params_from_dict, params_to_dict

    o = params_from_dict(Optics, {"contrast": 0.2, "bit_depth": 12, "exposure_s": 0.001},
                         "optics")
    assert (o.contrast, o.bit_depth, o.exposure_s) == (0.2, 12, 0.001)
    assert params_from_dict(Optics, params_to_dict(o)) == o
    with pytest.raises(RbcVisionError, match="unknown key"):
        params_from_dict(Optics, {"bitdepth": 12}, "optics")


def test_relief_darkens_the_side_it_points_to():
    xy = _cell_px("round", at=(40.0, 32.0))
    base = {"noise": 0.0, "photons": 0.0, "dust": 0, "gradient": 0.0, "drift": 0.0,
            "halo": 0.0, "bit_depth": 32, "contrast_sd": 0.0}
    flat = render_frame([xy], (64, 80), optics=Optics(**base))
    lit = render_frame([xy], (64, 80), optics=Optics(**base, relief=1.0,
                                                     relief_angle_deg=180.0))
    d = lit - flat
    r = 12.0  # the disc's radius in px
    left, right = d[32, int(40 - r)], d[32, int(40 + r)]
    assert left < -0.01 and right > 0.01  # darker towards -x, brighter on the far side
    assert abs(d[32, 40]) < 1e-4  # the flat interior is untouched


def test_per_cell_patches_equal_a_whole_frame_blur():
    from rbcvision.render.optics import modulation

    o = Optics(noise=0.0, photons=0.0, contrast_sd=0.0, relief=0.5, blur_px=1.5)
    mic = Microscope((60, 200), optics=o, rng=np.random.default_rng(0))
    outs = [_cell_px(k, at=(x, 30.0)) for k, x in
            (("parachute", 2.0), ("slipper", 60.0), ("bullet", 120.0), ("round", 197.0))]
    cov = rasterise(outs, (60, 200))
    m = modulation(cov, contrast=o.contrast, halo=o.halo, halo_px=o.halo_px,
                   blur_px=o.blur_px, relief=o.relief, relief_angle_deg=o.relief_angle_deg)
    whole = mic.illumination * (1 - (mic.static + m))
    assert np.abs(mic.clean(outs) - whole).max() < 1e-5


@pytest.mark.parametrize("exact", [False, True])
def test_shot_noise_mean_and_variance_at_low_counts(exact):
    # 20 electrons per background pixel: mean and variance of the Poisson law
    optics = Optics(dust=0, gradient=0.0, drift=0.0, bit_depth=32, noise=0.0,
                    photons=20 / 0.55, exact_poisson=exact)
    mic = Microscope((300, 300), optics=optics, rng=np.random.default_rng(1))
    e = mic.frame([]) * optics.photons
    assert e.mean() == pytest.approx(20.0, rel=0.01)
    assert e.var() == pytest.approx(20.0, rel=0.03)
    # the exact law gives whole electrons, never a negative count
    assert (np.allclose(e, np.round(e), atol=1e-3) and e.min() >= 0) == exact


def test_membrane_line_shows_where_adhering_cells_touch():
    from rbcvision.render.shapes import place_cluster

    outs = place_cluster([default_shape("bullet")] * 2, [0.05], nest_um=0.8)
    xy = [o / UM_PER_PX + (70.0, 32.0) for o in outs]
    contact = 70.0 + (outs[0][:, 0].min() + outs[1][:, 0].max()) / 2 / UM_PER_PX
    base = {"noise": 0.0, "photons": 0.0, "dust": 0, "gradient": 0.0, "drift": 0.0,
            "bit_depth": 32, "contrast_sd": 0.0}
    row = {}
    for membrane in (0.0, 0.15):
        img = render_frame(xy, (64, 120), optics=Optics(**base, membrane=membrane))
        row[membrane] = img[32]
    c = int(round(contact))
    line = row[0.15] - row[0.0]
    # a dark line at the contact (on the axis the halo of the summed coverage shows
    # only what the notches at the sides leak), little change deep inside the cells
    assert line[c - 1:c + 2].min() < -0.03
    assert abs(line[c - 10]) < 0.01 and abs(line[c + 10]) < 0.01


def test_negative_halo_is_the_other_side_of_focus():
    from scipy import ndimage

    base = {"noise": 0.0, "photons": 0.0, "dust": 0, "gradient": 0.0, "drift": 0.0,
            "bit_depth": 32, "contrast_sd": 0.0}
    xy = _cell_px(at=(60.0, 32.0))
    mask = rasterise([xy], (64, 120)) > 0.5
    ring_out = ndimage.binary_dilation(mask, iterations=3) & ~ndimage.binary_dilation(mask)
    for halo, brighter in ((0.7, True), (-0.7, False)):
        f = render_frame([xy], (64, 120), optics=Optics(**base, halo=halo))
        assert (f[ring_out].mean() > 0.55) == brighter
    with pytest.raises(RbcVisionError, match="halo"):
        Optics(halo=9.0)
