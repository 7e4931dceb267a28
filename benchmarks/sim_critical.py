"""Break-up velocity of the adhering pairs: bisection scan, resolution, epsilon and sigma.

Every trial is the paper sweep's pair (:func:`rbcvision.sim.paper.paper_case`, tol 2e-3,
steady or separating from 2 tau on, cap ``--cap`` tau) at one centreline velocity,
started from the adhered pair of an earlier sweep (``--from DIR``, the ``--out`` of
``rbcvision simulate --paper``: its 1 mm/s pair, resampled to N) or, with ``start =
separated``, from the same shapes moved just beyond the adhering distance. The scan
(:mod:`rbcvision.sim.critical`) brackets the break-up to +-10 %.

Parts (each appends to ``--out``/PART/, runs one trial at a time):

- ``base``: N = 64 (``--n``), both solutions, adhered and separated starts;
- ``sens``: N = 64 (``--n``), adhered start, epsilon x 0.5, 2 and sigma x 0.8, 1.25
  (``--eps-only``, ``--sig-only``, or one factor with ``--eps-scale`` / ``--sig-scale``:
  two factors can then run as two processes, each with its own ``--out``);
- ``conv``: adhered start, N = 96, 128, 160 (``--points`` to choose);
  with ``--guess-from DIR/base/critical_scan.csv`` the first brackets come from the
  N = 64 result (two trials per setting when it holds);
- ``trial``: single trials at ``--velocities`` (no bisection), e.g. an adhered verdict
  checked with a longer ``--steady-min``; each trial's outputs go to
  ``--out``/trial/LABEL/ (series.csv, summary.json, outlines.parquet) and its row is
  appended to ``--out``/trial/critical_trials.csv; progress every ``--every`` tau;
- ``plot``: the figure of every trial found under ``--out`` (``critical_scan.png``) and
  one table of them.

    nice -n 10 python benchmarks/sim_critical.py --part base --from SWEEP --out DIR
    nice -n 5 python benchmarks/sim_critical.py --part trial --solutions BS+Dex70 --n 96 \
        --velocities 5.886 --steady-min 10 --from SWEEP --out DIR
"""

from __future__ import annotations

import argparse
import logging
import math
import time
from pathlib import Path

import pandas as pd

from rbcvision.sim.critical import (
    SCAN_COLUMNS,
    TRIAL_COLUMNS,
    ScanSetting,
    plot_scan,
    run_scan,
    sweep_pair,
    trial_config,
    trial_row,
    trial_start,
)

SOLS = ("BS+Dex70", "BS+Dex150")


def settings_for(part: str, points, n: int = 64) -> list[ScanSetting]:
    if part == "base":
        return [ScanSetting(s, n, start=st) for s in SOLS for st in ("adhered", "separated")]
    if part == "sens":
        return ([ScanSetting(s, n, eps_scale=e) for s in SOLS for e in (0.5, 2.0)]
                + [ScanSetting(s, n, sig_scale=g) for s in SOLS for g in (0.8, 1.25)])
    if part == "conv":
        return [ScanSetting(s, n) for n in points for s in SOLS]
    raise SystemExit(f"unknown part {part!r}")


def guesses_from(base: pd.DataFrame, settings) -> dict:
    """First brackets from the N = 64 adhered-start results: the same bracket at other N;
    for a scaled epsilon the critical velocity times the scale +-10 % (v_c ~ epsilon if
    the break-up is a balance of adhesion and viscous stress), unchanged for sigma."""
    out = {}
    base = base[(base["start"] == "adhered") & (base["eps_scale"] == 1)
                & (base["sig_scale"] == 1)]
    for st in settings:
        row = base[base["solution"] == st.solution]
        if row.empty or not row["critical_mm_s"].notna().iloc[0]:
            continue
        a, b = float(row["adhered_mm_s"].iloc[0]), float(row["separated_mm_s"].iloc[0])
        if st.eps_scale == 1 and st.sig_scale == 1:
            out[st] = (a, b)
        else:
            g = float(row["critical_mm_s"].iloc[0]) * st.eps_scale
            out[st] = (g / 1.099, g * 1.099)
    return out


def _progress(name: str, tau_s: float, every: float):
    """A ``run_case`` progress callback printing the time (tau) and CPU every ``every`` tau."""
    c0, last = time.process_time(), [-math.inf]

    def report(t_s, t_end_s):
        t = t_s / tau_s
        if t - last[0] >= every - 1e-9:
            last[0] = t
            print(f"  {name}: {t:6.2f} tau, CPU {time.process_time() - c0:.0f} s", flush=True)
    return report


def single_trials(args) -> None:
    """``--part trial``: one run per velocity and solution, outputs kept, no bisection."""
    from rbcvision.files import write_table
    from rbcvision.sim.run import build_case, run_case, write_outputs

    out = args.out / "trial"
    out.mkdir(parents=True, exist_ok=True)
    table = out / "critical_trials.csv"
    rows = pd.read_csv(table).to_dict("records") if table.is_file() else []
    for sol in args.solutions:
        setting = ScanSetting(sol, args.n, eps_scale=args.eps_scale, sig_scale=args.sig_scale,
                              start=args.start or "adhered")
        start = trial_start(setting, sweep_pair(args.sweep, sol, args.start_v))
        for v in args.velocities:
            label = (f"{sol.replace('+', '_')}_N{args.n}_{v:g}mm_s_from{args.start_v:g}"
                     f"_min{args.steady_min:g}tau_eps{args.eps_scale:g}_sig{args.sig_scale:g}"
                     f"_{setting.start}")
            case = build_case(trial_config(setting, v, start, t_end_tau=args.cap,
                                           steady_min_tau=args.steady_min))
            tau = case.scales.tau_s
            res = run_case(case, progress=_progress(label, tau, args.every))
            row = trial_row(setting, v, res)
            write_outputs(res, out / label, plot=False)
            rows.append(row)
            write_table(pd.DataFrame(rows, columns=list(TRIAL_COLUMNS)), table)
            s = res.summary
            print(f"{label}: gap {row['gap_um']:.4f} um, {row['state']} at "
                  f"{s['t_end_s'] / tau:.2f} tau, rate over the last fifth "
                  f"{row['gap_rate_um_s']:.2e} um/s, {s['steps']} steps "
                  f"({s['rejected_steps']} rejected), CPU {s['cpu_s']:.0f} s, area drift "
                  f"{s['area_drift']:.1e}, perimeter drift {s['perimeter_drift']:.1e}"
                  + (f", stopped: {s['stopped']}" if s["stopped"] else ""), flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", default="base", choices=("base", "sens", "conv", "trial", "plot"))
    ap.add_argument("--from", dest="sweep", type=Path, help="a --paper output folder")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--points", type=int, nargs="*", default=[96, 128, 160])
    ap.add_argument("--n", type=int, default=64, help="base, sens: nodes per vesicle")
    ap.add_argument("--solutions", nargs="*", default=list(SOLS))
    ap.add_argument("--start", choices=("adhered", "separated"), help="only this start")
    ap.add_argument("--eps-only", action="store_true", help="sens: epsilon only")
    ap.add_argument("--sig-only", action="store_true", help="sens: sigma only")
    ap.add_argument("--cap", type=float, default=20.0, help="trial cap in tau")
    ap.add_argument("--steady-min", type=float, default=2.0,
                    help="shortest trial that may be called steady or separating, tau")
    ap.add_argument("--velocities", type=float, nargs="*", default=[],
                    help="trial: the velocities (mm/s)")
    ap.add_argument("--start-v", type=float, default=1.0,
                    help="trial: start from the sweep's final pair at this velocity")
    ap.add_argument("--eps-scale", type=float, default=1.0,
                    help="trial: the factor on epsilon; sens: only this factor")
    ap.add_argument("--sig-scale", type=float, default=1.0,
                    help="trial: the factor on sigma; sens: only this factor")
    ap.add_argument("--every", type=float, default=0.5, help="trial: progress every tau")
    ap.add_argument("--lo", type=float, nargs=2, metavar=("DEX70", "DEX150"),
                    help="first adhering guesses (mm/s), default the paper's")
    ap.add_argument("--hi", type=float, nargs=2, metavar=("DEX70", "DEX150"))
    ap.add_argument("--guess-from", type=Path, nargs="*",
                    help="a base critical_scan.csv: first brackets from its adhered-start "
                         "results (sens: scaled by eps_scale; conv: the same bracket)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    if args.part == "plot":
        found = {name: pd.concat([pd.read_csv(p) for p in sorted(args.out.rglob(f"*/{name}"))])
                 for name in ("critical_trials.csv", "critical_scan.csv")}
        trials, scans = found["critical_trials.csv"], found["critical_scan.csv"]
        plot_scan(trials, scans, args.out / "critical_scan.png")
        scans[list(SCAN_COLUMNS)].to_csv(args.out / "critical_scan.csv", index=False)
        trials[list(TRIAL_COLUMNS)].to_csv(args.out / "critical_trials.csv", index=False)
        print(scans[list(SCAN_COLUMNS)].to_string(index=False))
        return
    if args.part == "trial":
        single_trials(args)
        return
    guesses = {}
    if args.lo and args.hi:
        guesses = {s: (lo, hi) for s, lo, hi in zip(SOLS, args.lo, args.hi, strict=True)}
    settings = [s for s in settings_for(args.part, args.points, args.n)
                if s.solution in args.solutions]
    if args.start:
        settings = [s for s in settings if s.start == args.start]
    if args.eps_only:
        settings = [s for s in settings if s.sig_scale == 1]
    if args.sig_only:
        settings = [s for s in settings if s.eps_scale == 1]
    if args.part == "sens" and args.eps_scale != 1:
        settings = [s for s in settings if s.eps_scale == args.eps_scale]
    if args.part == "sens" and args.sig_scale != 1:
        settings = [s for s in settings if s.sig_scale == args.sig_scale]
    if args.guess_from:
        base = pd.concat([pd.read_csv(p) for p in args.guess_from])
        guesses.update(guesses_from(base, settings))
    for st in settings:
        if st.start == "separated":
            # does a pair just beyond the adhering distance come into contact? from the
            # paper's lowest velocity down, to 0.5 x it
            guesses[st] = (0.5, guesses.get(st.solution, (0, 20.0))[1])
    starts = {s: sweep_pair(args.sweep, s) for s in args.solutions}
    c0 = time.process_time()
    table = run_scan(args.out / args.part, settings, starts, guesses=guesses,
                     t_end_tau=args.cap, v_min=0.25, steady_min_tau=args.steady_min)
    print(table.to_string(index=False))
    print(f"CPU {time.process_time() - c0:.0f} s")


if __name__ == "__main__":
    main()
