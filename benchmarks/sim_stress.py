"""Stress tests of numerical stability (the long versions of tests/test_sim_solver.py).

Cases (solver units: R0 = 3 um, tau = 67.5 ms; Ca = 22.5 at 1 mm/s): a long run
(>= 1e4 steps), near contact (a Dex150 pair started at the Lennard-Jones
zero-force distance), the highest flow (20 mm/s, pairs with and without
adhesion), viscosity contrast 1/5/10, reduced area 0.5-0.95, N = 32-256. Each
row: steps, rejected steps, smallest and largest dt (the step adapts), area and
perimeter drift against the stated bounds, smallest membrane-membrane and
membrane-wall gap, NaN and crossing checks (self-intersection of an outline,
intersection of two outlines), outcome. Then a run that cannot continue, through
``run_case``: it must stop with a message and keep what it saved. Then
unphysical configs through ``rbcvision simulate`` (exit 2, one line).

Bounds (stated here, checked per row): area drift <= 1e-2 and perimeter drift
<= 1e-3 over the run. The adaptive step holds the time error of the area to
``tol`` (1e-3) per tau; the rest is the spatial error of the velocity at this N.

    python benchmarks/sim_stress.py [--quick] [--only TEXT] [--points N ...]
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from rbcvision.sim import SimConfig, outline, run_case
from rbcvision.sim.run import build_case
from rbcvision.sim.solver import Model, Simulation, SimulationError, StepParams

AREA_BOUND, PERIM_BOUND = 1e-2, 1e-3
SIG = 0.428 / 3.0
ZERO_FORCE = SIG * 2 ** (1 / 6)  # 480 nm / R0
CA_1MM = 22.5  # Ca at 1 mm/s, eta_out = 1 mPa s


def pair(n, reduced=0.65, gap=0.3):
    _, b = outline.ellipse_axes(reduced)
    return [outline.ellipse(n, reduced=reduced, angle_deg=90, center=(5.0, 0.0)),
            outline.ellipse(n, reduced=reduced, angle_deg=90, center=(5.0 + 2 * b + gap, 0.0))]


def _segments_cross(a: np.ndarray, b: np.ndarray, *, same: bool) -> bool:
    """Whether a segment of closed polygon ``a`` (N, 2) properly crosses one of ``b``."""
    p, r = a, np.roll(a, -1, axis=0) - a
    q, s = b, np.roll(b, -1, axis=0) - b
    rxs = r[:, None, 0] * s[None, :, 1] - r[:, None, 1] * s[None, :, 0]
    qp = q[None, :, :] - p[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[..., 0] * s[None, :, 1] - qp[..., 1] * s[None, :, 0]) / rxs
        u = (qp[..., 0] * r[:, None, 1] - qp[..., 1] * r[:, None, 0]) / rxs
    hit = (np.abs(rxs) > 1e-14) & (t > 1e-9) & (t < 1 - 1e-9) & (u > 1e-9) & (u < 1 - 1e-9)
    if same:  # neighbouring segments share a node: ignore them
        n = a.shape[0]
        i, j = np.indices((n, n))
        hit &= np.abs((i - j + 1) % n - 1) > 1
    return bool(hit.any())


def crossing(sim: Simulation) -> str:
    X = sim.state.X
    for i, x in enumerate(X):
        if _segments_cross(x, x, same=True):
            return f"outline {i} self-intersects"
    for i in range(len(X)):
        for j in range(i + 1, len(X)):
            shift = sim._pair_shift(X[i], X[j])
            if _segments_cross(X[i], X[j] + np.array([shift, 0.0]), same=False):
                return f"outlines {i} and {j} cross"
    return "none"


def gaps(sim: Simulation) -> tuple[float, float]:
    """Smallest membrane-membrane and membrane-wall distances (R0), upsampled x4."""
    X = [outline.resample(x.T, 4 * x.shape[0]).T for x in sim.state.X]
    mm = math.inf
    for i in range(len(X)):
        for j in range(i + 1, len(X)):
            shift = sim._pair_shift(sim.state.X[i], sim.state.X[j])
            d = np.sqrt(((X[i][:, None] - X[j][None] - [shift, 0.0]) ** 2).sum(-1))
            mm = min(mm, float(d.min()))
    mw = math.inf
    if sim.model.half_width is not None:
        mw = min(float(sim.model.half_width - np.abs(x[:, 1]).max()) for x in X)
    return mm, mw


#: ``--only``: run only the cases whose name contains this text
ONLY = None


def case(name, model, X, t, params=None, rows=None):
    if ONLY and ONLY not in name:
        return
    params = params or StepParams(dt=1e-3)
    sim = Simulation(model, X, params)
    c0 = time.process_time()
    dts, min_mm, min_mw = [], math.inf, math.inf
    outcome = "ok"
    try:
        for k in range(1, 51):
            sim.advance(t * k / 50)
            dts.append(sim.dt)
            mm, mw = gaps(sim)
            min_mm, min_mw = min(min_mm, mm), min(min_mw, mw)
    except SimulationError as exc:
        outcome = f"stopped at t = {sim.state.t:.4g}: {exc}"
    da, dl = sim.drift()
    finite = all(np.all(np.isfinite(x)) for x in sim.state.X)
    cross = crossing(sim) if finite else "n/a"
    within = da <= AREA_BOUND and dl <= PERIM_BOUND
    if outcome == "ok" and not (finite and cross == "none" and within):
        outcome = "FAILED checks"
    cpu = time.process_time() - c0
    row = {"case": name, "t": sim.state.t, "steps": sim.steps, "rejected": sim.rejected,
           "dt_min": min(dts) if dts else math.nan, "dt_max": max(dts) if dts else math.nan,
           "area": da, "perim": dl, "within": within, "gap_mm": min_mm, "gap_wall": min_mw,
           "finite": finite, "cross": cross, "outcome": outcome, "cpu": cpu}
    print(f"{name:38s} {row['t']:6.3f} {sim.steps:6d} {sim.rejected:5d} {row['dt_min']:8.1e} "
          f"{row['dt_max']:8.1e} {da:8.1e} {dl:8.1e} {'yes' if within else 'NO ':4s} "
          f"{min_mm / ZERO_FORCE if min_mm < math.inf else math.nan:7.2f} {min_mw:6.3f} "
          f"{'yes' if finite else 'NO ':4s} {cross:10s} {cpu:6.0f}  {outcome}", flush=True)
    if rows is not None:
        rows.append(row)
    return row


HEADER = (f"{'case':38s} {'t_tau':>6s} {'steps':>6s} {'rej':>5s} {'dt_min':>8s} {'dt_max':>8s} "
          f"{'area':>8s} {'perim':>8s} {'bnd':4s} {'gap/d0':>7s} {'wall':>6s} {'fin':4s} "
          f"{'crossing':10s} {'cpu_s':>6s}  outcome")


def stopping_run():
    """A run that cannot continue: it stops with a message and keeps its saves.

    One vesicle at lambda = 1 and 4.44 mm/s (Ca = 100) with N = 48 stops at ~3.8 tau
    without ``StepParams.filter_velocity`` (grid-scale instability, docs/simulator.md):
    the filter is switched off here so that the stop path is still exercised (with the
    default filter the case runs to the end).
    """
    cfg = SimConfig.from_dict({
        "solution": "BS", "fluid": {"eta_in_mPas": 1.0}, "channel": {"vmax_mm_s": 4.44},
        "vesicle": [{"x_um": 15.0, "y_um": 0.9, "angle_deg": 0.0}],
        "run": {"t_end_s": 0.4, "save_every_s": 0.01, "points_per_vesicle": 48}})
    case = build_case(cfg)
    unfiltered = replace(case.step_params(), filter_velocity=False)
    case.step_params = lambda: unfiltered
    c0 = time.process_time()
    res = run_case(case)
    s = res.summary
    saved = res.outlines["t_s"].nunique()
    print(f"\nrun that cannot continue (1 vesicle, lambda = 1, 4.44 mm/s, N = 48, no velocity "
          f"filter): stopped = "
          f"{s['stopped']!r}; reached {s['t_end_s']:.3g} of 0.4 s; {saved} saved frames kept "
          f"({time.process_time() - c0:.0f} s CPU)")
    if s["stopped"] is None or saved == 0:
        print("  FAILED: expected a stop with its saved frames kept")


BAD = {
    "negative viscosity": "[fluid]\neta_in_mPas = -5.0\n[[vesicle]]\nx_um = 10.0\n",
    "reduced area 1.2": "[[vesicle]]\nx_um = 10.0\nreduced_area = 1.2\n",
    "reduced area 0": "[[vesicle]]\nx_um = 10.0\nreduced_area = 0.0\n",
    "overlapping vesicles": "[[vesicle]]\nx_um = 10.0\n[[vesicle]]\nx_um = 11.0\n",
    "vesicle wider than the channel": "[[vesicle]]\nx_um = 10.0\nradius_um = 7.0\n",
}


def unphysical_configs():
    print("\nunphysical configs through `rbcvision simulate` (want exit 2, one line):")
    with tempfile.TemporaryDirectory() as tmp:
        for name, text in BAD.items():
            path = Path(tmp) / "case.toml"
            path.write_text("[run]\nt_end_s = 0.001\n" + text)
            p = subprocess.run([sys.executable, "-m", "rbcvision", "simulate", str(path),
                                "--out", str(Path(tmp) / "out")], capture_output=True,
                               text=True, timeout=120)
            lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
            ok = p.returncode == 2 and len(lines) == 1
            print(f"  {name:32s} exit {p.returncode} {'OK ' if ok else 'BAD'} "
                  f"{lines[-1] if lines else '(no message)'}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="shorter runs, fewer cases")
    ap.add_argument("--only", default=None, help="only the cases whose name contains this")
    ap.add_argument("--points", type=int, nargs="+", default=None,
                    help="N of the resolution rows (default 32 64 128, full mode also 256)")
    args = ap.parse_args()
    q = args.quick
    global ONLY
    ONLY = args.only
    T = 0.2 if q else 1.0
    c0 = time.process_time()
    rows = []
    print(HEADER)
    case("long run, 1 vesicle, 1e4 fixed steps", Model(viscosity_ratio=5.0, vmax=11.25),
         [outline.ellipse(32, reduced=0.65, center=(0, 0))], 1.0 if q else 10.0,
         StepParams(dt=1e-3, adaptive=False), rows)
    dex150 = {"viscosity_ratio": 5 / 1.8, "eps": 270.0}
    case("near contact, Dex150 pair, 0.5 mm/s", Model(vmax=11.25 * 1.8, **dex150),
         pair(48, gap=ZERO_FORCE), T, rows=rows)
    case("20 mm/s, BS pair, N = 64", Model(viscosity_ratio=5.0, vmax=20 * CA_1MM),
         pair(64, gap=0.3), T / 10, rows=rows)
    for lam in (1.0, 5.0, 10.0):
        case(f"contrast {lam:g}, pair, 1 mm/s", Model(viscosity_ratio=lam, vmax=CA_1MM),
             pair(32), T, rows=rows)
    for nu in (0.5, 0.65, 0.8, 0.95):
        # nu = 0.5 across the channel would not fit (long half-axis 2.1 R0 > H = 2)
        X = [outline.ellipse(48, reduced=nu, angle_deg=0 if nu < 0.6 else 90, center=(5.0, 0))]
        case(f"reduced area {nu}, 1 vesicle, 1 mm/s", Model(viscosity_ratio=5.0, vmax=CA_1MM),
             X, T, rows=rows)
    for n in args.points or ((32, 64, 128) if q else (32, 64, 128, 256)):
        case(f"N = {n}, Dex70 pair, 1 mm/s", Model(viscosity_ratio=5 / 1.67, vmax=CA_1MM * 1.67,
                                                  eps=108.0), pair(n), T / 4, rows=rows)
    # last: the slowest row (start-up transient at steps of ~1e-6 tau, ~3 min CPU quick)
    case("20 mm/s, Dex150 pair, N = 96", Model(vmax=20 * CA_1MM * 1.8, **dex150),
         pair(96, gap=ZERO_FORCE), T / 100, rows=rows)
    bad = [r["case"] for r in rows if r["outcome"] != "ok"]
    print(f"\n{len(rows) - len(bad)} of {len(rows)} cases ok; not ok: {bad or 'none'}")
    if not ONLY:
        stopping_run()
        unphysical_configs()
    print(f"total CPU {time.process_time() - c0:.0f} s")


if __name__ == "__main__":
    main()
