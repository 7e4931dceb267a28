"""One channel's trackpy linker, its search ranges, cut cells and the stitching of pieces."""

from __future__ import annotations

import functools
import math

import numpy as np
import pandas as pd

from ..errors import RbcVisionError
from .chains import chain_steps, continued_from_before, unexplained_ends
from .params import LinkParams
from .predict import _TrackVelocityPredictor, spread_between
from .relink import ESTABLISHED, relink_end, splice, track_pace
from .single_file import single_file_linker
from .velocity import track_velocity

#: largest group of cells within reach of each other that trackpy solves at once (its
#: default, 15, can take minutes on one frame of a crowded view: the search is
#: exhaustive); larger groups are split by the adaptive search, else not linked
_MAX_SUBNET = 10


@functools.lru_cache(maxsize=1)
def _bounded_linker(trackpy):
    """trackpy's ``Linker`` with ``_MAX_SUBNET`` as its adaptive subnet size."""
    return type("BoundedLinker", (trackpy.linking.Linker,),
                {"MAX_SUB_NET_SIZE_ADAPTIVE": _MAX_SUBNET})


def _costlier_unlinked(trackpy, factor: float):
    """trackpy's subnet solver with a track left unlinked costing ``factor`` squared
    search ranges (trackpy: one), so that a train of cells shifted by one spacing
    (one cell unlinked, the others on their neighbours' detections) costs more than
    every cell on its own detection, each a fraction of a search range away."""
    solve = trackpy.linking.subnetlinker.subnet_linker_numba

    def subnet_linker(source_set, dest_set, search_range, **kwargs):
        return solve(source_set, dest_set, factor * search_range, **kwargs)

    return subnet_linker


#: a prior pace further than this many median cell lengths per frame from the pace
#: the tracks measured missed it: the channel is linked again (``LinkParams.relink``)
RELINK_TOL = 0.25
#: largest axial search range of that second look, in median cell lengths: it knows the
#: spread between the channel's tracks, and a young track 4 spreads off the pace at 20 %
#: spread is ~1.7 lengths from its prediction (1.6: the first pass's default cap)
RELINK_SEARCH_FRACTION = 2.0

#: a chain of detections may step this many median cell lengths per frame off the pace
#: of the channel's tracks (:mod:`rbcvision.link.chains`): twice the widest search of a
#: second look, so that it reaches the cells no search reached
CHAIN_DEPARTURE = 2 * RELINK_SEARCH_FRACTION

#: most second looks with chains' hints
CHAIN_ROUNDS = 3

#: a track seen once may depart from the median track velocity by this many spreads
SPREAD_SIGMAS = 4.0


class _ChannelLinker:
    """One channel's trackpy ``Linker``, fed frame by frame (``v`` set: de-flowed
    ``s, offset`` and stitched; else ``x, y``)."""

    def __init__(self, trackpy, search_range, params: LinkParams, neighbour_px: float, *,
                 v: float | None = None, stitch=None, cut: _CutEnds | None = None,
                 length_px: float = math.inf, width_px: float = 0.0, pace=None,
                 view_px: float = math.inf, hints=None):
        ndim = 2
        self.trackpy, self.params, self.neighbour_px = trackpy, params, neighbour_px
        self.length_px, self.width_px, self.view_px = length_px, width_px, view_px
        self.oversize = trackpy.linking.utils.SubnetOversizeException
        self.dense_frames = 0
        # pooling over a rouleau is for channels (single file); a chamber's
        # neighbours may move apart
        self.predictor = _TrackVelocityPredictor(ndim, neighbour_px, params.velocity_window,
                                                 params.pool_velocities and v is not None,
                                                 pace=pace, hints=hints)
        # trackpy measures distances in units of the search range (so that it is 1):
        # ``scale`` (px per unit along s, offset) is read at every frame, and the
        # axial range widens with the measured spread of the tracks' velocities
        self.base = np.broadcast_to(np.asarray(search_range, float), (ndim,)).copy()
        self.scale = self.base[None, :].copy()
        self.spread_range = (params.spread_search and v is not None)
        self.spread_prior = params.velocity_spread * abs(v) if v is not None else math.nan
        self.max_axial = params.max_search_fraction * length_px
        scale = self.scale
        extra = {}
        if params.keep_order and v is not None:               # single file: channels only
            extra["link_strategy"] = single_file_linker(trackpy, params.unlinked_cost,
                                                         width_px, length_px)
        elif params.unlinked_cost != 1.0 and v is not None:  # trains: channels only
            extra["link_strategy"] = _costlier_unlinked(trackpy, params.unlinked_cost)
        self.linker = _bounded_linker(trackpy)(
            1.0, memory=params.memory, predictor=self.predictor,
            to_eucl=lambda x: x / scale, adaptive_stop=0.1, adaptive_step=0.9, **extra)
        self.v, self.stitch, self.memory, self.cut = v, stitch, params.memory, cut
        self.last_t = None
        self.parts: list[dict] = []

    def add(self, sub: pd.DataFrame) -> None:
        frame = sub["frame"].to_numpy(np.int64)
        if self.v is None:
            pos = np.c_[sub["x"].to_numpy(float), sub["y"].to_numpy(float)]
        else:
            s = self.cut.axial(sub) if self.cut is not None else sub["s"].to_numpy(float)
            pos = self._deflowed(frame, s, sub["offset"].to_numpy(float))
        part = {"frame": frame, "particle": self._link(frame, pos)}
        if self.v is not None:
            part.update(s=s, offset=sub["offset"].to_numpy(float))
        self.parts.append(part)

    def _deflowed(self, frame: np.ndarray, s: np.ndarray, offset: np.ndarray) -> np.ndarray:
        """(n, 2) positions trackpy links in a channel: ``s - v * frame`` (px, the axial
        position a cell moving at the flow keeps) and ``offset`` (px)."""
        return np.c_[s - self.v * frame, offset]

    def _link(self, frame: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Track ids of rows of whole frames (in frame order) at ``pos``; -1 where not finite."""
        good = np.isfinite(pos).all(axis=1)
        particle = np.full(len(pos), -1, np.int64)
        where = np.flatnonzero(good)
        if len(where):
            fr = frame[where]
            cuts = np.flatnonzero(np.diff(fr)) + 1
            for idx in np.split(where, cuts):
                self._level(int(frame[idx[0]]), pos[idx])
                particle[idx] = self.linker.particle_ids
        return particle

    def _level(self, t: int, coords: np.ndarray) -> None:
        if self.last_t is None:
            self._start(t, coords)
        else:
            if t <= self.last_t:
                raise RbcVisionError(f"TrackLinker.add needs whole frames after the last "
                                     f"one added: got frame {t} after frame {self.last_t}")
            for gap in range(self.last_t + 1, t):   # frames without cells count for memory
                self.linker.next_level(np.empty((0, coords.shape[1])), gap)
            self._widen()
            try:
                self.linker.next_level(coords, t)
            except self.oversize:
                # too many cells within reach of each other to link (even the adaptive
                # search gives up): their tracks end here and new ones start
                self.dense_frames += 1
                self._start(t, coords)
        self.last_t = t

    def _widen(self) -> None:
        """Axial search range: the base, or room for a track without a velocity of its
        own (predicted at the flow) to move at another pace: ``SPREAD_SIGMAS`` times
        the spread of velocities between tracks (measured, or the assumed least),
        capped at ``max_search_fraction`` cell lengths."""
        if not self.spread_range:
            return
        spread = max((x for x in (self.predictor.spread, self.spread_prior)
                      if math.isfinite(x)), default=math.nan)
        if math.isfinite(spread):
            self.scale[0, 0] = min(max(self.base[0], SPREAD_SIGMAS * spread),
                                   max(self.base[0], self.max_axial))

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
        particle = _stitch(f, self.v, *self.stitch, self.memory)
        if self.params.relink:
            particle = self._relinked(f, particle)
        # a chain mended may show the next (a train's cells, one after the other);
        # each look keeps the hints of the looks before
        hints: dict = {}
        for _ in range(CHAIN_ROUNDS if self.params.chain_starts else 0):
            mended, hints = self._chained(f, particle, hints)
            if mended is particle:
                break
            particle = mended
        return particle

    def _relinked(self, f: pd.DataFrame, particle: np.ndarray) -> np.ndarray:
        """The channel's ids, linked again where the prior missed the tracks' pace
        (:mod:`rbcvision.link.relink`), up to a few frames past the last miss."""
        frame = f["frame"].to_numpy(np.int64)
        reach = self.params.velocity_window
        slope = track_velocity(f.assign(particle=particle)) - self.v     # de-flowed

        def pace_at(t):
            return track_pace(frame, particle, slope, t, reach)

        priors = self.predictor.priors
        end = relink_end(priors, pace_at, RELINK_TOL * self.length_px, reach)
        if end is None:
            return particle
        # (after ``end`` the first pass's ids as linked, stitched again with the new ones)
        return self._look_again(f, f["particle"].to_numpy(np.int64), end,
                                _pace_schedule(priors, pace_at, end),
                                spread_between(_established_slopes(particle, slope)))

    def _look_again(self, f: pd.DataFrame, particle: np.ndarray, end: int, pace, spread: float,
                    hints=None) -> np.ndarray:
        """The channel's ids linked again from its start to frame ``end`` with the prior
        ``pace`` (frame -> de-flowed slope), the search widened to ``spread`` (px per
        frame, the spread between its tracks) and velocity ``hints`` for tracks seen
        once, joined to the ids ``particle`` after ``end`` and stitched."""
        frame = f["frame"].to_numpy(np.int64)
        again = _ChannelLinker(self.trackpy, self.base, self.params, self.neighbour_px,
                               v=self.v, stitch=self.stitch, length_px=self.length_px,
                               width_px=self.width_px, pace=pace, hints=hints)
        # a new track may move at any of the channel's paces: its tracks' spread
        again.spread_prior = max(again.spread_prior, spread)
        again.max_axial = max(again.max_axial, RELINK_SEARCH_FRACTION * self.length_px)
        early = np.flatnonzero(frame <= end)
        order = early[np.argsort(frame[early], kind="stable")]
        pos = self._deflowed(frame, f["s"].to_numpy(float), f["offset"].to_numpy(float))
        second = np.full(len(f), -1, np.int64)
        tracks = self.linker.track_cls
        after = next(tracks.counter) if hasattr(tracks, "counter") else 0
        try:
            second[order] = again._link(frame[order], pos[order])
        finally:
            tracks.reset_counter(after)    # trackpy's counter is shared by the channels
        joined = splice(particle, second, frame, end, self.memory)
        return _stitch(f.assign(particle=joined), self.v, *self.stitch, self.memory)

    def _chained(self, f: pd.DataFrame, particle: np.ndarray, hints: dict):
        """Another look with the velocity hints of the chains of detections the ids
        ``particle`` did not continue (:mod:`rbcvision.link.chains`), added to ``hints``.

        Returns the new ids and hints where they leave fewer tracks starting or
        ending in the middle of the view, else ``particle`` and ``hints`` themselves.
        """
        frame = f["frame"].to_numpy(np.int64)
        s, offset = f["s"].to_numpy(float), f["offset"].to_numpy(float)
        slope = track_velocity(f.assign(particle=particle))
        established = _established_slopes(particle, slope)
        pace = float(np.median(established)) if len(established) else self.v
        step = chain_steps(frame, s, offset, continued_from_before(frame, particle),
                           step_tol_px=self.stitch[0], offset_tol_px=self.stitch[1],
                           max_departure_px=CHAIN_DEPARTURE * self.length_px, pace_px=pace,
                           margin_px=self.length_px, max_gap=self.memory)
        hinted = np.flatnonzero(np.isfinite(step))
        if not len(hinted):
            return particle, hints
        pos = self._deflowed(frame, s, offset)       # the keys trackpy's points carry
        more = hints | {(int(frame[i]), *map(float, pos[i])): float(step[i] - self.v)
                        for i in hinted}
        reach = self.params.velocity_window
        end = max(k[0] for k in more) + reach

        def pace_at(t):
            return track_pace(frame, particle, slope - self.v, t, reach)

        every = [(t, 0.0) for t in np.unique(frame).tolist()]
        joined = self._look_again(f, particle, end, _pace_schedule(every, pace_at, end),
                                  spread_between(established), hints=more)
        span = (int(frame.min()), int(frame.max()))

        def broken(p):
            return unexplained_ends(frame, s, p, track_velocity(f.assign(particle=p)),
                                    pace_px=pace, view_px=self.view_px,
                                    margin_px=self.length_px, frames=span)

        return (joined, more) if broken(joined) < broken(particle) else (particle, hints)


def _pace_schedule(priors, pace_at, end: int):
    """``t -> prior`` for another look: the tracks' pace around ``t``, the flow (0,
    de-flowed) where too few tracks measured one (as the first pass did there)."""
    t = np.array([p[0] for p in priors if p[0] <= end], np.int64)
    pace = dict(zip(t.tolist(), np.nan_to_num(pace_at(t), nan=0.0).tolist(), strict=True))
    return lambda t1: pace.get(int(t1), 0.0)


def _established_slopes(particle: np.ndarray, slope: np.ndarray) -> np.ndarray:
    """One slope per established track (at least ``ESTABLISHED`` detections), in id order."""
    ok = (particle >= 0) & np.isfinite(slope)
    by = pd.Series(slope[ok]).groupby(particle[ok])
    return by.first().to_numpy()[by.size().to_numpy() >= ESTABLISHED]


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
