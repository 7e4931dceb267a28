"""BS pairs at 10 and 20 mm/s run on until their gap is stationary.

Each run continues the final pair of a sweep case (``--from DIR``, the ``--out`` of
``rbcvision simulate --paper``: relaxed copies placed at their stable gap, then run
until the 1 % test) with the sweep's step (N from the sweep, tol 2e-3, steps up to
0.05 tau), records the gap every tau, and stops once the gap's mean rate over the
last fifth of the run is below ``--rate`` um/s (the issue's 1e-3) after at least
``--min-tau``, and the gap's peak-to-peak over that fifth is below what that rate
would move it in that time (a gap swinging back to where the fifth began has a mean
rate near zero: the 10 mm/s pair passed the mean-rate test alone at 378 tau while
swinging by 0.35 um within the fifth), or at ``--cap`` tau. Prints the gap history
every 10 tau and writes ``bs_high_flow.csv`` (t_s, tau, gap_um per velocity) into ``--out``.

    nice -n 10 python benchmarks/sim_bs_high_flow.py --from SWEEP --out DIR
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd

from rbcvision.sim.critical import sweep_pair
from rbcvision.sim.paper import paper_case
from rbcvision.sim.run import build_case, pair_gaps
from rbcvision.sim.solver import Simulation


def last_fifth_rate(t_s, gap_um) -> float:
    t, g = np.asarray(t_s), np.asarray(gap_um)
    T = t[-1] - t[0]
    a, b = np.interp([t[0] + 0.8 * T, t[-1]], t, g)
    return float((b - a) / (0.2 * T))


def last_fifth_ptp(t_s, gap_um) -> float:
    """Peak-to-peak of the gap (um) over the last fifth of the run."""
    t, g = np.asarray(t_s), np.asarray(gap_um)
    return float(np.ptp(g[t >= t[0] + 0.8 * (t[-1] - t[0])]))


def run(sweep: Path, v: float, *, cap: float, min_tau: float, rate_um_s: float):
    start = sweep_pair(sweep, "BS", v)
    case = build_case(paper_case("BS", v, start=start, points=len(start[0])))
    r0, tau = case.scales.r0_um, case.scales.tau_s
    sim = Simulation(case.model, case.outlines, case.step_params())
    rows, c0 = [], time.process_time()
    t = 0.0
    while True:
        gap = pair_gaps(sim.state.X, case.model.period)[0] * r0
        rows.append({"vmax_mm_s": v, "tau": t, "t_s": t * tau, "gap_um": gap})
        if int(round(t)) % 10 == 0:
            print(f"  {v:g} mm/s, {t:5.0f} tau: gap {gap:.4f} um, steps {sim.steps}, "
                  f"CPU {time.process_time() - c0:.0f} s", flush=True)
        if t >= min_tau:
            ts, gs = [r["t_s"] for r in rows], [r["gap_um"] for r in rows]
            rate, ptp = last_fifth_rate(ts, gs), last_fifth_ptp(ts, gs)
            still = ptp <= rate_um_s * 0.2 * (ts[-1] - ts[0])
            if (abs(rate) <= rate_um_s and still) or t >= cap:
                break
        t += 1.0
        sim.advance(t)
    da, dl = sim.drift()
    print(f"{v:g} mm/s: {t:.0f} tau ({t * tau:.2f} s), gap {gap:.4f} um, rate over the last "
          f"fifth {rate:.2e} um/s, peak-to-peak there {ptp:.3f} um, {sim.steps} steps, "
          f"CPU {time.process_time() - c0:.0f} s, "
          f"area drift {da:.1e}, perimeter drift {dl:.1e}", flush=True)
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="sweep", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--velocities", type=float, nargs="*", default=[20.0, 10.0])
    ap.add_argument("--cap", type=float, default=400.0, help="tau")
    ap.add_argument("--min-tau", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=1e-3, help="um/s over the last fifth")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for v in args.velocities:
        rows += run(args.sweep, v, cap=args.cap, min_tau=args.min_tau, rate_um_s=args.rate)
        pd.DataFrame(rows).to_csv(args.out / "bs_high_flow.csv", index=False)


if __name__ == "__main__":
    main()
