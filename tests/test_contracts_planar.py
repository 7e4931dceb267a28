"""The image-plane velocity columns of ``cells`` and ``tracks``: in the contract, and
filled (NaN) where a table predates them."""

from __future__ import annotations

from rbcvision import contracts

PLANAR = ["vx_um_s", "vy_um_s", "speed_um_s", "vx_px_frame", "vy_px_frame", "speed_px_frame"]


def test_planar_columns_are_in_the_contract():
    for name in ("cells", "tracks"):
        cols = list(contracts.SCHEMAS[name])
        assert [c for c in cols if c in PLANAR] == PLANAR
        assert set(PLANAR) <= contracts.OPTIONAL[name]


def test_tables_without_them_still_conform():
    for name in ("cells", "tracks"):
        old = contracts.empty(name).drop(columns=PLANAR)
        old = contracts.conform(old.reindex([0]), name, strict=False).drop(columns=PLANAR)
        out = contracts.conform(old, name)          # strict: one row of an older table
        assert list(out.columns) == list(contracts.SCHEMAS[name])
        assert out[PLANAR].isna().all().all()
        assert (out[PLANAR].dtypes == "float64").all()
