"""Linking a recording's detections, chunk by chunk or at once."""

from __future__ import annotations

import contextlib
import logging
import math
import warnings

import numpy as np
import pandas as pd

from .channel import _ChannelLinker, _CutEnds, _free_size, _median_size, search_ranges
from .params import LinkParams
from .velocity import cell_velocities


@contextlib.contextmanager
def _quiet_trackpy():
    """Silence trackpy's per-frame INFO lines (it logs to stdout) and make its linking
    deterministic (:func:`_points_hashed_by_uuid`), restoring both after."""
    import trackpy

    logger = logging.getLogger("trackpy")
    level = logger.level
    logger.setLevel(max(level, logging.WARNING))
    try:
        with warnings.catch_warnings(), _points_hashed_by_uuid(trackpy.linking.utils.Point):
            warnings.filterwarnings("ignore", module="trackpy")
            yield
    finally:
        logger.setLevel(level)


def _uuid_hash(point) -> int:
    return point.uuid


@contextlib.contextmanager
def _points_hashed_by_uuid(point_cls):
    """Within the block, trackpy's ``Point`` hashes by its creation number, not by ``id``.

    trackpy keeps candidate points in sets and iterates over them to build and solve
    subnets; hashed by ``id`` (memory address), that order, and so the links chosen
    among equal costs in a crowded subnet, changes from run to run (trackpy issue
    776; its fix hashes by ``uuid``). ``uuid`` numbers points in creation order,
    which is the same in every run. Equality stays identity, so sets stay correct
    where a restart of trackpy's counter gives two points one number. Nothing is
    changed if the class already defines its hash (a trackpy with the fix), and the
    class is restored on leaving: other users of trackpy see it unchanged.
    """
    if "__hash__" in vars(point_cls):
        yield
        return
    point_cls.__hash__ = _uuid_hash
    try:
        yield
    finally:
        del point_cls.__hash__


def link_tracks(detections: pd.DataFrame, channels, flow, *, params: LinkParams = LinkParams()):  # noqa: B008 (frozen)
    """Give every detection a track id and every track its axial velocity.

    Parameters
    ----------
    detections : DataFrame
        The detections table (``frame``, ``x``, ``y``, ``channel``, ``s``,
        ``offset``, ``length``, ``width``, ``area``, ...), with ``s`` increasing
        downstream (channels oriented by :func:`rbcvision.flow.orient_channels`).
    channels : sequence of Channel
        The oriented channels.
    flow : dict
        Channel id -> :class:`~rbcvision.flow.ChannelFlow` (px per frame,
        downstream); a missing or unmeasured channel is linked without de-flowing.
    params : LinkParams
        Memory and search ranges.

    Returns
    -------
    DataFrame
        A copy of ``detections`` (same index) with ``particle`` (int64, unique
        across channels, -1 if the row could not be linked), ``velocity``
        (float64, the cell's own px per frame along the axis: a line fit of ``s``
        against ``frame`` over ``params.cell_velocity_frames`` detections of its
        track around it; NaN for single-frame tracks and cells outside every
        channel) and ``velocity_err`` (its standard error from the residuals).

    Notes
    -----
    Cells outside every channel (a wide chamber) are linked in ``(x, y)`` with
    the same predictor and ``free_search_fraction`` of the median cell size.
    The same as :class:`TrackLinker` fed the whole table at once.
    """
    out = detections.copy()
    if len(out) == 0:
        out["particle"] = np.full(0, -1, np.int64)
        out["velocity"] = np.full(0, np.nan)
        out["velocity_err"] = np.full(0, np.nan)
        return out
    order = np.argsort(out["frame"].to_numpy(np.int64), kind="stable")
    linker = TrackLinker(channels, flow, params=params, reference=detections)
    linker.add(out.iloc[order])
    particle = np.empty(len(out), np.int64)
    particle[order] = linker.particles()
    return with_tracks(out, particle, channels, window=params.cell_velocity_frames)


def with_tracks(cells: pd.DataFrame, particle: np.ndarray, channels, *,
                window: int = LinkParams.cell_velocity_frames) -> pd.DataFrame:
    """``cells`` (modified) with ``particle`` and each cell's own ``velocity`` and
    ``velocity_err`` (px/frame, :func:`~rbcvision.link.velocity.cell_velocities`
    over ``window`` detections; NaN outside every channel)."""
    cells["particle"] = np.asarray(particle, np.int64)
    inside = cells["channel"].isin({c.id for c in channels}).to_numpy()
    v, e = cell_velocities(cells, window)
    cells["velocity"] = np.where(inside, v, np.nan)
    cells["velocity_err"] = np.where(inside, e, np.nan)
    return cells


class TrackLinker:
    """Link detections into tracks chunk by chunk, as they are found.

    Each channel is linked with its own trackpy ``Linker`` in de-flowed
    coordinates (cells outside every channel in ``x, y``), one frame after the
    other, so that a long recording is linked while it is still being read;
    track pieces are stitched when :meth:`particles` is called. Fed the whole
    table at once it is :func:`link_tracks`.

    Parameters
    ----------
    channels, flow, params
        As for :func:`link_tracks`.
    reference : DataFrame
        Detections whose median cell sizes set each channel's search ranges
        (the pipeline: those seen before the flow was final); a channel without
        reference rows takes its first chunk's.
    """

    def __init__(self, channels, flow, *, params: LinkParams = LinkParams(),  # noqa: B008 (frozen)
                 reference: pd.DataFrame | None = None):
        import trackpy

        self.trackpy = trackpy
        self.params = params
        self.flow = flow or {}
        self.ids = {c.id for c in channels}
        self.view_px = {c.id: float(c.length_px) for c in channels}
        self.reference = reference
        self._channels: dict[int, _ChannelLinker] = {}
        self._rows: list[tuple[int, np.ndarray]] = []   # (channel, positions) per add
        self._n = 0

    def add(self, detections: pd.DataFrame) -> None:
        """Link the next detections: whole frames, after every frame added before."""
        channel = detections["channel"].to_numpy(np.int64)
        for ch_id in np.unique(channel):
            rows = np.flatnonzero(channel == ch_id)
            sub = detections.iloc[rows]
            linker = self._channels.get(int(ch_id))
            if linker is None:
                linker = self._channels[int(ch_id)] = self._new(int(ch_id), sub)
            with _quiet_trackpy():
                linker.add(sub)
            self._rows.append((int(ch_id), rows + self._n))
        self._n += len(detections)

    @property
    def dense_frames(self) -> int:
        """Frames whose cells were too many within reach of each other to link (their
        tracks end there and new ones start), summed over the channels."""
        return sum(c.dense_frames for c in self._channels.values())

    def particles(self) -> np.ndarray:
        """Track id (int64, unique across channels, -1 unlinked) of every row added."""
        out = np.full(self._n, -1, np.int64)
        next_id = 0
        for ch_id in sorted(self._channels):
            rows = np.concatenate([r for c, r in self._rows if c == ch_id])
            particle = self._channels[ch_id].particles()
            ok = particle >= 0
            uniq, local = np.unique(particle[ok], return_inverse=True)
            particle[ok] = local + next_id
            next_id += len(uniq)
            out[rows] = particle
        return out

    def _new(self, ch_id: int, first: pd.DataFrame) -> _ChannelLinker:
        ref = self.reference
        sub = ref[ref["channel"] == ch_id] if ref is not None else first
        sub = sub if len(sub) else first
        p = self.params
        if ch_id in self.ids:
            f = self.flow.get(ch_id)
            v = f.displacement_px if (f is not None and f.measured) else 0.0
            sigma = f.uncertainty_px if (f is not None and f.measured) else math.nan
            r_s, r_o = search_ranges(sub, sigma, p)
            length, width = _median_size(sub)
            return _ChannelLinker(self.trackpy, (r_s, r_o), p, p.pool_reach * length, v=v,
                                  stitch=(p.stitch_fraction * length, r_o), length_px=length,
                                  width_px=width, view_px=self.view_px[ch_id],
                                  cut=(_CutEnds(self.view_px[ch_id], length)
                                       if p.uncut_ends else None))
        size = _free_size(sub)
        return _ChannelLinker(self.trackpy, p.free_search_fraction * size, p, 2.0 * size)
