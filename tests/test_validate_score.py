"""Matching detections to truth and the validation scores (rbcvision.validate)."""

import json
import math

import pandas as pd
import pytest

from rbcvision.cli import main
from rbcvision.errors import RbcVisionError
from rbcvision.outputs import write_table
from rbcvision.render import GroupSpec, Optics, SceneSpec, render_recording
from rbcvision.render.shapes import default_shape
from rbcvision.validate import METRICS, match_detections, score, score_tables

UM = 0.25


@pytest.fixture(scope="module")
def truth():
    P, B, S = (default_shape(k) for k in ("parachute", "bullet", "slipper"))
    v = 600.0  # 6 um per frame: cells cross the 120 um view in 20 frames
    groups = (GroupSpec(100.0, v, (P,)), GroupSpec(70.0, v, (B, B), (0.1,), None, 0.8),
              GroupSpec(40.0, v, (P, P), (2.0,)), GroupSpec(8.0, v, (S,), (), (1.5,)),
              GroupSpec(-25.0, v, (B, B, B), (0.05, 0.2), None, 0.8),
              GroupSpec(-60.0, v, (P, S), (2.5,), (0.0, -1.5)))
    spec = SceneSpec(width_px=480, height_px=64, um_per_px=UM, fps=100.0, n_frames=20,
                     groups=groups, optics=Optics(noise=0.0, photons=0.0))
    _, tr, _ = render_recording(spec, seed=0)
    assert tr["cells"].edge.any() and (~tr["cells"].edge).sum() > 60
    assert tr["pairs"].adhering.any() and (~tr["pairs"].adhering).any()
    return tr


def _score(tr, cells=None, pairs=None):
    return score_tables(tr["cells"], tr["cells"] if cells is None else cells,
                        truth_pairs=tr["pairs"], result_pairs=tr["pairs"] if pairs is None
                        else pairs, um_per_px=UM)


def _inner(tr):
    return tr["cells"][~tr["cells"].edge]


def test_perfect_result_scores_perfect(truth):
    s = _score(truth)
    assert list(s)[:len(METRICS)] == list(METRICS)
    for k in ("precision", "recall", "cluster_n_acc", "link_acc", "adhering_acc",
              "pair_recall"):
        assert s[k] == 1.0
    for k in ("centroid_err_um", "length_err_um", "gap_err_um", "offset_err_um",
              "velocity_rel_err"):
        assert s[k] == 0.0
    n = len(_inner(truth))
    assert (s["n_truth"], s["n_matched"], s["n_false_pos"], s["n_missed"]) == (n, n, 0, 0)


def test_shape_accuracy_counts_wrong_labels_over_labelled_cells(truth):
    assert _score(truth)["shape_acc"] == 1.0
    r = truth["cells"].copy()
    inner = r.index[~r.edge]
    wrong = inner[::4]
    r.loc[wrong, "shape"] = "round"
    assert _score(truth, r)["shape_acc"] == pytest.approx(1 - len(wrong) / len(inner))
    assert math.isnan(_score(truth, r.drop(columns="shape"))["shape_acc"])


def test_shifted_centroids_and_biased_measures(truth):
    r = truth["cells"].copy()
    r["x_px"] += 0.4
    r["length_um"] += 0.3
    r["offset_um"] -= 0.12
    r["velocity_um_s"] *= 1.02
    s = _score(truth, r)
    assert s["centroid_err_um"] == pytest.approx(0.4 * UM)
    assert s["length_err_um"] == pytest.approx(0.3)
    assert s["offset_err_um"] == pytest.approx(0.12)
    assert s["velocity_rel_err"] == pytest.approx(0.02)
    assert s["precision"] == s["recall"] == 1.0


def test_dropped_and_extra_detections(truth):
    inner = _inner(truth)
    drop = inner.index[::7]
    r = truth["cells"].drop(index=drop)
    extra = inner.iloc[:5].copy()
    extra["y_px"] = 2.0  # on the top border of the view, far from every cell
    extra["x_px"] = inner.x_px.iloc[:5].to_numpy()
    r = pd.concat([r, extra], ignore_index=True)
    s = _score(truth, r)
    n = len(inner)
    assert s["recall"] == pytest.approx((n - len(drop)) / n)
    assert s["precision"] == pytest.approx((n - len(drop)) / (n - len(drop) + 5))
    assert (s["n_missed"], s["n_false_pos"]) == (len(drop), 5)


def test_swapped_ids_break_exactly_two_links(truth):
    inner = _inner(truth)
    counts = inner.groupby("particle").frame.agg(["min", "max", "count"])
    # two cells seen together over several frames
    both = inner.groupby("frame").particle.apply(set)
    a, b, f = None, None, None
    for fr, ps in both.items():
        for p in sorted(ps):
            for q in sorted(ps):
                if p < q and fr - 1 in both and {p, q} <= both[fr - 1]:
                    a, b, f = p, q, fr
                    break
            if a is not None:
                break
        if a is not None:
            break
    assert a is not None and counts.loc[a, "count"] > 1
    r = truth["cells"].copy()
    later = r.frame >= f
    pa, pb = (later & (r.particle == a)), (later & (r.particle == b))
    r.loc[pa, "particle"] = b
    r.loc[pb, "particle"] = a
    s = _score(truth, r)
    steps = sum(len(g) - 1 for _, g in inner.groupby("particle"))
    assert s["link_acc"] == pytest.approx((steps - 2) / steps)
    # every second frame processed (frame skipping): the steps span two frames
    skipped = truth["cells"][truth["cells"].frame % 2 == 0]
    assert _score(truth, skipped)["link_acc"] == 1.0
    unlinked = truth["cells"].copy()
    unlinked["particle"] = -1
    assert _score(truth, unlinked, pairs=truth["pairs"].iloc[:0])["link_acc"] == 0.0


def test_wrong_cluster_n_gaps_and_adhesion(truth):
    inner = _inner(truth)
    r = truth["cells"].copy()
    wrong = inner.index[:4]
    r.loc[wrong, "cluster_n"] += 1
    p = truth["pairs"].copy()
    p["gap_um"] += 0.2
    s0 = _score(truth)
    flip = p.index[:3]
    p.loc[flip, "adhering"] = ~p.loc[flip, "adhering"]
    s = _score(truth, r, p)
    cells = truth["cells"]
    cut = cells.groupby(["frame", "channel", "cluster"])["edge"].transform("any")
    scored = inner.index[~cut.loc[inner.index].to_numpy()]
    assert s["cluster_n_acc"] == pytest.approx(1 - len(wrong.intersection(scored)) / len(scored))
    assert s["gap_err_um"] == pytest.approx(0.2)
    n_pairs = s0["n_pairs_truth"]
    # the flipped pairs count only if both of their cells are in view
    tp = truth["pairs"].loc[flip]
    key = set(zip(inner.frame, inner.particle, strict=True))
    counted = sum((f, a) in key and (f, b) in key for f, a, b in
                  zip(tp.frame, tp.front_particle, tp.back_particle, strict=True))
    assert s["adhering_acc"] == pytest.approx(1 - counted / n_pairs)
    assert s["pair_recall"] == 1.0
    no_pairs = _score(truth, pairs=truth["pairs"].iloc[:0])
    assert no_pairs["pair_recall"] == 0.0 and math.isnan(no_pairs["gap_err_um"])


def test_edge_cells_are_dont_care(truth):
    cells = truth["cells"]
    edge = cells[cells.edge]
    # missing every edge cell costs nothing
    s = _score(truth, cells[~cells.edge])
    assert s["recall"] == 1.0 and s["precision"] == 1.0
    # a cut cell found off its true centroid (but within one length) is not a false positive
    r = pd.concat([cells[~cells.edge], edge.assign(x_px=edge.x_px + 0.8 * edge.length_px)])
    s = _score(truth, r)
    assert s["precision"] == 1.0 and s["n_ignored"] == len(edge)


def test_hungarian_beats_greedy_and_respects_the_radius():
    t = pd.DataFrame({"frame": [0, 0], "x_px": [0.0, 10.0], "y_px": [0.0, 0.0],
                      "length_px": [20.0, 20.0]})
    # greedy nearest would give r0 (at 6) to t1 and leave t0 with r1 at 12 (> radius 10)
    r = pd.DataFrame({"frame": [0, 0], "x_px": [6.0, 16.0], "y_px": [0.0, 0.0]})
    m = match_detections(t, r)
    assert sorted(zip(m.truth_row, m.result_row, strict=True)) == [(0, 0), (1, 1)]
    far = pd.DataFrame({"frame": [0, 1], "x_px": [10.5 + 10, 0.0], "y_px": [0.0, 0.0]})
    assert len(match_detections(t, far)) == 0  # too far, and no truth in frame 1
    with pytest.raises(RbcVisionError, match="max_fraction"):
        match_detections(t, r, max_fraction=0)


def test_empty_result(truth):
    s = _score(truth, truth["cells"].iloc[:0], truth["pairs"].iloc[:0])
    assert s["recall"] == 0.0 and math.isnan(s["precision"])
    assert math.isnan(s["centroid_err_um"])


def _write(folder, tables, fmt="parquet"):
    folder.mkdir(parents=True, exist_ok=True)
    for name, df in tables.items():
        write_table(df, folder / f"{name}.{fmt}")


def test_score_folders_and_cli(truth, tmp_path, capsys):
    _write(tmp_path / "truth", {"cells": truth["cells"], "pairs": truth["pairs"]}, "csv")
    (tmp_path / "truth" / "truth.json").write_text(json.dumps({"um_per_px": UM}))
    r = truth["cells"].copy()
    r["x_px"] += 0.4
    _write(tmp_path / "res", {"cells": r, "pairs": truth["pairs"]})
    s = score(tmp_path / "truth", tmp_path / "res")
    assert s["centroid_err_um"] == pytest.approx(0.1)
    assert main(["validate", str(tmp_path / "truth"), str(tmp_path / "res")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["centroid_err_um"] == pytest.approx(0.1) and out["recall"] == 1.0
    assert main(["validate", str(tmp_path / "truth"), str(tmp_path / "res"), "--table"]) == 0
    text = capsys.readouterr().out
    assert "centroid_err_um" in text and "target" in text and "ok" in text
    # result folder without pairs: pair metrics NaN -> null in the JSON
    _write(tmp_path / "res2", {"cells": r})
    assert main(["validate", str(tmp_path / "truth"), str(tmp_path / "res2")]) == 0
    assert json.loads(capsys.readouterr().out)["gap_err_um"] is None


@pytest.mark.parametrize("bad", ["missing", "empty", "corrupt", "file"])
def test_bad_folders_give_one_line_and_exit_2(truth, tmp_path, capsys, bad):
    good = tmp_path / "truth"
    _write(good, {"cells": truth["cells"]})
    res = tmp_path / "res"
    if bad == "empty":
        res.mkdir()
    elif bad == "corrupt":
        res.mkdir()
        (res / "cells.parquet").write_bytes(b"not parquet")
    elif bad == "file":
        res.write_text("x")
    assert main(["validate", str(good), str(res)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rbcvision validate: error:") and "\n" not in err
    assert capsys.readouterr().out == ""


def test_score_tables_without_edge_column_counts_every_cell():
    t = pd.DataFrame({"frame": [0], "x_px": [5.0], "y_px": [5.0], "particle": [0],
                      "length_px": [28.0], "length_um": [7.0], "offset_um": [0.0],
                      "velocity_um_s": [100.0], "cluster_n": [1]})
    s = score_tables(t, t.assign(x_px=6.0))
    assert s["recall"] == 1.0 and s["centroid_err_um"] == pytest.approx(0.25)
    assert GroupSpec(0.0).channel == 0


def test_cluster_n_not_scored_on_clusters_cut_by_the_border(truth):
    # a whole cell whose cluster has a member cut by the border: its cluster_n is not
    # measurable (the cut member may be a sliver), so a wrong one is no error
    cells = truth["cells"]
    cut = cells.groupby(["frame", "channel", "cluster"])["edge"].transform("any")
    victims = cells.index[cut & ~cells["edge"]]
    assert len(victims), "the fixture needs a cluster cut by the border"
    r = cells.copy()
    r.loc[victims, "cluster_n"] += 1
    assert _score(truth, r)["cluster_n_acc"] == 1.0
    r.loc[cells.index[~cut][:1], "cluster_n"] += 1
    assert _score(truth, r)["cluster_n_acc"] < 1.0
