"""The wave image model of the renderer (rbcvision.render.imaging, Optics(image_model="wave"))."""

import numpy as np
import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.render.imaging import thickness_profile
from rbcvision.render.optics import (
    OPTICS_PRESETS,
    Microscope,
    Optics,
    optics_preset,
    rasterise,
)

UM = 0.25
SHAPE = (96, 96)
CENTRE = (47.5, 47.5)  # between pixels: the mirror image of the grid is the grid


def _disc(r_px=16.0, at=CENTRE, n=256):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([at[0] + r_px * np.cos(t), at[1] + r_px * np.sin(t)], 1)


def _wave(**changes):
    base = {"image_model": "wave", "um_per_px": UM, "noise": 0.0, "photons": 0.0, "dust": 0,
            "gradient": 0.0, "drift": 0.0, "bit_depth": 32, "contrast_sd": 0.0,
            "blur_px": 0.0}
    return Optics(**{**base, **changes})


def _change(optics, outlines, shape=SHAPE, **kw):
    """``I / B - 1`` of outlines, noise-free."""
    mic = Microscope(shape, optics=optics, rng=np.random.default_rng(0))
    return mic.clean(outlines, **kw) / mic.illumination - 1


def test_in_focus_absorber_renders_its_transmission():
    mu, t = 0.2, 2.0
    o = _wave(index_contrast=0.0, absorption_per_um=mu, thickness_um=t, defocus_um=0.0,
              na_objective=0.9, na_condenser=0.6)
    d = _change(o, [_disc(16.0)])
    # the centre of a dome is its thickest point: transmission exp(-mu t)
    assert 1 + d[47:49, 47:49].mean() == pytest.approx(np.exp(-mu * t), abs=0.01)
    # far outside nothing; the total darkening is the object's (the transfer is 1 at f = 0)
    yy, xx = np.mgrid[0:96, 0:96]
    r = np.hypot(xx - CENTRE[0], yy - CENTRE[1])
    assert np.abs(d[r > 30]).max() < 0.01
    cov = rasterise([_disc(16.0)], SHAPE)
    assert -d.sum() > 0.7 * (1 - np.exp(-mu * t)) * cov.sum()
    # centred on the outline's centre (symmetric optics)
    w = -d
    assert (w * xx).sum() / w.sum() == pytest.approx(CENTRE[0], abs=0.02)
    assert (w * yy).sum() / w.sum() == pytest.approx(CENTRE[1], abs=0.02)


def test_a_pure_phase_object_in_focus_is_invisible():
    o = _wave(absorption_per_um=0.0, index_contrast=0.06, defocus_um=0.0)
    d = _change(o, [_disc(16.0)])
    assert np.abs(d).max() < 1e-4


def _ring_means(d, r_px=16.0):
    yy, xx = np.mgrid[0:SHAPE[0], 0:SHAPE[1]]
    r = np.hypot(xx - CENTRE[0], yy - CENTRE[1])
    inner = d[(r > r_px - 4) & (r < r_px - 0.5)].mean()
    outer = d[(r > r_px + 0.5) & (r < r_px + 4)].mean()
    return inner, outer


def test_phase_contrast_reverses_with_the_sign_of_defocus():
    above = _change(_wave(absorption_per_um=0.0, defocus_um=2.0), [_disc(16.0)])
    below = _change(_wave(absorption_per_um=0.0, defocus_um=-2.0), [_disc(16.0)])
    assert np.abs(above).max() > 0.03  # defocus makes the phase visible
    np.testing.assert_allclose(above, -below, atol=1e-5)  # linear in phase, odd in z
    # focus past the cell: bright just inside the edge, dark just outside; below: reversed
    inner, outer = _ring_means(above)
    assert inner > 0.01 and outer < -0.005
    inner, outer = _ring_means(below)
    assert inner < -0.01 and outer > 0.005


def test_a_wider_condenser_damps_the_defocus_rings():
    narrow = _change(_wave(absorption_per_um=0.0, defocus_um=3.0, na_condenser=0.05),
                     [_disc(16.0)])
    wide = _change(_wave(absorption_per_um=0.0, defocus_um=3.0, na_condenser=0.45),
                   [_disc(16.0)])
    assert np.abs(wide).max() < 0.8 * np.abs(narrow).max()


def test_oblique_light_gives_relief_antisymmetric_along_the_tilt():
    # the first-order transfer alone (the refraction loss is not antisymmetric)
    o = _wave(absorption_per_um=0.0, na_condenser=0.1, tilt_na=0.35, tilt_angle_deg=0.0,
              refraction=False)
    d = _change(o, [_disc(16.0)])
    assert np.abs(d).max() > 0.02  # in focus, visible only through the oblique light
    # antisymmetric along x (the tilt), symmetric along y
    np.testing.assert_allclose(d, -d[:, ::-1], atol=1e-5)
    np.testing.assert_allclose(d, d[::-1, :], atol=1e-5)
    # the edge facing the tilt is bright, the other dark
    row = d[47:49].mean(0)
    assert row[int(CENTRE[0] + 16)] > 0.01 and row[int(CENTRE[0] - 16)] < -0.01
    # turning the tilt turns the relief
    turned = _change(_wave(absorption_per_um=0.0, na_condenser=0.1, tilt_na=0.35,
                           tilt_angle_deg=90.0, refraction=False), [_disc(16.0)])
    np.testing.assert_allclose(turned, d.T, atol=1e-5)


def test_refraction_out_of_the_aperture_darkens_steep_edges():
    # a full condenser leaves no margin: light turned by the edge's phase gradient is lost
    full = _wave(absorption_per_um=0.0, na_objective=0.5, na_condenser=0.5)
    d = _change(full, [_disc(16.0)])
    inner, _ = _ring_means(d)
    assert inner < -0.02
    assert abs(d[47:49, 47:49].mean()) < 0.005  # the flat top turns no light
    assert np.abs(_change(Optics(**{**full.__dict__, "refraction": False}),
                          [_disc(16.0)])).max() < 1e-4
    # oblique light: the edge turning the light further off axis loses more
    tilted = _change(_wave(absorption_per_um=0.0, na_condenser=0.1, tilt_na=0.35),
                     [_disc(16.0)])
    row = tilted[47:49].mean(0)
    far, near = row[int(CENTRE[0] - 15)], row[int(CENTRE[0] + 15)]
    assert far < near
    # a weak phase object keeps its light (the deflection stays inside the margin)
    weak = _change(_wave(absorption_per_um=0.0, index_contrast=0.005), [_disc(16.0)])
    assert np.abs(weak).max() < 1e-4


def test_motion_blur_keeps_the_total_and_the_centre():
    o = _wave(defocus_um=-1.5)
    xy = _disc(10.0, at=(60.0, 48.0))
    shape = (96, 128)
    still = _change(o, [xy], shape=shape)
    moving = _change(o, [xy], shape=shape, motion_px=[(12.0, 0.0)])
    assert moving.sum() == pytest.approx(still.sum(), rel=0.01)
    # the darkening's first moment is the object's (the transfer is flat at f = 0),
    # taken on a window: far halos wrap round the periodic frame
    xx = np.arange(20, 101)
    cx = lambda d: (d[:, 20:101].sum(0) * xx).sum() / d[:, 20:101].sum()  # noqa: E731
    assert cx(still) == pytest.approx(60.0, abs=0.05)
    assert cx(moving) == pytest.approx(60.0, abs=0.05)
    assert np.abs(moving).max() < np.abs(still).max()  # smeared


def test_per_cell_density_scales_the_object():
    o = _wave(defocus_um=-1.5, absorption_per_um=0.0)  # phase only: linear in thickness
    one = _change(o, [_disc(10.0)])
    thick = _change(o, [_disc(10.0)], density=[1.3])
    np.testing.assert_allclose(thick, 1.3 * one, atol=1e-5)


def test_thickness_profiles():
    u = np.linspace(0, 1, 201)
    dome = thickness_profile(u, "dome")
    disco = thickness_profile(u, "discocyte")
    assert dome[0] == 0 and dome[-1] == pytest.approx(1.0)
    assert disco[0] == 0 and disco.max() == pytest.approx(1.0, abs=1e-3)
    # biconcave: the centre is a third of the rim's peak (Evans-Fung: 0.81 / 2.58 um)
    assert disco[-1] == pytest.approx(0.31, abs=0.02)
    assert 0.2 < u[np.argmax(disco)] < 0.4  # the rim peaks at r ~ 0.7 R


def test_vignetting_falls_quadratically_to_the_corners():
    o = _wave(vignetting=0.3)
    mic = Microscope((101, 201), optics=o, rng=np.random.default_rng(0))
    b = mic.illumination / o.background
    assert b[50, 100] == pytest.approx(1.0, abs=1e-6)
    assert b[0, 0] == pytest.approx(0.7, abs=1e-6) and b[100, 200] == pytest.approx(0.7, abs=1e-6)
    # halfway along the diagonal: a quarter of the loss
    assert b[25, 50] == pytest.approx(1 - 0.3 / 4, abs=1e-6)


def test_uneven_illumination_has_the_set_spread_and_scale():
    o = _wave(illumination_sd=0.05, illumination_scale_px=20.0)
    b = Microscope((256, 256), optics=o, rng=np.random.default_rng(4)).illumination
    rel = b / b.mean()
    assert rel.std() == pytest.approx(0.05, rel=0.02)
    assert np.abs(np.diff(rel, axis=1)).mean() < 0.1 * rel.std()  # smooth, not pixel noise
    # off by default: the default view is uniform up to its ramp
    assert Microscope((64, 64), optics=_wave(), rng=np.random.default_rng(4)
                      ).illumination.std() < 1e-6


def test_walls_stuck_cells_and_the_camera_work_in_the_wave_model():
    wall = np.array([[-5, 20], [130, 20], [130, 24], [-5, 24]], float)
    o = _wave(defocus_um=1.0, noise=0.01, photons=2000.0, dust=3, bit_depth=8)
    mic = Microscope((64, 128), optics=o, walls=[wall], stuck=[_disc(8.0, at=(90.0, 45.0))],
                     rng=np.random.default_rng(1))
    img = mic.frame([_disc(8.0, at=(40.0, 45.0))])
    assert img.dtype == np.uint8 and img.shape == (64, 128)
    clean = mic.clean([])
    assert clean[22, 10] < 0.8 * clean[50, 10]  # the wall absorbs
    assert abs(clean[45, 90] - clean[50, 10]) > 0.01  # the stuck cell shows


def test_presets_load_and_dark_is_the_default():
    assert optics_preset("dark") == Optics()
    assert Optics().image_model == "kernel"
    for name in OPTICS_PRESETS:
        o = optics_preset(name, um_per_px=0.3)
        assert o.um_per_px == 0.3
        d = _change(o.__class__(**{**o.__dict__, "noise": 0.0, "photons": 0.0, "dust": 0}),
                    [_disc(12.0)])
        assert np.abs(d).max() > 0.02, name  # every preset shows the cell
    assert {"dark", "relief", "defocus_above", "defocus_below"} <= set(OPTICS_PRESETS)
    assert optics_preset("defocus_above").defocus_um > 0 > optics_preset("defocus_below").defocus_um
    assert optics_preset("relief", tilt_angle_deg=90.0).tilt_angle_deg == 90.0
    with pytest.raises(RbcVisionError, match="unknown optics preset 'foo'; known"):
        optics_preset("foo")


@pytest.mark.parametrize(("changes", "match"), [
    ({"image_model": "waves"}, "image_model must be one of"),
    ({"thickness_profile": "cup"}, "thickness_profile must be one of"),
    ({"wavelength_um": 5.0}, r"wavelength_um must lie in \[0.3, 1.2\]"),
    ({"na_objective": 0.4, "na_condenser": 0.3, "tilt_na": 0.2}, "must not exceed na_objective"),
    ({"vignetting": 1.0}, "vignetting must lie in"),
    ({"defocus_um": float("nan")}, "defocus_um must lie in"),
    ({"na_objective": 1.4}, "cannot exceed the medium's index"),
])
def test_wave_parameters_are_validated(changes, match):
    with pytest.raises(RbcVisionError, match=match):
        Optics(**changes)
    with pytest.raises(RbcVisionError, match="um_per_px must be > 0"):
        Microscope((8, 8), optics=Optics(), rng=np.random.default_rng(0), um_per_px=0.0)


def test_wave_optics_round_trip_through_a_config_table():
    from rbcvision.config import params_from_dict, params_to_dict

    o = params_from_dict(Optics, {"image_model": "wave", "defocus_um": -2.0,
                                  "thickness_profile": "discocyte"}, "optics")
    assert (o.image_model, o.defocus_um, o.thickness_profile) == ("wave", -2.0, "discocyte")
    assert params_from_dict(Optics, params_to_dict(o)) == o
