"""Whole paper cases of an adhered pair at several adhesion step factors.

Does a larger ``lj_step_factor_implicit`` keep the answer of the paper sweep's adhered
cases? For each factor this runs one case as the sweep does (``run_case`` of
``paper_case``: N = 96, tol 2e-3, until steady or separating from 2 tau on, 40 tau cap)
from the same adhered start: the vesicle relaxed alone at ``--shape-v`` mm/s, two copies
nested :data:`rbcvision.synth.library.ADHESION_START_UM` apart (as the sweep's
continuation, a pair adhered at a lower flow meeting the case's flow). Prints, per
factor: state, tau at the stop, steps, CPU s, the gap at the end (um and / h0), its rate
over the last fifth, area and perimeter drift, and the change of the gap against the
next smaller factor given (the time-step convergence when the factors double).

``--contact EPS`` runs instead the stability test's Dex150 contact pair
(`test_dex150_pair_at_contact_stays_adhered_for_two_tau`: N = 48, 8 R0 box, 1 mm/s,
2 tau) at pair depth EPS (270: the test's; 1051.5: the sweep's calibrated Dex150) and
prints the quantities it bounds (gap / h0, area and perimeter drift).

    python benchmarks/sim_step_factor.py --solution BS+Dex70 --v 10 --factor 16 4
        [--shape-v 1] [--shape-cache NPY] [--start-dir CASE_DIR] [--t-end TAU]
        [--contact EPS]

``--start-dir``: start from the last saved pair of a sweep case's output folder instead
(the sweep's own continuation, e.g. the 3.5 mm/s case's folder for the 10 mm/s case).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from rbcvision.sim import forces
from rbcvision.sim.paper import paper_case
from rbcvision.sim.run import Case, build_case, relaxed_outline, run_case


@dataclass
class FactorCase(Case):
    """A case whose step controls take the given adhesion step factor."""

    factor: float = 4.0

    def step_params(self):
        return replace(super().step_params(), lj_step_factor_implicit=self.factor)


def adhered_start(solution: str, shape_v: float, cache: str | None) -> list[np.ndarray]:
    """The nested adhered pair (outlines in um) of ``solution`` relaxed at ``shape_v``."""
    from rbcvision.synth.library import ADHESION_START_UM, nested_pair

    case = build_case(paper_case(solution, shape_v))
    if cache and Path(cache).is_file():
        shape = np.load(cache)
    else:
        shape = relaxed_outline(case.model, case.config.run.points_per_vesicle)
        shape = shape * case.scales.r0_um
        if cache:
            np.save(cache, shape)
    return [np.column_stack([ves["outline_x_um"], ves["outline_y_um"]]) + [15.0, 0.0]
            for ves in nested_pair(shape, ADHESION_START_UM)]


def run_factor(solution: str, v: float, start, factor: float, t_end_tau: float = 40.0) -> dict:
    base = build_case(paper_case(solution, v, start=start, t_end_tau=t_end_tau))
    case = FactorCase(base.config, base.model, base.outlines, base.scales, factor=factor)
    res = run_case(case)
    s = res.summary
    gaps = _gap_series(res, case)
    sep_um = 2 * case.config.adhesion.zero_force_nm * 1e-3
    apart = gaps[gaps[:, 1] > sep_um]
    h0_um = forces.lj_line_equilibrium(case.model.sig) * case.scales.r0_um
    gap = s["gaps_um"][0] if s["gaps_um"] else float("nan")
    return {"factor": factor, "state": s["state"], "tau": s["t_end_s"] / s["tau_s"],
            "steps": s["steps"], "rejected": s["rejected_steps"], "cpu_s": s["cpu_s"],
            "gap_um": gap, "gap_h0": gap / h0_um,
            "rate_um_s": s["gap_rate_um_s"][0] if s["gap_rate_um_s"] else float("nan"),
            "area_drift": s["area_drift"], "perimeter_drift": s["perimeter_drift"],
            "stopped": s["stopped"] or "",
            "breakup_tau": apart[0, 0] if len(apart) else float("nan"),
            "gap_at_tau": {t: float(np.interp(t, gaps[:, 0], gaps[:, 1]))
                           for t in (0.5, 1, 1.5, 2, 2.5, 3, 5, 10) if t <= gaps[-1, 0]}}


def _gap_series(res, case) -> np.ndarray:
    """(t in tau, gap in um) of the first pair at every save."""
    from rbcvision.sim.run import pair_gaps

    r0, rows = case.scales.r0_um, []
    for t_s, frame in res.outlines.groupby("t_s"):
        xy = [g[["x_um", "y_um"]].to_numpy() / r0 for _, g in frame.groupby("vesicle")]
        rows.append((t_s / case.scales.tau_s, pair_gaps(xy, case.model.period)[0] * r0))
    return np.array(rows)


def contact_pair(eps: float, factor: float, tau: float = 2.0) -> dict:
    """The stability test's Dex150 contact pair run ``tau`` at adhesion step ``factor``."""
    import time

    from rbcvision.sim import outline
    from rbcvision.sim.solver import Model, Simulation, StepParams

    sig = 0.48 / 2 ** (1 / 6) / 3.0
    _, b = outline.ellipse_axes(0.65)
    X = [outline.ellipse(48, reduced=0.65, angle_deg=90, center=(2.0, 0.0)),
         outline.ellipse(48, reduced=0.65, angle_deg=90, center=(2.0 + 2 * b + 1.1 * sig, 0.0))]
    m = Model(viscosity_ratio=5 / 1.8, vmax=40.5, eps=eps, sig=sig, period=8.0)
    sim = Simulation(m, X, StepParams(dt=1e-4, tol=2e-3, lj_step_factor_implicit=factor))
    c0 = time.process_time()
    sim.advance(tau)
    d = np.sqrt(((sim.state.X[0][:, None] - sim.state.X[1][None]) ** 2).sum(-1)).min()
    da, dl = sim.drift()
    return {"factor": factor, "steps": sim.steps, "rejected": sim.rejected,
            "cpu_s": time.process_time() - c0, "gap_h0": d / forces.lj_line_equilibrium(sig),
            "area_drift": da, "perimeter_drift": dl}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solution", default="BS+Dex70")
    ap.add_argument("--v", type=float, default=1.0, help="centreline velocity, mm/s")
    ap.add_argument("--factor", type=float, nargs="+", default=[16.0, 8.0, 4.0])
    ap.add_argument("--shape-v", type=float, default=1.0,
                    help="flow the single vesicle is relaxed at, mm/s")
    ap.add_argument("--shape-cache", metavar="NPY", help="keep the relaxed outline here")
    ap.add_argument("--t-end", type=float, default=40.0, help="cap of a case, tau")
    ap.add_argument("--start-dir", metavar="CASE_DIR",
                    help="start from this case folder's final pair (outlines.parquet)")
    ap.add_argument("--contact", type=float, metavar="EPS",
                    help="run the stability test's contact pair at this pair depth instead")
    a = ap.parse_args()
    if a.contact is not None:
        print(f"contact pair (N = 48, 8 R0 box, 2 tau), pair depth {a.contact:g}")
        print(f"{'factor':>6} {'steps':>6} {'rej':>4} {'cpu_s':>6} {'gap/h0':>7} "
              f"{'area':>8} {'perim':>8}", flush=True)
        for f in a.factor:
            r = contact_pair(a.contact, f)
            print(f"{f:6g} {r['steps']:6d} {r['rejected']:4d} {r['cpu_s']:6.1f} "
                  f"{r['gap_h0']:7.4f} {r['area_drift']:8.1e} {r['perimeter_drift']:8.1e}",
                  flush=True)
        return
    if a.start_dir:
        import pandas as pd

        from rbcvision.sim.paper import final_outlines

        class _Saved:  # final_outlines reads only .outlines
            outlines = pd.read_parquet(Path(a.start_dir) / "outlines.parquet")

        start, origin = final_outlines(_Saved), f"final pair of {Path(a.start_dir).name}"
    else:
        start = adhered_start(a.solution, a.shape_v, a.shape_cache)
        origin = f"nested, shape at {a.shape_v:g} mm/s"
    print(f"{a.solution} at {a.v:g} mm/s, adhered start ({origin}), N = 96")
    print(f"{'factor':>6} {'state':>11} {'tau':>5} {'steps':>6} {'rej':>4} {'cpu_s':>6} "
          f"{'gap_um':>8} {'gap/h0':>7} {'rate':>9} {'area':>8} {'perim':>8}", flush=True)
    rows = []
    for f in a.factor:
        r = run_factor(a.solution, a.v, start, f, a.t_end)
        rows.append(r)
        print(f"{f:6g} {r['state']:>11} {r['tau']:5.2f} {r['steps']:6d} {r['rejected']:4d} "
              f"{r['cpu_s']:6.0f} {r['gap_um']:8.4f} {r['gap_h0']:7.4f} {r['rate_um_s']:9.1e} "
              f"{r['area_drift']:8.1e} {r['perimeter_drift']:8.1e} {r['stopped']}", flush=True)
        at = ", ".join(f"{t} tau {g:.4f}" for t, g in r["gap_at_tau"].items())
        print(f"       gap beyond twice the zero-force distance from {r['breakup_tau']:.2f} "
              f"tau; gap (um) at {at}", flush=True)
    by_f = {r["factor"]: r for r in rows}
    for f in sorted(by_f):
        if f / 2 in by_f:
            d = by_f[f]["gap_um"] - by_f[f / 2]["gap_um"]
            print(f"gap({f:g}) - gap({f / 2:g}) = {d:+.4f} um ({d / by_f[f / 2]['gap_um']:+.2%})")


if __name__ == "__main__":
    main()
