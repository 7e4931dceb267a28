"""A virtual experiment: a train of cells, observed at one position, rendered.

:func:`run_experiment` follows the cells of a recording from the channel
entrance to the field of view with the reduced train model (:mod:`.train`),
dresses each with the condition's steady outline (:mod:`.library`), and
renders the frames with :func:`rbcvision.render.scene.render_cells`, which
also measures the truth on the outlines. :func:`write_experiment` writes the
folder of ``rbcvision synth``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..files import AtomicDir
from .config import SynthConfig
from .library import ADHERING_GAP_UM, Condition, from_simulator, parametric
from .train import TrainParams, advance, entrance_train

#: Relaxation length of the span-wise position after the entrance (assumed):
#: the paper finds positions steady from 1 mm on and random at the entrance.
MIGRATION_LENGTH_UM = 250.0
#: Relative spread of cell size (outline scale), an assumption of a few percent.
SIZE_SPREAD_REL = 0.03
#: Default fraction of cells entering in aggregates per solution (assumed:
#: "In the presence of macromolecules rouleaux enter the channel").
AGGREGATE_FRACTION = {"BS": 0.0, "BS+Dex70": 0.3, "BS+Dex150": 0.5}
#: Deepest deformation of an adhering cell's nose into the rear of its leader.
NEST_UM = 1.5


@dataclass
class Experiment:
    """Frames and truth of one virtual recording."""

    frames: np.ndarray
    truth: dict
    channels: list
    condition: Condition
    config: SynthConfig


def condition_for(cfg: SynthConfig) -> Condition:
    """The cells' condition for ``cfg``: from the simulator or parametric."""
    rec = cfg.recording
    v = rec.v_mean_mm_s * 1000.0
    if cfg.train.shapes == "parametric":
        return parametric(rec.solution, v)
    return from_simulator(rec.solution, v, points=cfg.train.sim_points)


def run_experiment(cfg: SynthConfig, *, condition: Condition | None = None) -> Experiment:
    """Simulate the train, observe it at ``position_mm`` and render the frames.

    Parameters
    ----------
    cfg : SynthConfig
    condition : Condition, optional
        Cells at this flow; default :func:`condition_for`.
    """
    from ..render.scene import ChannelSpec, SceneSpec, render_cells

    rec = cfg.recording
    cond = condition or condition_for(cfg)
    rng = np.random.default_rng(rec.seed)
    fps, um = rec.frame_rate, rec.um_per_px
    v = rec.v_mean_mm_s * 1000.0
    fov = rec.width_px * um
    x0 = rec.position_mm * 1000.0
    duration = rec.frames / fps
    aggregate = cfg.train.aggregate_fraction
    if aggregate is None:
        aggregate = AGGREGATE_FRACTION[rec.solution]
    params = TrainParams(hematocrit_pct=rec.hematocrit_pct, v_mean_um_s=v,
                         v_spread_rel=cfg.train.v_spread_rel, cell_length_um=cond.length_um,
                         aggregate_fraction=aggregate)
    t_first = (x0 + fov) / v  # the first cell has just left the view
    n_cells = math.ceil(1.3 * v * (t_first + duration) / params.mean_spacing_um) + 10
    train = entrance_train(rng, n_cells, params=params, law=cond.law)
    times = t_first + np.arange(rec.frames) / fps
    s, stuck = _observe(train, cond, times, x0=x0, fov=fov, v_target=v)
    cells = _dress(rng, cond, s, stuck, x0=x0, fov=fov, fps=fps)
    spec = SceneSpec(width_px=rec.width_px, height_px=rec.height_px, um_per_px=um, fps=fps,
                     n_frames=rec.frames, channels=(ChannelSpec(),), optics=cfg.optics)
    frames, truth, channels = render_cells(spec, cells, seed=rec.seed)
    return Experiment(frames, _adhering_by_gap(truth), channels, cond, cfg)


def _observe(train, cond: Condition, times, *, x0, fov, v_target, rel_tol=2e-3, max_iter=6):
    """Positions at the frame times, with the observed mean velocity set to ``v_target``.

    Cells held up behind slower leaders move at the leader's pace, so the cells
    seen in the view are slower on average than their free velocities. Scaling
    every velocity by ``c`` only rescales time (``s_c(t) = s(c t)``), so sampling
    the same run at ``c x times`` gives a train with the same configuration along
    the channel and a chosen mean velocity. The cells seen change with ``c`` (the
    train is not stationary), so ``c`` is found by fixed-point iteration until the
    mean over the cells seen (of each cell's mean velocity in the view: what the
    pipeline's tracks measure, the paper's Table 1) is within ``rel_tol``.
    """
    run = {"law": cond.law, "length_um": cond.length_um,
           "break_up": not cond.law.adhesive, "return_contacts": True}
    c = 1.0
    s, stuck = advance(train, t_s=times, **run)
    for _ in range(max_iter if len(times) > 1 else 0):
        v_seen = _mean_velocity_seen(s, times[1] - times[0], x0=x0, fov=fov)
        if not np.isfinite(v_seen) or abs(v_seen / v_target - 1.0) <= rel_tol:
            break
        c *= v_target / v_seen
        s, stuck = advance(train, t_s=times * c, **run)
    return s, stuck


def _mean_velocity_seen(s: np.ndarray, dt: float, *, x0: float, fov: float) -> float:
    """Mean over cells of their mean velocity while inside the view (nan: none seen)."""
    v = np.diff(s, axis=0) / dt
    seen = (s[:-1] > x0) & (s[:-1] < x0 + fov)
    n = seen.sum(axis=0)
    if not n.any():
        return float("nan")
    per_cell = np.where(seen, v, 0.0).sum(axis=0)[n > 0] / n[n > 0]
    return float(per_cell.mean())


def _dress(rng, cond: Condition, s, stuck, *, x0, fov, fps) -> pd.DataFrame:
    """One row per visible cell and frame with its outline in the channel frame (um)."""
    n = s.shape[1]
    base = cond.outline_um
    length = cond.length_um
    scale = 1 + SIZE_SPREAD_REL * rng.standard_normal(n)
    side = rng.choice([-1.0, 1.0], size=n)
    half = 11.9 / 2 - np.ptp(base[:, 1]) / 2
    entry = rng.uniform(-half, half, size=n)
    velocity = np.gradient(s, axis=0) * fps if s.shape[0] > 1 else np.zeros_like(s)
    rows = []
    for k in range(s.shape[0]):
        visible = np.flatnonzero((s[k] > x0 - length) & (s[k] < x0 + fov + length))
        if visible.size == 0:
            continue
        group = np.r_[0, np.cumsum(~stuck[k])]  # cells joined by adhesion share a group
        # each rouleau nested from its head, even once the head has left the view: else
        # the cells still in view fall back to the train's spacing and jump back
        show = set(visible.tolist())
        placed = {}
        for i in np.flatnonzero(np.isin(group[:n], group[visible])):
            travelled = max(s[k, i], 0.0)
            relax = math.exp(-travelled / MIGRATION_LENGTH_UM)
            offset = side[i] * cond.offset_um * (1 - relax) + entry[i] * relax
            xy = base * scale[i]
            if side[i] < 0:  # a slipper on the other side is its mirror image
                xy = xy * (1.0, -1.0)
                xy = xy[::-1]
            outline = xy + (s[k, i] - x0, offset)
            if i > 0 and stuck[k, i - 1] and i - 1 in placed:
                outline = _behind_leader(placed[i - 1], outline, cond)
            placed[i] = outline
            if i not in show:
                continue
            rows.append({"frame": k, "particle": i, "channel": 0, "outline_um": outline,
                         "velocity_um_s": velocity[k, i], "shape": cond.shape,
                         "group": int(group[i])})
    return pd.DataFrame(rows, columns=["frame", "particle", "channel", "outline_um",
                                       "velocity_um_s", "shape", "group"])


def _behind_leader(leader_outline, outline, cond: Condition) -> np.ndarray:
    """An adhering cell's outline nested behind its leader at the adhered clearance.

    Adhering cells deform to share membrane (the paper's Fig. "simulations"):
    the nose of the back cell follows the rear of the leader up to
    :data:`NEST_UM` deep.
    """
    from ..render.shapes import place_cluster

    clearance = cond.adhered_clearance_um if math.isfinite(cond.adhered_clearance_um) else 0.1
    offset = float(outline[:, 1].mean())
    _, back = place_cluster([leader_outline, outline - (0.0, offset)], [clearance],
                            offsets_um=[0.0, offset], nest_um=NEST_UM)
    return back


def _adhering_by_gap(truth: dict) -> dict:
    """Truth rule of the virtual-experiment issue: adhering when gap < 2 x 480 nm."""
    pairs = truth["pairs"].copy()
    pairs["adhering"] = pairs["gap_um"] < ADHERING_GAP_UM
    clusters = truth["clusters"].copy()
    key = ["frame", "channel", "cluster"]
    share = pairs.groupby(key)["adhering"].mean().rename("share")
    clusters = clusters.drop(columns="share", errors="ignore").merge(
        share, left_on=key, right_index=True, how="left")
    kind = np.where(clusters["n"] <= 1, "single",
                    np.where(clusters["share"] >= 1, "adhering",
                             np.where(clusters["share"] <= 0, "hydrodynamic", "mixed")))
    clusters["kind"] = pd.Series(kind, index=clusters.index).astype("string")
    truth = dict(truth)
    truth["pairs"] = pairs
    truth["clusters"] = clusters.drop(columns="share")
    return truth


def write_experiment(exp: Experiment, out, *, fmt: str = "parquet"):
    """Write ``recording.tif``/``.avi``, ``recording.json`` and ``truth/`` atomically."""
    from ..render.io import write_recording
    from ..render.truth import write_truth

    rec = exp.config.recording
    with AtomicDir(out, last=("recording.json",)) as stage:
        meta = {"config": exp.config.to_dict(), "condition": exp.condition.source,
                "v_mean_mm_s": rec.v_mean_mm_s, "solution": rec.solution,
                "dp_mbar": rec.dp_mbar, "position_mm": rec.position_mm,
                "shape": exp.condition.shape, "offset_um": exp.condition.offset_um,
                "pair_law": exp.condition.to_dict()["law"],
                "channels": [c.to_dict() for c in exp.channels]}
        write_recording(exp.frames, stage / f"recording.{rec.format}", um_per_px=rec.um_per_px,
                        fps=rec.frame_rate, extra=meta)
        tables = {name: exp.truth[name] for name in ("cells", "pairs", "clusters", "tracks")}
        write_truth(tables, stage / "truth", fmt=fmt, meta=meta)
    return out
