"""Recordings of cells flowing single-file through straight channels, with truth.

A :class:`SceneSpec` holds the view (size, pixel size, frame rate), its
channels (:class:`ChannelSpec`: horizontal or vertical, a small tilt, flow
either way) and groups of cells (:class:`GroupSpec`: one cell or a rigid
cluster, each at its own velocity; :class:`~rbcvision.render.motion.MotionSpec`
adds the Poiseuille lag, a fluctuation along the track and a minimum gap to the
group ahead). :func:`render_recording` renders every frame
with :class:`~rbcvision.render.optics.Microscope` and measures the truth on the
outlines (:mod:`~rbcvision.render.truth`). :func:`random_train` fills a channel
with a random train of singles, hydrodynamic and adhering pairs and clusters;
:func:`preset_scene` builds the measurement issue's accuracy scenes;
:func:`render_cells` renders outlines given frame by frame (e.g. simulated);
:func:`write_recording` writes TIFF/AVI with a calibration sidecar.

Time: frame ``k`` is the instant ``k / fps``; with an exposure the image
averages the positions over ``[t - exposure/2, t + exposure/2]`` so its centre
is where the truth puts the cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pandas as pd

from ..calibration import Calibration
from ..errors import RbcVisionError
from ..geometry import Channel, polygon_centroid
from ..shapes import OTHER
from .io import spec_to_dict, write_recording  # noqa: F401  (re-exported)
from .motion import MotionSpec, group_motion
from .optics import Microscope, Optics
from .shapes import CellShape, place_cluster
from .truth import (
    DETECTION_COLUMNS,
    empty_detections,
    measure_outline,
    measure_outlines,
    truth_tables,
)


@dataclass(frozen=True)
class ChannelSpec:
    """A straight channel across the whole view."""

    orientation: Literal["horizontal", "vertical"] = "horizontal"
    """Axis along the image rows (horizontal) or columns (vertical)."""
    axis_px: float | None = None
    """Row (horizontal) or column (vertical) of the axis at the view centre;
    None = the view centre."""
    tilt_deg: float = 0.0
    """Rotation of the axis from its orientation, degrees (clockwise on screen), in (-45, 45)."""
    flow: int = 1
    """+1: left to right (horizontal) or top to bottom (vertical); -1: the other way."""
    width_um: float = 11.9
    """Distance between the walls' inner edges (the paper's 11.9 um)."""
    wall_um: float = 1.0
    """Apparent thickness of each wall line."""
    chamber: bool = False
    """True: a flow path across a wide chamber, not a channel: no walls, and the
    truth has ``channel`` -1 and NaN ``s``/``offset``/``front``/``rear`` (length
    and width stay measured along the path)."""

    def __post_init__(self):
        if self.orientation not in ("horizontal", "vertical"):
            raise RbcVisionError("channel orientation must be 'horizontal' or 'vertical', "
                                 f"got {self.orientation!r}")
        if self.flow not in (1, -1):
            raise RbcVisionError(f"channel flow must be +1 or -1, got {self.flow!r}")
        if not abs(self.tilt_deg) < 45:
            raise RbcVisionError(f"channel tilt_deg must lie in (-45, 45), got {self.tilt_deg}")
        if self.width_um <= 0 or self.wall_um < 0:
            raise RbcVisionError("channel width_um must be > 0 and wall_um >= 0")

    def channel(self, id: int, shape, um_per_px: float) -> Channel:
        """The :class:`~rbcvision.geometry.Channel` of this spec in a view ``(H, W)``."""
        h, w = shape
        a = math.radians(self.tilt_deg)
        if self.orientation == "horizontal":
            centre = ((w - 1) / 2, (h - 1) / 2 if self.axis_px is None else self.axis_px)
            d = (math.cos(a), math.sin(a))
        else:
            centre = ((w - 1) / 2 if self.axis_px is None else self.axis_px, (h - 1) / 2)
            d = (-math.sin(a), math.cos(a))
        d = (d[0] * self.flow, d[1] * self.flow)
        t0, t1 = _clip_line(centre, d, w, h)
        origin = (centre[0] + t0 * d[0], centre[1] + t0 * d[1])
        return Channel(id, origin, d, 0.5 * self.width_um / um_per_px, float(t1 - t0))


def _clip_line(p, d, w, h):
    """Parameters ``t0 < t1`` where the line ``p + t d`` enters and leaves the image."""
    lo, hi = -math.inf, math.inf
    for pc, dc, size in ((p[0], d[0], w), (p[1], d[1], h)):
        if abs(dc) < 1e-12:
            continue
        ta, tb = (-0.5 - pc) / dc, (size - 0.5 - pc) / dc
        lo, hi = max(lo, min(ta, tb)), min(hi, max(ta, tb))
    if not hi > lo:
        raise RbcVisionError("channel axis misses the view; check axis_px and tilt_deg")
    return lo, hi


@dataclass(frozen=True)
class GroupSpec:
    """One cell, or a cluster moving rigidly, at a constant velocity along its channel."""

    s0_um: float
    """Axial position of the front cell's centroid at t = 0 (0 = upstream border;
    negative: enters later)."""
    velocity_um_s: float = 1390.0
    """Velocity along the axis, downstream > 0."""
    shapes: tuple[CellShape, ...] = (CellShape(),)
    """Cells, front (downstream) first."""
    gaps_um: tuple[float, ...] = ()
    """Surface gaps between consecutive cells (see :func:`place_cluster`)."""
    offsets_um: tuple[float, ...] | None = None
    """Offset of each cell's centroid from the axis; None = all on the axis."""
    nest_um: float = 0.0
    """Adhering cells nest their fronts into the rear ahead within this distance."""
    channel: int = 0
    """Index into :attr:`SceneSpec.channels`."""

    def __post_init__(self):
        if not (math.isfinite(self.s0_um) and math.isfinite(self.velocity_um_s)):
            raise RbcVisionError(f"group s0_um and velocity_um_s must be finite, got "
                                 f"{self.s0_um}, {self.velocity_um_s}")
        if len(self.shapes) == 0:
            raise RbcVisionError("a group needs at least one cell shape")
        if self.nest_um < 0:
            raise RbcVisionError(f"group nest_um must be >= 0, got {self.nest_um}")

    def outlines_um(self, n_points: int = 96) -> list[np.ndarray]:
        """Member outlines in the cluster frame (um, front cell centroid at x = 0)."""
        return place_cluster(self.shapes, self.gaps_um, offsets_um=self.offsets_um,
                             nest_um=self.nest_um, n_points=n_points)


@dataclass(frozen=True)
class SceneSpec:
    """A synthetic recording: view, calibration, channels, cells and optics."""

    width_px: int = 960
    """View width (the paper's 0.25 mm field at 0.25 um/px is 1000 px)."""
    height_px: int = 88
    """View height."""
    um_per_px: float = 0.25
    """Pixel size."""
    fps: float = 30.0
    """Frame rate."""
    n_frames: int = 100
    """Frames to render."""
    channels: tuple[ChannelSpec, ...] = (ChannelSpec(),)
    """Channels (or chamber paths) in the view."""
    groups: tuple[GroupSpec, ...] = ()
    """Cells and clusters, each in one of the channels."""
    optics: Optics = field(default_factory=Optics)
    """Optics and camera."""
    stuck: tuple[GroupSpec, ...] = ()
    """Cells or debris stuck at ``s0_um`` (velocity ignored): drawn in every frame,
    not in the truth, for the background model to remove."""
    n_points: int = 96
    """Vertices per cell outline."""
    motion: MotionSpec = field(default_factory=MotionSpec)
    """Departures from one constant velocity per group (Poiseuille lag, fluctuation
    along a track, a minimum gap to the group ahead); default none."""

    def __post_init__(self):
        if self.width_px < 8 or self.height_px < 8:
            raise RbcVisionError(f"view must be at least 8x8 px, got "
                                 f"{self.width_px}x{self.height_px}")
        if self.n_frames < 1:
            raise RbcVisionError(f"n_frames must be >= 1, got {self.n_frames}")
        Calibration(self.um_per_px, self.fps)  # validates both
        for g in self.groups + self.stuck:
            if not 0 <= g.channel < len(self.channels):
                raise RbcVisionError(f"group channel {g.channel} is not one of the "
                                     f"{len(self.channels)} channels")

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height_px, self.width_px)

    @property
    def calibration(self) -> Calibration:
        return Calibration(self.um_per_px, self.fps, source="synthetic")

    def build_channels(self) -> list[Channel]:
        return [c.channel(i, self.shape, self.um_per_px) for i, c in enumerate(self.channels)]


# ---------------------------------------------------------------------------
# rendering
# ---------------------------------------------------------------------------
def wall_polygons(channel: Channel, spec: ChannelSpec, um_per_px: float,
                  margin_px: float = 50.0) -> list[np.ndarray]:
    """The two wall lines of ``channel`` as polygons (pixels), extended past the view."""
    t = spec.wall_um / um_per_px
    s0, s1 = -margin_px, channel.length_px + margin_px
    polys = []
    for side in (+1, -1):
        a = side * channel.half_width_px
        b = side * (channel.half_width_px + t)
        s = np.array([s0, s1, s1, s0])
        off = np.array([a, a, b, b])
        polys.append(np.stack(channel.from_axis(s, off), 1))
    return polys


class _Placed:
    """Outlines of one group in its channel frame, in pixels, for fast per-frame placement."""

    def __init__(self, group: GroupSpec, channel: Channel, um_per_px: float, fps: float,
                 first_id: int, n_points: int, chamber: bool):
        self.group = group
        self.channel = channel
        self.chamber = chamber
        outs = group.outlines_um(n_points)
        self.local = [o / um_per_px for o in outs]  # (K, 2): s, offset relative to the front
        same_k = len({len(o) for o in outs}) == 1
        self.stack = np.stack(self.local) if same_k else None
        self.ids = np.arange(first_id, first_id + len(outs))
        self.kinds = [sh.kind if isinstance(sh, CellShape) else OTHER for sh in group.shapes]
        self.v_px_frame = group.velocity_um_s / um_per_px / fps
        self.s0_px = group.s0_um / um_per_px
        lo = min(o[:, 0].min() for o in self.local)
        hi = max(o[:, 0].max() for o in self.local)
        self.extent = (lo, hi)

    def outlines_at(self, frame: float, s_front: float | None = None):
        """Member outlines in image pixels: (n, K, 2) array, or a list if K differs
        (front centroid at ``s_front``, px; default where the constant velocity puts it)."""
        if s_front is None:
            s_front = self.s0_px + self.v_px_frame * frame
        if self.stack is not None:
            x, y = self.channel.from_axis(s_front + self.stack[..., 0], self.stack[..., 1])
            return np.stack([x, y], -1)
        out = []
        for o in self.local:
            x, y = self.channel.from_axis(s_front + o[:, 0], o[:, 1])
            out.append(np.stack([x, y], 1))
        return out


def _inside(xy: np.ndarray, w: int, h: int) -> bool:
    return bool(xy[:, 0].min() >= -0.5 and xy[:, 1].min() >= -0.5
                and xy[:, 0].max() <= w - 0.5 and xy[:, 1].max() <= h - 0.5)


def _touches(xy: np.ndarray, w: int, h: int) -> bool:
    return bool(xy[:, 0].max() > -0.5 and xy[:, 1].max() > -0.5
                and xy[:, 0].min() < w - 0.5 and xy[:, 1].min() < h - 0.5)


def render_recording(spec: SceneSpec, *, seed: int = 0, frames_out=None,
                     cluster_params=None):
    """Render a recording and its truth.

    Parameters
    ----------
    spec : SceneSpec
    seed : int
        Seeds dust and noise (``np.random.default_rng(seed)``).
    frames_out : ndarray, optional
        ``(n_frames, H, W)`` array of the optics' dtype to render into (e.g. a memmap).
    cluster_params : rbcvision.clusters.ClusterParams, optional
        For the truth's clusters and pairs (default: the pipeline's defaults).

    Returns
    -------
    frames : (T, H, W) ndarray
        uint8 / uint16 / float32 by ``spec.optics.bit_depth``.
    truth : dict of DataFrame
        ``cells``, ``pairs``, ``clusters`` and ``tracks`` in the public contract
        columns (``particle`` = the true cell id; ``cells`` has extra ``edge`` and
        ``group`` columns; clusters and pairs from
        :func:`rbcvision.clusters.find_clusters` on the true outlines), and
        ``detections``: the pixel truth (the segmentation's columns + ``particle``,
        ``velocity``, ``group``, ``edge``).
    channels : list of Channel
        The channels (not the chamber paths), oriented with the flow; ``id`` is
        the index in ``spec.channels``.
    """
    h, w = spec.shape
    paths, mic, frames = _setup(spec, seed, frames_out)
    placed, next_id = [], 0
    for g in spec.groups:
        p = _Placed(g, paths[g.channel], spec.um_per_px, spec.fps, next_id, spec.n_points,
                    spec.channels[g.channel].chamber)
        placed.append(p)
        next_id += len(p.ids)
    density = mic.densities(next_id)  # one darkness per cell, kept in every frame
    exposure_frames = spec.optics.exposure_s * spec.fps
    # which groups can show in a frame: their axial extent overlaps the view
    s0 = np.array([p.s0_px for p in placed])
    v = np.array([p.v_px_frame for p in placed])
    moving = None if spec.motion.constant else _group_motion(spec, placed)
    vmax = np.abs(v) if moving is None else np.abs(moving[1]).max(1, initial=0.0)
    lo = np.array([p.extent[0] for p in placed]) - 5 - vmax * exposure_frames
    hi = np.array([p.extent[1] for p in placed]) + 5 + vmax * exposure_frames
    length = np.array([p.channel.length_px for p in placed])
    parts = []
    for k in range(spec.n_frames):
        outlines, motion, dens = [], [], []
        front = s0 + v * k if moving is None else moving[0][:, k]
        show = np.flatnonzero((front + hi > 0) & (front + lo < length)) if placed else []
        for gi in show:
            p = placed[gi]
            vk = p.v_px_frame if moving is None else float(moving[1][gi, k])
            d = np.asarray(p.channel.direction) * vk * exposure_frames
            xy = p.outlines_at(k, None if moving is None else float(front[gi]))
            outlines.extend(xy)
            motion.extend([d] * len(xy))
            dens.extend(density[p.ids])
            parts.append(_truth_rows(k, xy, p, gi, w, h, vk))
        frames[k] = mic.frame(outlines, t_s=k / spec.fps,
                              motion_px=np.array(motion) if motion else None,
                              density=np.array(dens) if dens else None)
    return _finish(spec, paths, frames, [r for part in parts for r in part], cluster_params)


def _group_motion(spec: SceneSpec, placed: list[_Placed]):
    """(front px, velocity px/frame), each ``(G, n_frames)``, of the placed groups."""
    offsets = [np.mean(p.group.offsets_um) if p.group.offsets_um else 0.0 for p in placed]
    return group_motion(
        spec.motion, s0_px=[p.s0_px for p in placed], v_px_frame=[p.v_px_frame for p in placed],
        offset_px=np.array(offsets, float) / spec.um_per_px,
        half_width_px=[p.channel.half_width_px for p in placed],
        extent_px=np.array([p.extent for p in placed], float).reshape(-1, 2),
        channel=np.array([p.group.channel for p in placed], np.int64), n_frames=spec.n_frames,
        fps=spec.fps, um_per_px=spec.um_per_px)


def _setup(spec: SceneSpec, seed: int, frames_out):
    """Channel frames, the microscope (walls, dust, noise) and the output array."""
    h, w = spec.shape
    rng = np.random.default_rng(seed)
    paths = spec.build_channels()
    walls = [p for c, cs in zip(paths, spec.channels, strict=True)
             if cs.wall_um > 0 and not cs.chamber for p in wall_polygons(c, cs, spec.um_per_px)]
    stuck = [o for g in spec.stuck for o in _Placed(
        g, paths[g.channel], spec.um_per_px, spec.fps, 0, spec.n_points, False).outlines_at(0)]
    mic = Microscope(spec.shape, optics=spec.optics, walls=walls, rng=rng, stuck=stuck,
                     um_per_px=spec.um_per_px)
    if frames_out is None:
        return paths, mic, np.empty((spec.n_frames, h, w), spec.optics.dtype)
    if frames_out.shape != (spec.n_frames, h, w) or frames_out.dtype != spec.optics.dtype:
        raise RbcVisionError(f"frames_out must be {(spec.n_frames, h, w)} "
                             f"{spec.optics.dtype}, got {frames_out.shape} {frames_out.dtype}")
    return paths, mic, frames_out


def _finish(spec: SceneSpec, paths, frames, rows, cluster_params=None):
    """Truth tables from the truth rows; the channels (not chamber paths)."""
    det = pd.DataFrame(rows, columns=list(DETECTION_COLUMNS)) if rows else empty_detections()
    if rows:
        det = det.astype({"frame": "int64", "channel": "int64", "blob": "int64",
                          "particle": "int64", "group": "int64", "edge": "bool"})
    channels = [c for c, cs in zip(paths, spec.channels, strict=True) if not cs.chamber]
    truth = truth_tables(det, channels, spec.calibration, cluster_params=cluster_params)
    truth["detections"] = det
    return frames, truth, channels


def render_cells(spec: SceneSpec, cells: pd.DataFrame, *, seed: int = 0, frames_out=None,
                 cluster_params=None):
    """Render given outlines frame by frame (e.g. a simulation) with truth.

    Parameters
    ----------
    spec : SceneSpec
        View, calibration, channels and optics; ``spec.groups`` is ignored.
    cells : DataFrame
        One row per cell and frame: ``frame`` (0 .. n_frames-1), ``particle``
        (true id), ``channel`` (index into ``spec.channels``), ``outline_um``
        ((K, 2) array of ``s, offset`` in um in that channel's frame, ``s`` from
        its upstream border). Optional: ``velocity_um_s`` (along the axis; default
        from the centroid track, used for motion blur and the truth), ``shape``
        (default "other"), ``group`` (default -1).
    seed : int
    frames_out, cluster_params
        As in :func:`render_recording`.

    Returns
    -------
    frames, truth, channels
        As :func:`render_recording`.
    """
    need = {"frame", "particle", "channel", "outline_um"}
    missing = sorted(need - set(cells.columns))
    if missing:
        raise RbcVisionError(f"render_cells needs columns {sorted(need)}; missing {missing}")
    h, w = spec.shape
    paths, mic, frames = _setup(spec, seed, frames_out)
    cells = cells.reset_index(drop=True)
    frame = cells["frame"].to_numpy(np.int64)
    chan = cells["channel"].to_numpy(np.int64)
    if len(cells) and (frame.min() < 0 or frame.max() >= spec.n_frames):
        raise RbcVisionError(f"cells.frame must lie in [0, {spec.n_frames}), got "
                             f"{frame.min()}..{frame.max()}")
    if len(cells) and (chan.min() < 0 or chan.max() >= len(spec.channels)):
        raise RbcVisionError(f"cells.channel must index the {len(spec.channels)} channels")
    um = spec.um_per_px
    # centroid track s (um) per particle -> default velocity
    local = [np.asarray(o, float) / um for o in cells["outline_um"]]
    if "velocity_um_s" in cells:
        v_px = cells["velocity_um_s"].to_numpy(float) / um / spec.fps
    else:
        s_c = np.array([polygon_centroid(o)[0] for o in local])
        v_px = _track_velocity(cells["particle"].to_numpy(), frame, s_c)
    kinds = cells["shape"].astype(str).to_numpy() if "shape" in cells else \
        np.full(len(cells), OTHER)
    groups = cells["group"].to_numpy(np.int64) if "group" in cells else \
        np.full(len(cells), -1)
    exposure_frames = spec.optics.exposure_s * spec.fps
    order = np.argsort(frame, kind="stable")
    bounds = np.searchsorted(frame[order], np.arange(spec.n_frames + 1))
    ids, which = np.unique(cells["particle"].to_numpy(), return_inverse=True)
    density = mic.densities(len(ids))[which]  # one darkness per cell
    rows = []
    for k in range(spec.n_frames):
        outlines, motion = [], []
        sel = order[bounds[k]:bounds[k + 1]]
        for i in sel:
            ch, cs = paths[chan[i]], spec.channels[chan[i]]
            xy = np.stack(ch.from_axis(local[i][:, 0], local[i][:, 1]), 1)
            outlines.append(xy)
            motion.append(np.asarray(ch.direction) * v_px[i] * exposure_frames)
            if not _touches(xy, w, h):
                continue
            m = measure_outline(xy, ch)
            if cs.chamber:
                m.update(s=np.nan, offset=np.nan, front=np.nan, rear=np.nan)
            rows.append({"frame": k, **m, "channel": -1 if cs.chamber else int(chan[i]),
                         "shape": kinds[i], "blob": int(groups[i]), "outline": xy,
                         "particle": int(cells["particle"].iat[i]), "velocity": v_px[i],
                         "group": int(groups[i]), "edge": not _inside(xy, w, h)})
        frames[k] = mic.frame(outlines, t_s=k / spec.fps,
                              motion_px=np.array(motion) if motion else None,
                              density=density[sel] if len(sel) else None)
    return _finish(spec, paths, frames, rows, cluster_params)


def _track_velocity(particle, frame, s) -> np.ndarray:
    """Per-row ds/dframe of each particle's track (central differences; 0 if seen once)."""
    v = np.zeros(len(s))
    order = np.lexsort((frame, particle))
    p, f, ss = particle[order], frame[order], s[order]
    for a, b in _runs(p):
        if b - a > 1:
            v[order[a:b]] = np.gradient(ss[a:b], f[a:b])
    return v


def _runs(values):
    """(start, stop) of each run of equal consecutive values."""
    edges = np.flatnonzero(np.r_[True, values[1:] != values[:-1], True])
    return zip(edges[:-1], edges[1:], strict=True)


def _truth_rows(k, xy, p: _Placed, gi, w, h, velocity: float) -> list[dict]:
    """Truth rows of the members of group ``p`` that show in frame ``k`` (moving at
    ``velocity`` px per frame)."""
    if isinstance(xy, np.ndarray):
        m = measure_outlines(xy, p.channel)
        ms = [{key: float(v[i]) for key, v in m.items()} for i in range(len(xy))]
    else:
        ms = [measure_outline(o, p.channel) for o in xy]
    rows = []
    for o, m, pid, kind in zip(xy, ms, p.ids, p.kinds, strict=True):
        if p.chamber:
            m.update(s=np.nan, offset=np.nan, front=np.nan, rear=np.nan)
        if _touches(o, w, h):
            rows.append({"frame": k, **m, "channel": -1 if p.chamber else p.channel.id,
                         "shape": kind, "blob": gi,
                         "outline": o, "particle": int(pid), "velocity": velocity,
                         "group": gi, "edge": not _inside(o, w, h)})
    return rows


def render_single_frame(outlines_um, *, shape=(88, 240), um_per_px: float = 0.25,
                        channel: ChannelSpec | None = ChannelSpec(),
                        centres_um=None, optics: Optics | None = None, seed: int = 0):
    """One frame of given cells (no motion), for quick tests.

    Parameters
    ----------
    outlines_um : sequence of (K, 2) ndarray
        Outlines in um in the channel frame (``x`` downstream, ``y`` offset), as
        :func:`place_cluster` returns; placed so that ``(0, 0)`` lies at the
        channel's centre point (or at ``centres_um`` (s, offset) per outline).
    shape : (int, int)
        ``(H, W)``.
    channel : ChannelSpec or None
        None: no walls, a horizontal axis through the centre for the truth.

    Returns
    -------
    frame : (H, W) ndarray
    truth : DataFrame
        Pixel truth detections (see :func:`render_recording`) for frame 0.
    channel : Channel
    """
    optics = optics or Optics()
    cs = channel or ChannelSpec(wall_um=0.0)
    ch = cs.channel(0, shape, um_per_px)
    mid = ch.length_px / 2
    rows, outs = [], []
    for i, o in enumerate(outlines_um):
        c = (0.0, 0.0) if centres_um is None else centres_um[i]
        s = mid + (c[0] + o[:, 0]) / um_per_px
        off = (c[1] + o[:, 1]) / um_per_px
        xy = np.stack(ch.from_axis(s, off), 1)
        outs.append(xy)
        rows.append({"frame": 0, **measure_outline(xy, ch), "channel": 0, "shape": OTHER,
                     "blob": 0, "outline": xy, "particle": i, "velocity": 0.0, "group": 0,
                     "edge": not _inside(xy, shape[1], shape[0])})
    walls = wall_polygons(ch, cs, um_per_px) if channel is not None and cs.wall_um > 0 else []
    mic = Microscope(shape, optics=optics, walls=walls, rng=np.random.default_rng(seed),
                     um_per_px=um_per_px)
    frame = mic.frame(outs, density=mic.densities(len(outs)))
    det = pd.DataFrame(rows, columns=list(DETECTION_COLUMNS)) if rows else empty_detections()
    return frame, det, ch


# Random trains and the accuracy scenes live in rbcvision.render.trains (re-exported).
from .trains import PRESETS, TRAIN_KINDS, preset_scene, random_train  # noqa: E402, F401
