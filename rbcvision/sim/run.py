"""Build a case from a :class:`SimConfig`, run it, and write its outputs.

Outputs of :func:`write_outputs` (one folder, written atomically):

- ``summary.json``: ``steps``, ``wall_s``, ``t_end_s``, ``area_drift``,
  ``perimeter_drift`` (max relative), ``vesicles`` (per vesicle ``x_um, y_um,
  velocity_mm_s, length_um``), ``gaps_um``, ``steady``, ``stopped`` (the
  message of a run that could not continue, else null), ``state`` ("steady",
  "separating", "not steady" or "stopped") and ``gap_rate_um_s`` (per pair, over
  the last fifth);
- ``outlines.parquet``: ``t_s, vesicle, node, x_um, y_um`` (y from the channel axis,
  x unwrapped: the periodic box does not fold it back);
- ``final_shapes.png`` and the resolved ``config.toml``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..errors import RbcVisionError
from ..geometry import line_crossings, min_distance
from . import forces, outline
from .config import DEFAULT_TOLERANCE, SimConfig
from .solver import Model, Simulation, SimulationError, StepParams

log = logging.getLogger(__name__)

OUTLINE_COLUMNS = ("t_s", "vesicle", "node", "x_um", "y_um")


@dataclass
class Case:
    """A ready-to-run case: the solver model, initial outlines (units of R0), scales."""

    config: SimConfig
    model: Model
    outlines: list[np.ndarray]
    scales: object

    def step_params(self) -> StepParams:
        r = self.config.run
        tol = DEFAULT_TOLERANCE[r.scheme] if r.tolerance is None else r.tolerance
        return StepParams(scheme=r.scheme, tol=tol, dt=1e-4,
                          dt_max=min(0.05, r.save_every_s / self.scales.tau_s),
                          correct_area=r.correct_area)


@dataclass
class SimResult:
    """What a run produced (physical units)."""

    config: SimConfig
    outlines: pd.DataFrame
    summary: dict
    series: pd.DataFrame = field(default_factory=pd.DataFrame)
    """Per saved time: t_s, vesicle, x_um, y_um, velocity_mm_s, length_um, width_um."""


def lj_depth(config: SimConfig) -> float:
    """Well depth of the point-pair Lennard-Jones potential in solver units (``kappa / R0^2``).

    ``adhesion.calibration = 'surface-energy'``: the depth for which the work to separate
    two flat membranes per unit contact length (:func:`rbcvision.sim.forces.lj_line_work`
    of the force as cut in the solver) equals ``epsilon``; ``'pair-well-depth'``:
    ``epsilon R0^2 / kappa`` itself.
    """
    ad = config.adhesion
    r0 = config.scales().r0_um
    eps_bar = ad.epsilon_uJ_m2 * 1e-6 * (r0 * 1e-6) ** 2 / config.membrane.kappa_J
    if ad.calibration == "pair-well-depth" or eps_bar == 0:
        return eps_bar
    sig = ad.zero_force_nm * 1e-3 / 2 ** (1 / 6) / r0
    work, _ = forces.lj_line_work(sig, Model.lj_cutoff * sig)
    return eps_bar / work


def build_case(config: SimConfig) -> Case:
    """Dimensionless model and initial outlines; checks the geometry of the case.

    Raises
    ------
    RbcVisionError
        If a vesicle does not fit between the walls or two vesicles overlap.
    """
    sc = config.scales()
    r0 = sc.r0_um
    ch, ad = config.channel, config.adhesion
    n = config.run.points_per_vesicle
    H = ch.width_um / 2 / r0
    model = Model(
        viscosity_ratio=config.fluid.eta_in_mPas / config.fluid.eta_out_mPas,
        flow="poiseuille", vmax=ch.vmax_mm_s / sc.velocity_mm_s,
        half_width=H, period=ch.period_um / r0,
        eps=lj_depth(config), sig=ad.zero_force_nm * 1e-3 / 2 ** (1 / 6) / r0)
    outlines = []
    for i, v in enumerate(config.vesicle):
        if v.outline_x_um is not None:
            xy = np.stack([np.asarray(v.outline_x_um), np.asarray(v.outline_y_um)], 1) / r0
            if outline_signed_area(xy) < 0:
                xy = xy[::-1]
            xy = outline.equal_arclength(xy, n)
        else:
            xy = outline.ellipse(n, reduced=v.reduced_area, radius=v.radius_um / r0,
                                 angle_deg=v.angle_deg, center=(v.x_um / r0, v.y_um / r0))
        if np.max(np.abs(xy[:, 1])) >= H:
            width = np.ptp(xy[:, 1]) * r0
            raise RbcVisionError(
                f"vesicle[{i}] spans y = {xy[:, 1].min() * r0:.2f}..{xy[:, 1].max() * r0:.2f} "
                f"um ({width:.2f} um wide) but the walls are at +-{ch.width_um / 2:g} um; "
                "move it towards the axis, turn it (angle_deg) or use a wider channel")
        outlines.append(xy)
    L = model.period
    for i in range(len(outlines)):
        for j in range(i + 1, len(outlines)):
            a, b = outlines[i], outlines[j]
            shift = L * round((a[:, 0].mean() - b[:, 0].mean()) / L)
            if min_distance(a, b + np.array([shift, 0.0])) <= 0:
                raise RbcVisionError(
                    f"vesicles {i} and {j} overlap at the start; move them apart (x_um) "
                    f"— the box is periodic with period {ch.period_um:g} um")
    return Case(config, model, outlines, sc)


def outline_signed_area(xy: np.ndarray) -> float:
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def centroid_velocity(g: outline.Geometry, u: np.ndarray) -> np.ndarray:
    """``(2,)`` velocity of the area centroid, ``(1/A) oint X (u . n) ds``."""
    un = (u[:, 0] * g.nx + u[:, 1] * g.ny) * g.weights
    # about the mean node (x is unwrapped: the error of oint u.n times |x| would count)
    return np.array([np.sum((g.x - g.x.mean()) * un), np.sum((g.y - g.y.mean()) * un)]) / g.area


def pair_gaps(xy_list: list[np.ndarray], period: float | None) -> list[float]:
    """Surface gaps between consecutive vesicles along the flow (units of the input).

    Vesicles are ordered along x inside the periodic box, starting after the
    largest centre spacing so that a cluster stays contiguous; each gap is taken
    along the axial line through the pair's mean offset (the paper's I), or the
    smallest distance if that line misses one of them.
    """
    n = len(xy_list)
    if n < 2:
        return []
    cx = np.array([x[:, 0].mean() for x in xy_list])
    if period:
        cx = np.mod(cx, period)
    order = np.argsort(cx)
    if period:
        spacing = np.diff(np.concatenate([cx[order], [cx[order][0] + period]]))
        start = (int(np.argmax(spacing)) + 1) % n
        order = np.roll(order, -start)
    gaps = []
    for a, b in zip(order[:-1], order[1:], strict=True):
        back = xy_list[a].copy()
        front = xy_list[b].copy()
        if period:
            back[:, 0] = np.mod(back[:, 0].mean(), period) + back[:, 0] - back[:, 0].mean()
            front[:, 0] = np.mod(front[:, 0].mean(), period) + front[:, 0] - front[:, 0].mean()
            if front[:, 0].mean() < back[:, 0].mean():
                front[:, 0] += period
        at = 0.5 * (back[:, 1].mean() + front[:, 1].mean())
        cb = line_crossings(back[:, 0], back[:, 1], at)
        cf = line_crossings(front[:, 0], front[:, 1], at)
        if cb.size and cf.size:
            gaps.append(float(cf.min() - cb.max()))
        else:
            gaps.append(min_distance(back, front))
    return gaps


def is_steady(series: pd.DataFrame, gaps: pd.DataFrame, *, rel: float = 0.01,
              gap_floor_um: float = 0.5, min_samples: int = 5) -> bool:
    """True when velocities, shapes (length, width) and gaps vary < ``rel`` over the last fifth.

    The variation is the range over the window relative to the window's mean
    magnitude (gaps: at least ``gap_floor_um``, so a contact gap of a few hundred nm
    is not held to nanometres).
    """
    if series.empty:
        return False
    t = np.sort(series["t_s"].unique())
    if t.size < 5 * min_samples // 1 or t[-1] <= 0:
        return False
    t0 = t[-1] - 0.2 * (t[-1] - t[0])
    win = series[series["t_s"] >= t0]
    for col in ("velocity_mm_s", "length_um", "width_um"):
        g = win.groupby("vesicle")[col]
        span = g.max() - g.min()
        scale = g.mean().abs().clip(lower=1e-12)
        if (span / scale > rel).any():
            return False
    if not gaps.empty:
        gw = gaps[gaps["t_s"] >= t0]
        g = gw.groupby("pair")["gap_um"]
        span = g.max() - g.min()
        scale = g.mean().abs().clip(lower=gap_floor_um)
        if (span / scale > rel).any():
            return False
    return True


def _gap_windows(gaps: pd.DataFrame):
    """Per pair: the gap's change over the last fifth, over the window before it
    (``[0.64, 0.8] T`` of the run), and its mean over the last fifth (um)."""
    out = []
    if gaps.empty:
        return out
    for _, g in gaps.groupby("pair"):
        t, v = g["t_s"].to_numpy(), g["gap_um"].to_numpy()
        t0, T = t[0], t[-1] - t[0]
        a, b, c = np.interp([t0 + 0.64 * T, t0 + 0.8 * T, t0 + T], t, v)
        out.append((c - b, b - a, float(v[t >= t0 + 0.8 * T].mean())))
    return out


def gap_rates(gaps: pd.DataFrame) -> list[float]:
    """Mean rate of change of every gap over the last fifth of the run (um/s)."""
    if gaps.empty:
        return []
    T = gaps["t_s"].max() - gaps["t_s"].min()
    return [float(d1 / (0.2 * T)) if T > 0 else 0.0 for d1, _, _ in _gap_windows(gaps)]


def is_separating(series: pd.DataFrame, gaps: pd.DataFrame, *, separated_um: float,
                  rel: float = 0.01, drift: float = 1e-3, gap_floor_um: float = 0.5) -> bool:
    """True when the shapes and velocities are steady but a separated pair keeps drifting
    without slowing down faster than ``1 / t``: it is far from a steady state.

    Two non-adhering vesicles in the channel repel each other below the stable gap
    (13.4 um for the paper's vesicles, :func:`stable_gap`) with a rate that falls off
    exponentially with the gap (e-fold every ~1.6 um), so from a close start the gap
    grows like ``l log t`` for hundreds of tau before the exponential approach to the
    stable gap (time constant 170-840 tau at 0.5-3.5 mm/s: docs/simulator.md,
    "Separated pairs"). Over that stretch the gap changes by up to ``l log 1.25`` over
    every last fifth of a run, so a short run passes the 1 % test of :func:`is_steady`
    and a long one fails it. The signature: the gap changes over the last fifth by more
    than ``drift`` (relative) and by at least as much as over the (shorter) window
    ``[0.64, 0.8] T`` before it, in the same direction — a drift rate falling like
    ``t^-p`` with ``p <= 1``; an approach that slows down exponentially fails this. Only
    pairs beyond ``separated_um`` (not adhering) count; every drifting gap must show it.
    ``rel``: the tolerance of the shapes and velocities (as in :func:`is_steady`).
    """
    if gaps.empty or not is_steady(series, gaps.iloc[0:0], rel=rel):
        return False
    moving = [(d1, d0, m) for d1, d0, m in _gap_windows(gaps)
              if abs(d1) > drift * max(abs(m), gap_floor_um)]
    return bool(moving) and all(m > separated_um and d1 * d0 > 0 and abs(d1) >= abs(d0)
                                for d1, d0, m in moving)


def run_case(config: SimConfig | Case, *, progress=None) -> SimResult:
    """Run one case to ``t_end_s`` (with ``until_steady``: until steady or separating)
    and collect outlines and summary.

    Parameters
    ----------
    config : SimConfig or Case
    progress : callable, optional
        Called as ``progress(t_s, t_end_s)`` after each save.

    Returns
    -------
    SimResult
        A run that cannot continue stops early; ``summary['stopped']`` says why
        and everything saved up to then is kept.
    """
    case = config if isinstance(config, Case) else build_case(config)
    cfg, sc = case.config, case.scales
    r0, tau = sc.r0_um, sc.tau_s
    sim = Simulation(case.model, case.outlines, case.step_params())
    save = cfg.run.save_every_s / tau
    t_end = cfg.run.t_end_s / tau
    rows, series, gap_rows = [], [], []
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    stopped = None
    steady = False
    separating_checks = 0
    # beyond twice the Lennard-Jones zero-force distance a pair is not adhering
    separated_um = 2 * cfg.adhesion.zero_force_nm * 1e-3
    k = 0

    def record():
        t_s = sim.state.t * tau
        for i, (x, u) in enumerate(zip(sim.state.X, sim.state.u, strict=True)):
            g = outline.geometry(x)
            rows.append((np.full(g.n, t_s), np.full(g.n, i), np.arange(g.n), x[:, 0] * r0,
                         x[:, 1] * r0))
            c = outline.centroid(x)
            v = centroid_velocity(g, u)
            series.append({"t_s": t_s, "vesicle": i, "x_um": c[0] * r0, "y_um": c[1] * r0,
                           "velocity_mm_s": v[0] * sc.velocity_mm_s,
                           "length_um": float(np.ptp(x[:, 0]) * r0),
                           "width_um": float(np.ptp(x[:, 1]) * r0)})
        for p, gap in enumerate(pair_gaps(sim.state.X, case.model.period)):
            gap_rows.append({"t_s": t_s, "pair": p, "gap_um": gap * r0})

    record()
    while k * save < t_end - 1e-12:
        k += 1
        try:
            sim.advance(min(k * save, t_end))
        except SimulationError as exc:
            stopped = exc.describe(tau)
            log.warning("run stopped: %s", exc)
            break
        record()
        if progress is not None:
            progress(sim.state.t * tau, cfg.run.t_end_s)
        if cfg.run.until_steady and k % 5 == 0 and sim.state.t >= _min_steady_time(case):
            ser_now, gaps_now = pd.DataFrame(series), pd.DataFrame(gap_rows)
            if is_separating(ser_now, gaps_now, separated_um=separated_um):
                separating_checks += 1
                if separating_checks >= 2:  # twice in a row: not a passing fluctuation
                    break
                continue
            separating_checks = 0
            steady = is_steady(ser_now, gaps_now)
            if steady:
                break
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    ser = pd.DataFrame(series)
    gaps = pd.DataFrame(gap_rows, columns=["t_s", "pair", "gap_um"])
    late = sim.state.t >= _min_steady_time(case)
    separating = late and is_separating(ser, gaps, separated_um=separated_um)
    steady = late and not separating and is_steady(ser, gaps)
    state = ("stopped" if stopped else "separating" if separating else
             "steady" if steady else "not steady")
    outlines_df = _outline_frame(rows)
    da, dl = sim.drift()
    last = ser[ser["t_s"] == ser["t_s"].max()]
    summary = {
        "steps": sim.steps, "rejected_steps": sim.rejected, "wall_s": wall, "cpu_s": cpu,
        "t_end_s": sim.state.t * tau, "area_drift": da, "perimeter_drift": dl,
        "vesicles": [{k2: float(r[k2]) for k2 in ("x_um", "y_um", "velocity_mm_s", "length_um")}
                     for _, r in last.iterrows()],
        "gaps_um": [float(g) for g in gaps[gaps["t_s"] == gaps["t_s"].max()]["gap_um"]]
        if not gaps.empty else [],
        "steady": bool(steady), "stopped": stopped, "state": state,
        "gap_rate_um_s": gap_rates(gaps),
        "scheme": cfg.run.scheme, "tau_s": tau, "capillary_number": case.model.vmax,
        "viscosity_ratio": case.model.viscosity_ratio, "epsilon_bar": case.model.eps,
        "adhesion_calibration": cfg.adhesion.calibration,
    }
    return SimResult(cfg, outlines_df, summary, ser)


def _min_steady_time(case: Case) -> float:
    """Dimensionless time before which no run is called steady.

    The last fifth of the run must last at least half a tau and the time the
    centreline flow needs to cross the box twice.
    """
    if case.config.run.steady_min_s is not None:
        return case.config.run.steady_min_s / case.scales.tau_s
    m = case.model
    cross = 2 * m.period / m.vmax if m.vmax > 0 else 0.0
    return 5 * max(0.5, cross)


def _outline_frame(rows) -> pd.DataFrame:
    if not rows:
        return pd.DataFrame({c: pd.Series(dtype="float64" if c.endswith(("_s", "_um")) else
                                          "int64") for c in OUTLINE_COLUMNS})
    cols = [np.concatenate(c) for c in zip(*rows, strict=True)]
    return pd.DataFrame({"t_s": cols[0].astype(float), "vesicle": cols[1].astype("int64"),
                         "node": cols[2].astype("int64"), "x_um": cols[3], "y_um": cols[4]})


def write_outputs(result: SimResult, out, *, plot: bool = True):
    """Write summary.json, outlines.parquet, config.toml and final_shapes.png into ``out``."""
    from ..files import AtomicDir, dumps_json, write_table

    with AtomicDir(out) as stage:
        write_table(result.outlines, stage / "outlines.parquet")
        (stage / "config.toml").write_text(result.config.to_toml())
        if not result.series.empty:
            write_table(result.series, stage / "series.csv")
        if plot:
            from .plot import plot_final_shapes

            plot_final_shapes(result, stage / "final_shapes.png")
        (stage / "summary.json").write_text(dumps_json(result.summary) + "\n")
    return out


def simulate(config: SimConfig, out=None, **kwargs) -> SimResult:
    """Run ``config`` and, if ``out`` is given, write the outputs there."""
    result = run_case(config, **kwargs)
    if out is not None:
        write_outputs(result, out)
    return result



# ---------------------------------------------------------------------------- pair law
def relaxed_outline(model: Model, n: int, *, reduced: float = 0.65, t_relax: float = 12.0,
                    tol: float = 2e-3, start: np.ndarray | None = None) -> np.ndarray:
    """Stationary shape of one vesicle in ``model``'s channel, centred on its centroid.

    Started as an ellipse across the channel (the parachute branch; at low flow a
    vesicle started along the flow can stay elongated instead: docs/simulator.md,
    "Separated pairs"), or from ``start`` (an ``(M, 2)`` outline, units of R0, e.g.
    the shape at a lower flow: no start-up transient), and run for ``t_relax`` (tau).
    ``tol``: the step tolerance; only the end state is kept, and the start-up transient
    it would resolve is forgotten (BS, 1 mm/s, N = 32, 12 tau: tol 2e-3 gives the outline
    of tol 2e-4 to 6.5e-8 R0 in a fifth of the CPU).

    Returns
    -------
    (n, 2) ndarray
        Outline in units of R0, centroid at the origin.
    """
    x0 = (outline.ellipse(n, reduced=reduced, angle_deg=90.0) if start is None else
          outline.equal_arclength(np.asarray(start, float) - outline.centroid(start), n))
    sim = Simulation(model, [x0], StepParams(dt=1e-3, tol=tol, correct_area=True))
    sim.advance(t_relax)
    x = sim.state.X[0]
    return x - outline.centroid(x)


def pair_outlines(shape: np.ndarray, gap: float, *, x0: float = 0.0) -> list[np.ndarray]:
    """Two copies of ``shape`` one behind the other, ``gap`` apart as :func:`pair_gaps`
    measures it (along the axis line), the back one centred at ``x0`` (units of R0)."""
    back = shape + np.array([x0, 0.0])
    front = back + np.array([np.ptp(shape[:, 0]) + gap, 0.0])
    front -= np.array([pair_gaps([back, front], None)[0] - gap, 0.0])
    return [back, front]


def pair_rate(model: Model, shape: np.ndarray, gap: float, *, t_end: float = 6.0,
              hold_every: float = 0.1, tol: float = 2e-4, dt_max: float = 0.05):
    """Quasi-steady relative velocity of two copies of ``shape`` held ``gap`` apart.

    The pair runs for ``t_end`` (tau) while the front vesicle is shifted back along
    the flow every ``hold_every`` so that the gap stays at ``gap``: the shapes adjust
    to each other at that gap (about 4 tau at lambda = 5) and the rate stops changing.

    Returns
    -------
    rate : float
        ``d gap / d t`` of the free pair (front minus back centroid velocity), units of
        R0 per tau; positive: they repel.
    history : (K, 2) ndarray
        Time (tau) and rate after every hold.
    """
    sim = Simulation(model, pair_outlines(shape, gap), StepParams(
        dt=1e-3, tol=tol, correct_area=True, dt_max=dt_max))
    out = []
    k = 0
    while sim.state.t < t_end - 1e-9:
        k += 1
        sim.advance(min(k * hold_every, t_end))
        X = sim.state.X
        X[1] = X[1] - np.array([pair_gaps(X, model.period)[0] - gap, 0.0])
        v = [centroid_velocity(outline.geometry(x), u)[0]
             for x, u in zip(X, sim.state.u, strict=True)]
        out.append((sim.state.t, v[1] - v[0]))
    hist = np.array(out)
    return float(hist[-1, 1]), hist


def stable_gap(model: Model, shape: np.ndarray, lo: float, hi: float, *, tol: float = 0.01,
               max_rates: int = 8, **rate_kw) -> tuple[float, float]:
    """The stable zero of the pair law between ``lo`` and ``hi`` (gaps, units of R0).

    :func:`pair_rate` at both ends must show repulsion inside (rate > 0 at ``lo``) and
    attraction outside (rate < 0 at ``hi``); the zero is then bracketed and found by
    regula falsi (Illinois) to ``tol``, or after ``max_rates`` rates. Two BS vesicles
    (lambda 5, reduced area 0.65, W = 12 um) have it at 13.40-13.46 um for 0.5-3.5 mm/s
    (benchmarks/sim_pair_potential.py).

    Returns
    -------
    gap, slope : float
        The zero (R0) and ``d rate / d gap`` there (1 / tau; negative: stable).

    Raises
    ------
    RbcVisionError
        If the rates at ``lo`` and ``hi`` do not bracket a stable zero.
    """
    r_lo = pair_rate(model, shape, lo, **rate_kw)[0]
    r_hi = pair_rate(model, shape, hi, **rate_kw)[0]
    if not (r_lo > 0 > r_hi):
        raise RbcVisionError(
            f"no stable pair gap between {lo:.3g} and {hi:.3g} R0: the rates there are "
            f"{r_lo:.3g} and {r_hi:.3g} R0/tau, expected > 0 then < 0; widen the bracket")
    # (gap, rate) at both ends; the weights halve a stale end (Illinois)
    a, b = [lo, r_lo, 1.0], [hi, r_hi, 1.0]
    last = None
    for _ in range(max_rates - 2):
        if b[0] - a[0] < tol:
            break
        fa, fb = a[1] * a[2], b[1] * b[2]
        g = (a[0] * fb - b[0] * fa) / (fb - fa)
        r = pair_rate(model, shape, g, **rate_kw)[0]
        new, stale = (a, b) if r > 0 else (b, a)
        new[:] = [g, r, 1.0]
        if last is new:  # the same end moved twice in a row
            stale[2] /= 2
        last = new
    slope = (b[1] - a[1]) / (b[0] - a[0])
    return float(a[0] - a[1] / slope), float(slope)
