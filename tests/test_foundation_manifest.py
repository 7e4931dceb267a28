import math

import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.manifest import read_manifest


def test_paths_are_relative_to_the_manifest_and_keys_unique(tmp_path):
    (tmp_path / "m").mkdir()
    manifest = tmp_path / "m" / "study.csv"
    manifest.write_text("path,um_per_px,fps,solution,dp_mbar,position_mm\n"
                        "day1/rec.avi,0.25,30,BS,100,1\n"
                        "day2/rec.avi,0.25,,BS+Dex70,50,10\n")
    m = read_manifest(manifest)
    assert m["path"].tolist() == [str(tmp_path / "m/day1/rec.avi"),
                                  str(tmp_path / "m/day2/rec.avi")]
    assert m["key"].tolist() == ["day1/rec", "day2/rec"]
    assert m["fps"].iloc[0] == 30 and math.isnan(m["fps"].iloc[1])
    assert m["solution"].tolist() == ["BS", "BS+Dex70"]
    assert math.isnan(m["viscosity_mPas"].iloc[0])


@pytest.mark.parametrize("text, match", [
    ("", "empty"),
    ("path,fps\na.avi,30\n", "lacks column"),
    ("path,um_per_px,fps\n", "no recordings"),
    ("path,um_per_px,fps\na.avi,abc,30\n", "non-numeric"),
    ("path,um_per_px,fps\na.avi,-1,30\n", "must be positive"),
    ("path,um_per_px,fps\na.avi,1,30\na.tif,1,30\n", "listed twice"),
    ("path,um_per_px,fps,solution\na.avi,1,30,plasma\n", "unknown solution"),
    ("path,um_per_px,fps\n,1,30\n", "empty path"),
])
def test_bad_manifests(tmp_path, text, match):
    path = tmp_path / "m.csv"
    path.write_text(text)
    with pytest.raises(RbcVisionError, match=match):
        read_manifest(path)


def test_missing_manifest(tmp_path):
    with pytest.raises(RbcVisionError, match="no such manifest"):
        read_manifest(tmp_path / "nope.csv")
