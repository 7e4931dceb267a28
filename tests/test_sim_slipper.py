"""One vesicle in Poiseuille flow: a steady off-axis slipper at moderate flow, a centred
symmetric shape at strong flow (as Kaoui et al., PRL 103 (2009) 188101, in unbounded
flow), and a centred parachute at strong flow in the paper's channel.

The long scan is benchmarks/sim_slipper.py (docs/simulator.md, "One vesicle"); these
are its cheapest cases. Reduced area 0.6, lambda = 1, N = 64, adaptive SBDF2.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from sim_slipper_core import Case, run_case


@pytest.fixture(scope="module")
def slippers():
    # two different starts, on opposite sides of the axis: one aligned with the flow,
    # one a bent, tilted outline; a steady slipper is an attractor both reach
    # measured peak-to-peak of y_c over the last 3 tau: 7.8e-4 at 16 tau for a (3.2e-4
    # at 18), 1.6e-4 at 10 tau for b; |y_c| 0.1068 and 0.1067, mirror 0.2293 and 0.2295
    a = run_case(Case(ca=3.0, confinement=None, start="aligned", y0=0.5, t_max=16.0,
                      t_min=16.0))
    b = run_case(Case(ca=3.0, confinement=None, start="slipper", y0=-0.3, angle_deg=40.0,
                      t_max=10.0, t_min=10.0))
    return a, b


def _settled(r, span=3.0):
    """Peak-to-peak of y_c over the last ``span`` tau."""
    return float(np.ptp(r["y_hist"][r["t_hist"] >= r["t_hist"][-1] - span]))


def test_moderate_flow_gives_a_steady_off_axis_asymmetric_slipper(slippers):
    for r in slippers:
        assert r["stopped"] is None
        assert abs(r["yc"]) > 0.05          # off the axis (a slipper by our definition)
        assert r["mirror"] > 0.05           # not symmetric about its own centre line
        assert _settled(r) < 2e-3           # no longer migrating
        assert r["area_drift"] < 1e-4


def test_slipper_is_the_same_attractor_from_both_sides(slippers):
    a, b = slippers
    # mirror images: the same distance from the axis and the same asymmetry, opposite sign
    assert np.sign(a["yc"]) == -np.sign(b["yc"])
    assert abs(abs(a["yc"]) - abs(b["yc"])) < 0.01
    assert abs(a["mirror"] - b["mirror"]) < 0.01
    assert abs(a["angle_deg"] + b["angle_deg"]) < 2.0


def test_strong_unbounded_flow_gives_a_centred_symmetric_shape():
    # 10 tau: y_c 3.7e-4, mirror 4.4e-4 (8.7e-4 and 1.3e-3 at 8 tau, but the last 2 tau
    # cost next to nothing: the start-up is the cost)
    r = run_case(Case(ca=30.0, confinement=None, start="aligned", y0=0.5, t_max=10.0,
                      t_min=10.0))
    assert r["stopped"] is None
    assert abs(r["yc"]) < 0.01
    assert r["mirror"] < 0.01
    assert abs(abs(r["angle_deg"]) - 90.0) < 2.0  # long axis across the flow (parachute)


def test_strong_channel_flow_gives_a_centred_parachute():
    # the paper's confinement (2 R0 / W = 0.5, W = 12 um), Ca 25 (1.1 mm/s at R0 = 3 um)
    # measured at 8 tau: y_c < 1e-5, mirror 4e-5, angle 89.9 deg (settled from 7 tau on)
    r = run_case(Case(ca=25.0, confinement=0.5, start="aligned", y0=0.3, t_max=8.0,
                      t_min=8.0))
    assert r["stopped"] is None
    assert abs(r["yc"]) < 0.01
    assert r["mirror"] < 0.01
    assert abs(abs(r["angle_deg"]) - 90.0) < 2.0
    assert 0.7 < r["v_vmax"] < 1.0  # lags the centreline flow
