"""``figures`` on media spelt another way, and on a medium of one's own with its viscosity."""

import numpy as np
import pandas as pd
import pytest

from rbcvision.cli import main
from rbcvision.figures import make_figures
from rbcvision.stats.peaks import PeakFitParams
from rbcvision.stats.statistics import StatsParams
from rbcvision.stats.synthetic import SyntheticRecording, write_results

FAST = StatsParams(peaks=PeakFitParams(n_bootstrap=5))


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    recs = [SyntheticRecording(f"{sol}/p1", solution=sol, dp_mbar=100.0, position_mm=1.0,
                               n_clusters=40, hydrodynamic_share=1.0,
                               class_probabilities={"PP": 0.5, "PS": 0.5},
                               type_probabilities=(0.5, 0.3, 0.2))
            for sol in ("BS+Dex70", "BS")]
    folder = tmp_path_factory.mktemp("media")
    manifest = write_results(recs, folder, seed=4, frames=False)
    return folder, manifest


def test_an_alias_and_a_medium_of_ones_own(results, tmp_path):
    folder, manifest = results
    m = pd.read_csv(manifest)
    m["solution"] = ["Dex70", "plasma"]
    m["viscosity_mPas"] = [np.nan, 1.3]
    mine = folder / "manifest_own_media.csv"    # beside the results' manifest: same keys
    m.to_csv(mine, index=False)
    make_figures(mine, folder / "results", tmp_path / "out", params=FAST, dpi=40)
    ca = pd.read_csv(tmp_path / "out" / "tableca.csv").set_index("solution")
    assert ca.loc["BS+Dex70", "viscosity_mPas"] == pytest.approx(1.67)   # the paper's
    assert np.isfinite(ca.loc["BS+Dex70", "paper_ca"])
    assert ca.loc["plasma", "viscosity_mPas"] == pytest.approx(1.3)
    assert np.isfinite(ca.loc["plasma", "ca"]) and np.isnan(ca.loc["plasma", "paper_ca"])


def test_an_unknown_medium_without_viscosity_is_one_line(results, tmp_path, capsys):
    folder, manifest = results
    m = pd.read_csv(manifest)
    m["solution"] = ["Dex40", "BS"]
    mine = folder / "manifest_unknown.csv"
    m.to_csv(mine, index=False)
    code = main(["figures", str(mine), "--results", str(folder / "results"), "--out",
                 str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "'Dex40'" in err and "BS+Dex70 (Dex70)" in err and "viscosity_mPas" in err
