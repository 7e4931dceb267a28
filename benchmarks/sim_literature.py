"""Literature checks of the vesicle simulator (the long versions of tests/test_sim_literature.py).

1. Tank-treading in unbounded simple shear (free space, ``Model(flow="shear")``),
   reduced area 0.65, lambda = 1: steady inclination of the long axis (second
   moment of the enclosed area), converged in N and in the step tolerance, at
   Ca = eta gamma R0^3 / kappa = 1, 10, 100; its trend with the reduced area and
   with the viscosity contrast (tank-treading -> tumbling).
2. One vesicle in the 12 um channel (confinement 2 R0 / W = 0.5, reduced area
   0.65), lambda = 1 and 5, started off the axis: steady lateral position,
   up-down asymmetry, velocity against the centreline velocity, over Ca.
3. Two vesicles without adhesion (BS, 1 mm/s, lambda = 5): the steady gap from
   two starting distances, in the paper's 60 um box and in a 120 um box.

Prints tables; docs/simulator_benchmarks.md records them with the citations.

    python benchmarks/sim_literature.py [--quick] [--part shear|trends|channel|pair]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from rbcvision.sim import outline
from rbcvision.sim.run import centroid_velocity, pair_gaps
from rbcvision.sim.solver import Model, Simulation, SimulationError, StepParams

FREE = {"half_width": None, "period": None}


# ---------------------------------------------------------------------------- measures
def inclination_deg(X: np.ndarray) -> float:
    """Angle (deg, in (-90, 90]) of the long axis of the area enclosed by ``X`` from +x.

    Second moments of the enclosed area by the divergence theorem
    (``int x^2 dA = 1/3 oint x^3 n_x ds`` ...), spectrally accurate on a Fourier outline.
    """
    g = outline.geometry(X)
    x, y = (X - outline.centroid(X)).T
    w = g.weights
    ixx = np.sum(x**3 * g.nx * w) / 3
    iyy = np.sum(y**3 * g.ny * w) / 3
    ixy = np.sum(x**2 * y * g.nx * w) / 2
    return float(0.5 * np.degrees(np.arctan2(2 * ixy, ixx - iyy)))


def lateral_history(sim, t_end: float, samples: int) -> tuple[list[float], str | None]:
    """Advance ``sim`` to ``t_end`` in ``samples`` equal parts; the first vesicle's
    centroid ``y`` after each, and the message of an early stop (else None)."""
    ys = []
    try:
        for k in range(1, samples + 1):
            sim.advance(t_end * k / samples)
            ys.append(outline.centroid(sim.state.X[0])[1])
    except SimulationError as exc:
        return ys, str(exc)
    return ys, None


# ---------------------------------------------------------------------------- shear
def shear_run(*, n=32, ca=1.0, lam=1.0, reduced=0.65, t_end=8.0, tol=1e-3, samples=40):
    """Angle history of one vesicle in unbounded shear ``u = ca * y`` (solver units).

    Returns
    -------
    dict with ``angle`` (final, deg), ``unwrapped`` ((samples,) deg), ``tumbling``
    (the long axis turned by more than 90 deg), ``area_drift``, ``steps``, ``cpu_s``.
    """
    X0 = outline.ellipse(n, reduced=reduced, angle_deg=45.0)
    sim = Simulation(Model(viscosity_ratio=lam, flow="shear", shear_rate=ca, **FREE), [X0],
                     StepParams(dt=1e-3, tol=tol))
    c0 = time.process_time()
    ang = []
    for k in range(1, samples + 1):
        sim.advance(t_end * k / samples)
        ang.append(inclination_deg(sim.state.X[0]))
    unwrapped = np.degrees(np.unwrap(np.radians(ang) * 2) / 2)
    return {"angle": ang[-1], "unwrapped": unwrapped,
            "tumbling": bool(np.ptp(unwrapped) > 90.0),
            "change_last_quarter": float(np.ptp(unwrapped[-samples // 4:])),
            "area_drift": sim.drift()[0], "steps": sim.steps,
            "cpu_s": time.process_time() - c0}


def shear_convergence(quick: bool):
    print("== tank-treading in unbounded shear, reduced area 0.65, lambda = 1")
    print(f"{'N':>4} {'tol':>7} {'Ca':>5} {'t_end':>6} {'angle_deg':>9} {'last_q':>7} "
          f"{'area_drift':>10} {'steps':>6} {'cpu_s':>6}")
    grid = [(32, 1e-3, 1.0), (64, 1e-3, 1.0), (32, 1e-4, 1.0)]
    if not quick:
        # Ca = 10 needs ~70 000 adaptive steps (the explicit advection of the
        # tank-treading membrane changes the area by dt^2 omega^2 A per step, so the
        # accepted dt falls like tol / Ca^2); Ca = 100 would need ~100x more: skipped
        grid += [(128, 1e-3, 1.0), (64, 1e-4, 1.0), (32, 1e-3, 10.0)]
    for n, tol, ca in grid:
        t_end = 8.0 if ca <= 1 else 8.0 / math.sqrt(ca) + 2.0
        r = shear_run(n=n, ca=ca, tol=tol, t_end=t_end)
        print(f"{n:4d} {tol:7.0e} {ca:5g} {t_end:6.1f} {r['angle']:9.3f} "
              f"{r['change_last_quarter']:7.3f} {r['area_drift']:10.1e} {r['steps']:6d} "
              f"{r['cpu_s']:6.1f}", flush=True)


def shear_trends(quick: bool):
    print("\n-- inclination against reduced area (N = 32, Ca = 1, lambda = 1)")
    for nu in (0.65, 0.8, 0.9, 0.95):
        r = shear_run(reduced=nu)
        print(f"  reduced area {nu:4.2f}: {r['angle']:7.3f} deg", flush=True)
    print("\n-- viscosity contrast (N = 32, Ca = 1): tank-treading or tumbling")
    lams = (1.0, 3.0, 5.0, 8.0) if quick else (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)
    for lam in lams:
        r = shear_run(lam=lam, t_end=20.0, samples=80)
        mode = "tumbling" if r["tumbling"] else "tank-treading"
        print(f"  lambda {lam:4g}: {mode:13s} final angle {r['angle']:7.2f} deg, turned "
              f"{np.ptp(r['unwrapped']):6.1f} deg over 20 tau ({r['cpu_s']:.0f} s CPU)",
              flush=True)


# ---------------------------------------------------------------------------- channel
def channel_run(*, ca, lam=1.0, n=48, y0=0.3, t_end=None, reduced=0.65, tol=1e-3):
    """One vesicle in the channel (H = 2 R0), started off-axis with its long axis along x.

    Returns the final lateral position, the up/down half-extents about the centroid,
    the front-rear curvature signs on the axis, ``v / vmax`` and the lateral drift
    over the last fifth of the run.
    """
    t_end = t_end or max(10.0, 150.0 / ca)
    X0 = outline.ellipse(n, reduced=reduced, angle_deg=0.0, center=(5.0, y0))
    sim = Simulation(Model(viscosity_ratio=lam, vmax=ca), [X0], StepParams(dt=1e-3, tol=tol))
    c0 = time.process_time()
    ys, stopped = lateral_history(sim, t_end, 25)
    X, U = sim.state.X[0], sim.state.u[0]
    c = outline.centroid(X)
    up, down = X[:, 1].max() - c[1], c[1] - X[:, 1].min()
    y_change = float(np.ptp(ys[-5:])) if len(ys) >= 5 else math.nan
    shape = classify(X, float(c[1]))
    if not y_change < 0.02:
        shape = "unsteady (lateral motion over the last fifth)"
    return {"yc": float(c[1]), "asym": float((up - down) / (up + down)),
            "v_ratio": float(centroid_velocity(outline.geometry(X), U)[0]) / ca,
            "y_change": y_change,
            "area_drift": sim.drift()[0], "steps": sim.steps, "t_end": sim.state.t,
            "stopped": stopped, "cpu_s": time.process_time() - c0,
            "shape": shape}


def classify(X: np.ndarray, yc: float) -> str:
    if abs(yc) > 0.05:
        return "slipper (off-centre)"
    g = outline.geometry(X)
    on_axis = np.abs(X[:, 1] - yc) < 0.3
    idx = np.flatnonzero(on_axis)
    rear, front = idx[np.argmin(X[idx, 0])], idx[np.argmax(X[idx, 0])]
    if g.curvature[rear] < 0 < g.curvature[front]:
        return "parachute (centred)"
    return "centred, convex rear (bullet)"


def channel_part(quick: bool):
    print("\n== one vesicle in the channel: confinement 0.5, reduced area 0.65, start y = 0.3 R0")
    print(f"{'lam':>4} {'Ca':>6} {'mm/s':>6} {'t_end':>6} {'y_c/R0':>8} {'asym':>7} "
          f"{'dy_last':>8} {'v/vmax':>7} {'area':>8} {'cpu_s':>6}  shape")
    cas = (2.0, 10.0, 50.0) if quick else (1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0)
    for lam in (1.0, 5.0):
        for ca in cas:
            r = channel_run(ca=ca, lam=lam)
            note = f"  STOPPED at t = {r['t_end']:.3g}: {r['stopped']}" if r["stopped"] else ""
            print(f"{lam:4g} {ca:6g} {ca / 22.5:6.2f} {r['t_end']:6.1f} {r['yc']:+8.4f} "
                  f"{r['asym']:+7.3f} {r['y_change']:8.1e} {r['v_ratio']:7.4f} "
                  f"{r['area_drift']:8.1e} {r['cpu_s']:6.1f}  {r['shape']}{note}", flush=True)


# ---------------------------------------------------------------------------- pair
def pair_run(*, gap, n=48, ca=22.5, lam=5.0, period=20.0, t_end=30.0, tol=1e-3):
    """Gap history of two BS vesicles (no adhesion) starting ``gap`` apart on the axis."""
    _, b = outline.ellipse_axes(0.65)
    X = [outline.ellipse(n, reduced=0.65, angle_deg=90, center=(5.0, 0.0)),
         outline.ellipse(n, reduced=0.65, angle_deg=90, center=(5.0 + 2 * b + gap, 0.0))]
    sim = Simulation(Model(viscosity_ratio=lam, vmax=ca, period=period), X,
                     StepParams(dt=1e-3, tol=tol))
    c0 = time.process_time()
    gaps = []
    for k in range(1, 31):
        sim.advance(t_end * k / 30)
        gaps.append(pair_gaps(sim.state.X, period)[0])
    return {"gaps": np.array(gaps), "area_drift": sim.drift()[0], "steps": sim.steps,
            "cpu_s": time.process_time() - c0}


def pair_part(quick: bool):
    print("\n== two BS vesicles, 1 mm/s (Ca = 22.5), lambda = 5: steady gap from two starts")
    boxes = (20.0,) if quick else (20.0, 40.0)
    t_end = 15.0 if quick else 40.0
    for period in boxes:
        for gap in (0.3, 4.0):
            r = pair_run(gap=gap, period=period, t_end=t_end)
            g = r["gaps"]
            print(f"  box {period * 3:5.0f} um, start gap {gap * 3:4.1f} um: gap at "
                  f"t/3, 2t/3, t = {g[9] * 3:.2f}, {g[19] * 3:.2f}, {g[-1] * 3:.2f} um "
                  f"(last sixth changes {np.ptp(g[-5:]) * 3:.3f} um; area drift "
                  f"{r['area_drift']:.1e}; {r['cpu_s']:.0f} s CPU)", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--part", choices=("shear", "trends", "channel", "pair"), default=None)
    args = ap.parse_args()
    c0 = time.process_time()
    parts = (("shear", shear_convergence), ("trends", shear_trends), ("channel", channel_part),
             ("pair", pair_part))
    for name, fn in parts:
        if args.part in (None, name):
            fn(args.quick)
    print(f"total CPU {time.process_time() - c0:.0f} s")


if __name__ == "__main__":
    main()
