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


def test_media_spelt_otherwise_and_other_media_with_their_viscosity(tmp_path):
    manifest = tmp_path / "m.csv"
    manifest.write_text("path,um_per_px,fps,solution,viscosity_mPas\n"
                        "a.avi,0.25,30,Dex70,\n"
                        "b.avi,0.25,30, bs + dex 150 ,\n"
                        "c.avi,0.25,30,buffer,\n"
                        "d.avi,0.25,30,dextran70,\n"
                        "e.avi,0.25,30,plasma,1.3\n"
                        "f.avi,0.25,30,,\n")
    m = read_manifest(manifest)
    assert m["solution"].tolist() == ["BS+Dex70", "BS+Dex150", "BS", "BS+Dex70", "plasma", ""]
    assert m["viscosity_mPas"].iloc[4] == 1.3


def test_unknown_medium_error_lists_what_is_accepted(tmp_path):
    manifest = tmp_path / "m.csv"
    manifest.write_text("path,um_per_px,fps,solution\na.avi,1,30,Dex40\n")
    with pytest.raises(RbcVisionError) as err:
        read_manifest(manifest)
    text = str(err.value)
    assert "'Dex40'" in text and "BS+Dex70 (Dex70)" in text and "viscosity_mPas" in text


def test_a_linked_recording_keeps_the_name_it_is_listed_under(tmp_path):
    elsewhere = tmp_path / "store" / "2026" / "raw_0001.avi"
    elsewhere.parent.mkdir(parents=True)
    elsewhere.write_bytes(b"")
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "rec.avi").symlink_to(elsewhere)
    manifest = tmp_path / "m" / "study.csv"
    manifest.write_text("path,um_per_px,fps\nrec.avi,0.25,30\n")
    m = read_manifest(manifest)
    assert m["key"].tolist() == ["rec"]
    assert m["path"].tolist() == [str(tmp_path / "m" / "rec.avi")]
