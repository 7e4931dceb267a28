"""Stress tests of numerical stability (the long versions of tests/test_sim_solver.py).

Each case reports: completed or the stop message, steps, rejected steps, the
smallest dt, area/perimeter drift, NaN/crossing checks. Cases: a long run
(>= 1e4 steps), near contact (Dex150 pair pushed to the Lennard-Jones distance),
the highest flow (20 mm/s), viscosity contrast 1/5/10, reduced area 0.5-0.95,
N = 32-256.

    /work/venv/bin/python benchmarks/sim_stress.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rbcvision.sim import outline
from rbcvision.sim.solver import Model, Simulation, SimulationError, StepParams


def pair(n, reduced=0.65, gap=0.3):
    _, b = outline.ellipse_axes(reduced)
    return [outline.ellipse(n, reduced=reduced, angle_deg=90, center=(5.0, 0.0)),
            outline.ellipse(n, reduced=reduced, angle_deg=90, center=(5.0 + 2 * b + gap, 0.0))]


def case(name, model, X, t, params=None):
    params = params or StepParams(dt=1e-3)
    sim = Simulation(model, X, params)
    c0 = time.perf_counter()
    dts = []
    msg = "ok"
    try:
        while sim.state.t < t - 1e-12:
            sim.advance(min(t, sim.state.t + t / 50))
            dts.append(sim.dt)
    except SimulationError as exc:
        msg = f"stopped: {exc}"
    da, dl = sim.drift()
    finite = all(np.all(np.isfinite(x)) for x in sim.state.X)
    crossing = sim._check(sim.state.X)
    print(f"{name:42s} {msg[:60]:60s} steps {sim.steps:6d} rej {sim.rejected:5d} "
          f"min dt {min(dts) if dts else float('nan'):8.1e} area {da:8.1e} perim {dl:8.1e} "
          f"finite {finite} check {crossing or 'ok'} ({time.perf_counter() - c0:.0f} s)",
          flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    q = ap.parse_args().quick
    T = 0.2 if q else 1.0
    ca20 = 450.0  # 20 mm/s at eta_out = 1 mPa s, R0 = 3 um
    case("long run, 1 vesicle, 1e4 fixed steps", Model(viscosity_ratio=5.0, vmax=11.25),
         [outline.ellipse(32, reduced=0.65, center=(0, 0))], 10.0 if not q else 1.0,
         StepParams(dt=1e-3, adaptive=False))
    case("near contact, Dex150 pair, 0.5 mm/s", Model(viscosity_ratio=5 / 1.8, vmax=20.25,
                                                     eps=270.0), pair(48, gap=0.15), T)
    case("highest flow 20 mm/s, Dex150 pair", Model(viscosity_ratio=5 / 1.8, vmax=ca20 * 1.8,
                                                   eps=270.0), pair(48), T / 20)
    for lam in (1.0, 5.0, 10.0):
        case(f"contrast {lam:g}, pair, 1 mm/s", Model(viscosity_ratio=lam, vmax=22.5),
             pair(32), T)
    for nu in (0.5, 0.65, 0.8, 0.95):
        X = [outline.ellipse(32, reduced=nu, angle_deg=0 if nu < 0.6 else 90, center=(5.0, 0))]
        case(f"reduced area {nu}, 1 vesicle, 1 mm/s", Model(viscosity_ratio=5.0, vmax=22.5), X, T)
    for n in (32, 64, 128, 256):
        case(f"N = {n}, Dex70 pair, 1 mm/s", Model(viscosity_ratio=5 / 1.67, vmax=22.5 * 1.67,
                                                  eps=108.0), pair(n), T / 4)


if __name__ == "__main__":
    main()
