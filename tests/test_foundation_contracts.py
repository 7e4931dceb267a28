import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rbcvision import contracts
from rbcvision.errors import RbcVisionError

ARCH = Path(__file__).resolve().parents[1] / "docs" / "ARCHITECTURE.md"


@pytest.mark.parametrize("name", contracts.TABLES)
def test_empty_tables_have_the_full_schema(name):
    df = contracts.empty(name)
    assert len(df) == 0
    assert list(df.columns) == list(contracts.SCHEMAS[name])
    for col, (dtype, _) in contracts.SCHEMAS[name].items():
        assert str(df[col].dtype) == dtype, col


def test_conform_orders_casts_and_keeps_extras():
    df = pd.DataFrame({"particle": [3.0, np.nan], "extra": [1, 2], "frame": [0, 1],
                       "x_px": [1, 2]})
    out = contracts.conform(df, "cells", strict=False)
    assert list(out.columns[: len(contracts.CELLS)]) == list(contracts.CELLS)
    assert out["particle"].tolist() == [3, -1]
    assert out["extra"].tolist() == [1, 2]
    assert out["x_px"].dtype == np.float64
    assert out["shape"].tolist() == ["", ""]
    with pytest.raises(RbcVisionError, match="lacks columns"):
        contracts.conform(df, "cells")


def test_unknown_table_name():
    with pytest.raises(RbcVisionError, match="unknown table"):
        contracts.empty("cell")


def test_public_columns_carry_units():
    unitless = {"frame", "particle", "channel", "cluster", "cluster_n", "shape", "n", "kind",
                "front_particle", "back_particle", "adhering", "cluster_track",
                "first_frame", "last_frame", "n_frames"}
    for name, schema in contracts.SCHEMAS.items():
        for col in schema:
            assert col in unitless or re.search(r"_(px|um|um2|um_s|px_frame)$", col), (name, col)


@pytest.mark.parametrize("name", contracts.TABLES)
def test_architecture_doc_lists_every_column(name):
    text = ARCH.read_text()
    section = text.split(f"### `{name}`", 1)
    assert len(section) == 2, f"ARCHITECTURE.md has no section for {name}"
    body = section[1].split("\n### ", 1)[0]
    documented = re.findall(r"^\| `([a-z0-9_]+)` \| (\w+) \|", body, flags=re.M)
    assert documented == [(c, d) for c, (d, _) in contracts.SCHEMAS[name].items()]
