import math

import numpy as np
import pytest

from rbcvision.calibration import Calibration
from rbcvision.errors import RbcVisionError


def test_conversions_are_consistent():
    cal = Calibration(um_per_px=0.25, fps=30)
    assert cal.um(8) == pytest.approx(2.0)
    assert cal.px(2.0) == pytest.approx(8.0)
    assert cal.um2(16) == pytest.approx(1.0)
    # 1.39 mm/s at 30 fps and 0.25 um/px is 185.3 px per frame
    assert cal.um_per_s(1390 / 30 / 0.25) == pytest.approx(1390.0)
    assert cal.seconds(60) == pytest.approx(2.0)
    np.testing.assert_allclose(cal.um(np.array([0.0, 4.0])), [0.0, 1.0])


def test_missing_calibration_gives_nan_not_a_guess():
    cal = Calibration()
    assert not cal.spatial and not cal.temporal
    assert math.isnan(cal.um(10)) and math.isnan(cal.um_per_s(1.0))
    half = Calibration(um_per_px=0.2)
    assert math.isnan(half.um_per_s(3.0)) and half.um(5) == pytest.approx(1.0)


@pytest.mark.parametrize("bad", [0, -0.1, float("nan"), float("inf"), "abc"])
def test_bad_calibration_is_refused(bad):
    with pytest.raises(RbcVisionError, match="um_per_px"):
        Calibration(um_per_px=bad)
    with pytest.raises(RbcVisionError, match="fps"):
        Calibration(fps=bad)
