"""estimate_flow recovers a known displacement per frame from moving blobs."""

import numpy as np
import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.flow import FlowParams, estimate_flow, orient_channels, orient_detections
from rbcvision.geometry import Channel, horizontal_channel


def moving_cells(channel, shape, v, n_frames, rng, *, n_cells=12, length=30.0, noise=0.02):
    """Foreground frames of ellipsoidal cells at random spacings moving by v px/frame."""
    h, w = shape
    period = channel.length_px + 4 * abs(v) + 200
    gaps = rng.uniform(0.9, 4.0, n_cells) * length
    s0 = np.cumsum(gaps) % period
    off = rng.uniform(-3, 3, n_cells)
    ys, xs = np.mgrid[0:h, 0:w]
    s_pix, o_pix = channel.to_axis(xs, ys)
    frames = rng.normal(0, noise, (n_frames, h, w)).astype(np.float32)
    for t in range(n_frames):
        s = (s0 + v * t) % period - 2 * abs(v) - 100
        for sc, oc in zip(s, off, strict=True):
            r2 = ((s_pix - sc) / (length / 2)) ** 2 + ((o_pix - oc) / 12.0) ** 2
            frames[t] += 0.3 * np.clip(1 - r2, 0, None) ** 0.5
    return frames


@pytest.mark.parametrize("v", [4.3, 61.7, 184.2, -210.6, 380.4])
def test_displacement_recovered_horizontal(v):
    rng = np.random.default_rng(1)
    ch = horizontal_channel(0, 44.0, 12.0, 960)
    fg = moving_cells(ch, (88, 960), v, 24, rng)
    f = estimate_flow(fg, [ch])[0]
    assert f.measured and f.n_pairs >= 10
    assert f.displacement_px == pytest.approx(v, abs=max(0.5, 0.005 * abs(v)))


@pytest.mark.parametrize("v", [25.5, -90.2])
def test_displacement_recovered_tilted_and_vertical(v):
    rng = np.random.default_rng(2)
    tilted = Channel(0, (-0.5, 30.0), (np.cos(0.06), np.sin(0.06)), 12.0, 600.0)
    vertical = Channel(1, (150.0, -0.5), (0.0, 1.0), 12.0, 200.0)
    fg = moving_cells(tilted, (120, 600), v, 20, rng) + moving_cells(
        vertical, (120, 600), -v / 3, 20, rng, n_cells=6, length=20)
    flow = estimate_flow(fg, [tilted, vertical])
    assert flow[0].displacement_px == pytest.approx(v, abs=max(0.5, 0.01 * abs(v)))
    assert flow[1].displacement_px == pytest.approx(-v / 3, abs=max(0.5, 0.01 * abs(v / 3)))


def test_frame_step_divides_the_lag():
    rng = np.random.default_rng(3)
    ch = horizontal_channel(0, 44.0, 12.0, 960)
    fg = moving_cells(ch, (88, 960), 30.0, 20, rng)   # 30 px between processed frames
    f = estimate_flow(fg, [ch], frame_index=np.arange(20) * 3)[0]
    assert f.displacement_px == pytest.approx(10.0, abs=0.2)


def test_empty_channel_is_not_measured_and_orientation():
    rng = np.random.default_rng(4)
    ch = horizontal_channel(0, 44.0, 12.0, 480)
    fg = rng.normal(0, 0.02, (10, 88, 480)).astype(np.float32)
    f = estimate_flow(fg, [ch])[0]
    assert not f.measured and f.n_pairs == 0
    moving = moving_cells(ch, (88, 480), -40.0, 16, rng)
    flow = estimate_flow(moving, [ch])
    oriented, flow2, flipped = orient_channels([ch], flow)
    assert flipped == {0}
    assert oriented[0].direction == pytest.approx((-1.0, 0.0))
    assert flow2[0].displacement_px == pytest.approx(40.0, abs=0.5)
    # Re-estimating in the oriented channel gives the positive displacement.
    assert estimate_flow(moving, oriented)[0].displacement_px == pytest.approx(40.0, abs=0.5)


def test_bad_input_refused():
    ch = horizontal_channel(0, 4.0, 2.0, 10)
    with pytest.raises(RbcVisionError):
        estimate_flow(np.zeros((10, 10)), [ch])
    with pytest.raises(RbcVisionError):
        estimate_flow(np.zeros((2, 10, 10)), [ch], max_fraction=1.5)


def test_flow_params_refuse_nonsense():
    for bad in ({"max_fraction": 1.2}, {"max_fraction": 0.0}, {"pairs": 1}, {"pairs": 2.5}):
        with pytest.raises(RbcVisionError, match="flow."):
            FlowParams(**bad)


def test_detections_follow_their_reversed_channel():
    # detections measured in the channel as found, then the channel reversed by the
    # flow: their s, offset, front and rear are those of the same points in the new frame
    import pandas as pd

    rng = np.random.default_rng(5)
    ch = horizontal_channel(0, 44.0, 12.0, 480)
    other = horizontal_channel(1, 70.0, 12.0, 480)
    x, y = rng.uniform(20, 460, 6), 44.0 + rng.uniform(-8, 8, 6)
    s, off = ch.to_axis(x, y)
    det = pd.DataFrame({"channel": [0, 0, 0, 1, 1, 0], "s": s, "offset": off,
                        "front": s + 12.0, "rear": s - 9.0, "x": x, "y": y})
    assert orient_detections(det, [ch, other], set()) is det
    flipped = ch.reversed()
    out = orient_detections(det, [flipped, other], {0})
    mine = det["channel"].to_numpy() == 0
    s2, off2 = flipped.to_axis(x, y)
    np.testing.assert_allclose(out["s"][mine], s2[mine], atol=1e-9)
    np.testing.assert_allclose(out["offset"][mine], off2[mine], atol=1e-9)
    np.testing.assert_allclose(out["front"][mine], s2[mine] + 9.0, atol=1e-9)
    np.testing.assert_allclose(out["rear"][mine], s2[mine] - 12.0, atol=1e-9)
    pd.testing.assert_frame_equal(out[~mine], det[~mine])      # the other channel as it was
    assert det["s"].to_numpy() == pytest.approx(s)             # the input is not changed


def test_chunked_accumulation_matches_one_call_and_stops_when_full():
    from rbcvision.flow import FlowEstimator

    rng = np.random.default_rng(8)
    ch = horizontal_channel(0, 44.0, 12.0, 480)
    fg = moving_cells(ch, (88, 480), 33.3, 30, rng)
    whole = estimate_flow(fg, [ch])[0]
    est = FlowEstimator([ch], (88, 480), max_pairs=20)
    for a in range(0, 30, 10):
        est.add(fg[a:a + 10], np.arange(a, a + 10))
    f = est.result()[0]
    assert est.full and f.n_pairs == 20
    assert f.displacement_px == pytest.approx(whole.displacement_px, abs=0.3)
    assert f.displacement_px == pytest.approx(33.3, abs=0.5)
