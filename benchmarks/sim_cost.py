"""Cost per step against points per vesicle (32-256) and vesicles (1-20).

Semi-implicit steps in the 12 um channel (periodic box long enough for the
vesicles, lambda = 5, 1 mm/s), fixed dt; medians of 5 timed steps after 2 warm-ups,
with the ratio to the first row of each table (same process, so the ratios are
meaningful on a shared machine).

    /work/venv/bin/python benchmarks/sim_cost.py
"""

from __future__ import annotations

import time

import numpy as np

from rbcvision.sim import outline
from rbcvision.sim.solver import Model, Simulation, StepParams


def per_step(n_points, n_ves, *, eps=0.0):
    spacing = 3.6
    period = max(20.0, spacing * n_ves + 4.0)
    X = [outline.ellipse(n_points, reduced=0.65, angle_deg=90, center=(i * spacing, 0.0))
         for i in range(n_ves)]
    sim = Simulation(Model(viscosity_ratio=5.0, vmax=22.5, period=period, eps=eps), X,
                     StepParams(dt=1e-4, adaptive=False))
    times = []
    for k in range(7):
        t0 = time.perf_counter()
        sim.advance(sim.state.t + 1e-4)
        if k >= 2:
            times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main():
    print("points per vesicle (2 vesicles):")
    base = None
    for n in (32, 64, 128, 256):
        t = per_step(n, 2)
        base = base or t
        print(f"  N = {n:4d}: {t * 1e3:8.2f} ms/step  ({t / base:5.1f}x)")
    print("vesicles (N = 32):")
    base = None
    for nv in (1, 2, 5, 10, 20):
        t = per_step(32, nv)
        base = base or t
        print(f"  {nv:3d} vesicles: {t * 1e3:8.2f} ms/step  ({t / base:5.1f}x)")


if __name__ == "__main__":
    main()
