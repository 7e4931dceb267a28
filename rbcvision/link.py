"""Link detections into tracks with trackpy, using the estimated flow.

A cell moves several cell spacings per frame (1.39 mm/s at 30 fps is 46 um per
frame; cells in a cluster sit 5-8 um apart), so nearest-neighbour linking in
image coordinates would pair a cell with its neighbour. Each channel is linked
in de-flowed coordinates ``(s - v * frame, offset)``, where ``v`` is the
channel's displacement per frame from :mod:`rbcvision.flow`: what is left is
each cell's small departure from the mean flow, which a per-track velocity
predictor (passed to trackpy's ``Linker``) learns as the track grows: a line
fit over the track's latest detections, its slope pooled over the cells of its
rouleau, so that one misplaced split does not throw the next prediction onto a
neighbour. Cells cut by an end of the view are linked at their uncut end. The
search range is a fraction of the measured cell length, so it scales with the
pixel size without assuming one.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numba import njit

from .errors import RbcVisionError


@dataclass(frozen=True)
class LinkParams:
    """Settings of the linking; every field is a TOML key of its ``[link]`` table.

    Only what linking reads: the flow estimate's settings are
    :class:`rbcvision.flow.FlowParams`, the limits of the summary's warnings
    :class:`rbcvision.quality.QualityParams`.
    """

    memory: int = 1
    """Frames a cell may vanish for and keep its id."""
    velocity_window: int = 5
    """Latest detections of a track whose line fit predicts its next position (2:
    the last step's velocity, trackpy's ``NearestVelocityPredict``). A longer fit
    keeps one misplaced detection from throwing the next prediction twice as far."""
    pool_velocities: bool = True
    """Predict each track with the median fitted velocity of the tracks within two
    median cell lengths (its rouleau, itself included) rather than its own: a
    cluster's cells move together, and a young track's own velocity carries a
    misplaced detection's full error. Channels only (not cells outside them)."""
    uncut_ends: bool = True
    """Link a cell cut by an end of the view (leaving or entering) at its uncut end
    plus the whole cells' median end-to-centroid distance, not at its visible
    centroid, which lags (leads) by up to half a length."""
    search_fraction: float = 0.5
    """Search range along the axis, as a fraction of the median cell length,
    around the predicted position (cells in a cluster are about one length apart)."""
    offset_search_fraction: float = 0.4
    """Search range across the axis, as a fraction of the median cell width."""
    stitch_fraction: float = 0.25
    """After linking, a track that starts where another ended (within ``memory`` + 1
    frames) continues it when the gap, bridged with the tracks' fitted velocities,
    is below this fraction of the median cell length. It mends the first step of a
    cell whose speed departs from the flow by more than the search range."""
    free_search_fraction: float = 0.9
    """Cells outside every channel (a wide chamber: no flow axis to de-flow along)
    are linked in x, y with this fraction of the median cell size as search range."""

    def __post_init__(self):
        if not isinstance(self.memory, int) or self.memory < 0:
            raise RbcVisionError(f"link.memory must be an integer >= 0, got {self.memory!r}")
        if not isinstance(self.velocity_window, int) or self.velocity_window < 2:
            raise RbcVisionError(f"link.velocity_window must be an integer >= 2 (frames), "
                                 f"got {self.velocity_window!r}")
        for name in ("search_fraction", "offset_search_fraction", "stitch_fraction",
                     "free_search_fraction"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise RbcVisionError(f"link.{name} must be a positive number, got {value!r}")


@contextlib.contextmanager
def _quiet_trackpy():
    """Silence trackpy's per-frame INFO lines (it logs to stdout) and restore after."""
    logger = logging.getLogger("trackpy")
    level = logger.level
    logger.setLevel(max(level, logging.WARNING))
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", module="trackpy")
            yield
    finally:
        logger.setLevel(level)


class _TrackVelocityPredictor:
    """trackpy predictor: each track continues along a line fitted to its latest positions.

    The line is a least-squares fit of position on frame over the track's last
    ``window`` detections. Extrapolating from the last position at the last
    step's velocity (trackpy's :class:`~trackpy.predict.NearestVelocityPredict`)
    doubles a misplaced detection's error in the prediction, and a split line
    that flips the other way the frame after triples it (inside a rouleau a
    wrong split puts a centroid 5-6 px off: 17 px, beyond the 14-px search
    range). With ``pool`` the slope is the median of the fitted slopes of the
    tracks within ``neighbour_px`` (itself included): a rouleau's cells move
    together, and a young track's own slope carries its misplaced detection in
    full. A track seen once takes that median (without ``pool``: the nearest
    fitted track's slope), else zero: the mean flow, in de-flowed coordinates.
    Only the tracks trackpy passes in (alive, or within memory) are kept, so the
    state does not grow with the recording.
    """

    def __init__(self, ndim: int, neighbour_px: float, window: int, pool: bool):
        self.ndim, self.neighbour_px, self.window, self.pool = ndim, neighbour_px, window, pool
        self.index: dict[int, int] = {}                 # track id -> row of the arrays
        self.t = np.empty((0, window))                  # frames, oldest first, NaN-padded
        self.pos = np.empty((0, window, ndim))

    def __call__(self, t1, points):
        points = list(points)
        n = len(points)
        tid = [p.track.id for p in points]
        pos = np.array([p.pos for p in points], dtype=float).reshape(n, self.ndim)
        t = np.array([p.t for p in points], dtype=float)
        row = np.array([self.index.get(i, -1) for i in tid], dtype=np.int64)
        self.t, self.pos, out = _line_predict(self.t, self.pos, row, pos, t, float(t1),
                                              self.neighbour_px**2, self.pool)
        self.index = dict(zip(tid, range(n), strict=True))
        return out


@njit(cache=True)
def _line_predict(old_t, old_p, row, pos, t, t1, near2, pool):
    """Histories joined by the new detections, and each row's position at ``t1``.

    ``old_t`` (m, k) frames (NaN: none, oldest first) and ``old_p`` (m, k, d)
    positions of the tracks of the last call; ``row`` (n,) each point's row in
    them (-1: new track), ``pos`` (n, d) and ``t`` (n,) its last detection.
    Returns the new ``(n, k)`` and ``(n, k, d)`` histories and the ``(n, d)``
    predictions. A kernel: ~10 small tracks a frame, where numpy's per-call
    overhead would cost ten times the arithmetic.
    """
    n, k = row.shape[0], old_t.shape[1]
    d = pos.shape[1]
    hist_t = np.full((n, k), np.nan)
    hist_p = np.full((n, k, d), np.nan)
    vel = np.full((n, d), np.nan)
    base = np.empty((n, d))      # the fitted line's mean position, at frame tm
    tm = t.copy()
    for i in range(n):
        j = row[i]
        if j >= 0:
            hist_t[i] = old_t[j]
            hist_p[i] = old_p[j]
        if not (j >= 0 and t[i] <= hist_t[i, k - 1]):   # a new detection (not memory)
            hist_t[i, :k - 1] = hist_t[i, 1:].copy()
            hist_p[i, :k - 1] = hist_p[i, 1:].copy()
            hist_t[i, k - 1] = t[i]
            hist_p[i, k - 1] = pos[i]
        cnt, st = 0, 0.0
        for q in range(k):
            if hist_t[i, q] == hist_t[i, q]:
                cnt += 1
                st += hist_t[i, q]
        tm[i] = st / cnt
        stt = 0.0
        for q in range(k):
            if hist_t[i, q] == hist_t[i, q]:
                stt += (hist_t[i, q] - tm[i]) ** 2
        for c in range(d):
            sp = 0.0
            for q in range(k):
                if hist_t[i, q] == hist_t[i, q]:
                    sp += hist_p[i, q, c]
            base[i, c] = sp / cnt
            if stt > 0:
                sv = 0.0
                for q in range(k):
                    if hist_t[i, q] == hist_t[i, q]:
                        sv += (hist_t[i, q] - tm[i]) * (hist_p[i, q, c] - base[i, c])
                vel[i, c] = sv / stt
        if stt == 0:         # seen once: extrapolate from the detection itself
            tm[i] = t[i]
            base[i] = pos[i]
    out = np.empty((n, d))
    buf = np.empty(n)
    for i in range(n):
        for c in range(d):
            v = vel[i, c]
            if pool or v != v:
                # the median over fitted tracks within reach (pool), or the nearest one's
                m, best, vbest = 0, np.inf, np.nan
                for j in range(n):
                    if vel[j, 0] != vel[j, 0]:
                        continue
                    r2 = 0.0
                    for e in range(d):
                        r2 += (pos[j, e] - pos[i, e]) ** 2
                    if r2 <= near2:
                        buf[m] = vel[j, c]
                        m += 1
                        if r2 < best:
                            best, vbest = r2, vel[j, c]
                if pool:
                    v = np.median(buf[:m]) if m else 0.0
                else:
                    v = vbest if m else 0.0
            out[i, c] = base[i, c] + v * (t1 - tm[i])
    return hist_t, hist_p, out


def link_tracks(detections: pd.DataFrame, channels, flow, *, params: LinkParams = LinkParams()):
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
        across channels, -1 if the row could not be linked) and ``velocity``
        (float64, px per frame along the axis from a line fit of ``s`` against
        ``frame`` over the track; NaN for single-frame tracks and cells outside
        every channel).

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
        return out
    order = np.argsort(out["frame"].to_numpy(np.int64), kind="stable")
    linker = TrackLinker(channels, flow, params=params, reference=detections)
    linker.add(out.iloc[order])
    particle = np.empty(len(out), np.int64)
    particle[order] = linker.particles()
    return with_tracks(out, particle, channels)


def with_tracks(cells: pd.DataFrame, particle: np.ndarray, channels) -> pd.DataFrame:
    """``cells`` (modified) with ``particle`` and the tracks' ``velocity`` columns."""
    cells["particle"] = np.asarray(particle, np.int64)
    inside = cells["channel"].isin({c.id for c in channels}).to_numpy()
    cells["velocity"] = (np.where(inside, track_velocity(cells), np.nan) if len(cells)
                         else np.full(0, np.nan))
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

    def __init__(self, channels, flow, *, params: LinkParams = LinkParams(),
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
            length = _median_size(sub)[0]
            return _ChannelLinker(self.trackpy, (r_s, r_o), p, 2.0 * length, v=v,
                                  stitch=(p.stitch_fraction * length, r_o),
                                  cut=(_CutEnds(self.view_px[ch_id], length)
                                       if p.uncut_ends else None))
        size = _free_size(sub)
        return _ChannelLinker(self.trackpy, p.free_search_fraction * size, p, 2.0 * size)


#: largest group of cells within reach of each other that trackpy solves at once (its
#: default, 15, can take minutes on one frame of a crowded view: the search is
#: exhaustive); larger groups are split by the adaptive search, else not linked
_MAX_SUBNET = 10


@functools.lru_cache(maxsize=1)
def _bounded_linker(trackpy):
    """trackpy's ``Linker`` with ``_MAX_SUBNET`` as its adaptive subnet size."""
    return type("BoundedLinker", (trackpy.linking.Linker,),
                {"MAX_SUB_NET_SIZE_ADAPTIVE": _MAX_SUBNET})


class _ChannelLinker:
    """One channel's trackpy ``Linker``, fed frame by frame (``v`` set: de-flowed
    ``s, offset`` and stitched; else ``x, y``)."""

    def __init__(self, trackpy, search_range, params: LinkParams, neighbour_px: float, *,
                 v: float | None = None, stitch=None, cut: _CutEnds | None = None):
        ndim = 2
        smallest = float(np.min(search_range))
        self.oversize = trackpy.linking.utils.SubnetOversizeException
        self.dense_frames = 0
        self.linker = _bounded_linker(trackpy)(
            search_range, memory=params.memory,
            # pooling over a rouleau is for channels (single file); a chamber's
            # neighbours may move apart
            predictor=_TrackVelocityPredictor(ndim, neighbour_px, params.velocity_window,
                                              params.pool_velocities and v is not None),
            adaptive_stop=0.1 * smallest, adaptive_step=0.9)
        self.v, self.stitch, self.memory, self.cut = v, stitch, params.memory, cut
        self.last_t = None
        self.parts: list[dict] = []

    def add(self, sub: pd.DataFrame) -> None:
        frame = sub["frame"].to_numpy(np.int64)
        if self.v is None:
            pos = np.c_[sub["x"].to_numpy(float), sub["y"].to_numpy(float)]
        else:
            s = self.cut.axial(sub) if self.cut is not None else sub["s"].to_numpy(float)
            pos = np.c_[s - self.v * frame, sub["offset"].to_numpy(float)]
        good = np.isfinite(pos).all(axis=1)
        particle = np.full(len(sub), -1, np.int64)
        where = np.flatnonzero(good)
        if len(where):
            fr = frame[where]
            cuts = np.flatnonzero(np.diff(fr)) + 1
            for idx in np.split(where, cuts):
                self._level(int(frame[idx[0]]), pos[idx])
                particle[idx] = self.linker.particle_ids
        part = {"frame": frame, "particle": particle}
        if self.v is not None:
            part.update(s=s, offset=sub["offset"].to_numpy(float))
        self.parts.append(part)

    def _level(self, t: int, coords: np.ndarray) -> None:
        if self.last_t is None:
            self._start(t, coords)
        else:
            if t <= self.last_t:
                raise RbcVisionError(f"TrackLinker.add needs whole frames after the last "
                                     f"one added: got frame {t} after frame {self.last_t}")
            for gap in range(self.last_t + 1, t):   # frames without cells count for memory
                self.linker.next_level(np.empty((0, coords.shape[1])), gap)
            try:
                self.linker.next_level(coords, t)
            except self.oversize:
                # too many cells within reach of each other to link (even the adaptive
                # search gives up): their tracks end here and new ones start
                self.dense_frames += 1
                self._start(t, coords)
        self.last_t = t

    def _start(self, t: int, coords: np.ndarray) -> None:
        """New tracks for every point of frame ``t``."""
        # init_level restarts trackpy's class-wide track counter, shared with the
        # other channels' linkers: their next tracks would reuse ids they hold
        tracks = self.linker.track_cls
        after = next(tracks.counter) if hasattr(tracks, "counter") else 0
        self.linker.init_level(coords, t)
        if self.last_t is None:
            tracks.reset_counter(max(after, len(coords)))
            return
        for i, point in enumerate(self.linker.hash.points):   # (init_level numbers from 0)
            point.track.id = after + i
        tracks.reset_counter(after + len(coords))

    def particles(self) -> np.ndarray:
        f = pd.DataFrame({k: np.concatenate([p[k] for p in self.parts]) for k in self.parts[0]})
        if self.v is None:
            return f["particle"].to_numpy(np.int64).copy()
        return _stitch(f, self.v, *self.stitch, self.memory)


class _CutEnds:
    """Where trackpy should look for a cell cut by an end of the view: its uncut end.

    A cell leaving (entering) the view loses its front (rear) to the image
    border, so its visible centroid lags (leads) its true one by up to half a
    length — beyond the axial search range — and the neighbour behind (ahead)
    may take the cut cell's detection. The uncut end is where the whole cell's
    end is: the cut cell is linked at that end plus the median end-to-centroid
    distance of the whole cells (taken from the first rows that have them).

    Parameters
    ----------
    view_px : float
        Length of the channel's axis in view: ``s`` runs from 0 to it.
    length_px : float
        Median cell length; an end within 15 % of it from an end of the view is cut.
    """

    def __init__(self, view_px: float, length_px: float):
        self.view_px, self.length_px = view_px, length_px
        self.tol = 0.15 * length_px
        self.to_front = self.to_rear = math.nan    # median centroid-to-end distances (px)

    def axial(self, sub: pd.DataFrame) -> np.ndarray:
        """``s`` of each row (px), cut cells' replaced by their uncut end's estimate."""
        s = sub["s"].to_numpy(float)
        if not {"edge", "front", "rear"} <= set(sub.columns) or not len(sub):
            return s
        edge = sub["edge"].to_numpy(bool)
        front, rear = sub["front"].to_numpy(float), sub["rear"].to_numpy(float)
        if not math.isfinite(self.to_front):
            whole = ~edge & np.isfinite(front) & np.isfinite(rear) & np.isfinite(s)
            if not whole.any():
                return s
            self.to_front = float(np.median(front[whole] - s[whole]))
            self.to_rear = float(np.median(s[whole] - rear[whole]))
        short = edge & (front - rear < self.length_px)   # longer: a merged blob, leave it
        front_cut = short & (front >= self.view_px - self.tol) & (rear > self.tol)
        rear_cut = short & (rear <= self.tol) & (front < self.view_px - self.tol)
        s = s.copy()
        s[front_cut] = rear[front_cut] + self.to_rear
        s[rear_cut] = front[rear_cut] - self.to_front
        return s


def search_ranges(sub: pd.DataFrame, sigma: float, params: LinkParams) -> tuple[float, float]:
    """Axial and cross search ranges (px) from the cells' median size and the flow spread."""
    length, width = _median_size(sub)
    r_s = params.search_fraction * length
    if math.isfinite(sigma):
        # An uncertain flow needs room, but never more than ~ half a cell spacing.
        r_s = max(r_s, min(3.0 * sigma, 0.7 * length))
    return max(r_s, 1.0), max(params.offset_search_fraction * width, 1.0)


def _median_size(sub: pd.DataFrame) -> tuple[float, float]:
    """Median cell length and width (px) in a channel; sqrt(area) where unmeasured."""
    length = float(np.nanmedian(sub["length"])) if len(sub) else math.nan
    width = float(np.nanmedian(sub["width"])) if "width" in sub and len(sub) else length
    if not math.isfinite(length) or length <= 0:
        length = math.sqrt(max(float(np.nanmedian(sub.get("area", pd.Series([25.0])))), 1.0))
    if not math.isfinite(width) or width <= 0:
        width = length
    return length, width


def _free_size(sub) -> float:
    """Median cell size (px) outside channels: the larger extent, else sqrt(area)."""
    ext = np.fmax(sub["length"].to_numpy(float), sub["width"].to_numpy(float)) \
        if {"length", "width"} <= set(sub.columns) else np.full(len(sub), np.nan)
    size = float(np.nanmedian(ext)) if np.isfinite(ext).any() else math.nan
    if not math.isfinite(size) or size <= 0:
        area = float(np.nanmedian(sub["area"])) if "area" in sub else math.nan
        size = math.sqrt(area) if math.isfinite(area) and area > 0 else 5.0
    return size


def _stitch(f: pd.DataFrame, v0: float, r_s: float, r_o: float, memory: int) -> np.ndarray:
    """Join track pieces: B continues A if it starts just after A ends, where A would be.

    The bridge uses the fitted velocity of B (else A, else the flow ``v0``);
    each end joins at most one start (mutual best by axial residual).
    """
    particle = f["particle"].to_numpy(np.int64).copy()
    ok = particle >= 0
    if ok.sum() < 2:
        return particle
    g = f[ok].assign(velocity=track_velocity(f[ok])).sort_values("frame", kind="stable")
    by = g.groupby("particle", sort=False)
    first, last = by.head(1).set_index("particle"), by.tail(1).set_index("particle")
    ends = pd.DataFrame({"a": last.index, "fa": last["frame"].to_numpy(),
                         "sa": last["s"].to_numpy(), "oa": last["offset"].to_numpy(),
                         "va": last["velocity"].to_numpy()})
    starts = pd.DataFrame({"b": first.index, "fb": first["frame"].to_numpy(),
                           "sb": first["s"].to_numpy(), "ob": first["offset"].to_numpy(),
                           "vb": first["velocity"].to_numpy()})
    cands = []
    for gap in range(1, memory + 2):
        cands.append(ends.assign(fb=ends["fa"] + gap).merge(starts, on="fb"))
    c = pd.concat(cands, ignore_index=True)
    if len(c) == 0:
        return particle
    v = c["vb"].where(np.isfinite(c["vb"]), c["va"]).fillna(v0).to_numpy()
    c["res"] = np.abs(c["sa"] + v * (c["fb"] - c["fa"]) - c["sb"])
    c = c[(c["res"] <= r_s) & (np.abs(c["oa"] - c["ob"]) <= r_o) & (c["a"] != c["b"])]
    c = c.sort_values("res", kind="stable")
    c = c.drop_duplicates("a").drop_duplicates("b")
    c = c.merge(c.drop_duplicates("b")[["a", "b"]], on=["a", "b"])
    if len(c) == 0:
        return particle
    parent = dict(zip(c["b"].to_numpy().tolist(), c["a"].to_numpy().tolist(), strict=True))

    def root(p):
        while p in parent:
            p = parent[p]
        return p

    roots = {p: root(p) for p in parent}
    lookup = np.vectorize(lambda p: roots.get(p, p), otypes=[np.int64])
    particle[ok] = lookup(particle[ok])
    return particle


def track_velocity(linked: pd.DataFrame) -> np.ndarray:
    """Per-row velocity (px/frame) of its track: least-squares slope of ``s`` on ``frame``.

    Rows flagged ``edge`` (outline cut by the image border: centroid biased) are
    left out of a track's fit when it has at least two other rows. NaN for rows
    with ``particle`` -1 and for tracks seen in one frame only.
    """
    p = linked["particle"].to_numpy(np.int64)
    t = linked["frame"].to_numpy(float)
    s = linked["s"].to_numpy(float)
    ok = (p >= 0) & np.isfinite(s)
    out = np.full(len(linked), np.nan)
    if not ok.any():
        return out
    if "edge" in linked:
        inner = ok & ~linked["edge"].to_numpy(bool)
        n_inner = np.bincount(p[inner], minlength=p.max() + 1)
        fit = inner | (ok & (n_inner[np.maximum(p, 0)] < 2))
    else:
        fit = ok
    slope = _slopes(p[fit], t[fit], s[fit])
    out[ok] = slope.reindex(p[ok]).to_numpy()
    return out


def _slopes(p, t, s) -> pd.Series:
    """Least-squares slope of s on t per id (NaN with fewer than two distinct t)."""
    uniq, inv = np.unique(p, return_inverse=True)
    n = np.bincount(inv).astype(float)
    t0 = np.bincount(inv, t) / n        # centre first: sums of squares stay small
    s0 = np.bincount(inv, s) / n
    dt = t - t0[inv]
    ds = s - s0[inv]
    stt = np.bincount(inv, dt * dt)
    sts = np.bincount(inv, dt * ds)
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = np.where(stt > 0, sts / stt, np.nan)
    return pd.Series(slope, index=uniq)


def summarize_tracks(linked: pd.DataFrame) -> pd.DataFrame:
    """One row per track, in pixels and frames.

    Returns
    -------
    DataFrame
        ``particle``, ``channel``, ``first_frame``, ``last_frame``, ``n_frames``,
        ``velocity`` (px/frame), ``mean_offset`` (px), ``shape`` (most frequent label).
    """
    cols = {"particle": "int64", "channel": "int64", "first_frame": "int64",
            "last_frame": "int64", "n_frames": "int64", "velocity": "float64",
            "mean_offset": "float64", "shape": "string"}
    tracked = linked[linked["particle"] >= 0]
    if len(tracked) == 0:
        return pd.DataFrame({c: pd.Series(dtype=d) for c, d in cols.items()})
    g = tracked.groupby("particle", sort=True)
    shape = (tracked.groupby(["particle", "shape"]).size().rename("k").reset_index()
             .sort_values(["particle", "k", "shape"], ascending=[True, False, True])
             .drop_duplicates("particle").set_index("particle")["shape"]
             if "shape" in tracked else None)
    table = pd.DataFrame({
        "channel": g["channel"].first(),   # linked per channel: one per track
        "first_frame": g["frame"].min(), "last_frame": g["frame"].max(),
        "n_frames": g["frame"].nunique(), "velocity": g["velocity"].first(),
        "mean_offset": g["offset"].mean(),
    })
    table["shape"] = shape.reindex(table.index) if shape is not None else ""
    return table.reset_index()[list(cols)].astype(cols)
