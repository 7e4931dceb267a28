"""Error against CPU time for the explicit (paper), semi-implicit and SBDF2 schemes.

Two problems at the default resolution (N = 64; 32 with ``--quick``): relaxation
at rest (free space, reduced area 0.65, lambda = 1) and a low-flow channel run
(one vesicle entering across the 12 um channel at 0.5 mm/s, Ca = 11.25,
lambda = 5), the latter also at N = 96 (the adhesive cases' resolution). Both
schemes run at fixed steps. The error is the largest node distance (units of R0)
to a reference: Richardson extrapolation ``2 X(h/2) - X(h)``
of two fine semi-implicit runs (both schemes are first order, so the reference
is second-order accurate; its own error estimate is printed). Explicit steps
go from twice the bending limit ``0.28 ds^3 (1 + lam)/2`` (SIMULATOR_NOTES) down
by factors of 1.41, 1.41, 2, 2; a run that stops or ends with an error > 0.1 R0 is "unstable".

The speed-up at equal error, for each semi-implicit run with error ``e``: the
CPU time of the cheapest stable explicit run with error <= ``e``, divided by the
semi-implicit CPU time. Explicit runs at their stability limit are already more
accurate than most semi-implicit runs, so at those errors the explicit cost is
that of its largest stable step: the limit, not accuracy, sets it. When no
explicit run is as accurate, its cost is extrapolated as first order (marked).
The same for the second-order SBDF2 scheme (``scheme="sbdf2"``, fixed steps,
Veerapaneni et al. 2009) at the semi-implicit steps.
The issue's relaxation bound (area and perimeter within 1e-5 over 2 tau) is
checked at the end (skipped with ``--quick``).

    python benchmarks/sim_schemes.py [--quick]

``--adaptive``: the error-controlled steps instead (adaptive SBDF2 at four
tolerances and the adaptive first-order step at two) against the same fixed
explicit sweep, over longer runs where the relaxation slows down (2 tau) and
the channel vesicle settles (1 tau); the reference is fixed-step SBDF2,
Richardson-extrapolated, checked against the explicit runs' own Richardson
extrapolation. Two errors, for every scheme alike: the node error above, and
the shape error, the largest distance from a node to the reference *curve*
(its Fourier interpolant), which does not count nodes sliding along the
outline (a reparametrisation); rigid motion is not removed in either, so a
vesicle in the wrong place is an error. The speed-up at equal error is given
for both.

    python benchmarks/sim_schemes.py --adaptive [--repeat 3]

CPU times of the adaptive comparison are medians of ``--repeat`` runs (3).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from rbcvision.sim import outline
from rbcvision.sim.solver import Model, Simulation, SimulationError, StepParams

FREE = {"flow": "none", "half_width": None, "period": None}
UNSTABLE = 0.1  # error (R0) above which a run counts as blown up


def run(model, X0, t, params):
    """Advance one vesicle to ``t``; returns (final outline or None, steps, CPU s, drift)."""
    sim = Simulation(model, [X0], params)
    c0 = time.process_time()
    try:
        sim.advance(t)
    except SimulationError:
        return None, sim.steps, time.process_time() - c0, (math.nan, math.nan)
    X = sim.state.X[0]
    if not np.all(np.isfinite(X)):
        return None, sim.steps, time.process_time() - c0, (math.nan, math.nan)
    return X.copy(), sim.steps, time.process_time() - c0, sim.drift()


def fixed(scheme, dt):
    return StepParams(scheme=scheme, dt=dt, adaptive=False)


def reference(model, X0, t, h):
    """Richardson-extrapolated semi-implicit outline at ``t`` and its error estimate."""
    Xh, _, c1, _ = run(model, X0, t, fixed("semi-implicit", h))
    Xh2, _, c2, _ = run(model, X0, t, fixed("semi-implicit", h / 2))
    ref = 2 * Xh2 - Xh
    # error of X(h/2) ~ |X(h/2) - X(h)|; the extrapolation removes that first-order term
    return ref, float(np.abs(Xh2 - Xh).max()), c1 + c2


def explicit_limit(X0, lam):
    ds = outline.geometry(X0).length / X0.shape[0]
    return 0.28 * ds**3 * (1 + lam) / 2


def sweep(name, model, X0, t, dts_imp, h_ref):
    lam = model.viscosity_ratio
    ref, ref_err, ref_cpu = reference(model, X0, t, h_ref)
    print(f"\n== {name}: t = {t} tau, N = {X0.shape[0]}; reference h = {h_ref:.1e} "
          f"(Richardson, first-order term {ref_err:.1e}, {ref_cpu:.1f} s CPU)")
    print(f"{'scheme':>14} {'dt':>9} {'steps':>6} {'cpu_s':>8} {'error':>9} "
          f"{'area_drift':>10} {'perim_drift':>11}")
    dt_lim = explicit_limit(X0, lam)
    rows = {"explicit": [], "semi-implicit": [], "sbdf2": []}
    # 2, 1.41, 1, 0.5, 0.25 x the estimated limit: the largest stable step to within 1.41
    sweeps = (("explicit", [dt_lim * f for f in (2.0, math.sqrt(2.0), 1.0, 0.5, 0.25)]),
              ("semi-implicit", dts_imp), ("sbdf2", dts_imp))
    for scheme, dts in sweeps:
        for dt in dts:
            X, steps, cpu, (da, dl) = run(model, X0, t, fixed(scheme, dt))
            e = math.inf if X is None else float(np.abs(X - ref).max())
            stable = e < UNSTABLE
            if stable:
                rows[scheme].append((dt, cpu, e))
            err_txt = f"{e:9.2e}" if stable else "unstable "
            print(f"{scheme:>14} {dt:9.2e} {steps:6d} {cpu:8.3f} {err_txt} {da:10.2e} {dl:11.2e}",
                  flush=True)
    return {scheme: equal_error(rows, scheme) for scheme in ("semi-implicit", "sbdf2")}


def equal_error(rows, scheme="semi-implicit"):
    """Print and return the speed-up at equal error for every run of ``scheme``."""
    ex = sorted(rows["explicit"], key=lambda r: r[1])  # by CPU, cheapest first
    out = []
    if not ex:
        print("  no stable explicit run")
        return out
    for dt, cpu, e in rows[scheme]:
        ok = [r for r in ex if r[2] <= e]
        if ok:
            cpu_ex, note = ok[0][1], f"explicit dt {ok[0][0]:.1e} (error {ok[0][2]:.1e})"
        else:
            best = min(ex, key=lambda r: r[2])
            cpu_ex = best[1] * best[2] / e  # first order: CPU ~ 1 / error
            note = f"extrapolated from explicit dt {best[0]:.1e} (error {best[2]:.1e})"
        out.append(cpu_ex / cpu)
        print(f"  {scheme} dt {dt:.1e}, error {e:.1e}: {cpu:.3f} s vs explicit "
              f"{cpu_ex:.3f} s, {note} -> speed-up {cpu_ex / cpu:.1f}x")
    return out


def curve_distance(X: np.ndarray, ref: np.ndarray, iterations: int = 8) -> np.ndarray:
    """``(N,)`` distance from each node of ``X`` to the closed curve through ``ref``.

    The curve is the Fourier interpolant of the ``(M, 2)`` reference nodes; the
    closest parameter of each node starts at the nearest of 16 M samples and is
    refined by Newton's method on ``(Z(t) - p) . Z'(t) = 0``.
    """
    m = ref.shape[0]
    c = np.fft.fft(ref[:, 0] + 1j * ref[:, 1]) / m
    k = np.fft.fftfreq(m, 1.0 / m)
    if m % 2 == 0:
        c[m // 2] = 0.0  # the Nyquist mode has no derivative
    p = X[:, 0] + 1j * X[:, 1]
    fine = np.arange(16 * m) * 2 * np.pi / (16 * m)
    zf = np.exp(1j * np.outer(fine, k)) @ c
    t = fine[np.argmin(np.abs(p[:, None] - zf[None, :]), axis=1)]
    for _ in range(iterations):
        e = np.exp(1j * np.outer(t, k))
        z, z1, z2 = e @ c, e @ (1j * k * c), e @ (-(k**2) * c)
        f = np.real((z - p) * np.conj(z1))
        df = np.abs(z1) ** 2 + np.real((z - p) * np.conj(z2))
        t = t - f / df
    return np.abs(np.exp(1j * np.outer(t, k)) @ c - p)


def adaptive_sweep(name, model, X0, t, tols, h_ref, tols_first=(1e-3, 1e-4), repeat=3):
    """Adaptive SBDF2 (and the adaptive first-order step) against fixed explicit Euler.

    The reference is fixed-step SBDF2 at ``h_ref`` and ``h_ref / 2``, Richardson-
    extrapolated for second order, ``(4 X(h/2) - X(h)) / 3``. Node and shape
    (``curve_distance``) errors of every run against it; CPU times are medians of
    ``repeat`` runs.
    """
    Xh, _, c1, _ = run(model, X0, t, fixed("sbdf2", h_ref))
    Xh2, _, c2, _ = run(model, X0, t, fixed("sbdf2", h_ref / 2))
    ref = (4 * Xh2 - Xh) / 3
    print(f"\n== {name}: t = {t} tau, N = {X0.shape[0]}; reference SBDF2 h = {h_ref:.1e} "
          f"(Richardson, second-order term {np.abs(Xh2 - Xh).max() / 3:.1e}, "
          f"{c1 + c2:.1f} s CPU)")
    print(f"CPU: median of {repeat} runs each")
    print(f"{'scheme':>22} {'dt / tol':>9} {'steps':>6} {'rej':>4} {'cpu_s':>8} {'node_err':>9} "
          f"{'shape_err':>9} {'area_drift':>10} {'perim_drift':>11}")
    dt_lim = explicit_limit(X0, model.viscosity_ratio)
    rows = {"explicit": [], "sbdf2": [], "semi-implicit": []}
    shape_rows = {"explicit": [], "sbdf2": [], "semi-implicit": []}
    explicit_X = {}
    runs = [("explicit", f, StepParams(scheme="explicit", dt=dt_lim * f, adaptive=False))
            for f in (2.0, math.sqrt(2.0), 1.0, 0.5, 0.25)]
    runs += [("sbdf2", tol, StepParams(scheme="sbdf2", dt=1e-4, tol=tol)) for tol in tols]
    runs += [("semi-implicit", tol, StepParams(dt=1e-4, tol=tol)) for tol in tols_first]
    for scheme, knob, params in runs:
        cpus = []
        for _ in range(repeat):  # deterministic runs: only the CPU time varies
            sim = Simulation(model, [X0], params)
            c0 = time.process_time()
            try:
                sim.advance(t)
                X = sim.state.X[0]
            except SimulationError:
                X = None
            cpus.append(time.process_time() - c0)
            if X is None or not np.all(np.isfinite(X)):
                break  # unstable: no point in timing it again
        cpu = float(np.median(cpus))
        e = math.inf if X is None or not np.all(np.isfinite(X)) else float(np.abs(X - ref).max())
        stable = e < UNSTABLE
        label = params.dt if scheme == "explicit" else knob
        es = float(curve_distance(X, ref).max()) if stable else math.inf
        if stable:
            rows[scheme].append((label, cpu, e))
            shape_rows[scheme].append((label, cpu, es))
            if scheme == "explicit":
                explicit_X[knob] = X.copy()
        da, dl = sim.drift() if stable else (math.nan, math.nan)
        kind = scheme + (" (fixed)" if scheme == "explicit" else " (adaptive)")
        errs = f"{e:9.2e} {es:9.2e}" if stable else "unstable  unstable "
        print(f"{kind:>22} {label:9.2e} {sim.steps:6d} {sim.rejected:4d} {cpu:8.3f} "
              f"{errs} {da:10.2e} {dl:11.2e}", flush=True)
    if 0.5 in explicit_X and 0.25 in explicit_X:
        # the explicit runs' own first-order extrapolation: an independent check of ref
        rich = 2 * explicit_X[0.25] - explicit_X[0.5]
        print(f"  explicit Richardson (dt x0.5, x0.25) against the reference: "
              f"{np.abs(rich - ref).max():.1e} R0")
    out = {}
    for measure, r in (("node", rows), ("shape", shape_rows)):
        print(f"  -- {measure} error")
        for s in ("sbdf2", "semi-implicit"):
            out[f"{s} ({measure})"] = equal_error(r, s)
    return out


def relaxation_bound(lam, n=32, correct_area=False):
    X0 = outline.ellipse(n, reduced=0.65, angle_deg=0)
    sim = Simulation(Model(viscosity_ratio=lam, **FREE), [X0],
                     StepParams(dt=1e-3, tol=3e-6, correct_area=correct_area))
    c0 = time.process_time()
    sim.advance(2.0)
    cpu = time.process_time() - c0
    da, dl = sim.drift()
    print(f"relaxation over 2 tau, lambda = {lam:g}, N = {n}, area correction "
          f"{'on' if correct_area else 'off'}: area drift {da:.2e}, perimeter "
          f"drift {dl:.2e} ({sim.steps} steps, {cpu:.1f} s CPU) -> "
          f"{'OK' if max(da, dl) <= 1e-5 else 'ABOVE 1e-5'}", flush=True)


def adaptive_main(repeat=3):
    """Adaptive SBDF2 on relaxation (2 tau) and the low-flow channel run (1 tau), N = 64."""
    c0 = time.process_time()
    X0 = outline.ellipse(64, reduced=0.65, angle_deg=0)
    tols = (1e-5, 1e-6, 1e-7, 1e-8)
    res = {"relaxation 2 tau": adaptive_sweep("relaxation at rest, lambda = 1", Model(**FREE),
                                              X0, 2.0, tols, h_ref=2.5e-4, repeat=repeat)}
    Xc = outline.ellipse(64, reduced=0.65, angle_deg=90, center=(5.0, 0.0))
    res["channel 1 tau"] = adaptive_sweep(
        "channel, 0.5 mm/s (Ca = 11.25), lambda = 5", Model(viscosity_ratio=5.0, vmax=11.25),
        Xc, 1.0, tols, h_ref=5e-4, repeat=repeat)
    print("\nsummary (adaptive, speed-up at equal error against explicit Euler, target >= 10x):")
    for k, by_scheme in res.items():
        for scheme, v in by_scheme.items():
            if v:
                print(f"  {k:16s} {scheme:>21s}: {min(v):.1f}x to {max(v):.1f}x")
    print(f"total CPU {time.process_time() - c0:.0f} s")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="N = 32, shorter runs (< 1 min)")
    ap.add_argument("--adaptive", action="store_true",
                    help="only the adaptive-step comparison (N = 64, 2 tau / 1 tau; ~6 min)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="--adaptive: CPU time = median of this many runs (default 3)")
    args = ap.parse_args()
    if args.adaptive:
        adaptive_main(args.repeat)
        return
    n = 32 if args.quick else 64
    c0 = time.process_time()
    X0 = outline.ellipse(n, reduced=0.65, angle_deg=0)
    t = 0.1 if args.quick else 0.2
    dts = [2e-2, 1e-2, 5e-3, 2.5e-3]
    res = {"relaxation": sweep("relaxation at rest, lambda = 1", Model(**FREE), X0, t, dts,
                               h_ref=2e-4 if args.quick else 1e-4)}
    for nc in (n,) if args.quick else (n, 96):
        Xc = outline.ellipse(nc, reduced=0.65, angle_deg=90, center=(5.0, 0.0))
        res[f"channel N={nc}"] = sweep(
            "channel, 0.5 mm/s (Ca = 11.25), lambda = 5", Model(viscosity_ratio=5.0, vmax=11.25),
            Xc, t / 2, [2e-2, 1e-2, 5e-3, 2.5e-3, 1.25e-3], h_ref=2e-4 if args.quick else 1e-4)
    print("\nsummary (speed-up at equal error against explicit Euler, target >= 10x):")
    for k, by_scheme in res.items():
        for scheme, v in by_scheme.items():
            if v:
                print(f"  {k:14s} {scheme:>13s}: {min(v):.1f}x to {max(v):.1f}x")
    if not args.quick:
        for lam in (1.0, 5.0):
            relaxation_bound(lam)
        relaxation_bound(1.0, correct_area=True)  # run_case's default
    print(f"total CPU {time.process_time() - c0:.0f} s")


if __name__ == "__main__":
    main()
