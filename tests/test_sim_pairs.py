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


@pytest.fixture(scope="module")
def zero(channel):
    m, shape = channel
    return stable_gap(m, shape, 12.0 / R0_UM, 15.0 / R0_UM, tol=0.01 / R0_UM, **HOLD)


def test_stable_gap_brackets_the_zero_of_the_pair_law(channel, zero):
    m, shape = channel
    gap, slope = zero
    assert 13.2 < gap * R0_UM < 14.1  # 13.81 at N = 32; N = 64: 13.45
    assert slope < 0
    with pytest.raises(RbcVisionError, match="no stable pair gap"):
        stable_gap(m, shape, 8.0 / R0_UM, 11.0 / R0_UM, **HOLD)  # both repel


def test_free_pair_started_at_the_stable_gap_is_steady_there(channel, zero):
    # the steady state itself, not the approach to it (which takes 1,500-16,000 tau): a free
    # pair of relaxed copies at the zero of the held law neither opens nor closes
    m, shape = channel
    gap, slope = zero
    sim = Simulation(m, pair_outlines(shape, gap), StepParams(dt=1e-3, tol=2e-4,
                                                               correct_area=True, dt_max=0.25))
    gaps = []
    for t in (16.0, 20.0):
        sim.advance(t)
        gaps.append(pair_gaps(sim.state.X, m.period)[0])
    rate = (gaps[1] - gaps[0]) / 4.0
    # measured at N = 32: 13.8071 um at the start, 13.8063 / 13.8063 at 16 / 20 tau, rate
    # -1.4e-5 um/tau (2e-4 um/s): what a pair 0.01 um (stable_gap's tol) off the zero does
    assert abs(gaps[1] - gap) * R0_UM < 0.01
    assert abs(rate) < abs(slope) * 0.02 / R0_UM
