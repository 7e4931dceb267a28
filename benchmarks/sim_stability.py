"""Grid-scale instability of long, high-Ca runs: reproductions with and without the fix.

Part ``single``: one vesicle in the channel (reduced area 0.65, started 0.3 R0 off
the axis along the flow), the cases that used to stop with "time step fell below
1e-9" (docs/simulator_benchmarks.md section 5), each with ``filter_velocity`` off
(before) and on (now). Printed per run: time reached (tau), the amplitude of the
outline's top Fourier modes (|m| >= N/2 - 2) at 1/3, 2/3 and the end (or the stop),
max |sigma|, smallest element length over the mean, area drift, centroid
velocity over vmax, CPU. The top modes grow exponentially without the filter while
tension, node spacing and wall distance stay normal until the last ~0.5 tau.

Part ``paper``: the sweep's high-flow cases that stopped, continued from the final
pairs of an earlier sweep (``--from DIR`` = the ``--out`` of ``rbcvision simulate
--paper``), exactly as the sweep chains them (the 20 mm/s adhesive cases start
from 3.5 mm/s because their 10 mm/s case stopped). Prints tau reached, steps, CPU.

    python benchmarks/sim_stability.py [--part single|paper] [--from DIR]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from rbcvision.sim import outline
from rbcvision.sim.run import centroid_velocity
from rbcvision.sim.solver import Model, Simulation, SimulationError, StepParams

SINGLE = ((50.0, 5.0, 48), (50.0, 1.0, 48), (100.0, 1.0, 48), (100.0, 5.0, 64))
PAPER = (("BS", 20.0, "BS_10mm_s"), ("BS+Dex70", 10.0, "BS_Dex70_3.5mm_s"),
         ("BS+Dex70", 20.0, "BS_Dex70_3.5mm_s"), ("BS+Dex150", 10.0, "BS_Dex150_3.5mm_s"),
         ("BS+Dex150", 20.0, "BS_Dex150_3.5mm_s"))


def top_modes(X: np.ndarray) -> float:
    n = X.shape[0]
    c = np.fft.fft(X[:, 0] + 1j * X[:, 1]) / n
    m = np.abs(np.fft.fftfreq(n, 1.0 / n))
    return float(np.abs(c[m >= n // 2 - 2]).max())


def single_run(ca: float, lam: float, n: int, *, filt: bool, t_end: float = 9.0) -> dict:
    X0 = outline.ellipse(n, reduced=0.65, angle_deg=0.0, center=(5.0, 0.3))
    sim = Simulation(Model(viscosity_ratio=lam, vmax=ca), [X0],
                     StepParams(dt=1e-3, tol=1e-3, filter_velocity=filt))
    c0 = time.process_time()
    tops, stopped = [], None
    try:
        for k in (1, 2, 3):
            sim.advance(t_end * k / 3)
            tops.append(top_modes(sim.state.X[0]))
    except SimulationError as exc:
        stopped = exc
        tops.append(top_modes(sim.state.X[0]))
    X, U = sim.state.X[0], sim.state.u[0]
    seg = np.hypot(*np.diff(np.vstack([X, X[:1]]), axis=0).T)
    return {"t": sim.state.t, "tops": tops, "sigma": float(np.abs(sim.state.sigma[0]).max()),
            "seg": float(seg.min() / seg.mean()), "area": sim.drift()[0],
            "v": float(centroid_velocity(outline.geometry(X), U)[0] / ca),
            "cpu": time.process_time() - c0, "steps": sim.steps, "stopped": stopped}


def single_part() -> None:
    print("== one vesicle, reduced area 0.65, H = 2 R0, 9 tau: filter_velocity off / on")
    for ca, lam, n in SINGLE:
        for filt in (False, True):
            r = single_run(ca, lam, n, filt=filt)
            tops = ", ".join(f"{t:.1e}" for t in r["tops"])
            end = (f"STOP at {r['t']:.2f} tau ({r['stopped'].state.get('max_u_vmax', 0):.3g}"
                   f" vmax)" if r["stopped"] else f"ran {r['t']:.1f} tau")
            v = "" if r["stopped"] else f", v/vmax {r['v']:.4f}"
            print(f"  Ca {ca:5.0f} lam {lam:g} N {n:3d} filter {'on ' if filt else 'off'}: "
                  f"{end}; top modes {tops}; |sigma| {r['sigma']:.3g}; min element "
                  f"{r['seg']:.3f}; area drift {r['area']:.1e}{v}; {r['steps']} steps, "
                  f"{r['cpu']:.1f} s CPU", flush=True)


def paper_part(src: Path) -> None:
    import pandas as pd

    from rbcvision.sim.paper import paper_case
    from rbcvision.sim.run import run_case

    print(f"== paper sweep, high flow, continued from the final pairs in {src}")
    for solution, v, prev in PAPER:
        df = pd.read_parquet(src / prev / "outlines.parquet")
        last = df[df["t_s"] == df["t_s"].max()].sort_values(["vesicle", "node"])
        start = [g[["x_um", "y_um"]].to_numpy() for _, g in last.groupby("vesicle")]
        cfg = paper_case(solution, v, start=start)
        c0 = time.process_time()
        s = run_case(cfg).summary
        tau = s["tau_s"]
        print(f"  {solution:9s} {v:4g} mm/s from {prev}: {s['t_end_s'] / tau:.2f} tau of "
              f"{cfg.run.t_end_s / tau:.2f}, {s['steps']} steps, "
              f"{time.process_time() - c0:.0f} s CPU, gap {s['gaps_um'][0]:.2f} um, area "
              f"drift {s['area_drift']:.1e}, steady {s['steady']}, stopped: "
              f"{s['stopped'] or '-'}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--part", choices=("single", "paper"), default=None)
    ap.add_argument("--from", dest="src", type=Path, default=None,
                    help="output directory of an earlier `rbcvision simulate --paper`")
    args = ap.parse_args()
    if args.part in (None, "single"):
        single_part()
    if args.part in (None, "paper"):
        if args.src is None:
            print("== paper part skipped: give --from DIR (a previous --paper output)")
        else:
            paper_part(args.src)


if __name__ == "__main__":
    main()
