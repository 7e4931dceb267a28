"""The simulator against published 2D vesicle results (cheap versions).

Longer runs, the published numbers and their sources: benchmarks/sim_literature.py
and docs/simulator_benchmarks.md. The paper's "a BS pair settles at one gap whatever its
start" is tested at its fixed point in tests/test_sim_pairs.py (the approach from a close
or a far start takes 1,500-16,000 tau, far beyond a test).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from rbcvision.sim import outline

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import sim_literature as lit


def test_inclination_measure_recovers_a_rotated_ellipse():
    for angle in (-60.0, 0.0, 20.4, 45.0, 89.0):
        X = outline.ellipse(32, reduced=0.65, angle_deg=angle, center=(1.0, -2.0))
        # ellipse() interpolates an equal-arclength outline: an ellipse to ~1e-4 R0
        assert lit.inclination_deg(X) == pytest.approx(angle, abs=0.01)


@pytest.fixture(scope="module")
def tank_treading():
    """lambda = 1, Ca = 1, N = 32, 8 tau: shared by the inclination and tumbling tests."""
    return lit.shear_run(n=32, t_end=8.0)


def test_tank_treading_inclination_in_unbounded_shear(tank_treading):
    # reduced area 0.65, lambda = 1, Ca = 1: steady tank-treading near 20 deg (the 2D
    # range of Veerapaneni et al. 2009; 20.4 deg in SIMULATOR_NOTES' quick experiment);
    # measured 20.30 at N = 32 and 20.30 at N = 64 (8 tau, tol 1e-3)
    r32 = tank_treading
    r48 = lit.shear_run(n=48, t_end=8.0)
    assert not r32["tumbling"]
    assert r32["change_last_quarter"] < 0.1  # steady
    assert 19.5 < r32["angle"] < 21.5
    assert abs(r48["angle"] - r32["angle"]) < 0.1  # converged in N


def test_inclination_rises_towards_45_degrees_as_the_vesicle_swells():
    # small-deformation limit: 45 deg for a circle; measured 20.3, 26.0, 35.4 deg
    angles = [lit.shear_run(reduced=nu, t_end=8.0)["angle"] for nu in (0.65, 0.8, 0.95)]
    assert angles[0] < angles[1] < angles[2] < 45.0
    assert angles[2] > 30.0


def test_high_viscosity_contrast_tumbles(tank_treading):
    # tank-treading at lambda = 1, tumbling at lambda = 10 (2D: Beaucourt et al. 2004;
    # Kaoui et al. 2009 PRE). Measured (samples every 0.25 tau): at lambda = 10 the long
    # axis has turned 190 deg by 13 tau, 213 by 16, 233 by 20; at lambda = 1 it settles
    # after 5 tau, 18.6 deg from its start (the same to 20 tau)
    tt = tank_treading
    tb = lit.shear_run(lam=10.0, t_end=16.0, samples=64)
    assert not tt["tumbling"] and np.ptp(tt["unwrapped"]) < 30.0
    assert tb["tumbling"] and np.ptp(tb["unwrapped"]) > 180.0


def test_channel_vesicle_is_a_centred_parachute_at_moderate_flow_and_lags_the_flow():
    # confinement 2 R0 / W = 0.5, reduced area 0.65, lambda = 5, 0.9 mm/s (Ca = 20),
    # started 0.3 R0 off the axis: it migrates to the axis and takes a parachute
    # shape (concave rear), slower than the centreline (measured v / vmax = 0.863)
    r = lit.channel_run(ca=20.0, lam=5.0, n=48, t_end=10.0)
    assert r["stopped"] is None
    assert abs(r["yc"]) < 0.02 and r["y_change"] < 0.02
    assert r["shape"] == "parachute (centred)"
    assert 0.80 < r["v_ratio"] < 0.92


def test_channel_vesicle_stays_off_the_axis_at_low_flow():
    # Ca = 2 (0.09 mm/s), lambda = 1: no centred steady state within 40 tau; the
    # vesicle moves off the axis, asymmetric (slipper-like; Kaoui et al. 2009, Tahiri
    # et al. 2013 put asymmetric shapes at low flow strength). Measured: it oscillates
    # across the axis with |y_c| up to ~0.13 R0 (a snaking motion, Boujja et al. 2018),
    # so the test checks the off-axis excursion, not a steady slipper
    r = lit.channel_run(ca=2.0, lam=1.0, n=48, t_end=40.0)
    assert r["stopped"] is None
    assert r["y_change"] > 0.05
    centred = lit.channel_run(ca=20.0, lam=1.0, n=48, t_end=10.0)
    assert abs(centred["yc"]) < 0.01 and centred["y_change"] < 0.01
