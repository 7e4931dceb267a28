"""The hydrodynamic pair's steady gap: the pair law d(gap)/dt against the gap.

Two BS vesicles (R0 = 3 um, reduced area 0.65, lambda = 5, walls 12 um apart), both
copies of one relaxed single-vesicle outline (the parachute), one behind the other.

Part ``rates``: the quasi-steady relative velocity at a held gap
(:func:`rbcvision.sim.run.pair_rate`: 6 tau, the front vesicle shifted back every
0.1 tau) at 0.5, 1, 2.5 and 3.5 mm/s for gaps of 1-25 um in a 120 um box, N = 64;
the zeros of the rate (linear interpolation) and their slope; the same near the zero
in a 180 um box, at N = 96, with wall nodes 0.1 R0 apart and with a 4x tighter step
tolerance; and in the paper's 60 um box. Writes docs/images/sim_pair_rate.png.

Part ``far``: held rates at 16-32 um (180 um box, 1 mm/s) against the channel's
first odd Stokes mode, ``exp(-7.4977 g / W) sin(2.7687 g / W)``.

Part ``runs``: free pairs (nothing held) from both sides of the stable zero g*
(g*/3 and 1.5 g*, relaxed copies, 120 um box, N = 64, steps up to 0.5 tau or 8 R0 of
travel) until
they are within 0.05 um of g* (or still, or a cap), against the time the measured law predicts
(``dg/dt = rate(g)`` integrated); and the sweep's start, two ellipses 0.6 um apart.

    nice -n 10 python benchmarks/sim_pair_potential.py [--part P] [--quick]

(P: rates, conv, far or runs; default: all four.)

Numbers: docs/simulator.md, "Separated pairs".
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from rbcvision.sim import outline
from rbcvision.sim.run import (
    pair_gaps,
    pair_outlines,
    pair_rate,
    relaxed_outline,
    stable_gap,
)
from rbcvision.sim.solver import Model, Simulation, SimulationError, StepParams

R0_UM = 3.0
CA_PER_MM_S = 22.5  # Ca = eta_out v R0^2 / kappa at 1 mm/s (BS: 1 mPa s, 4e-19 J)
VELOCITIES = (0.5, 1.0, 2.5, 3.5)
GAPS_UM = (1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0, 18.0,
           20.0, 22.0, 25.0)
IMAGE = Path(__file__).resolve().parents[1] / "docs" / "images" / "sim_pair_rate.png"


def model(v_mm_s: float, *, box_um: float = 120.0, wall_spacing: float = 0.15) -> Model:
    return Model(viscosity_ratio=5.0, vmax=v_mm_s * CA_PER_MM_S, half_width=2.0,
                 period=box_um / R0_UM, wall_spacing=wall_spacing)


def rate_um_tau(v, gap_um, shape, **kw) -> tuple[float, float]:
    """Held-gap rate (um / tau) and its change over the last tau (relative)."""
    mkw = {k: kw.pop(k) for k in ("box_um", "wall_spacing") if k in kw}
    r, hist = pair_rate(model(v, **mkw), shape, gap_um / R0_UM, **kw)
    before = np.interp(hist[-1, 0] - 1.0, hist[:, 0], hist[:, 1])
    return r * R0_UM, abs(r - before) / max(abs(r), 1e-300)


def zeros(gaps, rates) -> list[tuple[float, float]]:
    """Sign changes of a rate table: (gap, slope) by linear interpolation."""
    g, r = np.asarray(gaps), np.asarray(rates)
    ok = np.isfinite(r)
    g, r = g[ok], r[ok]
    out = []
    for i in np.flatnonzero(np.sign(r[:-1]) * np.sign(r[1:]) < 0):
        slope = (r[i + 1] - r[i]) / (g[i + 1] - g[i])
        out.append((float(g[i] - r[i] / slope), float(slope)))
    return out


def rate_table(velocities, gaps, n: int = 64):
    shapes, table, stars = {}, {}, {}
    for v in velocities:
        c0 = time.process_time()
        shapes[v] = relaxed_outline(model(v, box_um=60.0), n)
        rates = []
        for g in gaps:
            try:
                r, change = rate_um_tau(v, g, shapes[v])
            except SimulationError as exc:
                print(f"  {v:4.1f} mm/s  gap {g:5.1f} um  stopped: {exc.cause} at "
                      f"{exc.t:.2f} tau", flush=True)
                rates.append(np.nan)
                continue
            rates.append(r)
            flag = "" if change < 1e-2 else f"  (changed {change:.0%} over the last tau)"
            print(f"  {v:4.1f} mm/s  gap {g:5.1f} um  rate {r: .4e} um/tau "
                  f"{r / 67.5e-3: .4e} um/s{flag}", flush=True)
        table[v] = np.array(rates)
        z = zeros(gaps, rates)
        print(f"  {v:4.1f} mm/s: sign changes (linear between table gaps) " + ", ".join(
            f"{g0:.2f} um ({'stable' if s < 0 else 'unstable'}, slope {s:.2e} /tau)"
            for g0, s in z), flush=True)
        g_star, slope = refined_zero(v, shapes[v])
        stars[v] = g_star
        print(f"  {v:4.1f} mm/s: stable zero g* = {g_star:.3f} um (regula falsi to 0.005 um), "
              f"slope {slope:.2e} /tau; {time.process_time() - c0:.0f} s CPU",
              flush=True)
    return shapes, table, stars


def refined_zero(v: float, shape: np.ndarray, **kw) -> tuple[float, float]:
    """The stable zero in 12-15 um by :func:`stable_gap` (um) and the slope (1/tau)."""
    g, slope = stable_gap(model(v, **kw), shape, 12.0 / R0_UM, 15.0 / R0_UM,
                          tol=0.005 / R0_UM)
    return g * R0_UM, slope


def convergence(v: float, bracket=(13.0, 14.0), far_um: float = 22.0):
    """The zero in ``bracket`` (um) with the box, N, wall nodes and the step changed; and
    the rate at ``far_um``, where the 60 um box's periodic image is as near as the partner."""
    shape64 = relaxed_outline(model(v, box_um=60.0), 64)
    shape96 = relaxed_outline(model(v, box_um=60.0), 96)
    variants = (("120 um box, N 64 (reference)", shape64, {}),
                ("180 um box", shape64, {"box_um": 180.0}),
                ("60 um box (the paper's)", shape64, {"box_um": 60.0}),
                ("N 96", shape96, {}),
                ("wall nodes 0.1 R0 apart", shape64, {"wall_spacing": 0.1}),
                ("tol / 4, steps <= 0.0125 tau", shape64, {"tol": 5e-5, "dt_max": 0.0125}))
    for name, shape, kw in variants:
        rates = [rate_um_tau(v, g, shape, **kw)[0] for g in (*bracket, far_um)]
        z = zeros(bracket, rates[:2])
        where = f"zero {z[0][0]:.4f} um" if z else "no zero"
        print(f"  {v:4.1f} mm/s {name:30s} rate at {bracket[0]:g} / {bracket[1]:g} / "
              f"{far_um:g} um: {rates[0]: .5e} / {rates[1]: .5e} / {rates[2]: .4e} um/tau "
              f"-> {where}", flush=True)


def far_field(v: float = 1.0, gaps=(16.0, 20.0, 24.0, 26.0, 27.0, 28.0, 30.0, 32.0)):
    """Held rates far out (180 um box) against the first odd channel mode
    ``exp(-a g) sin(b g)``, ``a + i b = (7.4977 + 2.7687 i) / W`` (``sin z - z = 0``)."""
    shape = relaxed_outline(model(v, box_um=60.0), 64)
    a, b = 7.4977 / 12.0, 2.7687 / 12.0
    for g in gaps:
        r, _ = rate_um_tau(v, g, shape, box_um=180.0)
        mode = np.exp(-a * g) * np.sin(b * g)
        print(f"  {v:4.1f} mm/s gap {g:5.1f} um: rate {r: .4e} um/tau, rate / mode "
              f"{r / mode:6.1f}", flush=True)


def plot(gaps, table, stars, path: Path = IMAGE):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for v, r in table.items():
        line, = ax.plot(gaps, r / 67.5e-3, "o-", ms=3,
                        label=f"{v:g} mm/s, g* = {stars[v]:.2f} um")
        ax.plot([stars[v]], [0.0], "s", color=line.get_color(), ms=5)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_yscale("symlog", linthresh=1e-4)
    ax.set_xlabel("gap (um, along the axis)")
    ax.set_ylabel("d gap / dt (um/s), > 0: repel")
    ax.set_title("BS pair, lambda 5, W 12 um: held-gap rate")
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"  wrote {path}")


def free_run(m: Model, X, *, g_star: float, t_cap: float, tol_um: float = 0.05,
             still_um_tau: float = 2e-5, every: float = 5.0, label: str = ""):
    """Gap (um) history of a free pair until it is within ``tol_um`` of ``g_star`` (um),
    or its gap moves by less than ``still_um_tau`` over a save (it sits at its own fixed
    point), or ``t_cap`` (tau). Prints the gap every ~100 tau. Steps up to 0.5 tau, and
    at most 8 R0 of centreline travel (3.5 mm/s at 0.5 tau: rates fluctuated by 1e-3)."""
    dt_max = min(0.5, 8.0 / m.vmax)
    sim = Simulation(m, X, StepParams(dt=1e-3, tol=2e-4, correct_area=True, dt_max=dt_max))
    hist = [(0.0, pair_gaps(sim.state.X, m.period)[0] * R0_UM)]
    k, dv, shown = 0, np.inf, 0.0
    while (sim.state.t < t_cap - 1e-9 and abs(hist[-1][1] - g_star) > tol_um
           and abs(dv) > still_um_tau):
        k += 1
        sim.advance(min(k * every, t_cap))
        hist.append((sim.state.t, pair_gaps(sim.state.X, m.period)[0] * R0_UM))
        dv = (hist[-1][1] - hist[-2][1]) / (hist[-1][0] - hist[-2][0])
        if sim.state.t >= shown + 100.0 or sim.state.t <= 10.0:
            shown = sim.state.t
            print(f"      {label} t {sim.state.t:7.0f} tau  gap {hist[-1][1]:7.3f} um  "
                  f"rate {dv: .2e} um/tau  ({sim.steps} steps)", flush=True)
    lengths = [float(np.ptp(x[:, 0]) * R0_UM) for x in sim.state.X]
    return np.array(hist), sim.steps, dv, lengths


def law_time(gaps, rates, g0, g_star, tol_um=0.05):
    """Time (tau) the law dg/dt = rate(g) (linear interpolation) takes from g0 to g_star +- tol."""
    target = g_star - tol_um if g0 < g_star else g_star + tol_um
    g = np.linspace(g0, target, 4001)
    r = np.interp(g, gaps, rates)
    return float(np.trapezoid(1.0 / r, g))


def runs_part(velocities, ellipse_velocities, quick: bool):
    for v in velocities:
        shape = relaxed_outline(model(v, box_um=60.0), 64)
        g_star, _ = refined_zero(v, shape)
        # the law for the predicted times: held rates on 1 um steps and the zero itself
        gaps = np.arange(3.0, 26.0, 1.0)
        rates = np.array([rate_um_tau(v, g, shape)[0] for g in gaps])
        k = np.searchsorted(gaps, g_star)
        gaps, rates = np.insert(gaps, k, g_star), np.insert(rates, k, 0.0)
        print(f"  {v:4.1f} mm/s: g* = {g_star:.3f} um", flush=True)
        starts = [g_star / 3, 1.5 * g_star] if not quick else [g_star - 2.0, g_star + 2.0]
        for g0 in starts:
            c0 = time.process_time()
            X = pair_outlines(shape, g0 / R0_UM)
            hist, steps, dv, lengths = free_run(model(v), X, g_star=g_star,
                                                t_cap=2000.0 if quick else 40000.0,
                                                label=f"{v:g} mm/s from {g0:.2f} um:")
            t_end, g_end = hist[-1]
            print(f"    from {g0:5.2f} um: gap {g_end:.3f} um at {t_end:.0f} tau "
                  f"({t_end * 67.5e-3:.0f} s); the law: {law_time(gaps, rates, g0, g_star):.0f}"
                  f" tau to within 0.05 um; rate at the end {dv: .2e} um/tau; lengths "
                  f"{lengths[0]:.2f} / {lengths[1]:.2f} um; {steps} steps, "
                  f"{time.process_time() - c0:.0f} s CPU", flush=True)
    for v in ellipse_velocities:
        # the sweep's start: two ellipses across the channel 0.6 um apart
        _, b = outline.ellipse_axes(0.65)
        X = [outline.ellipse(64, reduced=0.65, angle_deg=90, center=(0.0, 0.0)),
             outline.ellipse(64, reduced=0.65, angle_deg=90, center=(2 * b + 0.2, 0.0))]
        c0 = time.process_time()
        hist, steps, dv, lengths = free_run(model(v), X, g_star=13.45, tol_um=0.0,
                                            t_cap=100.0 if quick else 400.0, every=2.0)
        print(f"  {v:4.1f} mm/s, ellipses 0.6 um apart: gap {hist[-1, 1]:.3f} um at "
              f"{hist[-1, 0]:.0f} tau, rate {dv: .2e} um/tau, lengths {lengths[0]:.2f} / "
              f"{lengths[1]:.2f} um; {steps} steps, {time.process_time() - c0:.0f} s CPU",
              flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--part", choices=("rates", "conv", "far", "runs"), default=None)
    ap.add_argument("--quick", action="store_true", help="fewer gaps and velocities")
    ap.add_argument("--velocities", type=float, nargs="+", default=None, help="mm/s")
    args = ap.parse_args()
    c0 = time.process_time()
    velocities = args.velocities or ((1.0,) if args.quick else VELOCITIES)
    if args.part in (None, "rates"):
        print("== held-gap rate of a BS pair (120 um box, N = 64; 1 tau = 67.5 ms)")
        gaps = GAPS_UM[::2] if args.quick else GAPS_UM
        _, table, stars = rate_table(velocities, gaps)
        plot(gaps, table, stars)
    if args.part in (None, "conv"):
        print("== the stable zero against box, N, wall nodes, step")
        for v in velocities:
            convergence(v)
    if args.part in (None, "far"):
        print("== far field against the channel's first odd mode (180 um box)")
        far_field()
    if args.part in (None, "runs"):
        print("== free pairs from both sides of g* (120 um box, N = 64)")
        runs_part(args.velocities or ((2.5,) if args.quick else (1.0, 3.5)),
                  (1.0,) if args.quick else (0.5, 1.0), args.quick)
    print(f"total CPU {time.process_time() - c0:.0f} s")


if __name__ == "__main__":
    main()
