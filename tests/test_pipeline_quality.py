"""Image quality: the edge width and contrast to noise the pipeline measures, the
summary's warnings outside the envelope of the accuracy targets (benchmarks/stress.py),
and ``segment.fit_alone = "auto"``.
"""

import math

import cv2
import numpy as np
import pytest

from rbcvision.config import PipelineConfig
from rbcvision.edges import coverage
from rbcvision.errors import RbcVisionError, RecordingNote
from rbcvision.pipeline import process_video
from rbcvision.quality import QualityParams
from rbcvision.render import ChannelSpec, Optics, SceneSpec, render_recording, write_recording
from rbcvision.render.scene import random_train
from rbcvision.segment import SegmentParams, detect_cells, edge_width_px


@pytest.mark.parametrize("sigma", [0.8, 1.5, 3.0])
def test_edge_width_of_a_blurred_disc(sigma):
    # a Gaussian-blurred straight edge rises from 25 % to 75 % over 2 x 0.674 sigma; a
    # disc of radius 40 px is straight enough, counting pixels between the two levels
    # is the error (measured 0.1-3.6 %)
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    outline = np.c_[80.3 + 40 * np.cos(t), 79.6 + 40 * np.sin(t)]
    img = cv2.GaussianBlur(coverage(outline, (160, 160)).astype(np.float32), (0, 0), sigma)
    assert edge_width_px(img, 1.0, [outline]) == pytest.approx(1.349 * sigma, rel=0.05)


def _recording(tmp_path, optics: Optics, *, um=0.25, seed=3, frames=40):
    rng = np.random.default_rng(seed)
    groups = random_train(rng, view_length_um=480 * um, duration_s=frames / 30.0,
                          velocity_um_s=1000.0, mix={"single": 0.5, "hydrodynamic": 0.5},
                          kinds=("parachute",))
    spec = SceneSpec(width_px=480, height_px=int(round(22 / um)), um_per_px=um, fps=30.0,
                     n_frames=frames, channels=(ChannelSpec(),), groups=groups, optics=optics)
    frames_, _, _ = render_recording(spec, seed=seed + 1)
    return write_recording(frames_, tmp_path / "rec.tif", um_per_px=um, fps=30.0)


def _quality_notes(summary):
    return [n for n in summary["notes"] if "contrast to noise" in n or "blurred" in n
            or "interior contrast" in n]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    # (stress points: default optics, 5x the read noise, 4.4x the blur)
    cases = {"good": Optics(), "noisy": Optics(noise=0.04), "blurred": Optics(blur_px=4.0)}
    out = {}
    for name, optics in cases.items():
        path = _recording(tmp_path_factory.mktemp(name), optics)
        out[name] = process_video(path).summary
        out[f"{name} path"] = path
    return out


def test_a_good_recording_has_no_quality_warning(runs):
    q = runs["good"]["image_quality"]
    assert not _quality_notes(runs["good"])
    assert q["contrast_to_noise"] > QualityParams().min_contrast_to_noise
    # 0.9 px blur and the 1 px smoothing: 1.35 px, the halo narrows the rise (~0.9 px)
    assert 0.6 <= q["edge_width_px"] <= 1.35 and q["edge_width_um"] < 0.3
    assert q["lone_cells_fitted_share"] == 0.0 and q["cells_measured"] >= 20


def test_noise_is_flagged_with_its_measured_ratio(runs):
    good, noisy = runs["good"]["image_quality"], runs["noisy"]["image_quality"]
    # the noise (read noise plus shot noise) grows ~3x, the cells' contrast does not
    assert noisy["noise"] > 2.5 * good["noise"]
    assert noisy["cell_contrast"] == pytest.approx(good["cell_contrast"], rel=0.15)
    notes = _quality_notes(runs["noisy"])
    assert len(notes) == 1 and notes[0].startswith("low contrast to noise")


def test_defocus_is_flagged_and_lone_cells_are_fitted(runs):
    q = runs["blurred"]["image_quality"]
    # sqrt(4^2 + 1) px of blur and smoothing: a rise of ~5.6 px less the halo's narrowing
    assert 3.0 < q["edge_width_px"] < 5.6
    assert q["edge_width_um"] == pytest.approx(0.25 * q["edge_width_px"])
    assert q["lone_cells_fitted_share"] == 1.0
    notes = _quality_notes(runs["blurred"])
    assert len(notes) == 1 and notes[0].startswith("blurred image")


def test_the_limits_are_the_config_s(runs):
    # the same recordings inside looser limits: no warning, the same measured quality
    loose = PipelineConfig.from_dict({"quality": {"min_contrast_to_noise": 1.5,
                                                  "max_edge_um": 2.0, "max_edge_px": 10.0}})
    for name in ("noisy", "blurred"):
        summary = process_video(runs[f"{name} path"], config=loose).summary
        assert not _quality_notes(summary), name
        assert summary["image_quality"] == pytest.approx(runs[name]["image_quality"],
                                                         nan_ok=True)
    # the limits' old place, [segment], is still read (with a note naming the new one)
    with pytest.warns(FutureWarning) as rec:
        old = PipelineConfig.from_dict({"segment": {"min_contrast_to_noise": 1.5,
                                                    "max_edge_um": 2.0, "max_edge_px": 10.0}})
    assert sorted(str(w.message).split()[2] for w in rec) == [
        "max_edge_px", "max_edge_um", "min_contrast_to_noise"]
    assert all("is now [quality]" in str(w.message) for w in rec)
    assert old == loose


def test_an_empty_view_says_no_cell_was_measured(tmp_path):
    spec = SceneSpec(width_px=200, height_px=88, n_frames=20, channels=(ChannelSpec(),))
    frames, _, _ = render_recording(spec, seed=1)
    path = write_recording(frames, tmp_path / "empty.tif", um_per_px=0.25, fps=30.0)
    summary = process_video(path).summary
    assert math.isnan(summary["image_quality"]["contrast_to_noise"])
    assert any("no cell with a measurable interior contrast" in n for n in summary["notes"])


def test_every_recording_note_is_warned_and_recorded_on_each_run(tmp_path):
    # warnings raised by the stages (here the calibration's, from the run itself) reach
    # the summary through one mechanism, in the order warned, on every run of this
    # process (the warnings registry would show a line only once)
    spec = SceneSpec(width_px=200, height_px=88, n_frames=12, channels=(ChannelSpec(),))
    frames, _, _ = render_recording(spec, seed=2)
    path = write_recording(frames, tmp_path / "uncalibrated.tif")
    for _ in range(2):
        with pytest.warns(RecordingNote) as rec:
            summary = process_video(path).summary
        warned = [str(w.message) for w in rec if w.category is RecordingNote]
        assert [w.split()[:3] for w in warned] == [["no", "pixel", "size"],
                                                   ["no", "frame", "rate"]]
        assert [n for n in summary["notes"] if n in warned] == warned


def _blurred_frame(blur_px, seed=5):
    um = 0.25
    rng = np.random.default_rng(seed)
    groups = random_train(rng, view_length_um=480 * um, duration_s=0.3,
                          velocity_um_s=1000.0, mix={"single": 1.0}, kinds=("parachute",))
    spec = SceneSpec(width_px=480, height_px=88, um_per_px=um, n_frames=6,
                     channels=(ChannelSpec(),), groups=groups,
                     optics=Optics(blur_px=blur_px, noise=0.002))
    frames, _, channels = render_recording(spec, seed=seed)
    empty, _, _ = render_recording(SceneSpec(width_px=480, height_px=88, um_per_px=um,
                                             n_frames=1, channels=(ChannelSpec(),),
                                             optics=Optics(blur_px=blur_px, noise=0.0)),
                                   seed=seed)
    bg = empty[0].astype(np.float32)
    return (bg - frames.astype(np.float32)) / bg, channels


@pytest.mark.parametrize("blur_px, um_per_px, fitted", [
    (0.9, 0.25, False),   # edges ~0.22 um: below fit_alone_edge_um
    (2.5, 0.25, True),    # ~0.55 um
    (2.5, None, False),   # no pixel size: "auto" cannot judge, so it does not fit
])
def test_fit_alone_auto_follows_the_edge_width(blur_px, um_per_px, fitted):
    fg, channels = _blurred_frame(blur_px)
    stats: dict = {}
    detect_cells(fg, 0, channels, noise=0.004, um_per_px=um_per_px, stats=stats)
    assert stats["edge_cells"] >= 3
    assert stats["fitted_alone_chunks"] == int(fitted)
    forced: dict = {}
    detect_cells(fg, 0, channels, segment=SegmentParams(fit_alone=True), noise=0.004,
                 stats=forced)
    assert forced["fitted"] >= stats["edge_cells"] // 2  # lone cells fitted when forced
    assert (stats["fitted"] >= forced["fitted"] // 2) == fitted


def test_fit_alone_edge_um_sets_where_auto_fits():
    fg, channels = _blurred_frame(0.9)  # edges ~0.22 um: not fitted by default (above)
    stats: dict = {}
    detect_cells(fg, 0, channels, segment=SegmentParams(fit_alone_edge_um=0.1),
                 noise=0.004, um_per_px=0.25, stats=stats)
    assert stats["fitted_alone_chunks"] == 1 and stats["fitted"] >= stats["edge_cells"] // 2


@pytest.mark.parametrize("kwargs, match", [
    ({"fit_alone": "sometimes"}, "fit_alone"),
    ({"fit_alone_edge_um": 0.0}, "fit_alone_edge_um"),
])
def test_segment_params_are_validated(kwargs, match):
    with pytest.raises(RbcVisionError, match=match):
        SegmentParams(**kwargs)


@pytest.mark.parametrize("kwargs, match", [
    ({"min_contrast_to_noise": -1.0}, "min_contrast_to_noise"),
    ({"max_edge_um": math.nan}, "max_edge_um"),
    ({"max_edge_px": 0.0}, "max_edge_px"),
    ({"min_frames_in_view": 0.0}, "min_frames_in_view"),
    ({"flow_min_peak": 1.5}, "flow_min_peak"),
    ({"max_single_frame_share": -0.1}, "max_single_frame_share"),
])
def test_quality_params_are_validated(kwargs, match):
    with pytest.raises(RbcVisionError, match=match):
        QualityParams(**kwargs)
