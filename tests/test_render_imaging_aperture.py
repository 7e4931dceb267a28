"""The aperture loss of the wave image model (rbcvision.render.imaging.aperture_fraction)
on patches of any size, a cell's one-pixel sliver entering the view included."""

import numpy as np
import pytest

from rbcvision.render.imaging import aperture_fraction

OPTICS = {"um_per_px": 0.25, "wavelength_um": 0.55, "na_objective": 0.4,
          "na_condenser": 0.2, "tilt_na": 0.1, "tilt_angle_deg": 30.0}


@pytest.mark.parametrize("shape", [(1, 7), (7, 1), (1, 1), (0, 4), (2, 2)])
def test_thin_patches_keep_their_shape(shape):
    rng = np.random.default_rng(4)
    phase = rng.uniform(0, 2, shape).astype(np.float32)
    out = aperture_fraction(phase, **OPTICS)
    assert out.shape == shape and out.dtype == np.float32
    assert np.all((out >= 0) & (out <= 1))


def test_sliver_loses_light_only_along_it():
    # a one-row patch: no gradient across it, the gradient along it as in a wider one
    ramp = np.tile(np.linspace(0, 40, 9, dtype=np.float32), (3, 1))
    wide = aperture_fraction(ramp, **OPTICS)
    thin = aperture_fraction(ramp[:1], **OPTICS)
    np.testing.assert_allclose(thin[0], wide[1], atol=1e-6)
    flat = aperture_fraction(np.zeros((1, 9), np.float32), **OPTICS)
    np.testing.assert_allclose(flat, 1.0)
