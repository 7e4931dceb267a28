"""Split-normal peak fits: recovery of known mixtures, model choice, errors, CLI."""

import json

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rbcvision.cli import main
from rbcvision.errors import RbcVisionError
from rbcvision.stats.peaks import (
    PeakFitParams,
    check_samples,
    fit_peaks,
    mixture_pdf,
    sample_mixture,
    split_normal_pdf,
)

KEYS = ("center", "w_minus", "w_plus", "weight")
# Paper, tab:table3: BS at 50 mbar (two peaks) and 20 mbar (one peak). Weights are not
# printed; 0.6 / 0.4 is our choice.
BS50 = [(7.67, 1.37, 1.52, 0.6), (11.56, 1.61, 1.64, 0.4)]
BS20 = [(6.61, 1.64, 3.47, 1.0)]
GRID = np.linspace(-5, 30, 3501)


def as_dicts(peaks):
    return [dict(zip(KEYS, p, strict=True)) for p in peaks]


def l1(fit, truth):
    return np.trapezoid(np.abs(fit.pdf(GRID) - mixture_pdf(GRID, as_dicts(truth))), GRID)


# Tolerances are about the 95th-99th percentile of the estimator's error over 60 seeded
# Monte-Carlo draws (docs/statistics.md, "Peak-fit accuracy"): the second (40 %) peak's
# centre and the inner widths are the least determined parameters of this model.
def test_two_bs50_peaks_recovered_n2000():
    x = sample_mixture(np.random.default_rng(3), 2000, BS50)
    fit = fit_peaks(x, "auto", params=PeakFitParams(n_bootstrap=30, seed=1))
    assert len(fit.peaks) == 2 and fit.n == 2000
    (p1, p2), (t1, t2) = fit.peaks, BS50
    assert p1["center"] < p2["center"]
    assert abs(p1["center"] - t1[0]) < 0.5
    assert abs(p2["center"] - t2[0]) < 1.0
    # the outer flanks are well determined; the inner widths trade off with the
    # weights along a flat likelihood ridge, so the density is checked as a whole
    assert abs(p1["w_minus"] - t1[1]) < 0.3
    assert abs(p2["w_plus"] - t2[2]) < 0.5
    assert l1(fit, BS50) < 0.08
    assert sum(p["weight"] for p in fit.peaks) == pytest.approx(1.0)
    for p, t in zip(fit.peaks, BS50, strict=True):
        assert all(np.isfinite(p[k + "_se"]) and p[k + "_se"] > 0 for k in KEYS)
        assert abs(p["center"] - t[0]) < 4 * p["center_se"]


def test_two_bs50_peaks_forced_n1000():
    x = sample_mixture(np.random.default_rng(5), 1000, BS50)
    fit = fit_peaks(x, 2, params=PeakFitParams(n_bootstrap=0))
    assert abs(fit.peaks[0]["center"] - 7.67) < 0.6
    assert abs(fit.peaks[0]["w_minus"] - 1.37) < 0.4
    assert l1(fit, BS50) < 0.12


def test_one_peak_data_chooses_one_peak():
    x = sample_mixture(np.random.default_rng(7), 1000, BS20)
    fit = fit_peaks(x, "auto", params=PeakFitParams(n_bootstrap=30))
    assert len(fit.peaks) == 1
    p = fit.peaks[0]
    assert abs(p["center"] - 6.61) < 0.5
    assert abs(p["w_minus"] - 1.64) < 0.35 and abs(p["w_plus"] - 3.47) < 0.35
    assert p["weight"] == 1.0 and p["weight_se"] == 0.0
    assert fit.bic_by_peaks[1] < fit.bic_by_peaks[2]
    assert abs(p["center"] - 6.61) < 4 * p["center_se"]


def test_forced_two_peaks_and_bic_definition():
    x = sample_mixture(np.random.default_rng(2), 800, BS50)
    f1 = fit_peaks(x, 1, params=PeakFitParams(n_bootstrap=0))
    f2 = fit_peaks(x, 2, params=PeakFitParams(n_bootstrap=0))
    assert len(f1.peaks) == 1 and len(f2.peaks) == 2
    assert f1.bic == pytest.approx(3 * np.log(800) - 2 * f1.loglik)
    assert f2.bic == pytest.approx(7 * np.log(800) - 2 * f2.loglik)
    assert f2.loglik >= f1.loglik  # nested models
    assert np.isnan(f2.peaks[0]["center_se"])  # no bootstrap asked


def test_bootstrap_is_seeded():
    x = sample_mixture(np.random.default_rng(4), 400, BS50)
    a = fit_peaks(x, 2, params=PeakFitParams(n_bootstrap=10, seed=3))
    b = fit_peaks(x, 2, params=PeakFitParams(n_bootstrap=10, seed=3))
    c = fit_peaks(x, 2, params=PeakFitParams(n_bootstrap=10, seed=4))
    assert a.to_dict() == b.to_dict()
    assert a.peaks[0]["center_se"] != c.peaks[0]["center_se"]


@settings(max_examples=30, deadline=None)
@given(c=st.floats(-50, 50), wm=st.floats(0.05, 10), wp=st.floats(0.05, 10))
def test_split_normal_integrates_to_one_and_is_continuous(c, wm, wp):
    grid = np.linspace(c - 12 * wm, c + 12 * wp, 40001)
    assert np.trapezoid(split_normal_pdf(grid, c, wm, wp), grid) == pytest.approx(1, abs=1e-6)
    left = split_normal_pdf(c - 1e-9, c, wm, wp)
    assert left == pytest.approx(split_normal_pdf(c, c, wm, wp), rel=1e-6)


@settings(max_examples=5, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_fit_is_permutation_invariant(seed):
    rng = np.random.default_rng(seed)
    x = sample_mixture(rng, 300, BS50)
    p = PeakFitParams(n_bootstrap=0)
    a = fit_peaks(x, 2, params=p)
    b = fit_peaks(rng.permutation(x), 2, params=p)
    assert b.loglik == pytest.approx(a.loglik, abs=1e-4)
    # the mixture density is the same function (peaks may swap only if exactly tied)
    np.testing.assert_allclose(a.pdf(GRID), b.pdf(GRID), atol=2e-3)


@pytest.mark.parametrize(("samples", "n_peaks", "match"), [
    ([1.0, 2.0, 3.0], 1, "at least 15 samples"),
    (np.arange(20.0), 2, "at least 35 samples"),
    (np.full(50, 7.0), "auto", "all 50 samples equal"),
    (np.r_[np.arange(40.0), np.nan], "auto", "NaN"),
    (np.arange(40.0), 3, "n_peaks must be"),
])
def test_degenerate_input_is_a_clear_error(samples, n_peaks, match):
    with pytest.raises(RbcVisionError, match=match):
        fit_peaks(samples, n_peaks)


def test_auto_with_few_samples_fits_one_peak():
    x = sample_mixture(np.random.default_rng(0), 20, BS20)
    check_samples(x)
    assert len(fit_peaks(x, "auto", params=PeakFitParams(n_bootstrap=0)).peaks) == 1


def _table(tmp_path, fmt):
    rng = np.random.default_rng(11)
    hyd = sample_mixture(rng, 2000, BS50)
    df = pd.DataFrame({"length_um": np.r_[hyd, rng.normal(4, 0.3, 300), rng.normal(20, 1, 50)],
                       "n": np.r_[np.full(2000, 2), np.full(300, 2), np.full(50, 3)],
                       "kind": ["hydrodynamic"] * 2000 + ["adhering"] * 300
                       + ["hydrodynamic"] * 50})
    path = tmp_path / f"clusters.{fmt}"
    df.to_parquet(path) if fmt == "parquet" else df.to_csv(path, index=False)
    return path


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_fit_peaks_command_prints_the_issue_json(tmp_path, capsys, fmt):
    path = _table(tmp_path, fmt)
    code = main(["fit-peaks", str(path), "--column", "length_um", "--peaks", "auto",
                 "--where", "n == 2 and kind == 'hydrodynamic'", "--bootstrap", "10"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"peaks", "n", "bic"} and out["n"] == 2000
    assert len(out["peaks"]) == 2
    assert set(out["peaks"][0]) == {"center", "w_minus", "w_plus", "weight", "center_se",
                                    "w_minus_se", "w_plus_se", "weight_se"}
    centers = [p["center"] for p in out["peaks"]]
    assert centers == sorted(centers)
    assert abs(centers[0] - 7.67) < 0.5 and abs(centers[1] - 11.56) < 1.0


@pytest.mark.parametrize(("extra", "match"), [
    (["--column", "width_um"], "no column 'width_um'"),
    (["--column", "kind"], "not numeric"),
    (["--column", "length_um", "--where", "n === 2"], "bad --where"),
    (["--column", "length_um", "--where", "n"], "not a true/false condition"),
    (["--column", "length_um", "--where", "n == 9"], "need at least"),
])
def test_fit_peaks_command_errors_are_one_line(tmp_path, capsys, extra, match):
    path = _table(tmp_path, "csv")
    assert main(["fit-peaks", str(path), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and match in err


def test_fit_peaks_command_missing_file(tmp_path, capsys):
    assert main(["fit-peaks", str(tmp_path / "nope.csv"), "--column", "x"]) == 2
    assert "no such table" in capsys.readouterr().err


@pytest.mark.parametrize("k", [1, 2])
def test_likelihood_gradient_matches_finite_differences(k):
    from scipy.optimize import approx_fprime

    from rbcvision.stats.peaks import _nll_and_grad

    rng = np.random.default_rng(k)
    x = rng.normal(8, 2, 400)
    counts = rng.integers(0, 3, 400).astype(float)   # bootstrap weights
    theta = np.array([7.5, 0.3, 0.6] if k == 1 else [7.0, 0.2, 0.4, 10.0, 0.1, 0.5, -0.3])
    value, grad = _nll_and_grad(theta, x, k, counts)
    numeric = approx_fprime(theta, lambda t: _nll_and_grad(t, x, k, counts)[0], 1e-6)
    np.testing.assert_allclose(grad, numeric, rtol=1e-4, atol=1e-3)
    # counts are multiplicities: weight 2 equals the sample listed twice
    dup = np.repeat(x, counts.astype(int))
    assert value == pytest.approx(_nll_and_grad(theta, dup, k)[0], rel=1e-12)


def test_bootstrap_restarts_leave_the_best_estimates_basin():
    # The two-peak likelihood has several optima along a ridge (inner width vs weight):
    # a resample refitted from the full-sample optimum alone stays in its basin, which
    # made the bootstrap errors too small. The restarts must never do worse, and must
    # find a better optimum in some resamples (docs/statistics.md).
    from rbcvision.stats.peaks import _bootstrap_fits, _fit

    x = sample_mixture(np.random.default_rng(8), 2000, BS50)
    theta, _ = _fit(x, 2, PeakFitParams())
    p = PeakFitParams(n_bootstrap=40, seed=2)
    _, ll_restart = _bootstrap_fits(x, 2, theta, p)
    _, ll_best = _bootstrap_fits(x, 2, theta, PeakFitParams(n_bootstrap=40, seed=2,
                                                            bootstrap_restarts=False))
    assert (ll_restart >= ll_best - 1e-6).all()
    assert (ll_restart > ll_best + 0.1).sum() >= 4   # 15 of 40 here


def test_errors_include_the_bootstrap_bias():
    from rbcvision.stats.peaks import _bootstrap_fits, _fit, _unpack

    x = sample_mixture(np.random.default_rng(6), 400, BS50)
    with_bias = fit_peaks(x, 2, params=PeakFitParams(n_bootstrap=12, seed=5))
    sd_only = fit_peaks(x, 2, params=PeakFitParams(n_bootstrap=12, seed=5,
                                                   se_includes_bias=False))
    theta, _ = _fit(x, 2, PeakFitParams())
    reps, _ = _bootstrap_fits(x, 2, theta, PeakFitParams(n_bootstrap=12, seed=5))
    bias = reps.mean(axis=0) - _unpack(theta, 2)
    for j, (a, b) in enumerate(zip(with_bias.peaks, sd_only.peaks, strict=True)):
        for i, k in enumerate(KEYS):
            assert b[k + "_se"] == pytest.approx(reps[:, j, i].std(ddof=1), rel=1e-9)
            assert a[k + "_se"] == pytest.approx(np.hypot(b[k + "_se"], bias[j, i]), rel=1e-9)
