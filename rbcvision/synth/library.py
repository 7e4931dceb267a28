"""What a virtual experiment needs to know about cells at one flow condition.

A :class:`Condition` holds, for one solution and mean cell velocity, the
steady outline of a cell, its span-wise position, the law by which two
neighbours approach or separate (:class:`~rbcvision.synth.train.PairLaw`) and
whether adhering pairs hold together. :func:`from_simulator` measures all of
it with the bundled vesicle simulator (cached on disk);
:func:`parametric` is a fast stand-in built from the renderer's parametric
shapes and numbers quoted in the paper, for tests and quick looks.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import RbcVisionError
from ..shapes import PARACHUTE, SLIPPER
from .train import PairLaw

#: Twice the Lennard-Jones zero-force distance: a simulated pair with a smaller
#: surface gap counts as adhering (virtual-experiment issue).
ADHERING_GAP_UM = 2 * 0.48
#: Span-wise position of off-centre slippers at 1000 mbar, Claveria et al. 2016
#: ("Span wise positions": 1.45 +- 0.35 um from the axis).
PAPER_SLIPPER_OFFSET_UM = 1.45


@dataclass(frozen=True)
class Condition:
    """Cells at one (solution, velocity).

    Parameters
    ----------
    solution : str
    v_mean_um_s : float
        Mean cell velocity.
    outline_x_um, outline_y_um : tuple of float
        Steady outline of a single cell, centroid at 0, ``x`` downstream,
        ``y`` towards positive offset.
    shape : str
        Its label (parachute, slipper, bullet, round).
    offset_um : float
        Steady distance of the centroid from the axis (cells take either side).
    law : PairLaw
        Relative velocity of neighbours against their surface gap.
    adhered_clearance_um : float
        Axial clearance of an adhering pair (NaN when adhesion is off).
    source : str
        "simulator" or "parametric".
    cost_cpu_s : float
        CPU seconds the simulator runs took (NaN for parametric conditions).
    points : int
        Nodes per vesicle of those runs (0 for parametric conditions).
    """

    solution: str
    v_mean_um_s: float
    outline_x_um: tuple[float, ...]
    outline_y_um: tuple[float, ...]
    shape: str
    offset_um: float
    law: PairLaw
    adhered_clearance_um: float
    source: str
    cost_cpu_s: float = math.nan
    points: int = 0

    @property
    def outline_um(self) -> np.ndarray:
        return np.c_[self.outline_x_um, self.outline_y_um]

    @property
    def length_um(self) -> float:
        return float(np.ptp(self.outline_x_um))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["law"] = asdict(self.law)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Condition:
        d = dict(d)
        law = d.pop("law")
        law = PairLaw(tuple(law["gap_um"]), tuple(law["rate_um_s"]),
                      float(law["contact_um"]), bool(law["adhesive"]))
        for name in ("adhered_clearance_um", "cost_cpu_s"):  # JSON writes NaN as null
            if name in d and d[name] is None:
                d[name] = math.nan
        return cls(law=law, **{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def parametric(solution: str, v_mean_um_s: float) -> Condition:
    """A stand-in condition from parametric shapes (no simulation).

    Parachutes on the axis below 5 mm/s, slippers 1.45 um off the axis above
    (the paper's observation at 1000 mbar); a pair law that holds neighbours at
    3 um and is screened over the channel's 2.85 um e-fold length; adhesion on
    for the dextran solutions below the paper's simulated break-up velocities
    (3.5 mm/s for Dex70, 20 mm/s for Dex150). Every number here is an
    assumption for tests; the simulator supplies the real ones.
    """
    from ..render.shapes import default_shape

    fast = v_mean_um_s > 5000
    kind = SLIPPER if fast else PARACHUTE
    xy = default_shape(kind).outline(64)
    rate_scale = 0.004 * v_mean_um_s  # um/s per um of gap mismatch
    gaps = np.array([0.0, 0.5, 1, 2, 3, 4, 6, 8, 11, 15])
    rates = rate_scale * (3.0 - gaps) * np.exp(-gaps / 2.85)
    rates[-1] = 0.0
    breaks = {"BS+Dex70": 3500.0, "BS+Dex150": 20000.0}
    adhesive = solution in breaks and v_mean_um_s < breaks[solution]
    law = PairLaw(tuple(gaps), tuple(rates), contact_um=0.05, adhesive=adhesive)
    return Condition(solution, float(v_mean_um_s), tuple(xy[:, 0]), tuple(xy[:, 1]), kind,
                     PAPER_SLIPPER_OFFSET_UM if fast else 0.0, law,
                     0.1 if adhesive else math.nan, "parametric")


# --- from the simulator ---------------------------------------------------------------

#: Nodes per vesicle of the simulator runs behind a condition. At 48 nodes the
#: 1000 mbar conditions (Ca ~ 200-400) blow up within 0.1-0.3 tau whether the
#: cell starts as an ellipse across or along the flow, or from a cell relaxed at
#: 2.5 mm/s ("velocity blew up", grid-scale modes, even with the simulator's
#: velocity filter); at 96 nodes (the simulator's paper sweep) they run.
SIM_POINTS = 96
#: Centreline velocity (mm/s) above which the single cell is first relaxed at
#: this velocity and then continued at the target (the start-up of an ellipse
#: meeting 10-20 mm/s needs steps of ~1e-6 tau; a relaxed cell takes ~1e-2).
RELAX_VMAX_MM_S = 2.5
#: Version of the recipe below; part of the cache key (bump when it changes).
RECIPE_VERSION = 6
#: Longest single-cell run (channel widths of travel) before it must be steady.
SINGLE_MAX_WIDTHS = 300
#: Start gaps (um) of the two-vesicle runs that measure the near side of the pair law.
PAIR_START_GAPS_UM = (0.3, 1.0, 2.5, 4.5, 7.0)
#: Gaps (um) at which the far side of the pair law is measured on a pair held at that
#: gap (:func:`rbcvision.sim.run.pair_rate`). A free pair crosses them far too slowly
#: to be followed (the 2D BS pair approaches its stable gap at 13.4 um over 500-30 000
#: tau; free runs of 60 channel widths of travel end below ~10 um), so the law binned
#: from free runs alone stopped on its repulsive side. Held at 1-2 um a pair is not
#: quasi-steady (the front vesicle keeps stretching) and at high flow it is 10-50x
#: dearer than from 8 um on, so the near side stays with the free runs.
HELD_GAPS_UM = (8.0, 10.0, 11.0, 12.0, 13.0, 14.0, 16.0, 18.0)
#: How long (tau) each held pair runs: its rate changes by < 1 % in the last tau from
#: 4 um on at 0.5-3.5 mm/s (docs/simulator.md, "Separated pairs").
HOLD_TAU = 6.0
#: Smallest axial clearance (um) at which the adhesion pair starts: for the
#: parachutes of the paper's dextran conditions the membranes are then ~0.47 um
#: apart, in the Lennard-Jones well (zero force at 0.48 um, cut-off 1.1 um);
#: at 0.3 um (0.24 apart, in the repulsive core) the Dex150 pair blew up at once.
ADHESION_START_UM = 0.65


def cache_dir() -> Path:
    """Where simulator-derived conditions are kept (``$RBCVISION_CACHE`` or ~/.cache)."""
    root = os.environ.get("RBCVISION_CACHE") or Path.home() / ".cache" / "rbcvision"
    return Path(root) / "synth"


def condition_key(solution: str, v_mean_um_s: float, *, points: int = SIM_POINTS) -> str:
    """Cache key of a simulator-derived condition: a digest of everything it depends on.

    The request (solution, velocity rounded to 1 nm/s, nodes), the recipe
    (:data:`RECIPE_VERSION`, :data:`RELAX_VMAX_MM_S`, :data:`PAIR_START_GAPS_UM`,
    :data:`HELD_GAPS_UM`, :data:`HOLD_TAU`),
    the simulator's physical constants for the solution and its time-stepping
    defaults (:class:`rbcvision.sim.StepParams`, e.g. ``filter_velocity``), and
    the source of :mod:`rbcvision.sim`, so an entry computed by another version
    of the simulator is never reused.
    """
    from ..sim import SOLUTIONS, StepParams

    inputs = {"solution": solution, "v_mean_um_s": round(float(v_mean_um_s), 3),
              "points": int(points), "recipe": RECIPE_VERSION, "relax_vmax": RELAX_VMAX_MM_S,
              "single_max": SINGLE_MAX_WIDTHS,
              "pair_gaps": PAIR_START_GAPS_UM, "held_gaps": HELD_GAPS_UM,
              "hold_tau": HOLD_TAU, "adhesion_start": ADHESION_START_UM,
              "physics": SOLUTIONS.get(solution),
              "step": asdict(StepParams()), "sim_source": _sim_source_digest()}
    return hashlib.sha256(json.dumps(inputs, sort_keys=True, default=str).encode()).hexdigest()


def cache_path(solution: str, v_mean_um_s: float, *, points: int = SIM_POINTS) -> Path:
    """The cache file of a simulator-derived condition (it may not exist yet)."""
    return cache_dir() / f"{condition_key(solution, v_mean_um_s, points=points)[:20]}.json"


def _sim_source_digest() -> str:
    sim = Path(__file__).resolve().parents[1] / "sim"
    h = hashlib.sha256()
    for f in sorted(sim.glob("*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def from_simulator(solution: str, v_mean_um_s: float, *, points: int = SIM_POINTS,
                   cache: bool = True) -> Condition:
    """Measure a condition with the vesicle simulator (cached on disk by its inputs).

    Runs (channel 12 um, period 60 um, R0 = 3 um, reduced area 0.65, the paper's
    viscosities and adhesion energies, ``points`` nodes per vesicle):

    1. one vesicle released slightly off the axis until steady (above
       :data:`RELAX_VMAX_MM_S` first relaxed at that velocity, then continued):
       its outline, span-wise position, and the ratio of its velocity to the
       centreline velocity, used to set the centreline velocity that gives
       ``v_mean_um_s``;
    2. two copies of that outline without adhesion (:func:`simulated_pair_law`):
       released at several initial gaps, every saved ``(gap, d gap / dt)`` is binned
       into the near side of the pair law; held at fixed gaps of 8-18 um, their
       relative velocity gives its far side (:func:`held_pair_rates`);
    3. with adhesion on (dextran): two copies of the outline, the back one
       nested :data:`ADHESION_START_UM` behind the front one
       (:func:`nested_pair`), run until steady; the pair adheres when its
       surface gap stays below twice the zero-force distance.

    One-off cost at 96 nodes: 32-224 CPU s per condition of Table 1
    (docs/virtual_experiment.md); kept in ``cost_cpu_s`` of the condition.

    Raises
    ------
    RbcVisionError
        If any of the runs stops early (the message of the simulator is kept).
    """
    path = cache_path(solution, v_mean_um_s, points=points)
    if cache and path.is_file():
        cond = Condition.from_dict(json.loads(path.read_text()))
        # labelled again: the label is the pipeline's classifier's (not part of the
        # cache key), so a cached outline follows its changes without a new simulation
        xy = np.stack([cond.outline_x_um, cond.outline_y_um], axis=1)
        return replace(cond, shape=_label(xy))
    cond = _simulate_condition(solution, v_mean_um_s, points)
    if cache:
        from ..files import write_json

        write_json(cond.to_dict(), path)
    return cond


def _sim_config(solution, vmax_mm_s, vesicles, t_end_s, points, *, adhesion=True,
                period_um=60.0, until_steady=False):
    from ..sim.config import SimConfig

    data = {"solution": solution, "channel": {"vmax_mm_s": vmax_mm_s, "period_um": period_um},
            "vesicle": vesicles,
            "run": {"t_end_s": t_end_s, "points_per_vesicle": points,
                    "save_every_s": t_end_s / 60, "until_steady": until_steady}}
    if not adhesion:
        data["adhesion"] = {"epsilon_uJ_m2": 0.0}
        data.pop("solution")
        from ..sim.config import SOLUTIONS

        data["fluid"] = {"eta_out_mPas": SOLUTIONS[solution][0]}
    return SimConfig.from_dict(data)


def _run(cfg, what: str):
    """``run_case`` that raises when the run could not reach its end."""
    from ..sim.run import run_case

    res = run_case(cfg)
    if res.summary["stopped"]:
        raise RbcVisionError(
            f"simulator-derived cells: the {what} run at vmax = {cfg.channel.vmax_mm_s:.3g} "
            f"mm/s, N = {cfg.run.points_per_vesicle} stopped: {res.summary['stopped']}; "
            "use train.shapes = 'parametric' or more train.sim_points")
    return res


def _final_outline(res, vesicle: int = 0) -> np.ndarray:
    df = res.outlines
    last = df[(df["t_s"] == df["t_s"].max()) & (df["vesicle"] == vesicle)]
    return last.sort_values("node")[["x_um", "y_um"]].to_numpy(float)


def relaxed_single(solution: str, vmax_mm_s: float, *, t_end_s: float,
                   points: int = SIM_POINTS):
    """One vesicle released 0.3 um off the axis and run at ``vmax_mm_s`` until steady.

    Steady by the simulator's test (``run.until_steady``: position, velocity and
    shape change < 1 % over the last fifth), or at ``t_end_s``. At low flow the
    shape relaxes slowly: at 0.25 mm/s (mean) the parachute is 6.22 um long after
    40 channel widths of travel and 5.98 um when steady (after 5 s); copies of the
    unrelaxed cell kept elongating as a pair (to 7.9 um) and the pair law measured
    on them closed at 4.6 um.

    Above :data:`RELAX_VMAX_MM_S` it is first relaxed at that velocity (for as
    long as 40 channel widths of travel take there) and continued from that
    outline: released as an ellipse into 10-20 mm/s the run blows up at 48 nodes
    and needs steps of ~1e-6 tau at 96.
    """
    start = [{"y_um": 0.3}]
    if vmax_mm_s > RELAX_VMAX_MM_S:
        t_relax = 40 * 12.0 / (RELAX_VMAX_MM_S * 1000 * 0.85)
        pre = _run(_sim_config(solution, RELAX_VMAX_MM_S, start, t_relax, points),
                   "single-cell relaxation")
        xy = _final_outline(pre)
        xy = xy - (xy[:, 0].mean(), 0.0)
        start = [{"outline_x_um": tuple(xy[:, 0]), "outline_y_um": tuple(xy[:, 1])}]
    return _run(_sim_config(solution, vmax_mm_s, start, t_end_s, points, until_steady=True),
                "single-cell")


def _simulate_condition(solution: str, v_mean_um_s: float, points: int) -> Condition:
    import time

    cpu0 = time.process_time()
    # 1. single vesicle; the cell moves at ~0.8-0.9 of the centreline in 2D
    vmax = v_mean_um_s / 1000 / 0.85
    tau_flow = 12.0 / (v_mean_um_s)  # one channel width of travel, s
    single = relaxed_single(solution, vmax, t_end_s=SINGLE_MAX_WIDTHS * tau_flow,
                            points=points)
    ser = single.series
    ratio = float(ser["velocity_mm_s"].iloc[-5:].mean()) / vmax
    vmax = v_mean_um_s / 1000 / ratio
    xy = _final_outline(single)
    from ..geometry import polygon_centroid

    cx, cy = polygon_centroid(xy)
    xy = xy - (cx, cy)
    offset = abs(cy)
    shape = _label(xy)
    # 2. pair law from several starting gaps
    law = simulated_pair_law(solution, vmax, outline_um=xy, t_end_s=60 * tau_flow,
                             points=points, start_gaps_um=PAIR_START_GAPS_UM,
                             held_gaps_um=HELD_GAPS_UM)   # (as the cache key reads them)
    # 3. adhesion
    clearance = math.nan
    if solution != "BS":
        res = _run(_sim_config(solution, vmax, nested_pair(xy, ADHESION_START_UM, cy),
                               40 * tau_flow, points, until_steady=True), "adhering-pair")
        gap = _final_surface_gap(res)
        if gap < ADHERING_GAP_UM:
            clearance = gap
            law = PairLaw(law.gap_um, law.rate_um_s, law.contact_um, adhesive=True)
    return Condition(solution, float(v_mean_um_s), tuple(xy[:, 0]), tuple(xy[:, 1]), shape,
                     offset, law, clearance, "simulator",
                     cost_cpu_s=time.process_time() - cpu0, points=points)


def nested_pair(outline_um: np.ndarray, clearance_um: float, offset_um: float = 0.0
                ) -> list[dict]:
    """Simulator vesicles: two copies of a centred outline, the back one nested.

    The back copy sits ``clearance_um`` (smallest axial clearance,
    :func:`rbcvision.render.shapes.place_cluster`) behind the front one, so a
    parachute's nose enters its leader's rear cup. Placed by the axial extents
    instead (:func:`train_of`), the nose of the back cell stops at the rim of the
    cup, the facing membranes are more than the adhesion's 1.1 um reach apart,
    and a dextran pair that adheres in the paper's sweep separates.
    """
    from ..render.shapes import place_cluster

    front, back = place_cluster([outline_um, outline_um], [clearance_um],
                                offsets_um=[offset_um, offset_um])
    return [{"outline_x_um": tuple(xy[:, 0]), "outline_y_um": tuple(xy[:, 1])}
            for xy in (front, back)]


def _final_surface_gap(res) -> float:
    """Smallest distance between the two vesicles' last outlines (um)."""
    from ..geometry import min_distance

    return min_distance(_final_outline(res, 0), _final_outline(res, 1))


def _gap_rates(res, *, skip: float = 0.2) -> np.ndarray:
    """(gap, d gap / dt) of a two-vesicle run after the first ``skip`` of it."""
    t, g = _surface_gaps(res.outlines)
    keep = t > t[int(len(t) * skip)]
    return np.c_[g[keep], np.gradient(g, t)[keep]]


def _surface_gaps(outlines) -> tuple[np.ndarray, np.ndarray]:
    """Axial clearance between vesicle 1's front and vesicle 0's rear, per saved time."""
    x = outlines.pivot_table(index="t_s", columns="vesicle", values="x_um",
                             aggfunc=["min", "max"])
    return x.index.to_numpy(float), (x[("min", 0)] - x[("max", 1)]).to_numpy(float)


def _bin_law(samples: np.ndarray, *, adhesive: bool, far: np.ndarray | None = None
             ) -> PairLaw:
    """Pair law from ``(gap, rate)`` samples binned by gap (medians per bin).

    ``far`` (``(K, 2)``, increasing gaps) continues the law beyond the samples, which
    are then used only below its first gap; without it the law ends 3 um past the
    last bin at rate 0.
    """
    edges = np.array([0.0, 0.5, 1, 1.5, 2, 3, 4, 5, 6.5, 8, 10, 13])
    g, r = samples[:, 0], samples[:, 1]
    if far is not None:
        g, r = g[g < far[0, 0]], r[g < far[0, 0]]
    centres, rates = [], []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = (g >= lo) & (g < hi)
        if sel.sum() >= 2:
            centres.append(float(np.median(g[sel])))
            rates.append(float(np.median(r[sel])))
    if far is None:
        if centres:
            centres.append(centres[-1] + 3.0)
            rates.append(0.0)
    else:
        centres += [float(x) for x in far[:, 0]]
        rates += [float(x) for x in far[:, 1]]
    if len(centres) < 3:
        raise RbcVisionError("the simulated pairs did not cover enough gaps for a pair law")
    return PairLaw(tuple(centres), tuple(rates), contact_um=0.05, adhesive=adhesive)


def held_pair_rates(solution: str, vmax_mm_s: float, *, outline_um: np.ndarray,
                    gaps_um=HELD_GAPS_UM, points: int = SIM_POINTS,
                    period_um: float = 60.0, hold_tau: float = HOLD_TAU) -> np.ndarray:
    """Relative velocity of two copies of one vesicle held at each gap (adhesion off).

    The front copy is shifted back every 0.1 tau so that the gap stays put while the
    shapes adjust to each other (:func:`rbcvision.sim.run.pair_rate`). The gaps are
    axial clearances, as :func:`train_of` places cells and the free runs measure them
    (the front cell's rearmost point to the back cell's nose); ``pair_rate`` holds the
    gap along the axis line, which is larger by the depth of a parachute's rear cup
    (1.5 um for the BS cell at 1.4 mm/s): mixing the two put the held rates 2-3x above
    the free runs' at the same gap.

    Parameters
    ----------
    solution, vmax_mm_s, points, period_um
        The channel's flow, as in :func:`simulated_pair_law`.
    outline_um : (P, 2) ndarray
        Relaxed outline of one vesicle at this flow (any position).
    gaps_um : sequence of float
        Increasing axial surface gaps.
    hold_tau : float
        Duration of each held run, tau.

    Returns
    -------
    (K, 2) ndarray
        Axial clearance (um) and ``d gap / dt`` (um/s; > 0: they separate).

    Raises
    ------
    RbcVisionError
        If a held run stops early (the simulator's message is kept).
    """
    from ..sim.run import build_case, pair_outlines, pair_rate
    from ..sim.solver import SimulationError

    cfg = _sim_config(solution, vmax_mm_s, train_of(outline_um, [gaps_um[0]]), 1.0, points,
                      adhesion=False, period_um=period_um)
    case = build_case(cfg)
    r0, tau = case.scales.r0_um, case.scales.tau_s
    shape = case.outlines[0] - (case.outlines[0][:, 0].mean(), 0.0)  # keep its offset
    back, front = pair_outlines(shape, 1.0)
    cup = 1.0 - (front[:, 0].min() - back[:, 0].max())  # axis gap - clearance, R0
    out = []
    for g in gaps_um:
        try:
            rate = pair_rate(case.model, shape, g / r0 + cup, t_end=hold_tau)[0]
        except SimulationError as exc:
            raise RbcVisionError(
                f"simulator-derived cells: the pair held {g:g} um apart at vmax = "
                f"{vmax_mm_s:.3g} mm/s, N = {points} stopped: {exc}; use train.shapes = "
                "'parametric' or more train.sim_points") from None
        out.append((float(g), rate * r0 / tau))
    return np.array(out)


def simulated_pair_law(solution: str, vmax_mm_s: float, *, outline_um: np.ndarray,
                       start_gaps_um=PAIR_START_GAPS_UM, t_end_s: float,
                       points: int = SIM_POINTS, period_um: float = 60.0,
                       skip: float = 0.05, flat: bool = True,
                       held_gaps_um=HELD_GAPS_UM) -> PairLaw:
    """The pair law of two identical vesicles measured with the simulator.

    Two copies of a relaxed single-vesicle outline (adhesion off: hydrodynamics
    only) are released at each start gap; every saved ``(gap, d gap / dt)``
    after the first ``skip`` of the run is binned by gap into a
    :class:`PairLaw`. Starting from relaxed shapes matters: released as
    ellipses, the pair spends its first ~0.1 s changing shape, and by the time
    the shapes have relaxed it has left the small gaps the law needs. From the
    first of ``held_gaps_um`` on the law is the held pairs' rates
    (:func:`held_pair_rates`): the stable gap and the weak attraction beyond it.

    Parameters
    ----------
    solution : str
        Sets the outer viscosity.
    vmax_mm_s : float
        Centreline velocity.
    outline_um : (P, 2) ndarray
        Relaxed outline of one vesicle at this flow (any position).
    start_gaps_um : sequence of float
        Initial axial surface gaps, one run each.
    t_end_s : float
        Duration of each run.
    points : int
        Nodes per vesicle.
    period_um : float
        Periodic box (>= 5 channel widths behaves as an isolated pair).
    skip : float
        Fraction of each run left out (the pair's own transient).
    flat : bool
        Apply :func:`flat_head` (see there; benchmarks/synth_train_error.py).
    held_gaps_um : sequence of float
        Gaps of the held pairs (empty: the law from the free runs alone, ending 3 um
        past their last bin at rate 0).
    """
    samples = []
    for g0 in start_gaps_um:
        cfg = _sim_config(solution, vmax_mm_s, train_of(outline_um, [g0]), t_end_s, points,
                          adhesion=False, period_um=period_um)
        samples.append(_gap_rates(_run(cfg, f"pair-law (start gap {g0:g} um)"), skip=skip))
    far = (held_pair_rates(solution, vmax_mm_s, outline_um=outline_um, gaps_um=held_gaps_um,
                           points=points, period_um=period_um) if len(held_gaps_um) else None)
    law = _bin_law(np.concatenate(samples), adhesive=False, far=far)
    return flat_head(law) if flat else law


def flat_head(law: PairLaw) -> PairLaw:
    """The law with its rate held at the peak value for gaps below the peak.

    Pairs released close together accelerate apart while their shapes adjust to
    each other, so the measured rate rises with the gap below its peak: the rate
    there is not a function of the gap alone, and a gap-only law with that slope
    makes a chain of cells unstable (neighbouring gaps collapse to contact). The
    flat head removes the instability; against full 8-vesicle runs it lowers the
    median gap error from 0.20-0.69 to 0.19-0.50 um (docs/virtual_experiment.md).
    """
    rates = np.asarray(law.rate_um_s, float)
    peak = int(np.argmax(rates))
    rates[:peak] = rates[peak]
    return PairLaw(law.gap_um, tuple(rates), law.contact_um, law.adhesive)


def train_of(outline_um: np.ndarray, gaps_um) -> list[dict]:
    """Simulator vesicles: copies of one outline on a line, leader first, at these gaps.

    Copy ``i + 1`` sits ``gaps_um[i]`` (axial surface gap) behind copy ``i``;
    returned as ``[[vesicle]]`` tables with ``outline_x_um``/``outline_y_um``.
    """
    xy = np.asarray(outline_um, float)
    length = float(np.ptp(xy[:, 0]))
    xs = -np.concatenate([[0.0], np.cumsum(length + np.asarray(gaps_um, float))])
    xy = xy - (xy[:, 0].max(), 0.0)  # leader's front at x = 0
    return [{"outline_x_um": tuple(xy[:, 0] + x), "outline_y_um": tuple(xy[:, 1])}
            for x in xs]


def _label(xy: np.ndarray) -> str:
    """Shape label of a simulated outline (centroid at 0) by the pipeline's classifier.

    The pipeline's own descriptors (rear cup, asymmetry) are used so that the
    truth and the measurement speak the same language. The earlier rule called
    every cell more than 0.5 um off the axis a slipper, but a parachute still
    drifting towards the axis is symmetric, cupped and a parachute.
    """
    from ..geometry import Channel
    from ..measure import classify_shape, shape_descriptors

    span = float(np.ptp(xy[:, 0]))
    axis = Channel(0, (float(xy[:, 0].min()) - 1.0, 0.0), (1.0, 0.0), 11.9 / 2, span + 2.0)
    return classify_shape(shape_descriptors(xy, axis))
