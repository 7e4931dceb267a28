"""``rbcvision simulate --paper``: the paper's sweep of vesicle pairs.

Two vesicles (R0 = 3 um, reduced area 0.65, inner viscosity 5 mPa s) between walls
12 um apart, for BS, BS+Dex70 and BS+Dex150 at six centreline velocities, run
until steady (or the cap). An adhesive pair starts close (gap ``start_gap_um``),
inside the Lennard-Jones range, so it either stays or comes apart. A BS pair starts
from two relaxed copies at its stable hydrodynamic gap (the zero of the pair law,
:func:`hydrodynamic_start`): free BS pairs converge to it from either side, but over
500-30 000 tau (docs/simulator.md, "Separated pairs").
Writes ``paper_pairs.csv`` (solution, vmax_mm_s, gap_um, adhering, steady, ...),
``paper_simulations.png`` (the "stationary shapes" figure) and one folder per case.
"""

from __future__ import annotations

import logging
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import RbcVisionError
from .config import SOLUTIONS, SimConfig

log = logging.getLogger(__name__)

PAPER_SOLUTIONS = ("BS", "BS+Dex70", "BS+Dex150")
PAPER_VELOCITIES = (0.5, 1.0, 2.5, 3.5, 10.0, 20.0)
COLUMNS = ("solution", "vmax_mm_s", "gap_um", "adhering", "steady", "state", "gap_rate_um_s",
           "velocity_front_mm_s", "velocity_back_mm_s", "t_end_s", "steps", "wall_s", "cpu_s",
           "stopped", "start")
"""``state``: 'steady' (the 1 % test), 'separating' (a separated pair whose gap still
grows like log t on its way to the stable gap, hundreds of tau away, see
:func:`rbcvision.sim.run.is_separating`), 'not steady' (reached the cap) or 'stopped';
``gap_rate_um_s``: the gap's mean rate of change over the last fifth of the run."""


def paper_case(solution: str, vmax_mm_s: float, *, start_gap_um: float = 0.6,
               boxes: float | None = None, points: int | None = None,
               tolerance: float = 2e-3, start=None, t_end_tau: float = 40.0,
               steady_min_tau: float | None = 2.0, save_tau: float = 0.1) -> SimConfig:
    """Config of one sweep case.

    ``points``: nodes per vesicle, default 96 — an adhering membrane bends over
    sqrt(kappa / 2W) = 0.08-0.13 R0 at the edge of the contact, which 48 nodes
    (0.16 R0 apart) cannot resolve at 10-20 mm/s; and at 10 mm/s even a BS pair at
    N = 48 grew an instability and stopped (0.14 tau) where N = 96 runs at dt = 1e-2
    with drift 2e-6 (docs/simulator.md).

    ``t_end_tau``: a safety cap in ``tau = eta_out R0^3 / kappa``; a run stops when
    it is steady or separating (:func:`rbcvision.sim.run.is_separating`), which every
    case of the sweep reaches well before it (docs/simulator.md); ``boxes``, if
    given, replaces it by the time the centreline flow needs to cross the 60 um box
    that many times. ``save_tau``: interval of the saves (the steady test looks at
    them every 5 saves).

    ``start``: initial outlines, a sequence of ``(N, 2)`` arrays in um (x along
    the flow, y from the axis), e.g. the final pair of the previous velocity
    (continuation); by default two ellipses across the channel ``start_gap_um``
    apart.

    ``steady_min_tau``: shortest run that may be called steady (``run.steady_min_s``;
    None: the general rule of :func:`rbcvision.sim.run.run_case`).
    """
    from .outline import ellipse_axes

    if points is None:
        points = 96
    _, b = ellipse_axes(0.65, 3.0)  # half-thickness along the flow, long axis across
    eta_out = SOLUTIONS[solution][0]
    tau_s = eta_out * 1e-3 * (3.0e-6) ** 3 / 4e-19
    t_end = t_end_tau * tau_s if boxes is None else boxes * 60.0e-3 / vmax_mm_s
    save = min(save_tau * tau_s, t_end / 20)
    if start is None:
        vesicles = [{"x_um": 15.0}, {"x_um": 15.0 + 2 * b + start_gap_um}]
    else:
        # fold the pair back into the first box (x is unwrapped in the outputs)
        shift = 60.0 * math.floor(min(float(np.mean(xy[:, 0])) for xy in start) / 60.0)
        start = [np.column_stack([xy[:, 0] - shift, xy[:, 1]]) for xy in start]
        vesicles = [{"x_um": float(np.mean(xy[:, 0])), "y_um": float(np.mean(xy[:, 1])),
                     "outline_x_um": [float(v) for v in xy[:, 0]],
                     "outline_y_um": [float(v) for v in xy[:, 1]]} for xy in start]
    run = {"t_end_s": t_end, "save_every_s": save, "until_steady": True,
           "points_per_vesicle": points, "tolerance": tolerance}
    if steady_min_tau is not None:
        run["steady_min_s"] = steady_min_tau * tau_s
    return SimConfig.from_dict({
        "solution": solution,
        "channel": {"vmax_mm_s": vmax_mm_s},
        "vesicle": vesicles,
        "run": run,
    })


def final_outlines(result) -> list[np.ndarray]:
    """The last saved outline of every vesicle of a :class:`SimResult`, ``(N, 2)`` in um."""
    df = result.outlines
    last = df[df["t_s"] == df["t_s"].max()].sort_values(["vesicle", "node"])
    return [g[["x_um", "y_um"]].to_numpy() for _, g in last.groupby("vesicle")]


#: where the BS pair law is searched for its stable zero (um): 13.40-13.46 um at 0.5-3.5 mm/s
#: (benchmarks/sim_pair_potential.py)
BS_BRACKET_UM = (12.0, 15.0)


def hydrodynamic_start(solution: str, vmax_mm_s: float, *, points: int = 96,
                       bracket_um=BS_BRACKET_UM, tol_um: float = 0.02,
                       hold_tau: float = 6.0, shape_um: np.ndarray | None = None
                       ) -> tuple[list[np.ndarray], float]:
    """Two relaxed copies of one vesicle at the pair's stable gap, for a non-adhering case.

    The vesicle relaxes alone in the case's channel for 12 tau, from an ellipse across
    the channel (the parachute) or from ``shape_um``, an outline in um such as the
    previous velocity's, which skips the ellipse's start-up transient, slow at high
    flow (after 4 tau the 20 mm/s pair drifted off its zero, "separating"; after 12
    every BS case ends steady at its own zero; at 10 mm/s the continued shape's zero is
    13.60 um, a fresh one's 13.35: the two stationary shapes differ);
    :func:`rbcvision.sim.run.stable_gap` finds the gap
    where the held pair's relative velocity changes sign from repulsion to attraction
    (rates held for ``hold_tau``). Why not start from ellipses 0.6 um apart: the pair
    converges to the same gap, but in ~500 tau from inside and ~6000-30 000 tau from
    1.5 times it (the law's slope at the zero is only -1e-3 to -5e-3 per tau), and at
    0.5 mm/s a close start can leave the front vesicle on the elongated branch of the
    single-vesicle shapes, which outruns the back one (docs/simulator.md).

    Returns
    -------
    outlines : list of (N, 2) ndarray
        Back and front outline in um (x along the flow, y from the axis).
    gap_um : float
        The stable gap found.
    """
    from .run import build_case, pair_outlines, relaxed_outline, stable_gap

    case = build_case(paper_case(solution, vmax_mm_s, points=points))
    r0 = case.scales.r0_um
    if shape_um is None:
        shape = relaxed_outline(case.model, points)
    else:
        shape = relaxed_outline(case.model, points, start=np.asarray(shape_um) / r0)
    gap, _ = stable_gap(case.model, shape, bracket_um[0] / r0, bracket_um[1] / r0,
                        tol=tol_um / r0, t_end=hold_tau)
    return [x * r0 for x in pair_outlines(shape, gap, x0=15.0 / r0)], gap * r0


#: step tolerance of a chain's first case, started from two ellipses 0.6 um apart: at the
#: sweep's 2e-3 the start-up of the BS pair is not converged in the step (gap at 20 tau
#: 12.65 um, against 2.01 um at 2e-4 and 2.16 um with adaptive SBDF2 at 1e-5:
#: docs/simulator.md); the continued cases start from a relaxed pair
_START_TOLERANCE = 2e-4


def _run_one(args):
    solution, v, out, kw = args[:4]
    start = args[4] if len(args) > 4 else None
    from .run import run_case, write_outputs

    kw = dict(kw)
    bs_start, hold_tau = kw.pop("bs_start", "stable gap"), kw.pop("hold_tau", 6.0)
    start_kind = "continued" if start is not None else "ellipses"
    if bs_start == "stable gap" and SOLUTIONS[solution][1] == 0:
        # every velocity at its own stable gap: the continued pair would need hundreds of
        # tau to get back to it after the change of flow (docs/simulator.md)
        try:
            start, _ = hydrodynamic_start(
                solution, v, points=kw.get("points") or 96, hold_tau=hold_tau,
                shape_um=None if start is None else start[0])
            start_kind = "stable gap"
        except RbcVisionError as exc:  # no zero in the bracket at this flow
            log.warning("%s %g mm/s: %s; %s start", solution, v, exc, start_kind)
    if start is None:
        kw["tolerance"] = min(kw.get("tolerance", 2e-3), _START_TOLERANCE)
    cfg = paper_case(solution, v, start=start, **kw)
    res = run_case(cfg)
    write_outputs(res, Path(out) / f"{solution.replace('+', '_')}_{v:g}mm_s")
    s = res.summary
    gap = s["gaps_um"][0] if s["gaps_um"] else math.nan
    vel = [ves["velocity_mm_s"] for ves in s["vesicles"]]
    zero_force_um = cfg.adhesion.zero_force_nm * 1e-3
    row = {"solution": solution, "vmax_mm_s": v, "gap_um": gap,
           "adhering": bool(gap < 2 * zero_force_um), "steady": s["steady"],
           "state": s["state"],
           "gap_rate_um_s": s["gap_rate_um_s"][0] if s["gap_rate_um_s"] else math.nan,
           "velocity_front_mm_s": max(vel), "velocity_back_mm_s": min(vel),
           "t_end_s": s["t_end_s"], "steps": s["steps"], "wall_s": s["wall_s"],
           "cpu_s": s.get("cpu_s", math.nan), "stopped": s["stopped"] or "",
           "start": start_kind}
    return row, res


def _run_chain(args):
    """One solution's velocities in increasing order, each from the previous final pair.

    Continuation in velocity: does a pair adhered at the lower flow stay adhered
    when the flow is raised? It also skips the start-up of an ellipse across the
    channel meeting 10-20 mm/s (steps of ~1e-6 tau, docs/simulator.md). A case
    that stopped early does not seed the next one (the last good pair does).
    """
    solution, velocities, out, kw = args
    done, start = [], None
    for v in sorted(velocities):
        row, res = _run_one((solution, v, out, kw, start))
        done.append((row, res))
        if not row["stopped"]:
            start = final_outlines(res)
    return done


def run_paper(out, *, workers: int | None = None, quick: bool = False,
              solutions=PAPER_SOLUTIONS, velocities=PAPER_VELOCITIES, mapper=None,
              continuation: bool = True, **case_kw):
    """Run the sweep in parallel and write the table and the figure into ``out``.

    Parameters
    ----------
    out : str or Path
    workers : int, optional
        Local worker processes (default: cores, at most 2); ignored with ``mapper``.
    quick : bool
        Short runs (a smoke test, not the paper's result).
    solutions, velocities : sequences
        The sweep.
    mapper : callable, optional
        ``mapper(fn, jobs) -> list`` running ``fn`` on every job elsewhere (e.g.
        on a dask cluster: :func:`rbcvision.batch.as_mapper`); each entry is
        ``fn(job)`` or the exception text of a case that failed. The simulator
        itself knows nothing of dask.
    continuation : bool
        Run each solution's velocities in increasing order, each case starting from
        the previous one's final pair (one job per solution; see :func:`_run_chain`).
        False: every case starts afresh (one job per case): from two ellipses, or a
        BS case from its stable gap (``bs_start``).
    **case_kw
        Passed to :func:`paper_case`, except ``bs_start`` ("stable gap", the default:
        every non-adhering case starts from :func:`hydrodynamic_start`, its vesicle
        relaxed from the previous case's; if no stable gap is bracketed at that flow,
        from the previous pair or ellipses as below; "ellipses": like the adhesive
        chains, from two ellipses ``start_gap_um`` apart, then continued) and
        ``hold_tau`` (the held-rate time of :func:`hydrodynamic_start`, default 6).

    Returns
    -------
    DataFrame
        The rows of ``paper_pairs.csv``; a case that failed has its reason in
        ``stopped`` and NaN numbers.
    """
    from ..files import write_table
    from .plot import plot_paper_grid

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if quick:
        case_kw.setdefault("boxes", 0.5)
        case_kw.setdefault("points", 32)
    workers = workers or min(2, os.cpu_count() or 1)
    if continuation:
        # one job per solution (its velocities in order), adhering solutions first
        jobs = [(s, tuple(velocities), str(out), case_kw) for s in solutions]
        jobs.sort(key=lambda j: j[0] == "BS")
        fn = _run_chain
    else:
        jobs = [(s, v, str(out), case_kw) for s in solutions for v in velocities]
        # slowest (adhering, low velocity) first so the two workers finish together
        jobs.sort(key=lambda j: (j[0] == "BS", j[1]))
        fn = _run_one
    t0 = time.perf_counter()
    if mapper is not None:
        values = mapper(fn, jobs)
    elif workers > 1 and len(jobs) > 1:
        import multiprocessing as mp

        # spawn: a fresh interpreter per worker; the solver limits BLAS to one thread
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            values = list(pool.map(fn, jobs))
    else:
        values = [fn(job) for job in jobs]
    rows, results = [], {}
    for job, value in zip(jobs, values, strict=True):
        if isinstance(value, str):  # the job failed: keep its reason for each of its cases
            for v in (job[1] if continuation else (job[1],)):
                rows.append({"solution": job[0], "vmax_mm_s": v, "gap_um": math.nan,
                             "adhering": False, "steady": False, "state": "stopped",
                             "stopped": value})
            continue
        for row, res in (value if continuation else [value]):
            rows.append(row)
            results[(row["solution"], row["vmax_mm_s"])] = res
    table = pd.DataFrame(rows, columns=list(COLUMNS))
    table = table.sort_values(["solution", "vmax_mm_s"], key=_solution_order).reset_index(
        drop=True)
    write_table(table, out / "paper_pairs.csv")
    plot_paper_grid(results, out / "paper_simulations.png", solutions=list(solutions),
                    velocities=list(velocities), width_um=12.0)
    log.info("paper sweep: %d cases in %.0f s", len(rows), time.perf_counter() - t0)
    return table


def _solution_order(col):
    if col.name == "solution":
        return col.map({s: i for i, s in enumerate(PAPER_SOLUTIONS)})
    return col


def break_velocity(table: pd.DataFrame, solution: str) -> float:
    """Lowest velocity of the sweep at which ``solution``'s pair is not adhering (nan: never)."""
    sub = table[(table["solution"] == solution) & ~table["adhering"]]
    return float(sub["vmax_mm_s"].min()) if not sub.empty else math.nan
