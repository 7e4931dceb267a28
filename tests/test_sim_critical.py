"""The break-up scan: bisection logic on a fake trial, and one real trial's configuration."""

import math

import numpy as np
import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.geometry import min_distance
from rbcvision.sim import outline
from rbcvision.sim.critical import (
    ScanSetting,
    bisect_break_up,
    run_scan,
    separated_start,
    trial_config,
    trial_start,
)


def _fake(critical):
    def trial(setting, v, start_um, **kw):
        return {"solution": setting.solution, "points": setting.points,
                "eps_scale": setting.eps_scale, "sig_scale": setting.sig_scale,
                "start": setting.start, "vmax_mm_s": v,
                "gap_um": 0.45 if v < critical else 11.0, "adhering": v < critical,
                "state": "steady", "gap_rate_um_s": 0.0, "t_end_s": 0.3, "steps": 10,
                "cpu_s": 1.0, "stopped": ""}, start_um
    return trial


def _pair():
    a = outline.ellipse(32, reduced=0.65, angle_deg=90, center=(5.0, 0.0)) * 3.0
    return [a, a + np.array([2.6, 0.0])]


@pytest.mark.parametrize("critical, lo, hi", [(3.0, 2.5, 3.5), (7.3, 2.5, 3.5), (0.9, 2.5, 3.5),
                                              (14.0, 10.0, 20.0)])
def test_bisection_brackets_the_break_up_to_ten_percent(critical, lo, hi):
    scan, trials = bisect_break_up(ScanSetting(), _pair(), lo, hi, trial=_fake(critical))
    a, b = scan["adhered_mm_s"], scan["separated_mm_s"]
    assert a < critical <= b
    assert b / a <= 1.1**2 + 1e-12
    assert abs(scan["critical_mm_s"] / critical - 1) <= 0.1
    assert scan["trials"] == len(trials) <= 6
    assert scan["note"] == ""


def test_bisection_reports_the_limits_when_nothing_brackets():
    scan, _ = bisect_break_up(ScanSetting(), _pair(), 2.5, 3.5, trial=_fake(1e3), v_max=20.0)
    assert math.isnan(scan["separated_mm_s"]) and "adheres at every velocity" in scan["note"]
    scan, _ = bisect_break_up(ScanSetting(), _pair(), 2.5, 3.5, trial=_fake(0.0), v_min=0.5)
    assert math.isnan(scan["adhered_mm_s"]) and "separates at every velocity" in scan["note"]


def test_separated_start_moves_the_front_vesicle_to_the_gap():
    back, front = separated_start(_pair(), 1.008)
    assert min_distance(back, front) == pytest.approx(1.008, abs=1e-6)
    assert np.allclose(back, _pair()[0])


@pytest.mark.parametrize("sig", [0.8, 1.25])
def test_trials_with_a_scaled_sigma_start_at_the_scaled_distance(sig):
    # the adhered start at the same place in the scaled well (the unscaled distance
    # put sigma x 1.25 inside the repulsive wall: every trial stopped at once)
    pair = _pair()
    d0 = min_distance(*pair)
    back, front = trial_start(ScanSetting("BS+Dex70", sig_scale=sig), pair)
    assert min_distance(back, front) == pytest.approx(sig * d0, abs=1e-6)
    assert np.allclose(back, pair[0])
    same = trial_start(ScanSetting("BS+Dex70"), pair)
    assert all(np.array_equal(a, b) for a, b in zip(same, pair, strict=True))
    back, front = trial_start(ScanSetting("BS+Dex70", sig_scale=sig, start="separated"), pair)
    assert min_distance(back, front) == pytest.approx(1.05 * 2 * 0.48 * sig, abs=1e-6)


def test_trial_config_scales_the_adhesion_and_rejects_bs():
    cfg = trial_config(ScanSetting("BS+Dex150", points=32, eps_scale=2.0, sig_scale=0.8), 5.0,
                       _pair())
    assert cfg.adhesion.epsilon_uJ_m2 == pytest.approx(24.0)
    assert cfg.adhesion.zero_force_nm == pytest.approx(384.0)
    assert cfg.run.points_per_vesicle == 32 and cfg.channel.vmax_mm_s == 5.0
    with pytest.raises(RbcVisionError, match="adhering solution"):
        trial_config(ScanSetting("BS"), 1.0, _pair())


def test_scan_writes_its_tables_and_figure(tmp_path):
    settings = [ScanSetting(), ScanSetting(start="separated"), ScanSetting("BS+Dex150")]
    starts = {"BS+Dex70": _pair(), "BS+Dex150": _pair()}
    own = {settings[2]: (3.9, 4.1)}  # a setting's own first bracket
    table = run_scan(tmp_path, settings, starts, trial=_fake(4.0), guesses=own)
    assert len(table) == 3 and table["critical_mm_s"].between(3.6, 4.4).all()
    assert table["trials"].iloc[2] == 2
    for name in ("critical_scan.csv", "critical_trials.csv", "critical_scan.png"):
        assert (tmp_path / name).stat().st_size > 100


def test_cli_critical_takes_one_mode_and_an_existing_sweep(tmp_path, capsys):
    from rbcvision.cli import main

    assert main(["simulate", "--critical", "--paper", "--out", str(tmp_path / "o")]) == 2
    assert main(["simulate", "--critical", "--from", str(tmp_path / "none"),
                 "--out", str(tmp_path / "o")]) == 2
    assert "rbcvision simulate --paper" in capsys.readouterr().err


def test_scan_figure_marks_stopped_trials(tmp_path):
    import pandas as pd

    from rbcvision.sim.critical import plot_scan

    rows = [_fake(4.0)(ScanSetting(), v, None)[0] for v in (3.0, 5.0)]
    rows[1]["stopped"] = "time step fell below 1e-09"
    plot_scan(pd.DataFrame(rows), pd.DataFrame(), tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 1000


def _result(pair, gap_um):
    """A finished trial's :class:`SimResult` with ``pair`` (um) as its final outlines."""
    import pandas as pd

    from rbcvision.sim.run import SimResult

    rows = [{"t_s": t, "vesicle": k, "node": i, "x_um": x, "y_um": y}
            for t in (0.0, 0.3) for k, xy in enumerate(pair) for i, (x, y) in enumerate(xy)]
    summary = {"gaps_um": [gap_um], "state": "steady", "gap_rate_um_s": [0.0], "t_end_s": 0.3,
               "steps": 10, "cpu_s": 1.0, "stopped": None}
    return SimResult(trial_config(ScanSetting(points=32), 5.0, pair), pd.DataFrame(rows), summary)


def test_a_cup_shaped_contact_off_the_axis_counts_as_adhering():
    # two equal ellipses 0.4 um apart, the front one's rear dimpled by 1.2 um on the
    # axis: the gap on the axis is 1.6 um (above the 0.96 um threshold) while the
    # dimple's rim, ~0.8 um off the axis, is ~0.55 um from the back one
    from rbcvision.sim.critical import trial_row

    t = np.linspace(0, 2 * np.pi, 256, endpoint=False)
    back = np.column_stack([2.0 * np.cos(t), 4.0 * np.sin(t)])
    dimple = 1.2 * np.exp(-((4.0 * np.sin(t)) / 0.5) ** 2) * (np.cos(t) < 0)
    front = np.column_stack([4.4 + 2.0 * np.cos(t) + dimple, 4.0 * np.sin(t)])
    closest = min_distance(back, front)
    # truth of the constructed pair: its horizontal gap 0.4 + ~y^2/8 + 1.2 exp(-4 y^2),
    # least near |y| = 0.8 (the closest distance is a little less)
    y = np.linspace(0.0, 3.0, 30001)
    exact = np.min(4.4 - 4.0 * np.sqrt(1 - y**2 / 16) + 1.2 * np.exp(-4 * y**2))
    assert exact == pytest.approx(0.55, abs=0.01)
    assert closest == pytest.approx(exact, abs=0.02)
    row = trial_row(ScanSetting(), 5.0, _result([back, front], 1.6))
    assert row["gap_um"] == pytest.approx(1.6)
    assert row["closest_um"] == pytest.approx(closest, abs=1e-9)
    assert row["adhering"]
    # moved apart by 1 um more: no longer adhering, whatever the axis says
    far = front + np.array([1.0, 0.0])
    row = trial_row(ScanSetting(), 5.0, _result([back, far], 2.6))
    assert row["closest_um"] == pytest.approx(min_distance(back, far), abs=1e-9)
    assert row["closest_um"] > 0.96 and not row["adhering"]
