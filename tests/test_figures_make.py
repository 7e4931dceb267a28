"""``rbcvision figures``: every figure and table from a synthetic result folder."""

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rbcvision.cli import main
from rbcvision.figures import FIGURES, make_figures
from rbcvision.figures.montage import cut_cluster, cut_typical, typical_cluster
from rbcvision.figures.tables import markdown_table
from rbcvision.manifest import read_manifest
from rbcvision.stats.peaks import PeakFitParams
from rbcvision.stats.results import load_results
from rbcvision.stats.statistics import StatsParams, paper_statistics
from rbcvision.stats.synthetic import SyntheticRecording, write_results

FAST = StatsParams(peaks=PeakFitParams(n_bootstrap=5))
N1, N0 = 80, 50   # passing clusters of the 1 mm and 0 mm recordings
RECS = [SyntheticRecording(f"{sol}/{dp:g}/p{pos:g}", solution=sol, dp_mbar=dp, position_mm=pos,
                           n_clusters=N1 if pos else N0, hydrodynamic_share=h,
                           class_probabilities={"PP": 0.4, "PS": 0.3, "SS": 0.2, "Other": 0.1},
                           type_probabilities=(0.5, 0.3, 0.12, 0.08) if pos else (0.9, 0.1))
        for sol, h in (("BS", 1.0), ("BS+Dex70", 0.5)) for dp in (100.0, 1000.0)
        for pos in (0.0, 1.0)]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fig")
    manifest = write_results(RECS, folder, seed=3, frames=True)
    sim = folder / "sim"
    sim.mkdir()
    import matplotlib.image as mpimg

    sim_img = np.zeros((20, 40, 3))
    sim_img[:, 20:] = 1.0
    mpimg.imsave(sim / "paper_simulations.png", sim_img)
    res = make_figures(manifest, folder / "results", folder / "out", sim_dir=sim, params=FAST,
                       dpi=60)
    return folder, res


def test_every_figure_and_table_is_written(made):
    folder, res = made
    out = folder / "out"
    for label in FIGURES:
        for ext in ("png", "pdf"):
            path = out / f"{label}.{ext}"
            assert path.is_file() and path.stat().st_size > 0, path
    for label in ("table0", "table1", "tableca", "tablemedian", "table3"):
        assert (out / f"{label}.csv").is_file()
        assert (out / f"{label}.md").read_text().startswith(f"# {label}")
    assert (out / "simulations.png").read_bytes() == \
        (folder / "sim" / "paper_simulations.png").read_bytes()
    assert (out / "simulations.pdf").read_bytes().startswith(b"%PDF")
    assert not [n for n in res.notes if "montage" in n]  # every recording was readable


def test_tables_hold_the_statistics_of_the_truth(made):
    folder, _ = made
    out = folder / "out"
    med = pd.read_csv(out / "tablemedian.csv")
    bs3 = med[(med.solution == "BS") & (med.dp_mbar == 100) & (med.n == 3)].iloc[0]
    assert abs(bs3["median_um"] - 15.4) < 4 * 1.25 / np.sqrt(bs3["count"])
    occ = pd.read_csv(out / "cluster_occ_data.csv")
    # position 0 recordings were drawn with P(n=1) = 0.9: the occurrence keeps position 0
    p0 = occ[(occ.position_mm == 0) & (occ.n == 1)]
    assert len(p0) == 4 and (np.abs(p0["probability"] - 0.9) < 4 * np.sqrt(0.09 / N0)).all()
    # ... while lengths pool positions 1, 2, 10 only: counts are those of the 1 mm files
    n2 = med[(med.n == 2)]["count"].sum()
    passing = folder / "results"
    total = sum(pd.read_parquet(passing / r.key / "clusters.parquet")
                .query("n == 2").drop_duplicates("cluster_track").query("cluster_track >= 0")
                .shape[0] + pd.read_parquet(passing / r.key / "clusters.parquet")
                .query("n == 2 and cluster_track < 0").shape[0]
                for r in RECS if r.position_mm == 1.0)
    assert n2 == total
    share = pd.read_csv(out / "macro_shape_clas_data_hydro_share.csv")
    dex = share[(share.solution == "BS+Dex70") & (share.category == "hydrodynamic")]
    assert (np.abs(dex["percent"] - 50) < 4 * 100 * np.sqrt(0.25 / dex["count"].sum() * 2)).all()
    t0 = pd.read_csv(out / "table0.csv")
    assert t0["vmax_mm_s"].max() == pytest.approx(20.758, abs=1e-3)
    ca = pd.read_csv(out / "tableca.csv")
    assert set(zip(ca.solution, ca.dp_mbar, strict=True)) == {
        ("BS", 100.0), ("BS", 1000.0), ("BS+Dex70", 100.0), ("BS+Dex70", 1000.0)}
    assert "| solution |" in (out / "tableca.md").read_text()


def test_typical_cluster_is_nearest_the_median_length(made):
    _, res = made
    passing = res.stats["passing"]
    sel = passing[(passing.n == 2) & (passing.solution == "BS") & (passing.dp_mbar == 100)]
    row = typical_cluster(sel)
    dist = (sel["length_um"] - sel["length_um"].median()).abs()
    assert abs(row["length_um"] - sel["length_um"].median()) == dist.min()
    assert typical_cluster(sel.iloc[:0]) is None


class _Frames:
    """A frame source that serves one synthetic frame."""

    def __init__(self, img):
        self.img = img

    def frame(self, key, index):
        return self.img


def _two_cells(x, y, s, radii, shape=(60, 80)):
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    img = np.full(shape, 200.0)
    for xi, yi, r in zip(x, y, radii, strict=True):
        img[(xx - xi) ** 2 + (yy - yi) ** 2 <= r * r] = 50.0
    cells = pd.DataFrame({"key": "k", "frame": 0, "channel": 0, "cluster": 3, "x_px": x,
                          "y_px": y, "s_px": s, "length_px": 8.0, "width_px": 8.0})
    row = pd.Series({"key": "k", "frame": 0, "channel": 0, "cluster": 3})
    return cells, row, _Frames(img)


@pytest.mark.parametrize(("x", "y", "s"), [
    ([20.0, 45.0], [30.0, 30.0], [45.0, 20.0]),    # horizontal, flow to the right
    ([45.0, 20.0], [30.0, 30.0], [20.0, 45.0]),    # horizontal, flow to the left
    ([40.0, 40.0], [12.0, 40.0], [12.0, 40.0]),    # vertical, flow downwards
    ([40.0, 40.0], [12.0, 40.0], [40.0, 12.0]),    # vertical, flow upwards
])
def test_cut_cluster_turns_the_flow_left_to_right(x, y, s):
    front = int(np.argmax(s))
    radii = [3.0 if i == front else 5.0 for i in range(2)]   # the front cell is smaller
    cells, row, src = _two_cells(x, y, s, radii)
    crop = cut_cluster(cells, row, src)
    assert crop.shape[1] > crop.shape[0]                     # along the flow is wide
    dark = crop < 0.5
    cols = np.flatnonzero(dark.any(axis=0))
    half = crop.shape[1] // 2
    left, right = dark[:, :half].sum(), dark[:, half:].sum()
    assert right < left                                      # the small front is on the right
    # blob separation along the crop equals the centre distance (25 or 28 px)
    assert cols.max() - cols.min() + 1 == pytest.approx(abs(s[0] - s[1]) + 3 + 5 + 1, abs=2)


def test_montage_of_missing_recording_is_skipped_with_a_note(tmp_path):
    rec = SyntheticRecording("BS/100/p1", position_mm=1.0, n_clusters=30)
    manifest = write_results([rec], tmp_path, seed=1)      # no frames written
    res = make_figures(manifest, tmp_path / "results", tmp_path / "out", params=FAST, dpi=30)
    assert (tmp_path / "out" / "geo_clust.png").is_file()
    assert any("not readable for the montage" in n for n in res.notes)
    assert any(n.startswith("simulations: skipped") for n in res.notes)
    assert not (tmp_path / "out" / "simulations.png").exists()


def test_per_frame_counting_counts_more(tmp_path):
    manifest = write_results(RECS[1:2], tmp_path, seed=2)
    results = load_results(read_manifest(manifest), tmp_path / "results")
    no_fit = PeakFitParams(n_bootstrap=0)
    once = paper_statistics(results, params=StatsParams(peaks=no_fit))
    per = paper_statistics(results, params=StatsParams(per_frame=True, peaks=no_fit))
    a = once["inter_length"].set_index("n")["count"]
    b = per["inter_length"].set_index("n")["count"]
    assert len(once["passing"]) == RECS[1].n_clusters
    assert len(per["passing"]) == len(results["clusters"])
    # followed clusters are seen in 4 frames, unfollowed ones (10 %) in one
    assert ((b > 2.5 * a) & (b <= 4 * a)).all()


def test_figures_command_errors_are_one_line(tmp_path, capsys):
    code = main(["figures", str(tmp_path / "none.csv"), "--results", str(tmp_path),
                 "--out", str(tmp_path / "o")])
    assert code == 2 and "no such manifest" in capsys.readouterr().err
    manifest = write_results(RECS[:1], tmp_path, seed=0)
    code = main(["figures", str(manifest), "--results", str(tmp_path / "missing"),
                 "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "no results folder" in err and "\n" not in err
    code = main(["figures", str(manifest), "--results", str(tmp_path / "results"),
                 "--out", str(tmp_path / "o"), "--sim", str(tmp_path / "nosim"),
                 "--bootstrap", "0"])
    assert code == 2 and "no simulation folder" in capsys.readouterr().err


def test_markdown_table_format():
    md = markdown_table(pd.DataFrame({"a": [1.23456, np.nan], "b": ["x|y", "z"]}))
    assert md.splitlines() == ["| a | b |", "|---|---|", "| 1.23 | x\\|y |", "|  | z |"]


def test_figures_from_recordings_without_clusters(tmp_path):
    manifest = write_results([SyntheticRecording("empty", n_clusters=0)], tmp_path)
    res = make_figures(manifest, tmp_path / "results", tmp_path / "out", params=FAST, dpi=30)
    for label in FIGURES[:-1]:
        assert (tmp_path / "out" / f"{label}.png").is_file()
    assert res.stats["median"].empty and res.stats["table3"].empty
    assert (tmp_path / "out" / "tablemedian.md").read_text().count("\n") == 4  # header only


def test_cut_typical_prefers_a_cluster_inside_the_frame():
    # two n = 2 clusters in one 60 x 80 frame: the one nearest the median length is cut
    # by the left border, the other lies inside
    yy, xx = np.mgrid[0:60, 0:80]
    img = np.full((60, 80), 200.0)
    for x in (2.0, 20.0, 45.0, 65.0):
        img[(xx - x) ** 2 + (yy - 30) ** 2 <= 16] = 50.0
    cells = pd.DataFrame({"key": "k", "frame": 0, "channel": 0, "cluster": [0, 0, 1, 1],
                          "x_px": [20.0, 2.0, 65.0, 45.0], "y_px": 30.0,
                          "s_px": [20.0, 2.0, 65.0, 45.0], "length_px": 8.0, "width_px": 8.0})
    # equal lengths: cluster 0 comes first in the order of distance to the median
    passing = pd.DataFrame({"key": "k", "frame": 0, "channel": 0, "cluster": [0, 1],
                            "length_um": [5.0, 5.0]})
    crop = cut_typical(cells, passing, _Frames(img))
    cols = np.flatnonzero((crop < 0.5).any(axis=0))
    assert cols.max() - cols.min() + 1 == pytest.approx(20 + 9, abs=2)   # 45..65 +- r
    # alone, the clipped cluster is still shown (clipped) rather than nothing
    assert cut_typical(cells, passing.iloc[:1], _Frames(img)) is not None


def test_figures_from_the_sample_recording_and_its_truth(tmp_path):
    sample = Path(__file__).resolve().parents[1] / "sample_data"
    if not (sample / "truth" / "clusters.csv").is_file():
        pytest.skip("sample_data/truth is not present")
    shutil.copytree(sample / "truth", tmp_path / "results" / "rbc")
    shutil.copyfile(sample / "rbc_30fps_1p39mm_s.tif", tmp_path / "rbc.tif")
    (tmp_path / "m.csv").write_text("path,um_per_px,fps,solution,dp_mbar,position_mm\n"
                                    "rbc.tif,0.25,30,BS,100,1\n")
    res = make_figures(tmp_path / "m.csv", tmp_path / "results", tmp_path / "out",
                       params=FAST, dpi=30)
    assert not [n for n in res.notes if "montage" in n]
    truth = pd.read_csv(sample / "truth" / "clusters.csv")
    followed = truth[truth.cluster_track >= 0]
    expect = followed.groupby("cluster_track")["n"].agg(lambda s: s.mode().min())
    expect = expect.value_counts().sort_index()
    unfollowed = truth[truth.cluster_track < 0]["n"].value_counts()
    got = res.stats["cluster_occ"].set_index("n")["count"]
    np.testing.assert_array_equal(got.to_numpy(),
                                  expect.add(unfollowed, fill_value=0).loc[got.index])
    med = res.stats["median"]
    two = followed[followed.n == 2].groupby("cluster_track")["length_um"].median()
    two = pd.concat([two, truth[(truth.cluster_track < 0) & (truth.n == 2)]["length_um"]])
    assert med.loc[med.n == 2, "median_um"].item() == pytest.approx(two.median())


def _pdf_ct2_inputs(folder):
    from rbcvision.figures.montage import FrameSource

    man = read_manifest(folder / "manifest.csv")
    cells = load_results(man, folder / "results")["cells"]
    return cells, FrameSource(man)


def test_pdf_ct2_photographs_are_the_clusters_nearest_the_peaks(made):
    folder, res = made
    cells, source = _pdf_ct2_inputs(folder)
    sols = ("BS", "BS+Dex70")
    # the fixture's fits have one peak (mode targets); a copy with two fitted peaks on
    # every curve checks the peak targets
    two_peaks = dict(res.stats, table3=res.stats["table3"].assign(
        n_peaks=2, L1_um=6.2, L2_um=11.3))
    try:
        for stats in (res.stats, two_peaks):
            _check_pdf_ct2_snapshots(stats, cells, source, sols)
    finally:
        source.close()


def _check_pdf_ct2_snapshots(stats, cells, source, sols):
    from rbcvision.figures.distributions import length_pdf_figure, pdf_snapshots

    shots = pdf_snapshots(stats, cells, source, solutions=sols)
    fig = length_pdf_figure(stats, "pdf_CT2", solutions=sols, title="t", cells=cells,
                            source=source)
    passing, t3 = stats["passing"], stats["table3"]
    assert {s["solution"] for s in shots} == set(sols)
    assert len(shots) == len(sols) * (2 if (t3["n_peaks"] == 2).all() else 1)
    for shot in shots:
        sel = passing[(passing.n == 2) & (passing.solution == shot["solution"])
                      & (passing.dp_mbar == shot["dp_mbar"])]
        # the photographed curve is the pressure drop with the most n = 2 clusters
        per_dp = passing[(passing.n == 2) & (passing.solution == shot["solution"])]
        assert len(sel) == per_dp["dp_mbar"].value_counts().max()
        row = t3[(t3.solution == shot["solution"]) & (t3.dp_mbar == shot["dp_mbar"])]
        if int(row["n_peaks"].iloc[0]) == 2:
            assert shot["target_um"] in (row["L1_um"].item(), row["L2_um"].item())
        else:                                      # the mode of the plotted density
            d = stats["pdf_CT2"]
            g = d[(d.solution == shot["solution"]) & (d.dp_mbar == shot["dp_mbar"])]
            assert shot["target_um"] == g["length_um"].iloc[g["density"].argmax()]
        # nearest the target among the clusters whose crop lies inside the frame
        dist = (sel["length_um"] - shot["target_um"]).abs().sort_values(kind="stable")
        first_inside = next(i for i in dist.index
                            if cut_cluster(cells, sel.loc[i], source, inside=True)
                            is not None)
        assert shot["length_um"] == sel.loc[first_inside, "length_um"]
        assert shot["crop"].ndim == 2 and shot["crop"].shape[1] > shot["crop"].shape[0]
    # one inset per photograph in each panel, and an arrow from each to the curve
    for ax, sol in zip(fig.axes[:len(sols)], sols, strict=True):
        mine = [s for s in shots if s["solution"] == sol]
        arrows = [t for t in ax.texts if getattr(t, "arrow_patch", None) is not None]
        assert len(ax.child_axes) == len(mine) == len(arrows) >= 1
        for arrow in arrows:
            assert any(arrow.xy[0] == s["target_um"] for s in mine)


def test_pdf_ct2_without_recordings_has_a_note(made, tmp_path):
    from rbcvision.figures.distributions import length_pdf_figure
    from rbcvision.figures.montage import FrameSource

    folder, res = made
    cells, _ = _pdf_ct2_inputs(folder)
    man = read_manifest(folder / "manifest.csv")
    man["path"] = [tmp_path / "gone.tif"] * len(man)      # no readable recording
    source = FrameSource(man)
    for src in (source, None):
        fig = length_pdf_figure(res.stats, "pdf_CT2", solutions=("BS",), title="t",
                                cells=cells, source=src)
        assert not fig.axes[0].child_axes
        why = "not readable" if src is not None else "not given"
        assert any(why in t.get_text() for t in fig.texts)
    assert any("not readable" in n for n in source.notes)
    source.close()
