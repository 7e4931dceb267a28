import json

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
