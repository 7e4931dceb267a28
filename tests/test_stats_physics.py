"""Eq. 1 (maximum velocity) and Eq. 2 (capillary number) against the paper's tables."""

import warnings

import numpy as np
import pandas as pd
import pytest

from rbcvision.cli import main
from rbcvision.errors import RbcVisionError
from rbcvision.stats import physics


def test_series_converges_to_closed_form_and_truncations_approach_it():
    aspect = 11.9 / 9.7
    converged = physics.series_sum(aspect)
    # truncated sums alternate around the limit and close in on it
    errs = [abs(physics.series_sum(aspect, n_terms=k) - converged) for k in (1, 2, 5, 20, 200)]
    assert errs == sorted(errs, reverse=True)
    assert errs[-1] < 1e-7
    # a very wide channel (sech -> 0) gives pi^3/32 exactly
    assert physics.series_sum(1e4) == pytest.approx(np.pi**3 / 32, rel=1e-15)


def test_series_has_no_overflow_for_extreme_aspects():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for aspect in (1e-3, 1.0, 1e3, 1e6):
            value = physics.series_sum(aspect)
            assert np.isfinite(value) and 0 < value <= np.pi**3 / 32
        physics.series_sum(1e3, n_terms=10_000)  # literal sum: cosh(1e7) would overflow


def test_vmax_matches_paper_table0_about_half_a_percent_above():
    table = physics.vmax_table()
    assert len(table) == 10
    # Paper values are printed with two decimals: ours must lie above them by the
    # systematic ~0.5 % plus at most the printing rounding (0.005 mm/s).
    diff = table["vmax_mm_s"] - table["paper_vmax_mm_s"]
    assert (diff > 0).all()
    assert (diff <= 0.007 * table["paper_vmax_mm_s"] + 0.005).all()
    # At 1000 mbar the rounding is negligible: the offset is 0.5 % +- 0.1 %
    big = table[table["dp_mbar"] == 1000]["diff_percent"]
    assert big.between(0.4, 0.6).all()


def test_vmax_scales_with_pressure_over_viscosity():
    v = physics.vmax_mm_s(np.array([50.0, 100.0]), np.array([1.0, 2.0]))
    assert v[0] == pytest.approx(v[1])


def test_capillary_numbers_reproduce_paper_tableca():
    ca = physics.capillary_table(physics.paper_velocities())
    # Ca printed with one decimal (0.05 rounding); uncertainties propagated from tab:table1
    assert np.abs(ca["ca"] - ca["paper_ca"]).max() <= 0.05 + 1e-9
    assert np.abs(ca["ca_err"] - ca["paper_ca_err"]).max() <= 0.05 + 1e-9


def test_capillary_table_rejects_bad_input():
    with pytest.raises(RbcVisionError, match="lacks columns"):
        physics.capillary_table(pd.DataFrame({"dp_mbar": [50]}))
    with pytest.raises(RbcVisionError, match="viscosity"):
        physics.capillary_table(pd.DataFrame({"dp_mbar": [50], "solution": ["PBS+X"],
                                              "v_mean_mm_s": [1.0]}))
    with pytest.raises(RbcVisionError, match="non-negative"):
        physics.capillary_table(pd.DataFrame({"dp_mbar": [50], "solution": ["BS"],
                                              "v_mean_mm_s": ["fast"]}))


def test_tables_command_writes_vmax_and_capillary(tmp_path, capsys):
    vel = tmp_path / "v.csv"
    physics.paper_velocities().to_csv(vel, index=False)
    assert main(["tables", "--out", str(tmp_path / "out"), "--velocities", str(vel)]) == 0
    vmax = pd.read_csv(tmp_path / "out" / "vmax.csv")
    assert {"dp_mbar", "solution", "vmax_mm_s", "paper_vmax_mm_s"} <= set(vmax.columns)
    assert vmax.loc[(vmax.dp_mbar == 1000) & (vmax.solution == "BS"), "vmax_mm_s"].item() \
        == pytest.approx(20.758, abs=1e-3)
    ca = pd.read_csv(tmp_path / "out" / "capillary.csv")
    assert ca.loc[(ca.dp_mbar == 50) & (ca.solution == "BS+Dex70"), "ca"].item() \
        == pytest.approx(16.909, abs=1e-3)
    assert "tab:tableca" in capsys.readouterr().out


def test_tables_command_missing_velocities_is_one_line_error(tmp_path, capsys):
    assert main(["tables", "--out", str(tmp_path), "--velocities", str(tmp_path / "no.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no such table" in err
