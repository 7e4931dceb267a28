"""``rbcvision simulate --paper``: the paper's sweep of vesicle pairs.

Two vesicles (R0 = 3 um, reduced area 0.65, inner viscosity 5 mPa s) between walls
12 um apart, for BS, BS+Dex70 and BS+Dex150 at six centreline velocities, run
until steady (or the cap). The pair starts close (gap ``start_gap_um``), inside
the Lennard-Jones range, so an adhering pair either stays or comes apart.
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

import pandas as pd

from .config import SimConfig

log = logging.getLogger(__name__)

PAPER_SOLUTIONS = ("BS", "BS+Dex70", "BS+Dex150")
PAPER_VELOCITIES = (0.5, 1.0, 2.5, 3.5, 10.0, 20.0)
COLUMNS = ("solution", "vmax_mm_s", "gap_um", "adhering", "steady", "velocity_front_mm_s",
           "velocity_back_mm_s", "t_end_s", "steps", "wall_s", "stopped")


def paper_case(solution: str, vmax_mm_s: float, *, start_gap_um: float = 0.6,
               boxes: float = 6.0, points: int | None = None,
               tolerance: float = 2e-3) -> SimConfig:
    """Config of one sweep case.

    ``points``: nodes per vesicle; default 48 without adhesion and 96 with it —
    an adhering membrane bends over sqrt(kappa / 2W) = 0.08-0.13 R0 at the edge of
    the contact, which 48 nodes (0.16 R0 apart) cannot resolve at 10-20 mm/s
    (docs/simulator.md).

    ``boxes``: the run lasts the time the centreline flow needs to cross the
    60 um box that many times (at least 0.15 s at 0.5 mm/s would be too short
    for shapes; see docs/simulator.md), stopping earlier once steady.
    """
    from .outline import ellipse_axes

    if points is None:
        points = 48 if solution == "BS" else 96
    _, b = ellipse_axes(0.65, 3.0)  # half-thickness along the flow, long axis across
    x0 = 15.0
    t_end = boxes * 60.0e-3 / vmax_mm_s
    save = t_end / 60
    return SimConfig.from_dict({
        "solution": solution,
        "channel": {"vmax_mm_s": vmax_mm_s},
        "vesicle": [{"x_um": x0}, {"x_um": x0 + 2 * b + start_gap_um}],
        "run": {"t_end_s": t_end, "save_every_s": save, "until_steady": True,
                "points_per_vesicle": points, "tolerance": tolerance},
    })


def _run_one(args):
    solution, v, out, kw = args
    from .run import run_case, write_outputs

    cfg = paper_case(solution, v, **kw)
    res = run_case(cfg)
    write_outputs(res, Path(out) / f"{solution.replace('+', '_')}_{v:g}mm_s")
    s = res.summary
    gap = s["gaps_um"][0] if s["gaps_um"] else math.nan
    vel = [ves["velocity_mm_s"] for ves in s["vesicles"]]
    zero_force_um = cfg.adhesion.zero_force_nm * 1e-3
    row = {"solution": solution, "vmax_mm_s": v, "gap_um": gap,
           "adhering": bool(gap < 2 * zero_force_um), "steady": s["steady"],
           "velocity_front_mm_s": max(vel), "velocity_back_mm_s": min(vel),
           "t_end_s": s["t_end_s"], "steps": s["steps"], "wall_s": s["wall_s"],
           "stopped": s["stopped"] or ""}
    return row, res


def run_paper(out, *, workers: int | None = None, quick: bool = False,
              solutions=PAPER_SOLUTIONS, velocities=PAPER_VELOCITIES, mapper=None,
              **case_kw):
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

    Returns
    -------
    DataFrame
        The rows of ``paper_pairs.csv``; a case that failed has its reason in
        ``stopped`` and NaN numbers.
    """
    from ..outputs import write_table
    from .plot import plot_paper_grid

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if quick:
        case_kw.setdefault("boxes", 0.5)
        case_kw.setdefault("points", 32)
    workers = workers or min(2, os.cpu_count() or 1)
    jobs = [(s, v, str(out), case_kw) for s in solutions for v in velocities]
    # slowest (adhering, low velocity) first so the two workers finish together
    jobs.sort(key=lambda j: (j[0] == "BS", j[1]))
    t0 = time.perf_counter()
    rows, results = [], {}
    if mapper is not None:
        for job, value in zip(jobs, mapper(_run_one, jobs), strict=True):
            if isinstance(value, str):  # the case failed: keep its reason
                rows.append({"solution": job[0], "vmax_mm_s": job[1], "gap_um": math.nan,
                             "adhering": False, "steady": False, "stopped": value})
                continue
            row, res = value
            rows.append(row)
            results[(row["solution"], row["vmax_mm_s"])] = res
    elif workers > 1:
        import multiprocessing as mp

        # spawn: a fresh interpreter per worker; the solver limits BLAS to one thread
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            for row, res in pool.map(_run_one, jobs):
                rows.append(row)
                results[(row["solution"], row["vmax_mm_s"])] = res
    else:
        for job in jobs:
            row, res = _run_one(job)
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
