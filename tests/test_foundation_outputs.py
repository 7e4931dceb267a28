import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rbcvision import contracts
from rbcvision.errors import RbcVisionError
from rbcvision.outputs import AtomicDir, read_table, write_json, write_table


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_tables_round_trip(tmp_path, fmt):
    df = contracts.conform(pd.DataFrame({"frame": [0, 1], "x_px": [1.5, 2.5],
                                         "shape": ["round", "slipper"]}), "cells", strict=False)
    path = write_table(df, tmp_path / f"cells.{fmt}")
    back = read_table(path, "cells")
    pd.testing.assert_frame_equal(back, df, check_dtype=False)
    assert [p.name for p in tmp_path.iterdir()] == [f"cells.{fmt}"]


def test_json_writes_nan_as_null(tmp_path):
    path = write_json({"a": float("nan"), "b": np.float64(2.0), "c": [np.int64(3)]},
                      tmp_path / "s.json")
    assert json.loads(path.read_text()) == {"a": None, "b": 2.0, "c": [3]}


def test_atomic_dir_publishes_only_on_success(tmp_path):
    out = tmp_path / "result"
    with pytest.raises(RuntimeError), AtomicDir(out) as stage:
        (stage / "cells.csv").write_text("x\n")
        raise RuntimeError("stage failed")
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []
    with AtomicDir(out) as stage:
        (stage / "cells.csv").write_text("x\n")
    assert (out / "cells.csv").read_text() == "x\n"
    # a second run into an existing folder replaces files; a failure leaves the old ones
    with pytest.raises(RuntimeError), AtomicDir(out) as stage:
        (stage / "cells.csv").write_text("y\n")
        raise RuntimeError
    assert (out / "cells.csv").read_text() == "x\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result"]


@pytest.mark.parametrize("content, match", [
    (b"", "cannot read"),
    (b"\x00\x01garbage", "cannot read"),
])
def test_corrupt_tables_give_clear_errors(tmp_path, content, match):
    path = tmp_path / "t.parquet"
    path.write_bytes(content)
    with pytest.raises(RbcVisionError, match=match):
        read_table(path)


def test_missing_table(tmp_path):
    with pytest.raises(RbcVisionError, match="no such table"):
        read_table(tmp_path / "none.csv")


def test_files_and_folders_get_the_umask_permissions(tmp_path):
    import os
    import stat

    old = os.umask(0o027)
    try:
        from rbcvision.files import _umask

        _umask.cache_clear()
        out = tmp_path / "res"
        with AtomicDir(out) as stage:
            write_json({"a": 1}, stage / "summary.json")
        path = write_json({"b": 2}, tmp_path / "single.json")
    finally:
        os.umask(old)
        _umask.cache_clear()
    assert stat.S_IMODE(out.stat().st_mode) == 0o750
    assert stat.S_IMODE((out / "summary.json").stat().st_mode) == 0o640
    assert stat.S_IMODE(path.stat().st_mode) == 0o640


def test_a_rerun_replaces_the_earlier_outputs_as_a_whole(tmp_path):
    out = tmp_path / "res"
    owns = ("*.parquet", "*.csv", "summary.json", "overlay.png")
    with AtomicDir(out, owns=owns) as stage:
        for name in ("cells.parquet", "overlay.png", "summary.json"):
            (stage / name).write_text("first")
    with AtomicDir(out, owns=owns) as stage:
        for name in ("cells.csv", "summary.json"):
            (stage / name).write_text("second")
    assert sorted(p.name for p in out.iterdir()) == ["cells.csv", "summary.json"]
    assert (out / "summary.json").read_text() == "second"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_rerun_keeps_the_users_own_files(tmp_path):
    out = tmp_path / "res"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "cells.parquet").write_text("earlier run")
    with AtomicDir(out, owns=("*.parquet", "*.csv", "summary.json")) as stage:
        (stage / "cells.csv").write_text("new")
        (stage / "summary.json").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == ["cells.csv", "notes.txt", "summary.json"]


@pytest.mark.parametrize("where", ["dir", "file"])
def test_an_unwritable_place_is_one_line_naming_it(tmp_path, where):
    target = Path("/proc/nope") if where == "dir" else Path("/proc/nope/x.json")
    with pytest.raises(RbcVisionError) as err:
        if where == "dir":
            with AtomicDir(target):
                pass
        else:
            write_json({}, target)
    text = str(err.value)
    assert text.startswith("cannot write into /proc") and "partial" not in text
    assert ".tmp" not in text and "Errno" not in text
