"""Clusters by the 1.5-cell-length criterion, pairs and surface gaps.

Pure geometry on outlines: the measurement and the renderer's truth both call
:func:`find_clusters`, so the two can only differ by what the outlines differ.

Criterion (Claveria et al. 2016 after Tomaiuolo et al. 2012): two consecutive
cells of one channel, sorted along the axis, belong to one cluster when the
axial distance between their centroids is at most ``length_factor`` times the
mean axial length of the two. Clusters are the chains this builds.

Two steps, in the pipeline's order:

1. :func:`find_clusters`, per frame (before linking, on the detections with their
   outlines): clusters, pairs, surface gaps and each frame's adhesion call;
2. :func:`track_clusters`, over the tracks (once the cells are linked): the pairs'
   particles, adhesion called on a pair's gap pooled over its frames
   (:func:`pool_adhesion`) and each cluster followed across frames
   (:func:`cluster_tracks`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numba import njit

from .geometry import line_crossings, min_distance_nb, polygon_centroid, to_axis_nb

_PAIR_COLUMNS = {
    "frame": "int64", "channel": "int64", "cluster": "int64",
    "front_particle": "int64", "back_particle": "int64",
    "center_distance_px": "float64", "gap_px": "float64", "min_gap_px": "float64",
    "adhering": "bool", "adhering_gap_px": "float64", "line_offset_px": "float64",
    "front_index": "int64", "back_index": "int64",
}
_CLUSTER_COLUMNS = {
    "frame": "int64", "channel": "int64", "cluster": "int64", "cluster_track": "int64",
    "n": "int64", "length_px": "float64", "kind": "string", "mean_offset_px": "float64",
}


@dataclass(frozen=True)
class ClusterParams:
    """Parameters of this stage; every field is a TOML key of its table."""

    length_factor: float = 1.5
    """Consecutive cells cluster when their axial centroid distance is at most
    this times their mean length (Tomaiuolo et al. 2012)."""
    adhering_gap_um: float = 0.5
    """A pair adheres when its axial surface gap is below this (about the optical
    resolution; the paper's simulated adhered pairs sit at 0.48 um)."""
    adhering_gap_fraction: float = 0.0625
    """Without a spatial calibration the threshold is this fraction of the pair's
    mean cell length (0.5 um of an 8 um cell), since no pixel size may be assumed."""
    edge_member_fraction: float = 0.8
    """A cell cut by the image border joins its cluster when its axial length is at
    least this fraction of the median length of the uncut cells of its channel (in
    the same call, at least ``_MIN_REFERENCE`` of them): most of a cell shows, and
    within ~0.7 px of the border a whole cell's blurred outline is traced to the
    border like a cut one's (docs/pipeline.md, "Cluster n at a border"). Shorter
    pieces stay out (at the border a parachute's rear can show as its two horns, an
    "n = 2 cluster" 0.01 um long). Above 1: no cut cell joins."""
    adhesion_frames: int = 5
    """Once linked, a pair is called adhering on the median of its gap over this many
    of its consecutive observations (centred; 1: each frame alone). A pair's state
    holds over a few frames, its measured gap does not: between touching cells
    cut apart it scatters by ~0.1 um from frame to frame (slippers at 0.3 um/px),
    which near the threshold flips the call; the median of a steadily opening or
    closing gap is its middle value, so a change of state stays in place."""

    def __post_init__(self):
        from .errors import RbcVisionError

        for name in ("length_factor", "adhering_gap_um", "adhering_gap_fraction",
                     "edge_member_fraction"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise RbcVisionError(f"clusters.{name} must be a positive number, got {value!r}")
        if int(self.adhesion_frames) != self.adhesion_frames or self.adhesion_frames < 1:
            raise RbcVisionError("clusters.adhesion_frames must be a whole number >= 1, got "
                                 f"{self.adhesion_frames!r}")


def empty_pairs() -> pd.DataFrame:
    """The pairs table of :func:`find_clusters` with zero rows."""
    return pd.DataFrame({c: pd.Series(dtype=d) for c, d in _PAIR_COLUMNS.items()})


def empty_clusters() -> pd.DataFrame:
    """The clusters table of :func:`find_clusters` with zero rows."""
    return pd.DataFrame({c: pd.Series(dtype=d) for c, d in _CLUSTER_COLUMNS.items()})


def find_clusters(detections: pd.DataFrame, channels, *, params: ClusterParams = ClusterParams(),
                  calibration=None):
    """Step 1, per frame: group consecutive cells of each channel into clusters; measure pairs.

    Parameters
    ----------
    detections : DataFrame
        One row per cell per frame with ``frame``, ``channel`` (-1 outside every
        channel) and ``outline`` ((K, 2) float array of x, y in px, closed, no
        repeated vertex). Optional: ``s``, ``offset`` (area centroid in the
        channel frame, px) and ``length`` (axial extent, px), computed from the
        outline when absent; ``particle`` (track id, -1 if unlinked); ``edge``
        (bool, outline cut by the image border): such cells join a cluster only
        where most of a cell shows (``params.edge_member_fraction``).
    channels : sequence of Channel
        The channels, oriented so that ``s`` increases downstream; looked up by ``id``.
    params : ClusterParams
        Criterion factor and adhesion threshold.
    calibration : Calibration or None
        Only used for the adhesion threshold: ``adhering_gap_um`` in px when the
        pixel size is known, else ``adhering_gap_fraction`` x the pair's mean length.

    Returns
    -------
    cells : DataFrame
        A copy of ``detections`` (same index) plus ``cluster`` (int64, id within
        the frame and channel, numbered upstream to downstream; -1 outside every
        channel or cut by the border to less than most of a cell) and ``cluster_n``
        (int64, cells in that cluster; 1 = single, -1 where ``cluster`` is).
    pairs : DataFrame
        One row per consecutive pair inside a cluster: ``frame``, ``channel``,
        ``cluster``, ``front_particle``, ``back_particle``, ``center_distance_px``
        (axial centroid distance), ``gap_px`` (back cell's front crossing to front
        cell's rear crossing on the axis-parallel line through the pair's mean
        offset; negative if the outlines overlap), ``min_gap_px`` (smallest
        outline-to-outline distance, 0 if they overlap), ``adhering`` (bool),
        ``line_offset_px`` (offset of the line the gap was measured on),
        ``front_index``, ``back_index`` (index labels of the two rows in ``cells``).
    clusters : DataFrame
        One row per cluster (singles included): ``frame``, ``channel``,
        ``cluster``, ``cluster_track`` (the same cluster followed across frames
        through its member tracks, -1 if no member is linked), ``n``,
        ``length_px`` (first to last centroid along the axis, 0 for a single),
        ``kind`` (single, hydrodynamic, adhering or mixed), ``mean_offset_px``.

    Notes
    -----
    When the line through the mean offset misses one of the two outlines (cells
    far apart across the channel), the gap is measured on the nearest line that
    crosses both, or between the axial extents if no such line exists.
    """
    by_id = {c.id: c for c in channels}
    cells = detections.copy()
    n_rows = len(cells)
    cells["cluster"] = np.full(n_rows, -1, dtype=np.int64)
    cells["cluster_n"] = np.full(n_rows, -1, dtype=np.int64)
    if n_rows == 0:
        return cells, empty_pairs(), empty_clusters()

    channel = cells["channel"].to_numpy(np.int64)
    known = np.isin(channel, list(by_id))
    if not known.any():
        return cells, empty_pairs(), empty_clusters()
    s, offset, length = _axial_geometry(cells, np.flatnonzero(known), channel, by_id)
    if "edge" in cells:
        edge = cells["edge"].to_numpy(bool) & known
        known &= ~edge | _mostly_shown(length, channel, known & ~edge, edge,
                                       params.edge_member_fraction)
    inside = np.flatnonzero(known)
    if len(inside) == 0:
        return cells, empty_pairs(), empty_clusters()
    frame = cells["frame"].to_numpy(np.int64)
    particle = (cells["particle"].to_numpy(np.int64) if "particle" in cells
                else np.full(n_rows, -1, np.int64))

    # Sort the cells of each (frame, channel) upstream to downstream.
    order = inside[np.lexsort((s[inside], channel[inside], frame[inside]))]
    same_group = ((frame[order][1:] == frame[order][:-1])
                  & (channel[order][1:] == channel[order][:-1]))
    back, front = order[:-1], order[1:]
    distance = s[front] - s[back]
    joined = same_group & (distance <= params.length_factor * 0.5 * (length[back] + length[front]))

    # Cluster ids: a new cluster starts wherever a link is missing; number within group.
    new_cluster = np.r_[True, ~joined]
    run = np.cumsum(new_cluster) - 1
    group_start = np.r_[True, ~same_group]
    first_run_of_group = np.maximum.accumulate(np.where(group_start, run, 0))
    local = run - first_run_of_group
    run_n = np.bincount(run)
    cluster = np.full(n_rows, -1, np.int64)
    cluster_n = np.full(n_rows, -1, np.int64)
    cluster[order] = local
    cluster_n[order] = run_n[run]
    cells["cluster"] = cluster
    cells["cluster_n"] = cluster_n

    pairs = _measure_pairs(cells, back[joined], front[joined], s, offset, length, channel,
                           frame, particle, cluster, by_id, params, calibration)
    clusters = _cluster_table(order, run, run[:-1][joined], frame, channel, cluster, s, offset,
                              particle, pairs)
    return cells, pairs, clusters


#: uncut cells of a channel needed for the reference length of its cut ones
_MIN_REFERENCE = 5


def _mostly_shown(length, channel, whole, edge, fraction):
    """Which ``edge`` rows are at least ``fraction`` of the median length of the
    ``whole`` rows of their channel (none where fewer than ``_MIN_REFERENCE``)."""
    out = np.zeros(len(length), bool)
    for c in np.unique(channel[edge]):
        ref = length[whole & (channel == c)]
        if len(ref) >= _MIN_REFERENCE:
            mine = edge & (channel == c)
            out[mine] = length[mine] >= fraction * np.median(ref)
    return out


def _axial_geometry(cells, rows, channel, by_id):
    """s, offset, length (px) per row, taken from columns or computed from outlines."""
    n = len(cells)
    have = all(c in cells for c in ("s", "offset", "length"))
    if have:
        return (cells["s"].to_numpy(float), cells["offset"].to_numpy(float),
                cells["length"].to_numpy(float))
    s, offset, length = (np.full(n, np.nan) for _ in range(3))
    outlines = cells["outline"].to_numpy()
    for i in rows:
        ch = by_id[channel[i]]
        xy = np.asarray(outlines[i], float)
        cx, cy = polygon_centroid(xy)
        s[i], offset[i] = ch.to_axis(cx, cy)
        su, _ = ch.to_axis(xy[:, 0], xy[:, 1])
        length[i] = su.max() - su.min()
    return s, offset, length


def _measure_pairs(cells, back, front, s, offset, length, channel, frame, particle, cluster,
                   by_id, params, calibration):
    """Gap, min gap and adhesion of each clustered consecutive pair."""
    if len(back) == 0:
        return empty_pairs()
    outlines = cells["outline"].to_numpy()
    rows = np.unique(np.r_[back, front])
    pos = np.searchsorted(rows, np.r_[back, front])
    polys = [np.asarray(outlines[i], np.float64) for i in rows]
    start = np.r_[0, np.cumsum([len(p) for p in polys])].astype(np.int64)
    xy = np.concatenate(polys)
    ch = [by_id[c] for c in channel[back]]
    frame_of = np.array([[*c.origin, *c.direction] for c in ch], np.float64)
    at = 0.5 * (offset[back] + offset[front])
    gap, line, min_gap = _pair_kernel(xy, start, pos[: len(back)], pos[len(back):],
                                      frame_of, at)
    if calibration is not None and calibration.spatial:
        threshold = np.full(len(back), calibration.px(params.adhering_gap_um))
    else:
        threshold = params.adhering_gap_fraction * 0.5 * (length[back] + length[front])
    index = cells.index.to_numpy()
    pairs = pd.DataFrame({
        "frame": frame[back], "channel": channel[back], "cluster": cluster[back],
        "front_particle": particle[front], "back_particle": particle[back],
        "center_distance_px": s[front] - s[back], "gap_px": gap, "min_gap_px": min_gap,
        "adhering": gap < threshold, "adhering_gap_px": threshold, "line_offset_px": line,
        "front_index": index[front], "back_index": index[back],
    })
    return pairs.astype(_PAIR_COLUMNS)


@njit(cache=True, nogil=True)
def _pair_kernel(xy, start, back, front, frame_of, at):
    """Axial gap, its line and the min distance of each pair (one compiled loop).

    The same geometry as :func:`axial_gap` and :func:`rbcvision.geometry.min_distance`
    (the tests check both agree); compiled because a video has thousands of pairs.
    """
    n = back.shape[0]
    gap = np.empty(n)
    line = np.empty(n)
    dist = np.empty(n)
    for k in range(n):
        a = xy[start[back[k]]:start[back[k] + 1]]
        b = xy[start[front[k]]:start[front[k] + 1]]
        ox, oy, dx, dy = frame_of[k, 0], frame_of[k, 1], frame_of[k, 2], frame_of[k, 3]
        # (loops, not array expressions: these compile several times faster)
        sa, oa = to_axis_nb(a, ox, oy, dx, dy)
        sb, ob = to_axis_nb(b, ox, oy, dx, dy)
        gap[k], line[k] = _gap_on_line(sa, oa, sb, ob, at[k])
        # Two boundary points ``gap`` apart on one line bound the min distance.
        ub = gap[k] if gap[k] > 0 else np.inf
        dist[k] = min_distance_nb(a, b, ub)
    return gap, line, dist


@njit(cache=True, nogil=True)
def _gap_on_line(sa, oa, sb, ob, at):
    oa0, oa1 = _range(oa)
    ob0, ob1 = _range(ob)
    lo = max(oa0, ob0)
    hi = min(oa1, ob1)
    if lo >= hi:
        return _range(sb)[0] - _range(sa)[1], np.nan
    margin = 1e-6 * (hi - lo)
    at = min(max(at, lo + margin), hi - margin)
    return _crossing_span(sb, ob, at)[0] - _crossing_span(sa, oa, at)[1], at


@njit(cache=True, nogil=True)
def _range(v):
    """Smallest and largest of a non-empty 1-D array (a loop: cheaper to compile)."""
    lo, hi = v[0], v[0]
    for i in range(1, v.shape[0]):
        lo, hi = min(lo, v[i]), max(hi, v[i])
    return lo, hi


@njit(cache=True, nogil=True)
def _crossing_span(su, off, at):
    """Smallest and largest ``s`` where the outline crosses the line ``offset = at``
    (NaN, NaN if it does not). (One kernel, no array of the crossings: each
    kernel more is a compilation more on a first run.)"""
    m = su.shape[0]
    lo, hi, found = np.nan, np.nan, False
    for i in range(m):
        j = (i + 1) % m
        o0, o1 = off[i] - at, off[j] - at
        if (o0 <= 0) != (o1 <= 0):
            t = o0 / (o0 - o1)
            c = su[i] + t * (su[j] - su[i])
            if found:
                lo, hi = min(lo, c), max(hi, c)
            else:
                lo, hi, found = c, c, True
    return lo, hi


def axial_gap(channel, back_xy: np.ndarray, front_xy: np.ndarray, at: float):
    """Surface gap between two outlines along the axis-parallel line ``offset = at``.

    Parameters
    ----------
    channel : Channel
        Frame of reference (``s`` downstream).
    back_xy, front_xy : (K, 2) ndarray
        Outlines (x, y in px) of the upstream and the downstream cell.
    at : float
        Offset (px) of the line; moved to the nearest offset that crosses both
        outlines if it misses one.

    Returns
    -------
    gap : float
        Front cell's rear crossing minus back cell's front crossing (px);
        negative when the outlines overlap on that line.
    at : float
        Offset of the line actually used (NaN if no line crosses both outlines,
        in which case the gap is between the axial extents).
    """
    sb, ob = channel.to_axis(back_xy[:, 0], back_xy[:, 1])
    sf, of = channel.to_axis(front_xy[:, 0], front_xy[:, 1])
    lo, hi = max(ob.min(), of.min()), min(ob.max(), of.max())
    if lo >= hi:
        return float(sf.min() - sb.max()), float("nan")
    # Stay strictly inside both offset ranges so the line crosses both outlines.
    margin = 1e-6 * (hi - lo)
    at = float(np.clip(at, lo + margin, hi - margin))
    cb = line_crossings(sb, ob, at)
    cf = line_crossings(sf, of, at)
    return float(cf[0] - cb[-1]), at


def _cluster_table(order, run, pair_run, frame, channel, cluster, s, offset, particle,
                   pairs):
    """One row per cluster, with its kind and its track across frames.

    ``order`` lists the rows by (frame, channel, s), so each cluster (``run``)
    is a contiguous slice; ``pair_run`` is the cluster of each row of ``pairs``.
    """
    starts = np.flatnonzero(np.r_[True, run[1:] != run[:-1]])
    n = np.diff(np.r_[starts, len(order)])
    last = starts + n - 1
    so = s[order]
    adh = (np.bincount(pair_run, pairs["adhering"].to_numpy(float), minlength=len(starts))
           if len(pairs) else np.zeros(len(starts)))
    kind = _kinds(n, adh)
    table = pd.DataFrame({
        "frame": frame[order][starts], "channel": channel[order][starts],
        "cluster": cluster[order][starts],
        "cluster_track": _cluster_tracks(run, frame[order], particle[order], len(starts)),
        "n": n, "length_px": so[last] - so[starts], "kind": kind,
        "mean_offset_px": np.add.reduceat(offset[order], starts) / n,
    })
    return table.astype(_CLUSTER_COLUMNS)


def _kinds(n: np.ndarray, adh: np.ndarray) -> np.ndarray:
    """Cluster kinds from the numbers of cells ``n`` and of adhering pairs ``adh``."""
    kind = np.where(n == 1, "single", "hydrodynamic").astype(object)
    kind[(n > 1) & (adh == n - 1)] = "adhering"
    kind[(n > 1) & (adh > 0) & (adh < n - 1)] = "mixed"
    return kind


def pool_adhesion(pairs: pd.DataFrame, clusters: pd.DataFrame, frames: int) -> None:
    """Call linked pairs adhering on their gap pooled over time; update cluster kinds.

    Parameters
    ----------
    pairs : DataFrame
        From :func:`find_clusters` over the whole recording, with ``front_particle``
        and ``back_particle`` set by linking. Rows with an unlinked cell (-1) keep
        their frame's call.
    clusters : DataFrame
        The matching cluster table; its ``kind`` is recomputed in place.
    frames : int
        Consecutive observations of one pair (same two particles) whose median gap
        is compared with the pair's threshold (:attr:`ClusterParams.adhesion_frames`).
    """
    if frames <= 1 or len(pairs) == 0:
        return
    linked = (pairs["front_particle"] >= 0) & (pairs["back_particle"] >= 0)
    if not linked.any():
        return
    # by row position (the table's index need not be unique), in frame order
    sub = pd.DataFrame({c: pairs[c].to_numpy() for c in
                        ("frame", "front_particle", "back_particle", "gap_px")})[linked.to_numpy()]
    sub = sub.sort_values("frame", kind="stable")
    pooled = (sub.groupby(["front_particle", "back_particle"], sort=False)["gap_px"]
              .rolling(frames, center=True, min_periods=1).median()
              .reset_index(level=[0, 1], drop=True))
    adhering = pairs["adhering"].to_numpy(bool).copy()
    rows = pooled.index.to_numpy()
    adhering[rows] = pooled.to_numpy() < pairs["adhering_gap_px"].to_numpy()[rows]
    pairs["adhering"] = adhering
    if len(clusters) == 0:
        return
    key = ["frame", "channel", "cluster"]
    adh = pairs.groupby(key)["adhering"].sum()
    count = adh.reindex(pd.MultiIndex.from_frame(clusters[key])).fillna(0).to_numpy()
    clusters["kind"] = pd.array(_kinds(clusters["n"].to_numpy(), count), dtype="string")


def track_clusters(cells: pd.DataFrame, pairs: pd.DataFrame, clusters: pd.DataFrame, *,
                   params: ClusterParams = ClusterParams()):
    """Step 2: the clusters of :func:`find_clusters` over the tracks of their cells.

    Parameters
    ----------
    cells : DataFrame
        The linked cells: the rows :func:`find_clusters` returned (same index
        labels, which ``pairs``' ``front_index``/``back_index`` name) with
        ``particle`` (track id, -1 unlinked).
    pairs : DataFrame
        The pairs table of :func:`find_clusters` (its particles are replaced).
    clusters : DataFrame
        The clusters table of :func:`find_clusters`.
    params : ClusterParams
        ``adhesion_frames``, the frames a pair's gap is pooled over.

    Returns
    -------
    pairs : DataFrame
        A copy with ``front_particle`` and ``back_particle`` from ``cells`` and
        ``adhering`` called on the pooled gap.
    clusters : DataFrame
        A copy with ``kind`` from the pooled calls and ``cluster_track``.
    """
    pairs, clusters = pairs.copy(), clusters.copy()
    if len(pairs):
        particle = cells["particle"]
        pairs["front_particle"] = particle.reindex(pairs["front_index"]).to_numpy()
        pairs["back_particle"] = particle.reindex(pairs["back_index"]).to_numpy()
        pool_adhesion(pairs, clusters, params.adhesion_frames)
    clusters["cluster_track"] = cluster_tracks(cells, clusters)
    return pairs, clusters


def cluster_tracks(cells: pd.DataFrame, clusters: pd.DataFrame) -> np.ndarray:
    """``cluster_track`` of each row of ``clusters`` from the members' ``particle``.

    For clusters found before linking: ``cells`` has ``frame``, ``channel``,
    ``cluster`` (as returned by :func:`find_clusters`) and ``particle``.

    Returns
    -------
    (len(clusters),) int64 ndarray
        Track id, -1 for clusters without a linked member.
    """
    if len(clusters) == 0:
        return np.zeros(0, np.int64)
    key = ["frame", "channel", "cluster"]
    row = pd.Series(np.arange(len(clusters)), index=pd.MultiIndex.from_frame(clusters[key]))
    members = cells[cells["cluster"].to_numpy() >= 0]
    run = row.reindex(pd.MultiIndex.from_frame(members[key])).to_numpy()
    found = np.isfinite(run)
    return _cluster_tracks(run[found].astype(np.int64), members["frame"].to_numpy()[found],
                           members["particle"].to_numpy(np.int64)[found], len(clusters))


def _cluster_tracks(run, frame, particle, n_clusters):
    """Follow clusters across frames through the tracks of their members.

    Each member's next detection links its cluster to the next one; a cluster
    continues the track of the earlier cluster when each is the other's best
    match (most shared members), so splits and merges start new tracks.
    """
    track = np.full(n_clusters, -1, np.int64)
    linked = particle >= 0
    if not linked.any():
        return track
    members = pd.DataFrame({"p": particle[linked], "f": frame[linked], "c": run[linked]})
    members = members.sort_values(["p", "f"], kind="stable")
    p, c = members["p"].to_numpy(), members["c"].to_numpy()
    step = p[1:] == p[:-1]
    edges = pd.DataFrame({"a": c[:-1][step], "b": c[1:][step]})
    edges = edges[edges["a"] != edges["b"]]
    counts = edges.value_counts().rename("k").reset_index()
    # Mutual best match; ties broken by the lower cluster index for determinism.
    counts = counts.sort_values(["k", "a", "b"], ascending=[False, True, True])
    best_b = counts.drop_duplicates("a")
    best_a = counts.drop_duplicates("b")
    mutual = best_b.merge(best_a, on=["a", "b"])
    successor = np.full(n_clusters, -1, np.int64)
    successor[mutual["a"].to_numpy()] = mutual["b"].to_numpy()
    has_pred = np.zeros(n_clusters, bool)
    has_pred[mutual["b"].to_numpy()] = True
    has_member = np.zeros(n_clusters, bool)
    has_member[c] = True
    for next_id, start in enumerate(np.flatnonzero(has_member & ~has_pred)):
        k = start
        while k >= 0:
            track[k] = next_id
            k = successor[k]
    return track


def gap_rates(p: pd.DataFrame, cells: pd.DataFrame) -> np.ndarray:
    """Per pairs row: d gap_px/dframe of its pair at that frame, the front cell's
    velocity minus the back cell's.

    Parameters
    ----------
    p : DataFrame
        Pairs with ``frame``, ``front_particle`` and ``back_particle`` (-1: unlinked).
    cells : DataFrame
        Cells with ``frame``, ``particle`` and ``velocity`` (px/frame along the axis):
        in the pipeline each from its whole track
        (:func:`rbcvision.link.velocity.cell_velocities`, cut where it stops
        abruptly), in the renderer's truth the instantaneous one.

    Returns
    -------
    (len(p),) float ndarray
        NaN where either cell has no velocity (unlinked, or a track of one frame).

    Notes
    -----
    Equal to the gap's rate where the two outlines keep their lengths. A fit of the
    pair's own gap series would see only the frames the pair is in the pairs table:
    a follower enters it half a cell length or less behind its leader and closes the
    last micrometre in a few frames, too few rows a side to place the stop (measured
    by ``benchmarks/velocity_spread.py``, docs/pipeline.md).
    """
    if not len(p):
        return np.full(0, np.nan)
    v = cells.drop_duplicates(["frame", "particle"]).set_index(["frame", "particle"])
    v = v["velocity"].astype(float)
    frame = p["frame"].to_numpy(np.int64)

    def at(end: str) -> np.ndarray:
        key = pd.MultiIndex.from_arrays([frame, p[f"{end}_particle"].to_numpy(np.int64)])
        return v.reindex(key).to_numpy()

    linked = (p["front_particle"].to_numpy() >= 0) & (p["back_particle"].to_numpy() >= 0)
    return np.where(linked, at("front") - at("back"), np.nan)
