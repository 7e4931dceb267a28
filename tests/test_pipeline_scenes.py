"""process_video on the measurement issue's three synthetic scenes, scored against truth.

Scenes (rbcvision.render, truth from the outlines):
A. 30 fps, 1.39 mm/s, 0.25 um/px: parachutes, singles and hydrodynamic pairs;
B. 30 fps, 0.9 mm/s, 0.3 um/px: parachutes and bullets, a third of the groups
   adhering pairs (gaps 25-300 nm), a third hydrodynamic pairs;
C. 300 fps, 15.75 mm/s, 0.2 um/px: off-axis slippers flowing right to left.
Targets of the issue for the stages of this module (flow, link, clusters).
"""

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import cKDTree

from rbcvision import contracts
from rbcvision.pipeline import process_video
from rbcvision.quality import QualityParams
from rbcvision.render import render_recording, write_recording
from rbcvision.render.trains import END_TO_END_SCENES, end_to_end_scene

SCENES = END_TO_END_SCENES


def build(name, tmp_path, seed=0):
    spec = end_to_end_scene(name, seed=seed)
    frames, truth, channels = render_recording(spec, seed=seed + 1)
    path = write_recording(frames, tmp_path / f"scene_{name}.tif", um_per_px=spec.um_per_px,
                           fps=spec.fps)
    return path, truth, channels, spec


def match(cells, truth, max_px):
    """(truth row, measured row) pairs: nearest centroid in the same frame within max_px."""
    ti, mi = [], []
    by_frame = dict(list(cells.groupby("frame")))
    for f, t in truth.groupby("frame"):
        m = by_frame.get(f)
        if m is None:
            continue
        d, j = cKDTree(m[["x_px", "y_px"]].to_numpy()).query(t[["x_px", "y_px"]].to_numpy())
        ok = d <= max_px
        ti.extend(t.index[ok])
        mi.extend(m.index[j[ok]])
    return truth.loc[ti].reset_index(drop=True), cells.loc[mi].reset_index(drop=True)


@pytest.fixture(scope="module", params=list(SCENES))
def scored(request, tmp_path_factory):
    name = request.param
    path, truth, channels, spec = build(name, tmp_path_factory.mktemp(name))
    res = process_video(path)     # calibration from the sidecar the renderer wrote
    inner = truth["cells"][~truth["cells"]["edge"]]
    t, m = match(res.cells, inner, max_px=0.25 * 7.0 / spec.um_per_px)
    return name, res, truth, t, m, channels


def test_detections_match_before_scoring(scored):
    # Prerequisite of the scores below (the image stages' own targets are theirs).
    name, res, truth, t, m, _ = scored
    inner = truth["cells"][~truth["cells"]["edge"]]
    assert len(t) >= 0.99 * len(inner), f"{name}: {len(t)} of {len(inner)} true cells found"


def test_flow_orients_the_channel_and_measures_the_speed(scored):
    name, res, truth, t, m, channels = scored
    sc = SCENES[name]
    assert len(res.channels) == 1
    assert res.channels[0].direction == pytest.approx(channels[0].direction, abs=0.02)
    flow = res.summary["flow"]["0"]["displacement_px_frame"]
    assert flow == pytest.approx(sc["v"] / sc["fps"] / sc["um"], rel=0.01)
    assert (res.cells["velocity_um_s"].dropna() > 0).all()


def test_velocity_error_within_one_percent(scored):
    name, res, truth, t, m, _ = scored
    err = np.abs(m["velocity_um_s"] / t["velocity_um_s"] - 1).dropna()
    assert len(err) >= 0.95 * len(t)
    assert err.max() <= 0.01, f"{name}: worst velocity error {err.max():.4f}"
    assert res.summary["mean_velocity_um_s"] == pytest.approx(SCENES[name]["v"], rel=0.01)


def test_consecutive_detections_keep_one_id(scored):
    name, res, truth, t, m, _ = scored
    d = pd.DataFrame({"true": t["particle"], "frame": t["frame"], "got": m["particle"]})
    d = d.sort_values(["true", "frame"])
    same = (d["true"].diff() == 0) & (d["frame"].diff() == 1)
    kept = (d["got"].diff() == 0)[same].mean()
    assert kept >= 0.995, f"{name}: {kept:.4f} of consecutive detections kept their id"
    # and an id never jumps to another true cell
    d = d.sort_values(["got", "frame"])
    same_id = (d["got"].diff() == 0) & (d["got"] >= 0)
    assert (d["true"].diff() == 0)[same_id].mean() >= 0.995


def test_cluster_n_correct(scored):
    # over cells whose true cluster lies whole in the view, as `rbcvision validate`
    # scores cluster_n_acc: a cell cut by the image border joins no measured cluster
    name, res, truth, t, m, _ = scored
    key = ["frame", "channel", "cluster"]
    tc = truth["cells"]
    cut = tc.loc[tc.groupby(key)["edge"].transform("any"), key].drop_duplicates()
    whole = t[key].merge(cut, how="left", indicator=True)["_merge"].eq("left_only").to_numpy()
    assert whole.mean() > 0.8  # (most clusters are whole: the score means something)
    right = (t["cluster_n"].to_numpy()[whole] == m["cluster_n"].to_numpy()[whole]).mean()
    assert right >= 0.98, f"{name}: cluster_n right for {right:.3f} of cells"


def pair_matches(res, t, m):
    """Measured pairs joined to true pairs through the matched cells' true ids."""
    true_id = dict(zip(zip(m["frame"], m["particle"], strict=True), t["particle"], strict=True))
    p = res.pairs.assign(
        tf=[true_id.get(k, -9) for k in zip(res.pairs["frame"], res.pairs["front_particle"],
                                             strict=True)],
        tb=[true_id.get(k, -9) for k in zip(res.pairs["frame"], res.pairs["back_particle"],
                                             strict=True)])
    return p


def test_gaps_and_adhesion(scored):
    name, res, truth, t, m, _ = scored
    tp = truth["pairs"]
    j = pair_matches(res, t, m).merge(tp, left_on=["frame", "tf", "tb"],
                                      right_on=["frame", "front_particle", "back_particle"],
                                      suffixes=("", "_t"))
    assert len(j) >= 0.9 * len(tp), f"{name}: {len(j)} of {len(tp)} true pairs found"
    gap_err = np.median(np.abs(j["gap_um"] - j["gap_um_t"]))
    assert gap_err <= 0.25, f"{name}: median gap error {gap_err:.3f} um"


def test_adhering_vs_hydrodynamic(scored):
    name, res, truth, t, m, _ = scored
    tp = truth["pairs"]
    j = pair_matches(res, t, m).merge(tp, left_on=["frame", "tf", "tb"],
                                      right_on=["frame", "front_particle", "back_particle"],
                                      suffixes=("", "_t"))
    right = (j["adhering"] == j["adhering_t"]).mean()
    assert right >= 0.95, f"{name}: adhering right for {right:.3f} of pairs"


def test_tables_follow_the_contract(scored):
    name, res, truth, t, m, _ = scored
    for table in contracts.TABLES:
        df = getattr(res, table)
        for col, (dtype, _) in contracts.SCHEMAS[table].items():
            assert str(df[col].dtype) == dtype, (table, col)
    s = res.summary
    for key in ("input", "calibration", "frames_read", "frames_skipped", "n_cells", "n_tracks",
                "n_clusters", "mean_velocity_um_s", "capillary_number", "timings_s", "notes",
                "config", "versions"):
        assert key in s
    assert s["frames_read"] == SCENES[name]["n"]
    assert s["calibration"]["um_per_px"] == SCENES[name]["um"]
    # every cluster row counts its member cells
    counts = res.cells[res.cells["cluster"] >= 0].groupby(["frame", "channel", "cluster"]).size()
    key = pd.MultiIndex.from_frame(res.clusters[["frame", "channel", "cluster"]])
    assert (counts.reindex(key).to_numpy() == res.clusters["n"].to_numpy()).all()
    # a passing cluster keeps one cluster_track while it crosses the view
    multi = res.clusters[res.clusters["n"] >= 2]
    assert (multi["cluster_track"] >= 0).mean() >= 0.99


def test_axial_frame_follows_the_flow(scored):
    # s, offset, front and rear are in the oriented channel (also after a reversal)
    name, res, truth, t, m, _ = scored
    assert np.median(np.abs(m["s_px"] - t["s_px"])) <= 0.5
    assert np.median(np.abs(m["offset_px"] - t["offset_px"])) <= 0.5
    assert np.median(np.abs(m["front_px"] - t["front_px"])) <= 1.0
    assert np.median(np.abs(m["rear_px"] - t["rear_px"])) <= 1.0


def test_no_image_quality_warning_on_the_target_scenes(scored):
    # the scenes where the targets hold lie inside the image-quality envelope
    name, res, *_ = scored
    q = res.summary["image_quality"]
    limits = QualityParams()
    assert q["contrast_to_noise"] > limits.min_contrast_to_noise, (name, q)
    assert q["edge_width_um"] < limits.max_edge_um, (name, q)
    assert not [n for n in res.summary["notes"] if "contrast to noise" in n or "blurred" in n]
