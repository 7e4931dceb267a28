"""Time stepping, walls, flow and adhesion of the vesicle simulator against known truth."""


import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss

from rbcvision.sim import forces, outline, solver
from rbcvision.sim.solver import Model, Simulation, StepParams

FREE = {"flow": "none", "half_width": None, "period": None}


@pytest.mark.parametrize("lam", [1.0, 5.0])
def test_relaxation_at_rest_conserves_area_and_perimeter(lam):
    # 2 tau of relaxation from an ellipse: the bound is 1e-5 relative; at
    # lambda = 1 the velocity filter used to cost 1.15e-5 (measured now 2.5e-6)
    X = outline.ellipse(32, reduced=0.65, angle_deg=0)
    sim = Simulation(Model(viscosity_ratio=lam, **FREE), [X],
                     StepParams(dt=1e-3, tol=3e-6))
    a0 = outline.geometry(X).area
    sim.advance(2.0)
    da, dl = sim.drift()
    assert da <= 1e-5 and dl <= 1e-5
    x = sim.state.X[0]
    assert np.all(np.isfinite(x))
    # it relaxed (the long axis shrank) and kept its reduced area
    assert np.ptp(x[:, 0]) < np.ptp(X[:, 0]) - 0.1
    assert outline.geometry(x).area == pytest.approx(a0, rel=1e-5)


def test_semi_implicit_agrees_with_explicit_euler_at_much_larger_steps():
    X = outline.ellipse(32, reduced=0.8, angle_deg=0)
    m = Model(**FREE)
    exp = Simulation(m, [X], StepParams(scheme="explicit", dt=1e-4, adaptive=False))
    exp.advance(0.1)
    imp = Simulation(m, [X], StepParams(dt=5e-3, adaptive=False))
    imp.advance(0.1)
    diff = np.abs(exp.state.X[0] - imp.state.X[0]).max()
    assert imp.steps == 20 and exp.steps == 1000
    assert diff < 5e-3
    # at a step 5x beyond the explicit bending limit (~0.3 ds^3 = 3e-3 here) explicit
    # Euler is wrecked (saturated grid-scale oscillation), the semi-implicit step is fine
    for scheme, bound in (("explicit", None), ("semi-implicit", 1e-3)):
        sim = Simulation(m, [X], StepParams(scheme=scheme, dt=1.6e-2, adaptive=False))
        sim.advance(0.32)
        if bound is None:
            assert sim.drift()[0] > 0.05
        else:
            assert max(sim.drift()) < bound


def test_walls_are_no_slip_and_the_flux_is_the_poiseuille_flux():
    X = outline.ellipse(48, reduced=0.65, angle_deg=90, center=(5.0, 0.1))
    for lam in (1.0, 5.0):
        sim = Simulation(Model(viscosity_ratio=lam, vmax=10.0), [X], StepParams(dt=1e-3))
        sim.advance(0.02)
        z, w = leggauss(48)
        for xc in (13.0, 0.0):
            u = sim.velocity_at(np.stack([np.full(48, xc), 2.0 * z], 1))
            assert np.sum(u[:, 0] * w * 2.0) == pytest.approx(4 * 2.0 * 10.0 / 3, rel=1e-3)
        # at the wall nodes the total velocity vanishes (the wall solve) — check through
        # the no-slip of the density: velocity half a wall spacing inside is ~ shear * h/2
        h = sim.walls.h
        pts = np.stack([sim.walls.x[:5] + 10.0, np.full(5, 2.0 - 0.02)], 1)
        u = sim.velocity_at(pts)
        assert np.abs(u[:, 1]).max() < 0.05 and np.abs(u[:, 0]).max() < 2.0 * 10.0 * 0.02 + 0.3
        assert h < 0.2


def test_one_vesicle_goes_to_a_centred_parachute_slower_than_the_centreline():
    vmax = 10.0
    m = Model(viscosity_ratio=5.0, vmax=vmax)
    # on the axis, entering across the channel: a parachute, slower than the centreline
    X = outline.ellipse(32, reduced=0.65, angle_deg=90, center=(5.0, 0.0))
    sim = Simulation(m, [X], StepParams(dt=1e-3, tol=2e-3))
    sim.advance(1.0)
    x, u = sim.state.X[0], sim.state.u[0]
    g = outline.geometry(x)
    c = outline.centroid(x)
    assert abs(c[1]) < 1e-6
    v = np.sum(x[:, 0] * (u[:, 0] * g.nx + u[:, 1] * g.ny) * g.weights) / g.area
    assert 0.6 * vmax < v < 0.95 * vmax
    on_axis = np.abs(x[:, 1]) < 0.3
    rear = np.flatnonzero(on_axis)[np.argmin(x[on_axis, 0])]
    front = np.flatnonzero(on_axis)[np.argmax(x[on_axis, 0])]
    assert g.curvature[rear] < 0 < g.curvature[front]  # concave rear, convex front
    # off the axis, it migrates towards it
    X = outline.ellipse(32, reduced=0.65, angle_deg=0, center=(5.0, 0.3))
    sim = Simulation(m, [X], StepParams(dt=1e-3, tol=2e-3))
    sim.advance(1.0)
    assert 0 < outline.centroid(sim.state.X[0])[1] < 0.29  # measured 0.274 at 1 tau


def test_lennard_jones_force_vanishes_at_the_line_equilibrium():
    eps, sig = 108.0, 0.1427
    h0 = forces.lj_line_equilibrium(sig)
    assert h0 == pytest.approx(1.0632 * sig, rel=1e-3)
    s = np.linspace(-3, 3, 6001)
    w = np.full(s.size, s[1] - s[0])
    for h, sign in ((h0, 0), (0.9 * h0, +1), (1.3 * h0, -1)):
        fx, fy, stiff, jac, jv = forces.lj_force(np.array([0.0]), np.array([h]), s, 0 * s, w,
                                                 0 * s, 0 * s, eps, sig, 20 * sig)
        assert abs(fx[0]) < 1e-8
        if sign == 0:
            assert abs(fy[0]) < 1e-6 * eps / sig
        else:
            assert np.sign(fy[0]) == sign  # repulsive inside, attractive outside
        # the stiff Jacobian is the derivative of the normal force
        d = 1e-6
        fp = forces.lj_force(np.array([0.0]), np.array([h + d]), s, 0 * s, w, 0 * s, 0 * s,
                             eps, sig, 20 * sig)[1][0]
        fm = forces.lj_force(np.array([0.0]), np.array([h - d]), s, 0 * s, w, 0 * s, 0 * s,
                             eps, sig, 20 * sig)[1][0]
        if h < 1.1 * h0:  # phi'' > 0 wherever it counts
            assert jac[0, 2] == pytest.approx((fp - fm) / (2 * d), rel=0.05)


def test_adhering_pair_settles_at_the_lennard_jones_distance():
    # two vesicles 0.25 R0 apart at low flow with Dex150 adhesion come to ~1.06 sigma
    N = 32
    a, b = outline.ellipse_axes(0.65)
    X1 = outline.ellipse(N, reduced=0.65, angle_deg=90, center=(5.0, 0.0))
    X2 = outline.ellipse(N, reduced=0.65, angle_deg=90, center=(5.0 + 2 * b + 0.25, 0.0))
    m = Model(viscosity_ratio=5.0, vmax=10.0, eps=270.0)
    sim = Simulation(m, [X1, X2], StepParams(dt=1e-3, tol=2e-3))
    sim.advance(0.3)
    d = np.sqrt(((sim.state.X[0][:, None] - sim.state.X[1][None]) ** 2).sum(-1)).min()
    assert 0.8 * m.sig < d < 1.5 * m.sig
    assert max(sim.drift()) < 5e-3
    # the same pair without adhesion stays apart
    sim0 = Simulation(Model(viscosity_ratio=5.0, vmax=10.0), [X1, X2], StepParams(dt=1e-3))
    sim0.advance(0.3)
    d0 = np.sqrt(((sim0.state.X[0][:, None] - sim0.state.X[1][None]) ** 2).sum(-1)).min()
    assert d0 > 1.5 * d  # measured 0.27 R0 vs 0.15 R0 with adhesion


def test_many_vesicles_no_nan_no_crossing():
    rng = np.random.default_rng(7)
    xs = np.arange(3) * 3.5 + rng.uniform(-0.2, 0.2, 3)
    X = [outline.ellipse(32, reduced=0.7, angle_deg=90 + rng.uniform(-20, 20),
                         center=(x, rng.uniform(-0.2, 0.2))) for x in xs]
    sim = Simulation(Model(viscosity_ratio=5.0, vmax=20.0, eps=108.0), X, StepParams(dt=1e-3))
    sim.advance(0.03)
    assert all(np.all(np.isfinite(x)) for x in sim.state.X)
    assert all(np.abs(x[:, 1]).max() < 2.0 for x in sim.state.X)
    assert sim._check(sim.state.X) is None
    assert max(sim.drift()) < 1e-2


@pytest.mark.slow  # 1371 steps at the default 8 / rate (2374 at 4, 4367 at 2); 22 s CPU at load 8
def test_dex150_pair_at_contact_stays_adhered_for_two_tau():
    # issue 4 / brief sim2: the Dex150 pair at 1 mm/s (Ca = 40.5, lambda = 5 / 1.8) used to
    # stop with "time step fell below 1e-9" after < 1 tau. Cause: the adhesion force
    # density varies on the scale of the contact edge (bending-adhesion length
    # sqrt(kappa / 2W) = 0.083 R0 < node spacing 0.16 R0) and sampled at the nodes it
    # aliased; projected from upsampled targets it does not (lj_targets). Box 8 R0 to
    # keep the test short (the paper's 20 R0 box gives the same gap: docs/simulator.md).
    N = 48
    sig = 0.48 / 2 ** (1 / 6) / 3.0
    _, b = outline.ellipse_axes(0.65)
    X1 = outline.ellipse(N, reduced=0.65, angle_deg=90, center=(2.0, 0.0))
    X2 = outline.ellipse(N, reduced=0.65, angle_deg=90, center=(2.0 + 2 * b + 1.1 * sig, 0.0))
    m = Model(viscosity_ratio=5 / 1.8, vmax=40.5, eps=270.0, sig=sig, period=8.0)
    sim = Simulation(m, [X1, X2], StepParams(dt=1e-4, tol=2e-3))
    sim.advance(2.0)  # raises SimulationError if the run cannot continue
    d = np.sqrt(((sim.state.X[0][:, None] - sim.state.X[1][None]) ** 2).sum(-1)).min()
    h0 = forces.lj_line_equilibrium(sig)  # 1.063 sig
    assert abs(d - h0) < 0.05 * h0  # measured 0.991 h0 = 1.054 sig
    # without the projection the same run once drifted 5.6e-3 (and the paper's case
    # failed); since the velocity filter it passes here too (lj_targets=False: drift
    # 3.8e-4, gap 0.983 h0), so the projection is checked on its own in
    # test_projected_adhesion_force_matches_the_resolved_one. Not shorter: at 1 tau the
    # perimeter drift is 2.1e-5 (it swings, 7e-6 at 0.75 and 1.5 tau, 5e-8 at 2)
    da, dl = sim.drift()
    assert da < 1e-3 and dl < 1e-5  # measured 3.1e-4, 1e-9 (2.0e-4 at factor 2)


def _flat_faced(n, cx):
    """Superellipse |x / 0.6|^4 + |y / 1.3|^4 = 1 (units of R0) at x = cx, ``n`` nodes."""
    t = 2 * np.pi * np.arange(4096) / 4096
    c, s = np.cos(t), np.sin(t)
    xy = np.stack([0.6 * np.sign(c) * np.sqrt(np.abs(c)) + cx,
                   1.3 * np.sign(s) * np.sqrt(np.abs(s))], 1)
    return outline.equal_arclength(xy, n)


def test_projected_adhesion_force_matches_the_resolved_one():
    # lj_targets: two flat faces at the line equilibrium, N = 48, Dex150 (sig 0.143 R0 <
    # node spacing 0.2 R0): the force density changes across the contact's edge faster
    # than the nodes resolve. Truth: the force at 16 N nodes, cut to the N modes.
    # Measured: projected 5.4 % of its peak off, sampled at the nodes 56 % (aliasing)
    N = 48
    sig = 0.48 / 2 ** (1 / 6) / 3.0
    m = Model(eps=270.0, sig=sig, **FREE)  # the force needs no flow: cheap to set up
    X = [_flat_faced(N, 2.0), _flat_faced(N, 3.2 + forces.lj_line_equilibrium(sig))]
    sims = {on: Simulation(m, X, StepParams(lj_targets=on)) for on in (True, False)}
    fine = [outline.resample(x.T, 16 * N).T for x in X]
    truth = outline.resample(sims[False].lj_forces(
        fine, [outline.geometry(x) for x in fine])[0], N)
    err = {}
    for on, sim in sims.items():
        f = sim.lj_forces(X, [outline.geometry(x) for x in X])[0]
        err[on] = np.abs(f - truth).max() / np.abs(truth).max()
    assert err[True] < 0.1
    assert err[False] > 0.3  # the case does alias: the check above has something to catch


def test_cross_jacobian_is_the_derivative_and_cancels_a_common_translation():
    # lj_cross_jacobian: d f(target) / d Y(source) of the stiff radial part; with the
    # target's own Jacobian it cancels for a pair translating together
    eps, sig = 270.0, 0.1427
    rng = np.random.default_rng(3)
    s = np.linspace(-1.0, 1.0, 41)
    sx, sy = s, 0.02 * rng.standard_normal(s.size)
    w = np.full(s.size, s[1] - s[0])
    tx = np.array([0.01, 0.2])
    ty = np.array([1.02, 1.05]) * forces.lj_line_equilibrium(sig)
    z = np.zeros(s.size)
    M = forces.lj_cross_jacobian(tx, ty, sx, sy, w, eps, sig, 2.5 * sig)
    jac = forces.lj_force(tx, ty, sx, sy, w, z, z, eps, sig, 2.5 * sig)[3]
    for ex, ey in ((1.0, 0.0), (0.0, 1.0)):
        shift = np.concatenate([np.full(s.size, ex), np.full(s.size, ey)])
        moved = M @ shift  # (2T,) response to moving every source node by e
        own = np.stack([jac[:, 0] * ex + jac[:, 1] * ey, jac[:, 1] * ex + jac[:, 2] * ey])
        assert np.allclose(moved, -own.ravel(), rtol=1e-12, atol=1e-9 * np.abs(own).max())
    # at the line equilibrium phi'' > 0 dominates: the normal block is the exact derivative
    d = 1e-7
    f0 = forces.lj_force(tx, ty, sx, sy + d, w, z, z, eps, sig, 2.5 * sig)[1]
    f1 = forces.lj_force(tx, ty, sx, sy - d, w, z, z, eps, sig, 2.5 * sig)[1]
    fd = (f0 - f1) / (2 * d)
    assert np.allclose(M[2:, 41:].sum(1), fd, rtol=0.05)


def test_joint_pair_solve_takes_five_times_the_adhesion_step_and_keeps_the_gap():
    # The partner's side of the adhesion Jacobian implicit (lj_joint): at 5 / rate the
    # Dex150 pair settles at the line equilibrium (measured 1.061 sig, 845 steps); with
    # the partner lagged the same run touched at 0.38 tau, and at 1 / rate (the old
    # bound) it needs 3072 steps (gap 1.039 sig). N = 32, 8 R0 box, 1 mm/s, lambda 2.8.
    N = 32
    sig = 0.48 / 2 ** (1 / 6) / 3.0
    _, b = outline.ellipse_axes(0.65)
    X1 = outline.ellipse(N, reduced=0.65, angle_deg=90, center=(2.0, 0.0))
    X2 = outline.ellipse(N, reduced=0.65, angle_deg=90, center=(2.0 + 2 * b + 1.5 * sig, 0.0))
    m = Model(viscosity_ratio=5 / 1.8, vmax=40.5, eps=270.0, sig=sig, period=8.0)
    sim = Simulation(m, [X1, X2], StepParams(dt=1e-4, tol=2e-3, lj_step_factor_implicit=5.0))
    sim.advance(0.5)  # raises SimulationError if the pair touches or the step collapses
    d = np.sqrt(((sim.state.X[0][:, None] - sim.state.X[1][None]) ** 2).sum(-1)).min()
    h0 = forces.lj_line_equilibrium(sig)
    assert abs(d - h0) < 0.05 * h0
    assert sim.steps < 1200  # 5 / rate; 1 / rate took 3072
    assert max(sim.drift()) < 1e-3  # measured 5.3e-4


def test_sbdf2_is_second_order_and_more_accurate_than_backward_euler():
    # relaxation at rest (N = 32, 0.2 tau) against an SBDF2 run at a 16x smaller step
    X = outline.ellipse(32, reduced=0.65, angle_deg=0)
    m = Model(**FREE)

    def run(scheme, dt):
        sim = Simulation(m, [X], StepParams(scheme=scheme, dt=dt, adaptive=False))
        sim.advance(0.2)
        return sim.state.X[0]

    ref = run("sbdf2", 3.125e-4)
    e = {dt: np.abs(run("sbdf2", dt) - ref).max() for dt in (5e-3, 2.5e-3)}
    assert e[5e-3] / e[2.5e-3] > 3.0  # measured 3.8 (first order: 2)
    assert e[5e-3] < np.abs(run("semi-implicit", 5e-3) - ref).max() / 5  # 6e-5 vs 8e-4


def test_area_correction_restores_the_area_of_every_step():
    # one vesicle entering the channel at Ca = 11.25: the adaptive step drifts ~1e-4 in
    # 0.2 tau; the correction keeps the area to round-off and barely moves the perimeter
    X = outline.ellipse(32, reduced=0.65, angle_deg=90, center=(5.0, 0.0))
    m = Model(viscosity_ratio=5.0, vmax=11.25)
    drift = {}
    for on in (False, True):
        sim = Simulation(m, [X], StepParams(dt=1e-3, tol=1e-3, correct_area=on))
        sim.advance(0.2)
        drift[on] = sim.drift()
    assert drift[False][0] > 1e-4  # measured 1.7e-4
    assert drift[True][0] < 1e-10  # measured 1e-12
    assert drift[True][1] < 1.5 * drift[False][1]  # perimeter: 2.1e-5 vs 1.9e-5


def test_adaptive_sbdf2_step_grows_as_relaxation_slows_within_the_drift_bound():
    # the default step of run_case: SBDF2, tol 1e-5 R0 per step, N = 64, no area
    # correction; 2 tau of relaxation at lambda = 1 against a fixed-step SBDF2 run
    X = outline.ellipse(64, reduced=0.65, angle_deg=0)
    m = Model(**FREE)
    sim = Simulation(m, [X], StepParams(scheme="sbdf2", dt=1e-4, tol=1e-5))
    sim.advance(2.0)
    ref = Simulation(m, [X], StepParams(scheme="sbdf2", dt=2e-3, adaptive=False))
    ref.advance(2.0)
    # measured 6.5e-6, most of it the fixed run's own error (7.1e-6 against a converged
    # run; the adaptive one: 5.9e-7); 3e-5 before the filtered implicit bending and the
    # step cap (SBDF2_RELAX_STEPS)
    assert np.abs(sim.state.X[0] - ref.state.X[0]).max() < 2e-5
    assert sim.steps < 220 and sim.rejected < 10  # measured 180 and 5; explicit: 3956
    assert sim.dt > 100 * 1e-4  # the step grew from 1e-4 tau (measured 0.025)
    da, dl = sim.drift()
    assert da <= 1e-5 and dl <= 1e-5  # measured 4.0e-7, 8.4e-10


def test_sbdf2_stays_second_order_with_the_velocity_filter():
    # N = 64: the filter cuts modes whose bending rate dt r >> 1 at these steps; with the
    # implicit bending on base + h u (not base + h F u) successive differences fell by
    # 2.7 and 2.3 (order ~1.3), now by 3.9 and 4.2
    X = outline.ellipse(64, reduced=0.65, angle_deg=0)
    m = Model(**FREE)
    start = Simulation(m, [X], StepParams(scheme="sbdf2", dt=1e-3, adaptive=False))
    start.advance(0.1)  # past the start-up transient
    X1 = start.state.X[0]
    out = {}
    for dt in (0.02, 0.01, 0.005):
        sim = Simulation(m, [X1], StepParams(scheme="sbdf2", dt=dt, adaptive=False))
        sim.advance(0.5)
        out[dt] = sim.state.X[0]
    d1 = np.abs(out[0.02] - out[0.01]).max()
    d2 = np.abs(out[0.01] - out[0.005]).max()
    assert d1 / d2 > 3.4 and d1 < 3e-5  # measured 3.9, 1.4e-5


def test_velocity_filter_keeps_the_area_rate():
    rng = np.random.default_rng(5)
    X = outline.ellipse(48, reduced=0.65, angle_deg=30)
    g = outline.geometry(X)
    u = np.stack([np.sin(3 * np.arange(48) * 2 * np.pi / 48), np.zeros(48)], 1)
    u += 0.3 * rng.standard_normal((48, 2))  # grid-scale content for the filter to remove
    uf = solver._filter_velocity(u, g)

    def rate(v):
        return float(np.sum((v[:, 0] * g.nx + v[:, 1] * g.ny) * g.weights))

    assert abs(rate(solver._spectral_filter(u, solver.VELOCITY_FILTER_ORDER)) - rate(u)) > 1e-3
    assert rate(uf) == pytest.approx(rate(u), abs=1e-12)


def test_flow_kind_must_match_the_walls():
    X = [outline.ellipse(32, reduced=0.6)]
    with pytest.raises(ValueError, match="needs walls"):
        Simulation(Model(vmax=1.0, half_width=None, period=None), X)
    with pytest.raises(ValueError, match="unbounded"):
        Simulation(Model(flow="parabolic", curvature=1.0), X)
    with pytest.raises(ValueError, match="flow must be one of"):
        Simulation(Model(flow="couette", **{k: v for k, v in FREE.items() if k != "flow"}), X)


def test_parabolic_flow_is_the_channel_profile_without_walls():
    # u = -c y^2: the free-space vesicle sees the curvature of the channel's profile,
    # vmax (1 - y^2 / H^2) = vmax - (vmax / H^2) y^2, minus its centreline velocity
    sim = Simulation(Model(flow="parabolic", curvature=3.0, half_width=None, period=None),
                     [outline.ellipse(32, reduced=0.6)])
    y = np.linspace(-1, 1, 5)
    u, v = sim.background(np.zeros_like(y), y)
    np.testing.assert_allclose(u, -3.0 * y**2)
    assert not v.any()
    assert sim.diagnostics()["max_u_vmax"] > 0  # the curvature is the velocity scale
