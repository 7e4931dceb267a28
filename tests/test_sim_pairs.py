"""Two BS vesicles (no adhesion) have a stable hydrodynamic gap (the paper's effective potential).

Lambda 5, reduced area 0.65, walls 12 um apart, 1 mm/s, a 120 um box: the held-gap
rate of two relaxed copies changes sign from repulsion to attraction at 13.45 um
(N = 64, benchmarks/sim_pair_potential.py; N = 96 moves the rates there by 1e-4
relative; 13.81 um at the N = 32 and 0.25 tau steps used here),
so free pairs started on either side of it move towards each other. Each assertion
fails if that zero is absent (rates of one sign).
"""

import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.sim.run import pair_gaps, pair_outlines, pair_rate, relaxed_outline, stable_gap
from rbcvision.sim.solver import Model, Simulation, StepParams

R0_UM = 3.0
HOLD = {"t_end": 4.0, "hold_every": 0.25, "dt_max": 0.25}


@pytest.fixture(scope="module")
def channel():
    m = Model(viscosity_ratio=5.0, vmax=22.5, half_width=2.0, period=40.0)
    return m, relaxed_outline(m, 32, t_relax=6.0)


def test_held_gap_rate_repels_inside_and_attracts_outside_the_stable_gap(channel):
    m, shape = channel
    inside, _ = pair_rate(m, shape, 11.0 / R0_UM, **HOLD)
    outside, _ = pair_rate(m, shape, 16.0 / R0_UM, **HOLD)
    # measured at N = 32: +2.3e-2 and -4.2e-4 um/tau (N = 64: +2.1e-2, -9.7e-4)
    assert inside * R0_UM > 1e-2
    assert outside * R0_UM < -2e-4


def test_free_pairs_either_side_of_the_stable_gap_converge_towards_each_other(channel):
    m, shape = channel
    moved = []
    for g0 in (12.0, 15.0):
        sim = Simulation(m, pair_outlines(shape, g0 / R0_UM),
                         StepParams(dt=1e-3, tol=2e-4, correct_area=True, dt_max=0.25))
        sim.advance(60.0)
        moved.append(pair_gaps(sim.state.X, m.period)[0] * R0_UM - g0)
    grew, shrank = moved
    # measured at N = 32 over 60 tau: +0.38 um and -0.038 um
    assert grew > 0.15
    assert shrank < -0.015


def test_stable_gap_brackets_the_zero_of_the_pair_law(channel):
    m, shape = channel
    gap, slope = stable_gap(m, shape, 12.0 / R0_UM, 15.0 / R0_UM, tol=0.01 / R0_UM, **HOLD)
    assert 13.2 < gap * R0_UM < 14.1  # 13.81 at N = 32; N = 64: 13.45
    assert slope < 0
    with pytest.raises(RbcVisionError, match="no stable pair gap"):
        stable_gap(m, shape, 8.0 / R0_UM, 11.0 / R0_UM, **HOLD)  # both repel
