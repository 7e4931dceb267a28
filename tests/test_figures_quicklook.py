"""The quick-look figure of one recording: what each panel counts."""

import numpy as np
import pandas as pd
import pytest

from rbcvision import contracts
from rbcvision.errors import RbcVisionError
from rbcvision.figures.quicklook import quicklook_figure, write_quicklook


def _tables(rng):
    n_tracks = 30
    v = rng.normal(900.0, 40.0, n_tracks)
    tracks = contracts.conform(pd.DataFrame({
        "particle": np.arange(n_tracks), "channel": 0, "first_frame": 0, "last_frame": 9,
        "n_frames": np.r_[np.full(n_tracks - 3, 10), 1, 1, 1], "velocity_um_s": v,
        "mean_offset_um": 0.0, "shape": ["parachute"] * 20 + ["slipper"] * 10,
        "velocity_px_frame": v / 30 / 0.25}), "tracks", strict=False)
    cells = contracts.conform(pd.DataFrame({
        "frame": np.repeat(np.arange(10), 3), "channel": 0,
        "offset_um": rng.normal(0.0, 1.0, 30)}), "cells", strict=False)
    # Cluster track 0 is seen as n = 2 in three frames and n = 3 once: one cluster of 2.
    clusters = contracts.conform(pd.DataFrame({
        "frame": [0, 1, 2, 3, 0, 5], "channel": 0, "cluster": [0, 0, 0, 0, 1, 0],
        "cluster_track": [0, 0, 0, 0, 1, -1], "n": [2, 2, 2, 3, 1, 4]}), "clusters", strict=False)
    pairs = contracts.conform(pd.DataFrame({
        "frame": np.arange(8), "gap_um": [0.05, 0.1, 0.02, 3.0, 4.0, 5.0, 6.0, np.nan],
        "adhering": [True, True, True, False, False, False, False, False]}), "pairs", strict=False)
    return cells, pairs, clusters, tracks


def _bar_heights(ax):
    return np.array([p.get_height() for p in ax.patches])


def test_panels_count_what_they_say():
    cells, pairs, clusters, tracks = _tables(np.random.default_rng(0))
    fig = quicklook_figure(cells, pairs, clusters, tracks, n_frames=12, title="rec")
    velocity, offset, sizes, gaps, per_frame, shapes = fig.axes
    assert _bar_heights(velocity).sum() == 27          # tracks seen in >= 2 frames
    assert "µm/s" in velocity.get_xlabel()
    # one observation per followed cluster (its most frequent n) and per unfollowed one
    assert [t.get_text() for t in sizes.get_xticklabels()] == ["1", "2", "4"]
    assert _bar_heights(sizes) == pytest.approx([1 / 3, 1 / 3, 1 / 3])
    labels = sorted(t.get_text() for t in gaps.get_legend().get_texts())
    assert labels == ["adhering (3)", "hydrodynamic (4)"]
    x, y = per_frame.lines[0].get_data()
    assert len(x) == 12 and list(y) == [3] * 10 + [0, 0]   # empty frames at the end count
    assert shapes.get_yticklabels()[0].get_text() == "parachute"
    assert offset.get_xlabel() == "span-wise offset (µm)"
    assert offset.get_ylabel() == "probability density"


def test_uncalibrated_tables_use_pixels_and_empty_ones_say_so(tmp_path):
    cells, pairs, clusters, tracks = _tables(np.random.default_rng(1))
    tracks["velocity_um_s"] = np.nan
    empty = {name: contracts.empty(name) for name in contracts.TABLES}
    fig = quicklook_figure(cells, pairs, clusters, tracks)
    assert "px/frame" in fig.axes[0].get_xlabel()
    fig = quicklook_figure(**empty)
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert {"no track velocity", "no clusters", "no neighbouring cells"} <= set(texts)


def test_write_quicklook_from_a_result_folder(tmp_path):
    from rbcvision.files import write_table

    for name, df in zip(contracts.TABLES, _tables(np.random.default_rng(2)), strict=True):
        write_table(df, tmp_path / f"{name}.parquet")
    path = write_quicklook(tmp_path)
    assert path == tmp_path / "quicklook.png"
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(RbcVisionError, match="no result folder"):
        write_quicklook(tmp_path / "nope")
