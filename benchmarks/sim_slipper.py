"""Where one 2D vesicle in Poiseuille flow becomes a slipper: flow, confinement, shape.

One vesicle (lambda = 1 unless given), N = 64, adaptive SBDF2 (tol 1e-6), started
off the axis, run until its lateral position and its up-down asymmetry have settled
(both vary by < ``settle`` over the last fifth of the run, checked from ``t_min`` on;
else up to ``t_max``). Parts:

``unbounded``  free-space parabolic flow ``u = -Ca_c y^2`` (Kaoui et al. 2009 set-up;
               ``Model(flow="parabolic", curvature=Ca_c)``): reduced area x Ca_c.
``channel``    between walls (confinement 2 R0 / W) on a log grid of the centreline Ca.
``starts``     the same channel cases from an aligned, a tilted and a bent, tilted
               "slipper-like" outline, and lambda = 5 (bistability check).
``converge``   N 64 / 96 and tol 1e-6 / 1e-7 of the slippers found.
``transition`` the end of the slipper window at confinement 0.2; confinement 0.1.
``paper``      the paper's cell (reduced area 0.65, lambda 5) at confinement 0.5, low flow.
``long``       one snaking case for 500 tau (limit cycle or slow decay).

States: ``slipper`` (steady, |y_c| > 0.05 R0, mirror asymmetry > 0.01),
``near-axis asymmetric`` (steady, tilted, |y_c| <= 0.05 R0), ``centred`` (steady on
the axis, mirror-symmetric), ``snaking`` (y_c keeps oscillating: amplitude, period
printed), ``damped oscillation``, ``migrating`` (still moving at t_max), ``stopped``
(the run failed; its message is printed). "Steady": y_c and the mirror asymmetry vary
by < 2e-3 R0 over the last fifth and, at their drift rates, would not move by more than
10 % over another run as long (``sim_slipper_core.is_steady``).
Flow strengths: Ca = eta vmax R0^2 / kappa (centreline), Ca_w = 2 (2 R0 / W) Ca (wall
shear rate), Ca_c = (2 R0 / W)^2 Ca (curvature vmax / (W/2)^2 times R0^4).

    python benchmarks/sim_slipper.py [--quick] [--part NAME] [--cap TAU]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from sim_slipper_core import Case, flow_numbers, run_case

HEADER = (f"{'2R0/W':>5} {'nu':>4} {'lam':>3} {'start':>12} {'Ca':>6} {'Ca_w':>6} {'Ca_c':>6} "
          f"{'t':>6} {'y_c':>8} {'mirror':>6} {'angle':>6} {'amp':>6} {'period':>6} "
          f"{'dy/dt':>8} {'v/vmax':>6} {'cpu_s':>6}  state")


def row(case: Case, r: dict) -> str:
    f = flow_numbers(case.ca, case.confinement)
    conf = "inf" if case.confinement is None else f"{case.confinement:.2f}"
    start = case.start if case.start == "aligned" else f"{case.start}{case.angle_deg:.0f}"
    start = f"{start}@{case.y0:.2g}"
    osc = r["state"] in ("snaking", "damped oscillation")
    period = f"{r['period']:6.2f}" if osc else f"{'-':>6}"
    amp = f"{r['amp']:6.3f}" if osc else f"{'-':>6}"
    extra = f" N={case.n} tol={case.tol:g}" if (case.n, case.tol) != (64, 1e-6) else ""
    return (f"{conf:>5} {case.reduced:4.2f} {case.lam:3g} {start:>12} {f['Ca']:6.3g} "
            f"{f['Ca_w']:6.3g} {f['Ca_c']:6.3g} {r['t']:6.1f} {r['yc']:+8.4f} "
            f"{r['mirror']:6.3f} {r['angle_deg']:+6.1f} {amp} {period} {r['dy_dt']:+8.1e} "
            f"{r['v_vmax']:6.3f} "
            f"{r['cpu_s']:6.1f}  {r['state']}{extra}"
            + (f" ({r['stopped'][:90]})" if r["stopped"] else ""))


def t_max_for(ca_c: float, cap: float) -> float:
    """Run length: 200 curvature times ``1 / Ca_c`` (the lateral relaxation is slow at
    weak flow), at least 60 tau, at most ``cap``."""
    return float(min(cap, max(60.0, 200.0 / ca_c)))


def unbounded_cases(quick: bool, cap: float):
    if quick:
        return [Case(ca=3.0, confinement=None, t_max=60.0)]
    out = []
    for nu in (0.6, 0.7, 0.8, 0.9):
        for ca_c in (0.3, 1.0, 3.0, 10.0, 30.0):
            out.append(Case(ca=ca_c, confinement=None, reduced=nu, t_max=t_max_for(ca_c, cap)))
    return out


def channel_cases(quick: bool, cap: float):
    if quick:
        return [Case(ca=10.0, confinement=0.4, t_max=60.0)]
    out = []
    for conf in (0.2, 0.3, 0.4, 0.5, 0.6, 0.7):
        for ca in (0.5, 1.5, 4.0, 10.0, 25.0, 60.0, 150.0, 400.0):
            y0 = min(0.5, 0.5 * (1 / conf - 1))
            out.append(Case(ca=ca, confinement=conf, reduced=0.6, y0=y0,
                            t_max=t_max_for(ca * conf**2, cap)))
    return out


def starts_cases(quick: bool, cap: float):
    """Bistability: the slipper-window and the paper's confinement from other starts
    (a tilted ellipse, a bent, tilted slipper-like outline), lambda = 5, other shapes."""
    if quick:
        return [Case(ca=25.0, confinement=0.2, start="slipper", angle_deg=-35.0, t_max=80.0)]
    out = []
    for conf, ca in ((0.2, 25.0), (0.3, 11.0), (0.5, 4.0), (0.5, 10.0)):
        y0 = 0.5 if conf < 0.5 else 0.3
        t_max = t_max_for(ca * conf**2, cap)
        out.append(Case(ca=ca, confinement=conf, start="tilted", angle_deg=-30.0, y0=y0,
                        t_max=t_max))
        out.append(Case(ca=ca, confinement=conf, start="slipper", angle_deg=-35.0, y0=y0,
                        t_max=t_max))
    for conf, ca in ((None, 1.0), (None, 3.0), (0.2, 25.0), (0.5, 4.0)):
        y0 = 0.3 if conf == 0.5 else 0.5
        out.append(Case(ca=ca, confinement=conf, lam=5.0, y0=y0, start="slipper",
                        angle_deg=-35.0, t_max=t_max_for(ca * (conf or 1) ** 2, cap)))
    for nu in (0.65, 0.7, 0.8, 0.9):
        out.append(Case(ca=25.0, confinement=0.2, reduced=nu, t_max=t_max_for(1.0, cap)))
    return out


def converge_cases(quick: bool, cap: float):
    """The slippers again at N = 96 and at tol 1e-7 (compare with the N = 64 rows)."""
    base = [{"ca": 3.0, "confinement": None, "t_max": 40.0},
            {"ca": 25.0, "confinement": 0.2, "t_max": 100.0}]
    if quick:
        base = base[:1]
    out = []
    for b in base:
        out.append(Case(**b))
        out.append(Case(**b, n=96))
        out.append(Case(**b, tol=1e-7))
    return out


def transition_cases(quick: bool, cap: float):
    """Where the slipper ends at confinement 0.2 (between the grid's Ca 10, 25 and 60),
    and the slipper at confinement 0.1 (Ca_c 1, between 0.2 and unbounded)."""
    if quick:
        return [Case(ca=35.0, confinement=0.2, t_max=60.0)]
    return [Case(ca=15.0, confinement=0.2, t_max=t_max_for(0.6, cap)),
            Case(ca=35.0, confinement=0.2, t_max=t_max_for(1.4, cap)),
            Case(ca=45.0, confinement=0.2, t_max=100.0, t_min=100.0),
            Case(ca=100.0, confinement=0.1, t_max=100.0)]


def long_cases(quick: bool, cap: float):
    """A snaking case (confinement 0.5, Ca 4, aligned start) for 500 tau: is it a
    limit cycle? (half peak-to-peak of y_c per fifth of the run printed below its row)."""
    return [Case(ca=4.0, confinement=0.5, t_max=100.0 if quick else 500.0,
                 t_min=100.0 if quick else 500.0)]


def windows(r: dict) -> str:
    """Half peak-to-peak of y_c in each fifth of the run after the first."""
    t, y = r["t_hist"], r["y_hist"]
    width = t[-1] / 5
    out = []
    for a in np.arange(width, t[-1], width):
        w = (t >= a) & (t < a + width)
        out.append(f"{a:.0f}-{a + width:.0f} tau: {0.5 * np.ptp(y[w]):.3f}")
    return "    half peak-to-peak of y_c: " + ", ".join(out)


def paper_cases(quick: bool, cap: float):
    """The paper's cell (reduced area 0.65, lambda = 5) in its 12 um channel (R0 = 3 um,
    confinement 0.5; Ca 22.5 = 1 mm/s) at low flow, from a slipper-like and an aligned start."""
    if quick:
        return [Case(ca=4.0, confinement=0.5, reduced=0.65, lam=5.0, start="slipper",
                     angle_deg=-35.0, y0=0.3, t_max=60.0)]
    out = []
    for ca in (2.0, 4.0, 8.0):
        for start in ("slipper", "aligned"):
            out.append(Case(ca=ca, confinement=0.5, reduced=0.65, lam=5.0, start=start,
                            angle_deg=-35.0 if start == "slipper" else 0.0, y0=0.3,
                            t_max=t_max_for(ca / 4, cap)))
    return out


PARTS = {"unbounded": unbounded_cases, "channel": channel_cases, "starts": starts_cases,
         "converge": converge_cases, "transition": transition_cases, "paper": paper_cases,
         "long": long_cases}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--part", choices=sorted(PARTS), default=None)
    ap.add_argument("--cap", type=float, default=300.0, help="longest run (tau)")
    ap.add_argument("--save", default=None,
                    help="write the final outlines and y_c histories to this .npz")
    args = ap.parse_args()
    c0 = time.process_time()
    saved = {}
    for name, make in PARTS.items():
        if args.part not in (None, name):
            continue
        print(f"== {name}")
        print(HEADER, flush=True)
        for case in make(args.quick, args.cap):
            r = run_case(case)
            print(row(case, r), flush=True)
            if name == "long":
                print(windows(r), flush=True)
            key = f"{name}{len(saved) // 3:03d}"
            saved.update({f"{key}_X": r["X"], f"{key}_t": r["t_hist"], f"{key}_y": r["y_hist"]})
            if args.save:
                np.savez(args.save, **saved)
    print(f"total CPU {time.process_time() - c0:.0f} s")


if __name__ == "__main__":
    main()
