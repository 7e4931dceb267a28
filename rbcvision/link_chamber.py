"""Link cells that move in two dimensions (a wide chamber) with a velocity-field predictor.

Outside a single-file channel there is no axis to de-flow along: cells follow
streamlines that bend around obstacles, at up to about a cell diameter per
frame, and their neighbours are about a diameter away. Nearest-neighbour
linking then pairs a cell with the neighbour that took its place. Here each
cell's next position is predicted from the velocity field at its position
(:mod:`rbcvision.motion`), corrected by its own track's mean departure from the
field over its latest steps once it has any (a cell deeper in the chamber, or
squeezed in a slit, moves slower than the field's tile average, and keeps doing
so). Each frame's detections are then assigned to the tracks by one optimal
(Hungarian) assignment over the candidates within a fraction of the cell size of
the predictions, which weighs the miss from the prediction and the change of size
(a fragment of a cell, or two touching cells outlined as one, is the worse
candidate for a whole cell's track than the whole cell at the same miss). The
result does not depend on the order of the rows within a frame.

Velocities in the image plane (:func:`planar_velocities`, for every linked cell,
in channels too): per cell, the slope of a least-squares line of ``x`` and ``y``
on ``frame`` over a centred window of its track's detections (local: a chamber's
tracks curve); per track, the slope over the whole track (its mean velocity).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .errors import RbcVisionError
from .motion import VelocityField


@dataclass(frozen=True)
class ChamberParams:
    """Settings of the linking of cells outside every channel."""

    search_fraction: float = 0.8
    """Search range around the predicted position, as a fraction of the median cell
    size (> 0). Cells in a crowd are about one size apart, and each frame's
    candidates are assigned jointly; a detection that is part of a cell (one half of a
    cell under relief optics) lands up to half a size from the cell's centre."""
    memory: int = 2
    """Frames a cell may vanish for and keep its id (>= 0); it is looked for at the
    field's prediction over the gap."""
    residual_steps: int = 4
    """Latest steps of a track whose mean departure from the field corrects its
    prediction (>= 1)."""
    velocity_window: int = 5
    """Detections of a track (centred on each cell) whose line fit gives the cell's
    velocity (>= 2)."""
    size_weight: float = 0.5
    """Weight of a change of size against a miss in position (>= 0; 0: position only).
    Among the links within the search range the assignment minimises the sum of
    ``d**2 + (size_weight * s * ln r)**2`` for a miss ``d`` (px) from the prediction,
    the median cell size ``s`` (px) and the ratio ``r`` of the two detections' sizes
    (sqrt of ``area``): a fragment of a cell, or two cells outlined as one, is the
    worse candidate for a whole cell's track than a whole cell at the same miss. A
    track's size is the median over its latest five detections. The size never
    refuses a link on its own (sizes jump when an outline flips between a crescent
    and the whole cell); rows without an ``area`` link on position alone."""

    def __post_init__(self):
        if not (math.isfinite(self.size_weight) and self.size_weight >= 0):
            raise RbcVisionError(f"chamber.size_weight must be a number >= 0, got "
                                 f"{self.size_weight!r}")
        if not (math.isfinite(self.search_fraction) and self.search_fraction > 0):
            raise RbcVisionError(f"chamber.search_fraction must be a positive number, got "
                                 f"{self.search_fraction!r}")
        for name, lo in (("memory", 0), ("residual_steps", 1), ("velocity_window", 2)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < lo:
                raise RbcVisionError(f"chamber.{name} must be an integer >= {lo}, got "
                                     f"{value!r}")


#: latest detections whose median size is a track's size (one fragment or one merged
#: outline among them does not change it)
_SIZE_STEPS = 5


class _Track:
    """A track's state: its id, last detection (frame, x, y, size) and latest steps'
    departures from the field (px/frame)."""

    __slots__ = ("id", "t", "x", "y", "sizes", "residuals")

    def __init__(self, track_id: int, t: int, x: float, y: float, z: float):
        self.id, self.t, self.x, self.y = track_id, t, x, y
        self.sizes = [z]
        self.residuals: list[tuple[float, float]] = []

    @property
    def z(self) -> float:
        """The track's size: the median of its latest detections' (NaN if unknown)."""
        known = [v for v in self.sizes if v == v]
        return float(np.median(known)) if known else math.nan


class ChamberLinker:
    """Link whole frames of cells outside every channel, one frame after the other.

    Each frame, every live track (seen within ``memory + 1`` frames) predicts its
    position: the field at its last position plus the mean of its latest
    ``residual_steps`` departures from the field, times the frames elapsed. The
    tracks and the frame's detections are then paired by one optimal assignment
    (Hungarian) that minimises the sum over links of the squared miss from the
    prediction plus the squared size penalty (see ``ChamberParams.size_weight``);
    only misses within the search range may link, and leaving a track or a
    detection unlinked costs the squared search range (so a link is made whenever
    it is cheaper than two unlinked ends).

    Parameters
    ----------
    field : VelocityField
        The recording's displacement per frame (:func:`rbcvision.motion.estimate_motion`).
    cell_size_px : float
        Median cell size (px, > 0; e.g. :func:`cell_size`), for the search range.
    params : ChamberParams
        Search range, memory and the predictor's window.

    Examples
    --------
    Fed frames in order (``detections`` holds ``frame``, ``x``, ``y``)::

        linker = ChamberLinker(field, cell_size(detections))
        for frame in chunks:
            linker.add(frame)
        detections["particle"] = linker.particles()
    """

    def __init__(self, field: VelocityField, cell_size_px: float, *,
                 params: ChamberParams = ChamberParams()):
        if not (math.isfinite(cell_size_px) and cell_size_px > 0):
            raise RbcVisionError(f"cell_size_px must be a positive number, got "
                                 f"{cell_size_px!r}")
        self.params, self.field = params, field
        self.search_px = max(params.search_fraction * float(cell_size_px), 1.0)
        self.size_scale = params.size_weight * float(cell_size_px)
        self.dense_frames = 0     # the summary's note on crowds; the assignment never gives up
        self.last_t: int | None = None
        self._tracks: list[_Track] = []
        self._next_id = 0
        self._ids: list[np.ndarray] = []

    def add(self, detections: pd.DataFrame) -> None:
        """Link the next detections: whole frames, after every frame added before.

        Rows with a non-finite ``x`` or ``y`` get -1.
        """
        frame = detections["frame"].to_numpy(np.int64)
        pos = np.c_[detections["x"].to_numpy(float), detections["y"].to_numpy(float)]
        size = _log_size(detections)
        if len(frame) and np.any(np.diff(frame) < 0):
            raise RbcVisionError("ChamberLinker.add needs rows sorted by frame")
        out = np.full(len(frame), -1, np.int64)
        good = np.flatnonzero(np.isfinite(pos).all(axis=1))
        if len(good):
            cuts = np.flatnonzero(np.diff(frame[good])) + 1
            for idx in np.split(good, cuts):
                out[idx] = self._level(int(frame[idx[0]]), pos[idx], size[idx])
        self._ids.append(out)

    def particles(self) -> np.ndarray:
        """Track id (int64, from 0, -1 unlinked) of every row added, in the order added."""
        return np.concatenate(self._ids) if self._ids else np.zeros(0, np.int64)

    def _level(self, t: int, coords: np.ndarray, z: np.ndarray) -> np.ndarray:
        if self.last_t is not None and t <= self.last_t:
            raise RbcVisionError(f"ChamberLinker.add needs whole frames after the last one "
                                 f"added: got frame {t} after frame {self.last_t}")
        self.last_t = t
        live = [tr for tr in self._tracks if t - tr.t <= self.params.memory + 1]
        link = self._assign(live, self._predict(live, t), coords, z)
        ids = np.empty(len(coords), np.int64)
        for j, (x, y) in enumerate(coords.tolist()):
            if j in link:
                tr = live[link[j]]
                self._step(tr, t, x, y, float(z[j]))
            else:
                tr = _Track(self._next_id, t, x, y, float(z[j]))
                self._next_id += 1
                live.append(tr)
            ids[j] = tr.id
        self._tracks = live
        return ids

    def _predict(self, live: list[_Track], t: int) -> np.ndarray:
        """Predicted positions (k, 2) at frame ``t`` of the live tracks: the last
        position moved on by the field there plus the track's mean residual."""
        last = np.array([(tr.x, tr.y) for tr in live], float).reshape(len(live), 2)
        fx, fy = self.field.at(last[:, 0], last[:, 1])
        res = np.array([np.mean(tr.residuals, axis=0) if tr.residuals else (0.0, 0.0)
                        for tr in live], float).reshape(len(live), 2)
        dt = np.array([t - tr.t for tr in live], float)[:, None]
        return last + dt * (np.c_[fx, fy] + res)

    def _assign(self, live: list[_Track], pred: np.ndarray, coords: np.ndarray,
                z: np.ndarray) -> dict[int, int]:
        """The optimal links: detection index -> live-track index.

        Solved per group of tracks and detections connected by links within reach
        (a whole frame at once would need memory quadratic in the cells).
        """
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        if not live or not len(coords):
            return {}
        miss2 = ((pred[:, None, :] - coords[None, :, :]) ** 2).sum(-1)
        tz = np.array([tr.z for tr in live])
        jump = np.nan_to_num(self.size_scale * (tz[:, None] - z[None, :]))
        cost = miss2 + jump ** 2
        reach = miss2 <= self.search_px ** 2
        ti, dj = np.nonzero(reach)
        if not len(ti):
            return {}
        m = len(live)
        graph = coo_matrix((np.ones(len(ti)), (ti, m + dj)), shape=(m + len(coords),) * 2)
        _, label = connected_components(graph, directed=False)
        link: dict[int, int] = {}
        for g in np.unique(label[ti]):
            rows = np.flatnonzero(label[:m] == g)
            cols = np.flatnonzero(label[m:] == g)
            for rr, kk in self._solve(cost[np.ix_(rows, cols)], reach[np.ix_(rows, cols)]):
                link[int(cols[kk])] = int(rows[rr])
        return link

    def _solve(self, c: np.ndarray, ok: np.ndarray) -> list[tuple[int, int]]:
        """Minimum-cost links (row, column) of one group, unlinked ends at the squared
        search range each."""
        from scipy.optimize import linear_sum_assignment

        m, n = c.shape
        none = self.search_px ** 2
        forbid = 1e6 * (none + c[ok].max() + 1.0)
        full = np.full((m + n, n + m), forbid)
        full[:m, :n] = np.where(ok, c, forbid)
        full[:m, n:][np.diag_indices(m)] = none      # a track left unlinked
        full[m:, :n][np.diag_indices(n)] = none      # a detection left unlinked
        full[m:, n:] = 0.0
        r, k = linear_sum_assignment(full)
        keep = (r < m) & (k < n)
        return [(int(rr), int(kk)) for rr, kk in zip(r[keep], k[keep], strict=True)
                if ok[rr, kk]]

    def _step(self, tr: _Track, t: int, x: float, y: float, z: float) -> None:
        """Move ``tr`` to its new detection and record its departure from the field."""
        fx, fy = self.field.at(np.array([tr.x]), np.array([tr.y]))
        dt = t - tr.t
        tr.residuals.append(((x - tr.x) / dt - float(fx[0]), (y - tr.y) / dt - float(fy[0])))
        del tr.residuals[:-self.params.residual_steps]
        tr.t, tr.x, tr.y = t, x, y
        tr.sizes.append(z)
        del tr.sizes[:-_SIZE_STEPS]


def _log_size(detections: pd.DataFrame) -> np.ndarray:
    """ln(sqrt(``area``)) of each row (NaN where unknown: no size penalty)."""
    if "area" not in detections:
        return np.full(len(detections), np.nan)
    area = detections["area"].to_numpy(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(np.isfinite(area) & (area > 0), 0.5 * np.log(area), np.nan)


def cell_size(detections: pd.DataFrame) -> float:
    """Median cell size (px): the larger of ``length`` and ``width``, else sqrt(``area``).

    Returns NaN when neither is known.
    """
    if {"length", "width"} <= set(detections.columns) and len(detections):
        ext = np.fmax(detections["length"].to_numpy(float), detections["width"].to_numpy(float))
        if np.isfinite(ext).any():
            size = float(np.nanmedian(ext))
            if size > 0:
                return size
    if "area" in detections and len(detections):
        area = detections["area"].to_numpy(float)
        if np.isfinite(area).any() and np.nanmedian(area) > 0:
            return float(math.sqrt(np.nanmedian(area)))
    return math.nan


def link_chamber(detections: pd.DataFrame, field: VelocityField, *,
                 cell_size_px: float | None = None,
                 params: ChamberParams = ChamberParams()) -> pd.DataFrame:
    """Give every detection a track id (the whole table at once: :class:`ChamberLinker`).

    Parameters
    ----------
    detections : DataFrame
        ``frame``, ``x``, ``y`` (px) and, for the default cell size, ``length`` and
        ``width`` or ``area``.
    field : VelocityField
        Displacement per frame over the image.
    cell_size_px : float, optional
        Median cell size (px); default :func:`cell_size` of ``detections``.
    params : ChamberParams
        Search range, memory and the predictor's window.

    Returns
    -------
    DataFrame
        A copy of ``detections`` (same index) with ``particle`` (int64, -1 unlinked).
    """
    out = detections.copy()
    if len(out) == 0:
        out["particle"] = np.zeros(0, np.int64)
        return out
    size = cell_size(detections) if cell_size_px is None else float(cell_size_px)
    if not math.isfinite(size):
        raise RbcVisionError("link_chamber needs cell_size_px, or length/width or area "
                             "columns to measure it")
    order = np.argsort(out["frame"].to_numpy(np.int64), kind="stable")
    linker = ChamberLinker(field, size, params=params)
    linker.add(out.iloc[order])
    particle = np.empty(len(out), np.int64)
    particle[order] = linker.particles()
    out["particle"] = particle
    return out


def planar_velocities(linked: pd.DataFrame, *, window: int = 5) -> pd.DataFrame:
    """Velocity of each linked cell in the image plane (px/frame), local to its track.

    Parameters
    ----------
    linked : DataFrame
        ``frame``, ``x``, ``y``, ``particle`` (-1: unlinked) and optionally ``edge``
        (outline cut by the image border: its centroid is biased, so it is left out
        of the fits of a track that has at least two other rows).
    window : int
        Detections of the track in each cell's fit (>= 2), centred on the cell
        (shifted inwards at the ends of the track).

    Returns
    -------
    DataFrame
        Same index: ``vx``, ``vy`` (slope of ``x`` and ``y`` on ``frame`` over the
        window) and ``speed`` (their norm); NaN for unlinked rows and tracks with
        fewer than two distinct frames in the fit.
    """
    if isinstance(window, bool) or not isinstance(window, int) or window < 2:
        raise RbcVisionError(f"window must be an integer >= 2, got {window!r}")
    n = len(linked)
    out = pd.DataFrame({"vx": np.full(n, np.nan), "vy": np.full(n, np.nan)},
                       index=linked.index)
    p = linked["particle"].to_numpy(np.int64)
    t = linked["frame"].to_numpy(float)
    x, y = linked["x"].to_numpy(float), linked["y"].to_numpy(float)
    ok = (p >= 0) & np.isfinite(x) & np.isfinite(y)
    if ok.any():
        rows = np.flatnonzero(ok)
        w = _fit_weights(p[rows], linked["edge"].to_numpy(bool)[rows]
                         if "edge" in linked else None)
        order = np.lexsort((t[rows], p[rows]))
        rows, w = rows[order], w[order]
        vx, vy = _window_slopes(p[rows], t[rows], x[rows], y[rows], w, window)
        out.iloc[rows, 0] = vx
        out.iloc[rows, 1] = vy
    out["speed"] = np.hypot(out["vx"].to_numpy(), out["vy"].to_numpy())
    return out


def track_planar_velocities(linked: pd.DataFrame) -> pd.DataFrame:
    """Each track's mean velocity in the image plane (px/frame): slopes over the track.

    Parameters
    ----------
    linked : DataFrame
        As for :func:`planar_velocities`.

    Returns
    -------
    DataFrame
        One row per track id >= 0, sorted: ``particle``, ``vx``, ``vy`` (slopes of a
        least-squares line of ``x`` and ``y`` on ``frame`` over the whole track, rows
        cut by the border left out as in :func:`planar_velocities`) and ``speed``
        (the norm of that mean velocity: less than the mean speed of a curved track);
        NaN for tracks seen in one frame.
    """
    p = linked["particle"].to_numpy(np.int64)
    t = linked["frame"].to_numpy(float)
    x, y = linked["x"].to_numpy(float), linked["y"].to_numpy(float)
    ok = (p >= 0) & np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return pd.DataFrame({"particle": pd.Series(dtype="int64"),
                             "vx": pd.Series(dtype="float64"), "vy": pd.Series(dtype="float64"),
                             "speed": pd.Series(dtype="float64")})
    w = _fit_weights(p[ok], linked["edge"].to_numpy(bool)[ok] if "edge" in linked else None)
    uniq, inv = np.unique(p[ok], return_inverse=True)
    vx = _weighted_slopes(inv, t[ok], x[ok], w, len(uniq))
    vy = _weighted_slopes(inv, t[ok], y[ok], w, len(uniq))
    return pd.DataFrame({"particle": uniq, "vx": vx, "vy": vy, "speed": np.hypot(vx, vy)})


def _fit_weights(p: np.ndarray, edge: np.ndarray | None) -> np.ndarray:
    """1 per row, 0 for border-cut rows of tracks with at least two other rows."""
    if edge is None:
        return np.ones(len(p))
    uniq, inv = np.unique(p, return_inverse=True)
    inner = np.bincount(inv, ~edge, minlength=len(uniq))
    return np.where(edge & (inner[inv] >= 2), 0.0, 1.0)


def _weighted_slopes(inv, t, v, w, n) -> np.ndarray:
    sw = np.bincount(inv, w, n)
    with np.errstate(invalid="ignore", divide="ignore"):
        t0 = np.bincount(inv, w * t, n) / sw      # centre first: sums of squares stay small
        v0 = np.bincount(inv, w * v, n) / sw
        dt, dv = t - t0[inv], v - v0[inv]
        stt = np.bincount(inv, w * dt * dt, n)
        stv = np.bincount(inv, w * dt * dv, n)
        return np.where(stt > 1e-12, stv / stt, np.nan)


def _window_slopes(p, t, x, y, w, window):
    """Weighted line-fit slopes of ``x``, ``y`` on ``t`` over a centred window of each
    row's track; rows sorted by track, then frame."""
    n = len(p)
    start = np.r_[0, np.flatnonzero(np.diff(p)) + 1]
    length = np.diff(np.r_[start, n])
    first = np.repeat(start, length)
    last = np.repeat(start + length, length)          # one past the track's end
    i = np.arange(n)
    lo = np.clip(i - (window - 1) // 2, first, np.maximum(last - window, first))
    hi = np.minimum(lo + window, last)
    idx = lo[:, None] + np.arange(window)[None, :]
    inside = idx < hi[:, None]
    idx = np.minimum(idx, n - 1)
    ww = np.where(inside, w[idx], 0.0)
    # frames counted from each window's first (small numbers: no cancellation)
    tt = np.where(inside, t[idx] - t[lo][:, None], 0.0)
    sw = ww.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        tm = (ww * tt).sum(1) / sw
        dt = tt - tm[:, None]
        stt = (ww * dt * dt).sum(1)
        out = []
        for v in (x, y):
            vv = np.where(inside, v[idx], 0.0)
            vm = (ww * vv).sum(1) / sw
            out.append(np.where(stt > 1e-12, (ww * dt * (vv - vm[:, None])).sum(1) / stt,
                                np.nan))
    return out[0], out[1]


def add_planar_velocities(linked: pd.DataFrame, tracks: pd.DataFrame) -> None:
    """Give ``linked`` and its ``tracks`` table (both modified) ``vx``, ``vy``, ``speed``
    (px/frame): each cell's from :func:`planar_velocities`, each track's from
    :func:`track_planar_velocities`."""
    if len(linked):
        linked[["vx", "vy", "speed"]] = planar_velocities(linked).to_numpy()
    planar = track_planar_velocities(linked).set_index("particle")
    tracks[["vx", "vy", "speed"]] = planar.reindex(tracks["particle"]).to_numpy()
