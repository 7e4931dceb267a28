"""Cost per step against points per vesicle (32-256) and vesicles (1-20).

Semi-implicit steps in the 12 um channel (periodic box long enough for the
vesicles, lambda = 5, 1 mm/s), fixed dt; medians of 5 timed steps after 2
warm-ups (wall and CPU time), with the ratio to the first row of each table and
the exponent of a log-log fit (same process, so ratios are meaningful on a
shared machine). Then a profile of one configuration per table says what
dominates (cumulative CPU of the solver's building blocks).

    python benchmarks/sim_cost.py [--quick]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import numpy as np

from rbcvision.sim import outline
from rbcvision.sim.solver import Model, Simulation, StepParams

# building blocks of a step, as (label, function name in the profile)
BLOCKS = [
    ("self operators (dense S, D per vesicle)", "self_matrices"),
    ("bending/tension operators", "operators"),
    ("dense solve (numpy.linalg.solve)", "solve"),
    ("vesicle-vesicle + vesicle-wall layers (sl_apply)", "sl_apply"),
    ("double layers (dl_apply)", "dl_apply"),
    ("close-pair double-layer matrices (dl_matrix)", "dl_matrix"),
    ("wall velocity on vesicles (Walls.velocity)", "velocity"),
    ("wall density solve (Walls.density)", "density"),
    ("geometry (FFT derivatives)", "geometry"),
    ("pair distances (_min_distance: near test, checks)", "_min_distance"),
    ("step-size limit from the gaps (_gap_limit)", "_gap_limit"),
]


def make(n_points, n_ves):
    spacing = 3.6  # centres 3.6 R0 apart: gaps ~2.5 R0, far pairs (no upsampling)
    period = max(20.0, spacing * n_ves + 4.0)
    X = [outline.ellipse(n_points, reduced=0.65, angle_deg=90, center=(i * spacing, 0.0))
         for i in range(n_ves)]
    return Simulation(Model(viscosity_ratio=5.0, vmax=22.5, period=period), X,
                      StepParams(dt=1e-4, adaptive=False))


def per_step(n_points, n_ves, repeats=5):
    """Median wall and CPU seconds of one step."""
    sim = make(n_points, n_ves)
    wall, cpu = [], []
    for k in range(repeats + 2):
        t0, c0 = time.perf_counter(), time.process_time()
        sim.advance(sim.state.t + 1e-4)
        if k >= 2:
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu))


def table(title, values, fn, label):
    print(title)
    rows = []
    for v in values:
        w, c = fn(v)
        rows.append((v, w, c))
        print(f"  {label(v)}: {w * 1e3:8.2f} ms/step wall, {c * 1e3:8.2f} ms CPU  "
              f"({c / rows[0][2]:5.1f}x)", flush=True)
    x = np.log([r[0] for r in rows])
    slope = np.polyfit(x, np.log([r[2] for r in rows]), 1)[0]
    tail = np.polyfit(x[-3:], np.log([r[2] for r in rows[-3:]]), 1)[0]
    print(f"  fitted exponent (CPU ~ x^p): p = {slope:.2f} overall, {tail:.2f} over the last "
          f"three rows")


def profile(n_points, n_ves, steps=5):
    sim = make(n_points, n_ves)
    sim.advance(sim.state.t + 1e-4)  # warm-up (numba caches, LU of the walls)
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(steps):
        sim.advance(sim.state.t + 1e-4)
    prof.disable()
    stats = pstats.Stats(prof).stats
    total = max(v[3] for v in stats.values())
    print(f"profile, N = {n_points}, {n_ves} vesicles ({total / steps * 1e3:.1f} ms/step "
          f"under the profiler):")
    for label, name in BLOCKS:
        cum = sum(v[3] for k, v in stats.items() if k[2] == name)
        if cum:
            print(f"  {label:52s} {100 * cum / total:5.1f} %")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer sizes")
    q = ap.parse_args().quick
    ns = (32, 64, 128) if q else (32, 64, 128, 256)
    nvs = (1, 2, 5) if q else (1, 2, 5, 10, 20)
    table("points per vesicle (2 vesicles):", ns, lambda n: per_step(n, 2),
          lambda n: f"N = {n:4d}")
    table("vesicles (N = 32):", nvs, lambda nv: per_step(32, nv),
          lambda nv: f"{nv:3d} vesicles")
    profile(ns[-1], 2)
    profile(32, nvs[-1])


if __name__ == "__main__":
    main()
