"""Error against CPU time for the explicit (paper) and semi-implicit schemes.

Two problems: relaxation at rest (free space, reduced area 0.65, lambda = 1 and 5)
and a low-flow channel run (one vesicle, 0.5 mm/s, lambda = 5). The error is the
largest node distance to a converged run (semi-implicit, adaptive, tol 1e-7) at
the same time, plus the area drift. The speed-up at equal error interpolates the
explicit CPU time at the semi-implicit error (log-log). Also checks the issue's
relaxation bound: area and perimeter within 1e-5 over 2 tau.

    /work/venv/bin/python benchmarks/sim_schemes.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rbcvision.sim import outline
from rbcvision.sim.solver import Model, Simulation, StepParams

FREE = {"flow": "none", "half_width": None, "period": None}


def run(model, X0, t, params):
    sim = Simulation(model, [X0], params)
    c0 = time.process_time()
    sim.advance(t)
    return sim, time.process_time() - c0


def error(sim, ref):
    return float(np.abs(sim.state.X[0] - ref.state.X[0]).max())


def sweep(name, model, X0, t, dts_exp, dts_imp):
    ref, _ = run(model, X0, t, StepParams(dt=1e-4, tol=1e-7))
    print(f"\n== {name}: t = {t} tau, N = {X0.shape[0]}")
    print(f"{'scheme':>14} {'dt':>9} {'steps':>6} {'cpu_s':>8} {'error':>9} {'area_drift':>10}")
    rows = {"explicit": [], "semi-implicit": []}
    for scheme, dts in (("explicit", dts_exp), ("semi-implicit", dts_imp)):
        for dt in dts:
            sim, cpu = run(model, X0, t, StepParams(scheme=scheme, dt=dt, adaptive=False))
            e = error(sim, ref)
            rows[scheme].append((cpu, e))
            print(f"{scheme:>14} {dt:9.2e} {sim.steps:6d} {cpu:8.3f} {e:9.2e} "
                  f"{sim.drift()[0]:10.2e}")
    # speed-up at equal error: explicit CPU interpolated at each semi-implicit error
    ex = np.array(sorted(rows["explicit"], key=lambda r: r[1]))
    for cpu, e in rows["semi-implicit"]:
        if ex[:, 1].min() <= e <= ex[:, 1].max():
            cpu_ex = np.exp(np.interp(np.log(e), np.log(ex[:, 1]), np.log(ex[:, 0])))
            print(f"  at error {e:.2e}: explicit {cpu_ex:.3f} s vs semi-implicit {cpu:.3f} s "
                  f"-> speed-up {cpu_ex / cpu:.1f}x")
        elif e < ex[:, 1].min():
            print(f"  at error {e:.2e}: below every explicit run (best explicit "
                  f"{ex[0, 1]:.2e} for {ex[0, 0]:.3f} s)")
        else:
            print(f"  at error {e:.2e}: above every stable explicit run: speed-up > "
                  f"{ex[:, 0].min() / cpu:.1f}x")


def relaxation_bound(lam, n=32):
    X0 = outline.ellipse(n, reduced=0.65, angle_deg=0)
    sim, cpu = run(Model(viscosity_ratio=lam, **FREE), X0, 2.0, StepParams(dt=1e-3, tol=3e-6))
    da, dl = sim.drift()
    print(f"relaxation over 2 tau, lambda = {lam}, N = {n}: area drift {da:.2e}, perimeter "
          f"drift {dl:.2e} ({sim.steps} steps, {cpu:.1f} s CPU) -> "
          f"{'OK' if max(da, dl) <= 1e-5 else 'ABOVE 1e-5'}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    n = 32
    X0 = outline.ellipse(n, reduced=0.65, angle_deg=0)
    t = 0.1 if args.quick else 0.3
    # explicit limit ~0.3 ds^3 ~ 1.5e-3 at N = 32 (ds ~ 0.24)
    sweep("relaxation, lambda = 1", Model(**FREE), X0, t,
          [1e-3, 5e-4, 2.5e-4, 1.25e-4], [2e-2, 1e-2, 5e-3, 2.5e-3])
    Xc = outline.ellipse(n, reduced=0.65, angle_deg=90, center=(5.0, 0.0))
    sweep("channel, 0.5 mm/s (Ca = 11.25), lambda = 5", Model(viscosity_ratio=5.0, vmax=11.25),
          Xc, t / 2, [2e-3, 1e-3, 5e-4, 2.5e-4], [1e-2, 5e-3, 2.5e-3, 1.25e-3])
    for lam in (1.0, 5.0):
        relaxation_bound(lam)


if __name__ == "__main__":
    main()
