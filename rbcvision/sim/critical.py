"""The break-up velocity of an adhering pair, by bisection in the centreline velocity.

A trial runs one pair of the paper's sweep (:func:`rbcvision.sim.paper.paper_case`) at
one velocity from a given start until it is steady or separating, and asks whether it
ends adhering (the membranes' closest distance below twice the zero-force distance:
not the gap on the axis, which a cup-shaped rear in contact off the axis leaves wide).
The bisection is geometric:
``lo`` adheres, ``hi`` does not, until ``hi / lo <= (1 + rel)^2``; the break-up
velocity is then ``sqrt(lo hi)`` to within ``rel``. Starting from an adhered pair
gives the velocity at which a contact is torn apart; starting from a pair just
beyond the adhering distance, the velocity below which two separated cells come
into contact (the difference is the hysteresis). Writes ``critical_trials.csv``,
``critical_scan.csv`` and ``critical_scan.png`` (docs/simulator.md, "Break-up
velocity").
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import RbcVisionError

log = logging.getLogger(__name__)

#: the paper's simulations (Claveria et al. 2016, "Numerical"): highest velocity with
#: an adhered pair and lowest with a separated one (mm/s)
PAPER_THRESHOLDS = {"BS+Dex70": (2.5, 3.5), "BS+Dex150": (10.0, 20.0)}

TRIAL_COLUMNS = ("solution", "points", "eps_scale", "sig_scale", "start", "vmax_mm_s",
                 "gap_um", "closest_um", "adhering", "state", "gap_rate_um_s", "t_end_s",
                 "steps", "cpu_s", "stopped")
SCAN_COLUMNS = ("solution", "points", "eps_scale", "sig_scale", "start", "adhered_mm_s",
                "separated_mm_s", "critical_mm_s", "half_width_rel", "trials", "cpu_s", "note")


@dataclass(frozen=True)
class ScanSetting:
    """One bisection: which solution, resolution, scaled adhesion and start."""

    solution: str = "BS+Dex70"
    """'BS+Dex70' or 'BS+Dex150'."""
    points: int = 64
    """Nodes per vesicle."""
    eps_scale: float = 1.0
    """Factor on the solution's surface energy epsilon."""
    sig_scale: float = 1.0
    """Factor on the zero-force distance (480 nm)."""
    start: str = "adhered"
    """'adhered' (a pair in contact) or 'separated' (the same shapes moved apart to
    ``SEPARATED_GAP`` times twice the zero-force distance)."""


#: the separated start's gap in units of the adhering threshold (twice the zero-force
#: distance): just beyond it, still inside the force's cut-off (2.5 sigma = 2.23 x 480 nm)
SEPARATED_GAP = 1.05


def trial_config(setting: ScanSetting, vmax_mm_s: float, start_um, *, t_end_tau: float = 20.0,
                 steady_min_tau: float = 2.0, tolerance: float = 2e-3):
    """The :class:`SimConfig` of one trial (the sweep's case with the scaled adhesion)."""
    from .config import SOLUTIONS
    from .paper import paper_case

    if setting.solution not in SOLUTIONS or SOLUTIONS[setting.solution][1] == 0:
        raise RbcVisionError(f"a break-up scan needs an adhering solution, got "
                             f"{setting.solution!r}")
    cfg = paper_case(setting.solution, vmax_mm_s, start=start_um, points=setting.points,
                     tolerance=tolerance, t_end_tau=t_end_tau, steady_min_tau=steady_min_tau)
    ad = dataclasses.replace(cfg.adhesion,
                             epsilon_uJ_m2=cfg.adhesion.epsilon_uJ_m2 * setting.eps_scale,
                             zero_force_nm=cfg.adhesion.zero_force_nm * setting.sig_scale)
    cfg = cfg.replace(adhesion=ad)
    cfg.validate()
    return cfg


def separated_start(pair_um, gap_um: float) -> list[np.ndarray]:
    """The two outlines with the front one moved along the flow to ``gap_um`` from the back."""
    from ..geometry import min_distance

    back, front = sorted(pair_um, key=lambda xy: float(np.mean(xy[:, 0])))
    # the gap along the axis is where the front one's rear meets the back one's nose;
    # shift until the closest distance is the requested gap (monotonic in the shift)
    for _ in range(4):
        front = front + np.array([gap_um - min_distance(back, front), 0.0])
    return [back, front]


def trial_start(setting: ScanSetting, pair_um) -> list[np.ndarray]:
    """The start of ``setting``'s trials from an adhered pair ``pair_um`` (um) of the
    unscaled potential.

    Separated start: the front vesicle moved to :data:`SEPARATED_GAP` times the
    adhering threshold (which scales with ``sig_scale``). Adhered start: the pair as
    it is, or with ``sig_scale`` its closest distance scaled alike, so that it starts
    at the same place in the scaled well (left at the unscaled distance, a pair at
    ``sig_scale`` 1.25 starts inside the repulsive wall and one at 0.8 away from the
    well's bottom: every such trial stopped at once).
    """
    from ..geometry import min_distance

    if setting.start == "separated":
        return separated_start(pair_um, SEPARATED_GAP * 2 * 0.48 * setting.sig_scale)
    if setting.sig_scale == 1:
        return list(pair_um)
    back, front = sorted(pair_um, key=lambda xy: float(np.mean(xy[:, 0])))
    return separated_start(pair_um, min_distance(back, front) * setting.sig_scale)


def run_trial(setting: ScanSetting, vmax_mm_s: float, start_um, **kw) -> tuple[dict, list]:
    """Run one trial; returns its row of ``critical_trials.csv`` and the final outlines (um)."""
    from .paper import final_outlines
    from .run import run_case

    cfg = trial_config(setting, vmax_mm_s, start_um, **kw)
    res = run_case(cfg)
    return trial_row(setting, vmax_mm_s, res), final_outlines(res)


def trial_row(setting: ScanSetting, vmax_mm_s: float, res) -> dict:
    """The row of ``critical_trials.csv`` of a finished trial's :class:`SimResult`.

    ``gap_um`` is the gap on the axis (the sweep's, the paper's I); ``closest_um`` the
    closest distance of the two final outlines, which decides ``adhering``.
    """
    from ..geometry import min_distance
    from .paper import final_outlines

    cfg, s = res.config, res.summary
    gap = s["gaps_um"][0] if s["gaps_um"] else math.nan
    pair = final_outlines(res)
    closest = float(min_distance(*pair)) if len(pair) == 2 else math.nan
    row = {**dataclasses.asdict(setting), "vmax_mm_s": vmax_mm_s, "gap_um": gap,
           "closest_um": closest,
           "adhering": bool(closest < 2 * cfg.adhesion.zero_force_nm * 1e-3),
           "state": s["state"],
           "gap_rate_um_s": s["gap_rate_um_s"][0] if s["gap_rate_um_s"] else math.nan,
           "t_end_s": s["t_end_s"], "steps": s["steps"], "cpu_s": s.get("cpu_s", math.nan),
           "stopped": s["stopped"] or ""}
    log.info("%s %g mm/s: gap %.3f um (closest %.3f), %s", setting, vmax_mm_s, gap, closest,
             s["state"])
    return row


def bisect_break_up(setting: ScanSetting, start_um, lo: float, hi: float, *, rel: float = 0.1,
                    v_min: float = 0.25, v_max: float = 80.0, trial=run_trial, **kw
                    ) -> tuple[dict, list[dict]]:
    """Bracket and bisect the velocity where ``setting``'s pair stops adhering.

    Parameters
    ----------
    setting : ScanSetting
    start_um : sequence of (N, 2) ndarray
        The adhered pair every trial starts from (um; re-sampled to ``setting.points``),
        moved for ``setting``'s start and sigma first (:func:`trial_start`).
    lo, hi : float
        First guesses (mm/s) of an adhering and a separating velocity; widened by 2x
        (within ``v_min``..``v_max``) if they do not bracket.
    rel : float
        Half-width of the final bracket, relative (0.1: +-10 %).
    trial : callable
        ``trial(setting, v, start_um, **kw) -> (row, outlines)`` (default :func:`run_trial`).

    Returns
    -------
    scan : dict
        The row of ``critical_scan.csv``: ``adhered_mm_s`` and ``separated_mm_s`` (the
        final bracket; NaN where the limits were reached without finding that side),
        ``critical_mm_s = sqrt(adhered separated)``.
    trials : list of dict
        Every trial's row, in the order run.
    """
    start_um = trial_start(setting, start_um)
    trials, note = [], ""

    def adheres(v):
        row, _ = trial(setting, v, start_um, **kw)
        trials.append(row)
        if row["stopped"]:
            raise _Stopped(row["stopped"])
        return row["adhering"]

    a = b = math.nan
    try:
        while True:  # an adhering velocity
            if adheres(lo):
                a = lo
                break
            b, lo = lo, lo / 2
            if lo < v_min:
                note = f"separates at every velocity tried down to {b:g} mm/s"
                break
        if not math.isnan(a):
            if math.isnan(b) or b > hi:
                while True:  # a separating velocity
                    if not adheres(hi):
                        b = hi
                        break
                    a, hi = hi, hi * 2
                    if hi > v_max:
                        note = f"adheres at every velocity tried up to {a:g} mm/s"
                        break
            while not math.isnan(b) and b / a > (1 + rel) ** 2:
                mid = math.sqrt(a * b)
                if adheres(mid):
                    a = mid
                else:
                    b = mid
    except _Stopped as exc:
        note = f"a trial stopped: {exc}"
    crit = math.sqrt(a * b) if not (math.isnan(a) or math.isnan(b)) else math.nan
    scan = {**dataclasses.asdict(setting), "adhered_mm_s": a, "separated_mm_s": b,
            "critical_mm_s": crit,
            "half_width_rel": math.sqrt(b / a) - 1 if not math.isnan(crit) else math.nan,
            "trials": len(trials), "cpu_s": float(sum(r["cpu_s"] for r in trials)),
            "note": note}
    return scan, trials


class _Stopped(Exception):
    pass


def adhered_start(solution: str, *, points: int = 64, vmax_mm_s: float = 1.0,
                  t_end_tau: float = 20.0) -> list[np.ndarray]:
    """An adhered pair of ``solution``: the sweep's first case (two ellipses 0.6 um apart)."""
    from .paper import _START_TOLERANCE, final_outlines, paper_case
    from .run import run_case

    res = run_case(paper_case(solution, vmax_mm_s, points=points, tolerance=_START_TOLERANCE,
                              t_end_tau=t_end_tau))
    gap = res.summary["gaps_um"][0]
    if res.summary["stopped"] or gap >= 0.96:
        raise RbcVisionError(f"{solution} at {vmax_mm_s:g} mm/s did not give an adhered pair "
                             f"(gap {gap:.3g} um, {res.summary['stopped'] or 'not stopped'}); "
                             "start the scan from a lower velocity")
    return final_outlines(res)


def sweep_pair(sweep, solution: str, vmax_mm_s: float = 1.0) -> list[np.ndarray]:
    """Final outlines (um) of one case of a ``--paper`` output folder."""
    path = Path(sweep) / f"{solution.replace('+', '_')}_{vmax_mm_s:g}mm_s" / "outlines.parquet"
    if not path.is_file():
        raise RbcVisionError(f"no {path}; give the --out folder of 'rbcvision simulate "
                             "--paper'")
    df = pd.read_parquet(path)
    last = df[df["t_s"] == df["t_s"].max()].sort_values(["vesicle", "node"])
    return [g[["x_um", "y_um"]].to_numpy() for _, g in last.groupby("vesicle")]


def run_scan(out, settings, starts, *, guesses=None, rel: float = 0.1, trial=run_trial,
             **kw) -> pd.DataFrame:
    """Bisect every setting, writing the two tables and the figure into ``out``.

    Parameters
    ----------
    out : str or Path
    settings : sequence of ScanSetting
    starts : mapping
        ``solution -> outlines (um)`` of an adhered pair (:func:`adhered_start`).
    guesses : mapping, optional
        ``ScanSetting or solution -> (lo, hi)``, the first bracket in mm/s (a setting's
        own entry first); default the paper's thresholds.
    **kw
        Passed to every trial (:func:`trial_config`).

    Returns
    -------
    DataFrame
        The rows of ``critical_scan.csv`` (columns ``SCAN_COLUMNS``).
    """
    from ..files import write_table

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    guesses = {**PAPER_THRESHOLDS, **(guesses or {})}
    scans, trials = [], []

    def logged(*args, **trial_kw):
        # every trial written as it ends: a long scan can be read while it runs
        row, outlines = trial(*args, **trial_kw)
        trials.append(row)
        write_table(pd.DataFrame(trials, columns=list(TRIAL_COLUMNS)),
                    out / "critical_trials.csv")
        return row, outlines

    for setting in settings:
        lo, hi = guesses.get(setting, guesses[setting.solution])
        scan, _ = bisect_break_up(setting, starts[setting.solution], lo, hi, rel=rel,
                                  trial=logged, **kw)
        scans.append(scan)
        write_table(pd.DataFrame(scans, columns=list(SCAN_COLUMNS)), out / "critical_scan.csv")
    table = pd.DataFrame(scans, columns=list(SCAN_COLUMNS))
    plot_scan(pd.DataFrame(trials, columns=list(TRIAL_COLUMNS)), table,
              out / "critical_scan.png")
    return table


def plot_scan(trials: pd.DataFrame, scans: pd.DataFrame, path) -> None:
    """Steady gap against vmax per solution, the paper's thresholds shaded."""
    from matplotlib.figure import Figure

    sols = [s for s in PAPER_THRESHOLDS if s in set(trials["solution"])] or list(PAPER_THRESHOLDS)
    fig = Figure(figsize=(5.0 * len(sols), 3.6))
    for k, sol in enumerate(sols):
        ax = fig.add_subplot(1, len(sols), k + 1)
        sub = trials[trials["solution"] == sol]
        for key, g in sub.groupby(["points", "eps_scale", "sig_scale", "start"]):
            n, es, ss, start = key
            label = f"N={n}" + (f" eps x{es:g}" if es != 1 else "") + (
                f" sig x{ss:g}" if ss != 1 else "") + f", {start}"
            g = g.sort_values("vmax_mm_s")
            done = g["stopped"].fillna("").astype(str) == ""
            line = ax.plot(g.loc[done, "vmax_mm_s"], g.loc[done, "gap_um"],
                           "o" if start == "adhered" else "s", ms=4,
                           mfc="none" if start == "separated" else None, label=label)
            if (~done).any():  # a run that stopped: its gap at the stop, crossed
                ax.plot(g.loc[~done, "vmax_mm_s"], g.loc[~done, "gap_um"], "x", ms=7,
                        color=line[0].get_color(), label=label + ", stopped")
        lo, hi = PAPER_THRESHOLDS[sol]
        ax.axvspan(lo, hi, color="0.85", zorder=0, label="paper: adhered <-> separated")
        ax.axvline(lo, color="tab:green", lw=1)
        ax.axvline(hi, color="tab:red", lw=1)
        ax.axhline(0.96, color="k", lw=0.8, ls=":", label="adhering threshold 0.96 um")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("centreline velocity vmax (mm/s)")
        ax.set_ylabel("gap at the end of the trial (um)")
        ax.set_title(sol, fontsize=9)
        ax.legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
