"""Per-figure statistics recover the known distributions of synthetic result folders."""

import numpy as np
import pandas as pd
import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.manifest import read_manifest
from rbcvision.stats.peaks import PeakFitParams, mixture_pdf
from rbcvision.stats.results import at_positions, load_results, passing_clusters
from rbcvision.stats.statistics import (
    StatsParams,
    class_share_at_peaks,
    pair_shape_classes,
    paper_statistics,
    shares_by_length,
)
from rbcvision.stats.synthetic import SyntheticRecording, recording_tables, write_results

BS = SyntheticRecording("BS/p1", position_mm=1.0, n_clusters=1500)
BS0 = SyntheticRecording("BS/p0", position_mm=0.0, n_clusters=600,
                         type_probabilities=(0.85, 0.1, 0.05), length_per_cell_um=20.0)
DEX = SyntheticRecording("Dex70/p10", solution="BS+Dex70", position_mm=10.0, n_clusters=1500,
                         hydrodynamic_share=0.4, offset_um=1.45,
                         class_probabilities={"PS": 0.7, "SS": 0.3},
                         velocity_um_s=(920.0, 40.0), gap_um=(2.2, 1.5, 1.0))


@pytest.fixture(scope="module")
def stats(tmp_path_factory):
    folder = tmp_path_factory.mktemp("syn")
    manifest = write_results([BS, BS0, DEX], folder, seed=10)
    results = load_results(read_manifest(manifest), folder / "results")
    return paper_statistics(results, params=StatsParams(peaks=PeakFitParams(n_bootstrap=10)))


def _row(df, **where):
    mask = np.ones(len(df), bool)
    for k, v in where.items():
        mask &= (df[k] == v).to_numpy()
    assert mask.sum() == 1, (where, mask.sum())
    return df[mask].iloc[0]


def _binomial_tol(p, n, k=4.0):
    return k * np.sqrt(p * (1 - p) / n)


def test_each_passing_cluster_counted_once_and_per_frame_option():
    tables = recording_tables(BS, seed=1)
    clusters = tables["clusters"].assign(key="a", solution="BS", dp_mbar=100.0,
                                         position_mm=1.0, viscosity_mPas=np.nan)
    once = passing_clusters(clusters)
    assert len(once) == BS.n_clusters
    followed = clusters["cluster_track"] >= 0
    per_frame = passing_clusters(clusters, per_frame=True)
    assert len(per_frame) == len(clusters)
    assert followed.sum() == (once["n_frames"] > 1).sum() * BS.frames_per_cluster
    # the median over frames removes the zero-median jitter exactly
    first = clusters[followed].groupby("cluster_track")["length_um"].first()
    got = once[once["cluster_track"] >= 0].set_index("cluster_track")["length_um"]
    np.testing.assert_allclose(got.loc[first.index], first, atol=1e-12)
    # the representative frame has exactly the median length
    rep = clusters.set_index(["frame", "cluster"])["length_um"]
    np.testing.assert_allclose(rep.loc[list(zip(once.frame, once.cluster, strict=True))],
                               once["length_um"], atol=1e-12)


def test_occurrence_per_position_matches_type_probabilities(stats):
    occ = stats["cluster_occ"]
    for rec in (BS, BS0, DEX):
        p = np.array(rec.type_probabilities) / sum(rec.type_probabilities)
        rows = occ[(occ.solution == rec.solution) & (occ.position_mm == rec.position_mm)]
        assert rows["count"].sum() == rec.n_clusters
        np.testing.assert_array_equal(rows["n"], np.arange(1, p.size + 1))
        tol = _binomial_tol(p, rec.n_clusters)
        assert (np.abs(rows["probability"].to_numpy() - p) < tol).all()
        assert rows["cumulative"].iloc[-1] == pytest.approx(1.0)
        assert np.all(np.diff(rows["cumulative"]) > 0)


def _mixture_median(peaks):
    grid = np.linspace(-10, 40, 50001)
    cdf = np.cumsum(mixture_pdf(grid, [dict(zip(("center", "w_minus", "w_plus", "weight"),
                                                p, strict=True)) for p in peaks]))
    cdf /= cdf[-1]
    return float(np.interp(0.5, cdf, grid))


def test_cluster_length_quartiles_pool_positions_1_2_10_only(stats):
    q = stats["inter_length"]
    bs3 = _row(q, solution="BS", n=3)
    # position 0 (20 um per cell) is excluded: n = 3 median is 2 * 7.7 um (sd 1 um)
    assert bs3["count"] == pytest.approx(BS.n_clusters * 0.12, rel=0.25)
    assert abs(bs3["median"] - 15.4) < 4 * 1.25 / np.sqrt(bs3["count"])
    assert abs((bs3["q3"] - bs3["q1"]) - 1.349) < 0.25    # IQR of N(., 1)
    bs2 = _row(q, solution="BS", n=2)
    truth = _mixture_median(BS.peaks)
    assert abs(bs2["median"] - truth) < 0.35
    fit = _row(stats["inter_length_fit"], solution="BS")
    truth_slope = np.polyfit([2, 3, 4], [truth, 15.4, 23.1], 1)[0]
    assert fit["slope"] == pytest.approx(truth_slope, abs=0.3)
    med = stats["median"]
    m = _row(med, solution="BS", n=3)
    assert m["plus_um"] == pytest.approx(bs3["q3"] - bs3["median"])
    assert m["minus_um"] == pytest.approx(bs3["median"] - bs3["q1"])
    assert set(med["n"]) == {2, 3, 4}


def test_gap_medians_by_type(stats):
    g = stats["inter_gap"]
    for n, truth in zip((2, 3, 4), BS.gap_um, strict=True):
        assert abs(_row(g, solution="BS", n=n)["median"] - truth) < 0.1
    for n, truth in zip((3, 4), DEX.gap_um[1:], strict=True):
        assert abs(_row(g, solution="BS+Dex70", n=n)["median"] - truth) < 0.12
    # Dex70 n = 2: 60 % adhering pairs with gap 0, so the median is 0
    assert _row(g, solution="BS+Dex70", n=2)["median"] == 0.0
    assert _row(stats["inter_gap_fit"], solution="BS")["slope"] == pytest.approx(-1.0, abs=0.15)


def test_hydrodynamic_share_of_n2(stats):
    hs = stats["hydro_share"]
    dex = _row(hs, solution="BS+Dex70", category="hydrodynamic")
    n2 = hs[(hs.solution == "BS+Dex70")]["count"].sum()
    assert abs(dex["percent"] / 100 - 0.4) < _binomial_tol(0.4, n2)
    assert _row(hs, solution="BS", category="hydrodynamic")["percent"] == 100.0
    # per length bin: adhering (5 +- 0.4 um) dominate the 4-6 um bins, never above 7 um
    by = stats["macro_shape_clas"]
    adh = by[(by.solution == "BS+Dex70") & (by.category == "adhering")]
    assert (adh.loc[adh.length_um.between(4, 6), "percent"] > 80).all()
    assert (adh.loc[adh.length_um > 7.5, "percent"] == 0).all()
    tot = by.groupby(["solution", "length_um"])["percent"].sum()
    np.testing.assert_allclose(tot, 100.0)


def test_shape_pair_classes_front_then_back(stats):
    sc = stats["shape_class_share"]
    n = sc[sc.solution == "BS+Dex70"]["count"].sum()
    assert abs(_row(sc, solution="BS+Dex70", category="PS")["percent"] / 100 - 0.7) \
        < _binomial_tol(0.7, n)
    # PS (front parachute, back slipper) never comes out as SP: the order is right
    assert _row(sc, solution="BS+Dex70", category="SP")["count"] == 0
    bs = sc[sc.solution == "BS"].set_index("category")["percent"] / 100
    nb = sc[sc.solution == "BS"]["count"].sum()
    for cls, p in BS.class_probabilities.items():
        assert abs(bs[cls] - p) < _binomial_tol(p, nb)
    assert bs[["PR", "SP", "Other"]].sum() == 0


def test_pair_class_labels_and_other():
    cells = pd.DataFrame({"key": "k", "frame": [0, 0, 1, 1, 2, 2], "channel": 0,
                          "cluster": 0, "s_px": [10.0, 40.0, 40.0, 10.0, 5.0, 9.0],
                          "shape": ["slipper", "parachute", "round", "parachute",
                                    "bullet", "parachute"]})
    clusters = pd.DataFrame({"key": "k", "frame": [0, 1, 2, 3], "channel": 0, "cluster": 0,
                             "n": [2, 2, 2, 1]})
    out = pair_shape_classes(cells, clusters)
    # frame 0: front (larger s) parachute, back slipper; frame 1: round-parachute is not a
    # class; frame 2: a bullet; frame 3: a single
    assert out["pair_class"].tolist() == ["PS", "Other", "Other", ""]


def test_length_densities_and_peaks(stats):
    for name in ("pdf_CT2", "pure_hydro"):
        d = stats[name]
        for _, g in d.groupby("solution"):
            width = np.diff(g["length_um"]).min()
            assert g["density"].sum() * width == pytest.approx(1.0, abs=1e-9)
    # all n = 2 of Dex70 has the adhering mode near 5 um; hydrodynamic only has not
    allp = stats["pdf_CT2"][stats["pdf_CT2"].solution == "BS+Dex70"]
    hyd = stats["pure_hydro"][stats["pure_hydro"].solution == "BS+Dex70"]
    assert allp.loc[allp.density.idxmax(), "length_um"] == pytest.approx(5.0, abs=1.0)
    assert hyd.loc[hyd.density.idxmax(), "length_um"] > 6.0
    t3 = stats["table3"]
    bs = _row(t3, solution="BS")
    assert bs["n_peaks"] in (1, 2) and bs["n"] == stats["shape_class_share"].query(
        "solution == 'BS'")["count"].sum()
    assert 6.5 < bs["L1_um"] < 8.5


def test_span_wise_offsets(stats):
    s = stats["dist_summary"]
    assert _row(s, solution="BS")["peak_abs_offset_um"] < 0.25
    assert abs(_row(s, solution="BS+Dex70")["peak_abs_offset_um"] - 1.45) < 0.15
    d = stats["dist"]
    for _, g in d.groupby("solution"):
        assert g["density"].sum() * 0.25 == pytest.approx(1.0, abs=1e-9)


def test_mean_velocity_and_capillary_number(stats):
    t1 = stats["table1"]
    bs = _row(t1, solution="BS")
    assert abs(bs["v_mean_mm_s"] - 1.39) < 4 * 0.05 / np.sqrt(bs["n_tracks"])
    assert bs["v_err_mm_s"] == pytest.approx(0.05 / np.sqrt(bs["n_tracks"]), rel=0.15)
    ca = stats["tableca"]
    dex = _row(ca, solution="BS+Dex70")
    v = _row(t1, solution="BS+Dex70")["v_mean_mm_s"]
    assert dex["ca"] == pytest.approx(1.67e-3 * v * 1e-3 * 9e-12 / 4e-19)


def test_shares_by_length_bins():
    df = pd.DataFrame({"solution": "BS", "dp_mbar": 50.0, "length_um": [0.2, 0.7, 1.5, 1.6],
                       "kind": ["hydrodynamic", "adhering", "adhering", "adhering"]})
    out = shares_by_length(df, "kind", ("hydrodynamic", "adhering"), bin_um=1.0)
    h = out[out.category == "hydrodynamic"].set_index("length_um")["percent"]
    assert h.to_dict() == {0.5: 50.0, 1.5: 0.0}


def test_missing_results_are_one_line_errors(tmp_path):
    manifest = write_results([SyntheticRecording("a", n_clusters=20)], tmp_path)
    man = read_manifest(manifest)
    with pytest.raises(RbcVisionError, match="no results folder"):
        load_results(man, tmp_path / "nope")
    (tmp_path / "other").mkdir()
    with pytest.raises(RbcVisionError, match="no results for recording 'a'"):
        load_results(man, tmp_path / "other")


def test_rows_without_position_are_pooled_with_a_warning():
    df = pd.DataFrame({"position_mm": [0.0, 1.0, np.nan, 5.0]})
    with pytest.warns(UserWarning, match="position_mm"):
        out = at_positions(df)
    assert out.index.tolist() == [1, 2]


def test_class_share_under_each_peak():
    hyd = pd.DataFrame({"solution": "BS", "dp_mbar": 50.0,
                        "length_um": [6.0, 7.0, 7.5, 8.9, 11.0, 11.5, 12.0, 20.0],
                        "pair_class": ["PP", "PP", "PS", "PP", "PS", "PS", "SS", "SS"]})
    t3 = pd.DataFrame([{"solution": "BS", "dp_mbar": 50.0, "n_peaks": 2,
                        "L1_um": 7.5, "w1_minus_um": 1.0, "w1_plus_um": 1.5,
                        "L2_um": 11.5, "w2_minus_um": 1.0, "w2_plus_um": 1.0}])
    out = class_share_at_peaks(hyd, t3).set_index(["peak", "category"])
    # peak 1 covers 6.5-9.0 um: 7.0 PP, 7.5 PS, 8.9 PP; peak 2 covers 10.5-12.5 um
    assert out.loc[(1, "PP"), "percent"] == pytest.approx(200 / 3)
    assert out.loc[(1, "PP"), "peak_count"] == 3
    assert out.loc[(2, "PS"), "percent"] == pytest.approx(200 / 3)
    assert out.loc[(2, "SS"), "count"] == 1


def test_a_rouleau_sliding_into_view_gets_its_full_length():
    # one followed cluster seen as 2, 7, 12 cells (two frames each) and a pair seen as
    # 2 cells in 3 frames and 1 in 1: the modal n (ties: larger) and its frames' length
    n = np.array([2, 2, 7, 7, 12, 12, 2, 2, 2, 1])
    length = np.array([7.0, 7.2, 40.0, 41.0, 70.0, 71.0, 8.0, 8.2, 8.4, 0.0])
    clusters = pd.DataFrame({
        "frame": np.r_[0:6, 0:4], "channel": 0, "cluster": np.r_[np.zeros(6), np.ones(4)],
        "cluster_track": np.r_[np.zeros(6), np.ones(4)].astype(int), "n": n,
        "kind": "hydrodynamic", "length_um": length, "mean_offset_um": 0.0,
        "key": "a", "solution": "BS", "dp_mbar": 100.0, "position_mm": 10.0,
        "viscosity_mPas": np.nan})
    once = passing_clusters(clusters).set_index("cluster_track")
    assert once.loc[0, "n"] == 12 and once.loc[0, "length_um"] == 70.5
    assert once.loc[1, "n"] == 2 and once.loc[1, "length_um"] == 8.2
    assert list(once["n_frames"]) == [6, 4]
