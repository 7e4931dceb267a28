"""The comparison report puts our numbers beside the paper's."""

import numpy as np
import pandas as pd
import pytest

from rbcvision.stats import paper, physics
from rbcvision.stats.report import comparison_tables, write_report


def _stats():
    """Statistics that equal the paper's own numbers: every difference must be 0."""
    t1 = physics.paper_velocities().rename(columns={})
    t1["n_tracks"], t1["n_recordings"], t1["viscosity_mPas"] = 100, 1, np.nan
    median = pd.DataFrame([{"solution": s, "dp_mbar": float(dp), "n": n, "count": 50,
                            "median_um": m, "plus_um": p, "minus_um": q}
                           for (s, dp, n), (m, p, q) in paper.MEDIAN.items()])
    rows = []
    for (s, dp), peaks in paper.TABLE3.items():
        row = {"solution": s, "dp_mbar": float(dp), "n": 500, "n_peaks": len(peaks)}
        for i, (c, wm, wp) in enumerate(peaks, start=1):
            row.update({f"L{i}_um": c, f"w{i}_minus_um": wm, f"w{i}_plus_um": wp,
                        f"L{i}_um_se": 0.1})
        rows.append(row)
    hs = pd.DataFrame([{"solution": s, "dp_mbar": float(dp), "category": "hydrodynamic",
                        "count": 10, "percent": v}
                       for (s, dp), v in paper.HYDRO_SHARE_PERCENT.items()])
    dist = pd.DataFrame([{"solution": "BS", "dp_mbar": 1000.0, "peak_abs_offset_um": 1.45}])
    gap = pd.DataFrame([{"solution": sol, "dp_mbar": 100.0, "n": 2, "median": m}
                        for sol, (m, _, _) in paper.GAP_100MBAR_N2.items()])
    cls = pd.DataFrame([{"solution": sol, "dp_mbar": float(dp), "peak": pk, "category": c,
                         "percent": v} for (sol, dp, pk, c), v in paper.CLASS_AT_PEAKS.items()])
    return {"vmax": physics.vmax_table(), "table1": t1, "dist_summary": dist,
            "inter_gap": gap, "class_at_peaks": cls,
            "tableca": physics.capillary_table(physics.paper_velocities()),
            "median": median, "table3": pd.DataFrame(rows), "hydro_share": hs}


def test_paper_numbers_compared_with_themselves_differ_by_zero():
    comp = comparison_tables(_stats())
    assert np.abs(comp["table1"]["diff_percent"]).max() == 0
    assert len(comp["table1"]) == 10 and comp["table1"]["paper_mm_s"].notna().all()
    assert np.abs(comp["tablemedian"]["diff_um"]).max() == 0
    assert len(comp["tablemedian"]) == 30
    t3 = comp["table3"]
    assert len(t3) == 19                       # 9 two-peak cases + BS 20 mbar with one
    assert np.abs(t3["diff_L_um"]).max() == 0
    assert np.abs(comp["tableca"]["diff_percent"]).max() < 0.5
    assert np.abs(comp["hydro_share"]["diff_points"]).max() == 0
    text = comp["text"]
    assert len(text) == 1 + 3 + 8 and np.abs(text["diff"]).max() == 0


def test_one_fitted_peak_against_two_printed_leaves_the_second_empty():
    stats = _stats()
    t3 = stats["table3"]
    i = t3.index[(t3.solution == "BS") & (t3.dp_mbar == 50)][0]
    t3.loc[i, "n_peaks"] = 1
    comp = comparison_tables(stats)["table3"]
    rows = comp[(comp.solution == "BS") & (comp.dp_mbar == 50)]
    assert rows["peak"].tolist() == [1, 2]
    assert np.isnan(rows["ours_L_um"].iloc[1]) and rows["paper_L_um"].iloc[1] == 11.56


def test_write_report_markdown(tmp_path):
    (tmp_path / "figs").mkdir()
    (tmp_path / "figs" / "dist.png").write_bytes(b"png")
    path = write_report(_stats(), tmp_path / "report.md", figures_dir=tmp_path / "figs",
                        notes=["took 1 s"])
    text = path.read_text()
    assert "## Mean RBC velocity (tab:table1)" in text
    assert "| BS | 1000 | 15.8 |" in text     # 15.75 at 3 significant digits, dp as int
    assert "![dist](figs/dist.png)" in text and "- took 1 s" in text
    assert text.count("## ") == 9


@pytest.mark.parametrize("key", [("BS", 50, 2), ("BS+Dex150", 1000, 4)])
def test_paper_median_table_transcribed(key):
    assert key in paper.MEDIAN and len(paper.MEDIAN) == 30
