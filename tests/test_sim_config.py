"""The simulator's case file, its errors, and the `rbcvision simulate` command."""

import json

import numpy as np
import pandas as pd
import pytest

from rbcvision.cli import main
from rbcvision.errors import RbcVisionError
from rbcvision.sim import RunParams, SimConfig, build_case
from rbcvision.sim.run import gap_rates, is_separating, is_steady, pair_gaps


def test_defaults_are_the_issue_s():
    cfg = SimConfig.from_dict({"vesicle": [{}]})
    assert (cfg.channel.width_um, cfg.channel.period_um, cfg.channel.vmax_mm_s) == (12, 60, 1.0)
    assert (cfg.fluid.eta_out_mPas, cfg.fluid.eta_in_mPas) == (1.0, 5.0)
    assert cfg.membrane.kappa_J == 4e-19
    assert (cfg.adhesion.epsilon_uJ_m2, cfg.adhesion.zero_force_nm) == (0.0, 480.0)
    v = cfg.vesicle[0]
    assert (v.radius_um, v.reduced_area, v.angle_deg) == (3.0, 0.65, 90.0)
    r = cfg.run
    assert (r.t_end_s, r.scheme, r.points_per_vesicle, r.save_every_s, r.until_steady) == (
        2.0, "semi-implicit", 64, 0.01, False)
    assert r.tolerance is None  # the scheme's own default (1e-3; 1e-5 for sbdf2)


@pytest.mark.parametrize("solution, eta, eps, eps_bar",
                         [("BS", 1.0, 0.0, 0.0), ("BS+Dex70", 1.67, 4.8, 108.0),
                          ("BS+Dex150", 1.80, 12.0, 270.0)])
def test_solutions_set_viscosity_and_adhesion(solution, eta, eps, eps_bar):
    cfg = SimConfig.from_dict({"solution": solution, "vesicle": [{}]})
    assert cfg.fluid.eta_out_mPas == eta and cfg.adhesion.epsilon_uJ_m2 == eps
    case = build_case(cfg)
    # eps_bar = eps R0^2 / kappa is the contact's work; the point-pair depth is 1 / (1.8014
    # sigma / R0) = 3.8945 times it (tests/test_sim_adhesion.py)
    assert case.model.eps == pytest.approx(3.8945 * eps_bar, rel=1e-4)
    # sigma = 480 nm / 2^(1/6) = 428 nm in units of R0 = 3 um
    assert case.model.sig * 3.0 == pytest.approx(0.4276, abs=1e-4)
    # Ca = eta v R0^2 / kappa; tau = 67.5 ms at eta = 1 mPa s
    assert case.scales.tau_s == pytest.approx(0.0675 * eta, rel=1e-12)
    assert case.model.vmax == pytest.approx(eta * 1e-3 * 1e-3 * 9e-12 / 4e-19, rel=1e-12)


def test_toml_round_trip(tmp_path):
    cfg = SimConfig.from_dict({"solution": "BS+Dex70", "vesicle": [{"x_um": 1.0}, {"x_um": 9}],
                               "run": {"until_steady": True}})
    p = tmp_path / "c.toml"
    p.write_text(cfg.to_toml())
    assert SimConfig.from_toml(p) == cfg


@pytest.mark.parametrize("data, words", [
    ({"fluid": {"eta_out_mPas": -1.0}, "vesicle": [{}]}, "eta_out_mPas must be a positive"),
    ({"fluid": {"eta_in_mPas": 0.0}, "vesicle": [{}]}, "eta_in_mPas must be a positive"),
    ({"vesicle": [{"reduced_area": 1.0}]}, "reduced_area must be in (0, 1)"),
    ({"vesicle": [{"reduced_area": -0.2}]}, "reduced_area must be in (0, 1)"),
    ({"vesicle": []}, "no vesicle"),
    ({"vesicle": [{}], "run": {"points_per_vesicle": 33}}, "points_per_vesicle"),
    ({"vesicle": [{}], "channel": {"widht_um": 3}}, "unknown key"),
    ({"solution": "plasma", "vesicle": [{}]}, "solution must be one of"),
    ({"solution": "BS", "fluid": {"eta_out_mPas": 2.0}, "vesicle": [{}]}, "remove one"),
    ({"vesicle": [{}], "run": {"scheme": "rk4"}}, "must be one of"),
])
def test_unphysical_configs_are_refused(data, words):
    with pytest.raises(RbcVisionError, match=words.replace("(", r"\(").replace(")", r"\)")):
        SimConfig.from_dict(data)


def test_geometric_errors():
    with pytest.raises(RbcVisionError, match="wide"):  # 10.5 um across in a 10 um channel
        build_case(SimConfig.from_dict({"channel": {"width_um": 10.0}, "vesicle": [{}]}))
    with pytest.raises(RbcVisionError, match="wide"):  # off-centre into the wall
        build_case(SimConfig.from_dict({"vesicle": [{"y_um": 1.5}]}))
    with pytest.raises(RbcVisionError, match="overlap"):
        build_case(SimConfig.from_dict({"vesicle": [{"x_um": 0}, {"x_um": 2.0}]}))
    with pytest.raises(RbcVisionError, match="overlap"):  # across the periodic boundary
        build_case(SimConfig.from_dict({"vesicle": [{"x_um": 0.5}, {"x_um": 59.0}]}))
    build_case(SimConfig.from_dict({"vesicle": [{"x_um": 0}, {"x_um": 4.0}]}))


def test_pair_gaps_along_the_axis():
    th = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    circ = np.stack([np.cos(th), np.sin(th)], 1)
    # centres 3 apart: gap 1 between them, 20 - 3 - 2 = 15 across the periodic boundary
    gaps = pair_gaps([circ + [1.0, 0.0], circ + [4.0, 0.0]], 20.0)
    assert gaps == pytest.approx([1.0], abs=1e-3)
    three = pair_gaps([circ + [21.0, 0.0], circ + [4.0, 0.0], circ + [7.5, 0.0]], 20.0)
    assert three == pytest.approx([1.0, 1.5], abs=2e-3)


def test_steady_criterion():
    t = np.linspace(0, 1, 51)

    def series(v):
        return pd.DataFrame({"t_s": t, "vesicle": 0, "velocity_mm_s": v, "length_um": 6.0,
                             "width_um": 7.0})

    gaps = pd.DataFrame({"t_s": t, "pair": 0, "gap_um": 0.8})
    assert is_steady(series(1.0 + 0 * t), gaps)
    assert not is_steady(series(1.0 + 0.2 * t), gaps)  # 4 % over the last fifth
    assert is_steady(series(1.0 + 0.02 * t), gaps)     # 0.4 %
    assert not is_steady(series(1.0 + 0 * t), gaps.assign(gap_um=0.8 + t))


def test_separating_criterion_tells_log_drift_from_an_approach_to_a_gap():
    # steady shapes; gaps in um over 40 s: l log t never passes the 1 % test and is
    # "separating"; an exponential approach to a fixed gap is not; neither is a contact
    t = np.linspace(0, 40.0, 401)
    ser = pd.DataFrame({"t_s": np.repeat(t, 2), "vesicle": np.tile([0, 1], t.size),
                        "velocity_mm_s": 1.0, "length_um": 6.0, "width_um": 7.0})

    def gaps(g):
        return pd.DataFrame({"t_s": t, "pair": 0, "gap_um": g})

    log_drift = gaps(10.0 + 1.0 * np.log1p(t / 2.0))
    assert not is_steady(ser, log_drift)  # 1 log 1.25 = 0.2 um over the last fifth > 1 %
    assert is_separating(ser, log_drift, separated_um=0.96)
    slow = gaps(10.0 + 0.3 * np.log1p(t / 2.0))  # 0.5 % over the last fifth: passes
    assert is_steady(ser, slow) and is_separating(ser, slow, separated_um=0.96)
    approach = gaps(12.0 - 10.0 * np.exp(-t / 10.0))
    assert not is_steady(ser, approach)  # still 1.9 % over the last fifth
    assert not is_separating(ser, approach, separated_um=0.96)
    assert not is_separating(ser, gaps(0.3 + 0.1 * np.log1p(t)), separated_um=0.96)
    wobbly = ser.assign(width_um=7.0 + 0.5 * np.sin(np.repeat(t, 2)))
    assert not is_separating(wobbly, log_drift, separated_um=0.96)  # shapes not steady
    # the rate over the last fifth: d/dt log1p(t / 2) averaged over [32, 40]
    assert gap_rates(log_drift)[0] == pytest.approx(np.log(42 / 34) / 8.0, rel=1e-3)


def test_simulate_command_writes_the_outputs(tmp_path, capsys):
    case = tmp_path / "case.toml"
    case.write_text("""
solution = "BS"
[channel]
vmax_mm_s = 1.0
[[vesicle]]
x_um = 10.0
[[vesicle]]
x_um = 16.0
[run]
t_end_s = 0.002
save_every_s = 0.001
points_per_vesicle = 32
""")
    out = tmp_path / "out"
    assert main(["simulate", str(case), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for key in ("steps", "wall_s", "t_end_s", "area_drift", "perimeter_drift", "vesicles",
                "gaps_um", "steady"):
        assert key in summary
    assert summary["t_end_s"] == pytest.approx(0.002)
    assert set(summary["vesicles"][0]) == {"x_um", "y_um", "velocity_mm_s", "length_um"}
    assert 0 < summary["vesicles"][0]["velocity_mm_s"] < 1.0
    assert len(summary["gaps_um"]) == 1 and 0 < summary["gaps_um"][0] < 6
    df = pd.read_parquet(out / "outlines.parquet")
    assert list(df.columns) == ["t_s", "vesicle", "node", "x_um", "y_um"]
    assert sorted(df["t_s"].unique()) == pytest.approx([0.0, 0.001, 0.002])
    assert df["y_um"].abs().max() < 6.0 and len(df) == 3 * 2 * 32
    assert (out / "final_shapes.png").stat().st_size > 1000
    # user mistakes: one line on stderr, exit 2, no output folder
    bad = tmp_path / "bad.toml"
    bad.write_text("[fluid]\neta_in_mPas = -5\n[[vesicle]]\n")
    assert main(["simulate", str(bad), "--out", str(tmp_path / "o2")]) == 2
    assert "eta_in_mPas must be a positive" in capsys.readouterr().err
    assert not (tmp_path / "o2").exists()


def test_sbdf2_scheme_from_the_config_uses_its_own_tolerance():
    from rbcvision.sim.run import run_case

    cfg = SimConfig.from_dict({"vesicle": [{"x_um": 10.0}],
                               "run": {"scheme": "sbdf2", "t_end_s": 0.02,
                                       "points_per_vesicle": 32}})
    case = build_case(cfg)
    assert case.step_params().tol == 1e-5  # node error per step (R0), not area per tau
    first = build_case(cfg.replace(run=RunParams(t_end_s=0.02, points_per_vesicle=32)))
    assert first.step_params().scheme == "semi-implicit" and first.step_params().tol == 1e-3
    res = run_case(case)
    s = res.summary
    assert s["scheme"] == "sbdf2" and s["stopped"] is None
    assert s["t_end_s"] == pytest.approx(0.02)
    assert 0.5 < s["vesicles"][0]["velocity_mm_s"] < 1.0  # lags the 1 mm/s centreline
