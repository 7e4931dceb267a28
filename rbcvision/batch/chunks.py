"""Long recordings as several tasks: frame chunks processed apart, stitched into one result.

Each chunk is an ordinary :func:`~rbcvision.pipeline.process_video` run on a
frame range (``ReadParams.first_frame``/``last_frame``) that reaches
``overlap`` frames into each neighbour. Chunk ``k`` keeps the rows of its own
range; the frames two neighbours share tell which of their tracks are the
same cell: detections of one frame in both chunks are matched by position
(mutual nearest, within a fraction of a cell length), and two tracks are joined
when they are each other's most frequent match. Tracks are therefore not cut at
chunk borders.

After stitching, what depends on whole tracks is recomputed from the merged
rows (back in the stages' columns, :func:`rbcvision.pipeline.tables.internal_cells`)
with the stages' own functions: the per-track velocity (line fit of
``s`` on frame, :func:`rbcvision.link.track_velocity`), the tracks table
(:func:`rbcvision.link.summarize_tracks`) and ``cluster_track``
(:func:`rbcvision.clusters.cluster_tracks`). Per-frame quantities (cells,
clusters, pairs) are the chunk's own.

Differences from processing the recording whole: each chunk estimates its own
background, channels and flow from its frames. The chunks' channels must agree
(:func:`check_channels`); if they do not, the caller processes the recording
whole instead.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from ..calibration import Calibration
from ..errors import RbcVisionError


@dataclasses.dataclass(frozen=True)
class Chunk:
    """One frame range of a recording: its own frames and the frames it reads.

    ``own_start``/``own_stop`` (stop excluded) are the input indices whose rows the
    chunk contributes; ``first_frame``/``last_frame`` is the range it processes
    (``own`` widened by the overlap, clipped to the recording).
    """

    index: int
    own_start: int
    own_stop: int
    first_frame: int
    last_frame: int


def plan_chunks(n_frames: int, *, read, split_frames: int, overlap: int) -> list[Chunk]:
    """Cut a recording's frame range into chunks of about ``split_frames`` frames.

    Parameters
    ----------
    n_frames : int
        Frames in the input.
    read : ReadParams
        The user's frame range and step (chunk borders stay on the step's grid).
    split_frames : int
        Target input frames per chunk; a range not longer than 1.5 times this is
        one chunk.
    overlap : int
        Input frames each chunk reads beyond its own range on each side.

    Returns
    -------
    list of Chunk
        One element (the whole range) when no split is needed.
    """
    if split_frames < 1 or overlap < 0:
        raise RbcVisionError(f"split_frames must be >= 1 and overlap >= 0, got "
                             f"{split_frames} and {overlap}")
    start = read.first_frame
    stop = min(n_frames, read.last_frame) if read.last_frame is not None else n_frames
    step = read.step
    span = stop - start
    n = max(1, round(span / split_frames)) if span > 1.5 * split_frames else 1
    # Borders on the step grid, so the chunks read exactly the frames a whole run reads.
    per = math.ceil(math.ceil(span / step) / n) * step
    borders = sorted({start + i * per for i in range(n) if start + i * per < stop} | {stop})
    chunks = []
    ov = math.ceil(overlap / step) * step
    for i, (a, b) in enumerate(zip(borders[:-1], borders[1:], strict=True)):
        chunks.append(Chunk(i, a, b, max(start, a - ov), min(stop, b + ov)))
    return chunks


def chunk_config(config, chunk: Chunk):
    """The pipeline config that processes ``chunk`` (same settings, its frame range)."""
    read = dataclasses.replace(config.read, first_frame=chunk.first_frame,
                               last_frame=chunk.last_frame)
    return config.replace(read=read)


@dataclasses.dataclass
class ChunkTables:
    """The output tables and summary of one chunk, as written by ``process``."""

    chunk: Chunk
    cells: pd.DataFrame
    pairs: pd.DataFrame
    clusters: pd.DataFrame
    summary: dict


def read_chunk(folder, chunk: Chunk) -> ChunkTables:
    """Read a chunk's result folder (written by :meth:`ProcessResult.write`)."""
    from ..outputs import find_table, read_table

    folder = Path(folder)
    tables = {name: read_table(find_table(folder, name), name)
              for name in ("cells", "pairs", "clusters")}
    summary = json.loads((folder / "summary.json").read_text())
    return ChunkTables(chunk, summary=summary, **tables)


def check_channels(parts: list[ChunkTables], *, tol_px: float = 3.0) -> str | None:
    """None when every chunk found the same channels, else why not.

    Same means the same ids, orientation and geometry within ``tol_px`` (origin
    and end of the axis).
    """
    ref = parts[0].summary.get("channels", [])
    for p in parts[1:]:
        other = p.summary.get("channels", [])
        if len(other) != len(ref):
            return (f"chunk {p.chunk.index} found {len(other)} channel(s), chunk 0 found "
                    f"{len(ref)}")
        for a, b in zip(ref, other, strict=True):
            if a["id"] != b["id"] or _axis_distance(a, b) > tol_px:
                return f"channel {a['id']} differs between chunk 0 and chunk {p.chunk.index}"
    return None


def _axis_distance(a: dict, b: dict) -> float:
    def ends(c):
        x0, y0 = c["origin_x_px"], c["origin_y_px"]
        return np.array([[x0, y0], [x0 + c["length_px"] * c["direction_x"],
                                    y0 + c["length_px"] * c["direction_y"]]])
    return float(np.abs(ends(a) - ends(b)).max())


def match_border(a: pd.DataFrame, b: pd.DataFrame, frames: tuple[int, int], *,
                 tol_fraction: float = 0.3) -> pd.DataFrame:
    """Pairs of tracks of two chunks that are the same cells in their shared frames.

    Parameters
    ----------
    a, b : DataFrame
        ``cells`` tables of consecutive chunks (``frame``, ``channel``, ``x_px``,
        ``y_px``, ``particle``, ``length_px``).
    frames : (start, stop)
        The input frames both chunks processed.
    tol_fraction : float
        Largest centroid distance of a match, as a fraction of the median cell length.

    Returns
    -------
    DataFrame
        ``a``, ``b`` (particle ids in each chunk) and ``votes`` (frames matched),
        one row per joined pair: each track joins at most one (mutual best).
    """
    from scipy.spatial import cKDTree

    empty = pd.DataFrame({"a": pd.Series(dtype="int64"), "b": pd.Series(dtype="int64"),
                          "votes": pd.Series(dtype="int64")})
    sa, sb = (_shared(t, frames) for t in (a, b))
    if len(sa) == 0 or len(sb) == 0:
        return empty
    length = float(np.nanmedian(np.r_[sa["length_px"], sb["length_px"]]))
    tol = max(tol_fraction * length, 1.0) if math.isfinite(length) else 2.0
    # Frame and channel as far-apart coordinates: one tree matches every frame at once.
    far = 10.0 * (tol + np.abs(np.r_[sa[["x_px", "y_px"]].to_numpy().ravel(),
                                     sb[["x_px", "y_px"]].to_numpy().ravel()]).max())

    def points(t):
        return np.c_[t["x_px"], t["y_px"], far * t["frame"], far * (t["channel"] + 1)]

    pa, pb = points(sa), points(sb)
    da, ia = cKDTree(pb).query(pa, distance_upper_bound=tol)
    _, ib = cKDTree(pa).query(pb, distance_upper_bound=tol)
    ok = np.isfinite(da)
    ok[ok] = ib[ia[ok]] == np.flatnonzero(ok)  # mutual nearest
    votes = pd.DataFrame({"a": sa["particle"].to_numpy()[ok],
                          "b": sb["particle"].to_numpy()[ia[ok]]})
    votes = votes.value_counts().rename("votes").reset_index()
    votes = votes.sort_values(["votes", "a", "b"], ascending=[False, True, True])
    best = votes.drop_duplicates("a").merge(votes.drop_duplicates("b"), on=["a", "b", "votes"])
    return best.reset_index(drop=True).astype("int64") if len(best) else empty


def _shared(cells: pd.DataFrame, frames) -> pd.DataFrame:
    f = cells["frame"].to_numpy()
    keep = (f >= frames[0]) & (f < frames[1]) & (cells["particle"].to_numpy() >= 0)
    keep &= np.isfinite(cells["x_px"].to_numpy()) & np.isfinite(cells["y_px"].to_numpy())
    return cells[keep]


def stitch(parts: list[ChunkTables], *, viscosity_mPas: float | None = None,
           config=None, tol_fraction: float = 0.3):
    """Merge the chunks of one recording into one :class:`ProcessResult`.

    Parameters
    ----------
    parts : list of ChunkTables
        In chunk order.
    viscosity_mPas : float, optional
        For the capillary number of the merged summary.
    config : PipelineConfig, optional
        The recording's config (recorded in the summary; default: chunk 0's
        with the frame range of the whole).
    tol_fraction : float
        See :func:`match_border`.

    Returns
    -------
    ProcessResult
        Public tables as ``process`` writes them; ``summary["chunks"]`` lists the
        ranges and the tracks joined at each border.
    """
    from .. import contracts
    from ..clusters import cluster_tracks
    from ..link import cell_velocities, summarize_tracks
    from ..link_chamber import add_planar_velocities
    from ..pipeline import ProcessResult, internal_cells, public_tracks

    cal = _calibration(parts[0].summary)
    # Globally unique ids first: chunk k's particle p becomes base_k + p.
    base, bases = 0, []
    for p in parts:
        bases.append(base)
        base += _max_id(p) + 1
    parent: dict[int, int] = {}
    joined = []
    for k in range(len(parts) - 1):
        a, b = parts[k], parts[k + 1]
        shared = (max(a.chunk.first_frame, b.chunk.first_frame),
                  min(a.chunk.last_frame, b.chunk.last_frame))
        m = match_border(a.cells, b.cells, shared, tol_fraction=tol_fraction)
        for pa, pb in zip(m["a"].to_numpy() + bases[k], m["b"].to_numpy() + bases[k + 1],
                          strict=True):
            parent[int(pb)] = _root(parent, int(pa))
        joined.append(int(len(m)))

    cells, pairs, clusters = [], [], []
    for p, b0 in zip(parts, bases, strict=True):
        own = _own(p.cells, p.chunk)
        cells.append(own.assign(particle=_global(own["particle"], b0, parent)))
        pr = _own(p.pairs, p.chunk)
        pairs.append(pr.assign(front_particle=_global(pr["front_particle"], b0, parent),
                               back_particle=_global(pr["back_particle"], b0, parent)))
        clusters.append(_own(p.clusters, p.chunk))
    cells = pd.concat(cells, ignore_index=True)
    pairs = pd.concat(pairs, ignore_index=True)
    clusters = pd.concat(clusters, ignore_index=True)

    # Ids 0, 1, ... in order of first appearance (the cells table is frame-sorted).
    ids = cells["particle"].to_numpy()
    uniq = pd.unique(ids[ids >= 0])
    relabel = pd.Series(np.arange(len(uniq), dtype=np.int64), index=uniq)
    for df, cols in ((cells, ["particle"]), (pairs, ["front_particle", "back_particle"])):
        for c in cols:
            v = df[c].to_numpy()
            df[c] = np.where(v >= 0, relabel.reindex(v).fillna(-1).to_numpy(), -1).astype(
                np.int64)

    # the stages' functions on the stages' columns (pixels, bare names)
    linked = internal_cells(cells)
    inside = linked["channel"].to_numpy() >= 0
    window = (config.link.cell_velocity_frames if config is not None
              else parts[0].summary.get("config", {}).get("link", {}).get(
                  "cell_velocity_frames", 5))
    v, err = cell_velocities(linked, int(window))   # each cell's own, over the whole track
    v, err = np.where(inside, v, np.nan), np.where(inside, err, np.nan)
    for name, values in (("velocity", v), ("velocity_err", err)):
        cells[f"{name}_px_frame"] = values
        cells[f"{name}_um_s"] = cal.um_per_s(values)
    if len(clusters):
        clusters["cluster_track"] = cluster_tracks(linked, clusters)
    linked = linked.assign(velocity=v, velocity_err=err)
    tracks_px = summarize_tracks(linked)
    add_planar_velocities(linked, tracks_px)
    for name in ("vx", "vy", "speed"):
        cells[f"{name}_px_frame"] = linked[name].to_numpy(float)
        cells[f"{name}_um_s"] = cal.um_per_s(linked[name].to_numpy(float))
    tracks = public_tracks(tracks_px, cal)
    cells = contracts.conform(cells, "cells")
    pairs = contracts.conform(pairs, "pairs")
    clusters = contracts.conform(clusters, "clusters")
    summary = _merge_summaries(parts, cells, clusters, tracks, cal, viscosity_mPas, joined,
                               config)
    return ProcessResult(cells, pairs, clusters, tracks, summary, channels=[])


def _root(parent: dict, p: int) -> int:
    while p in parent:
        p = parent[p]
    return p


def _max_id(p: ChunkTables) -> int:
    ids = np.r_[p.cells["particle"].to_numpy(np.int64),
                p.pairs["front_particle"].to_numpy(np.int64),
                p.pairs["back_particle"].to_numpy(np.int64)]
    return int(ids.max(initial=-1))


def _global(local: pd.Series, base: int, parent: dict) -> np.ndarray:
    """Chunk-local ids -> ids unique over the chunks, joined tracks sharing their root's."""
    v = local.to_numpy(np.int64)
    out = pd.Series(np.where(v >= 0, v + base, -1))
    roots = {q: _root(parent, q) for q in np.unique(out[out >= 0]).tolist() if q in parent}
    if roots:
        out = out.map(roots).fillna(out)
    return out.to_numpy(np.int64)


def _own(df: pd.DataFrame, chunk: Chunk) -> pd.DataFrame:
    f = df["frame"].to_numpy()
    return df[(f >= chunk.own_start) & (f < chunk.own_stop)].copy()


def _calibration(summary: dict) -> Calibration:
    c = summary.get("calibration", {}) or {}
    return Calibration(um_per_px=c.get("um_per_px"), fps=c.get("fps"),
                       source=c.get("source", "none"))


def _merge_summaries(parts, cells, clusters, tracks, cal, viscosity_mPas, joined, config):
    first = parts[0].summary
    s = dict(first)
    step = int(((first.get("config") or {}).get("read") or {}).get("step", 1))
    s["frames_read"] = int(sum(min(len(range(p.chunk.own_start, p.chunk.own_stop, step)),
                                   p.summary.get("frames_read", 0)) for p in parts))
    # Empty frames are counted per processed range; scale each chunk to its own range.
    s["frames_skipped"] = int(round(sum(_own_fraction(p) * p.summary.get("frames_skipped", 0)
                                        for p in parts)))
    moving = tracks[(tracks["n_frames"] >= 2) & (tracks["channel"] >= 0)]
    v_px = float(moving["velocity_px_frame"].mean()) if len(moving) else math.nan
    v_um = float(cal.um_per_s(v_px))
    s["mean_velocity_px_frame"] = v_px
    s["mean_velocity_um_s"] = v_um
    if viscosity_mPas is not None:
        from ..stats.physics import capillary_number

        s["capillary_number"] = float(capillary_number(viscosity_mPas, v_um / 1000.0))
    multi = clusters[clusters["n"] >= 2]
    s.update(n_cells=int(len(cells)), n_tracks=int(len(tracks)), n_clusters=int(len(multi)),
             n_cluster_tracks=int(multi.loc[multi["cluster_track"] >= 0,
                                            "cluster_track"].nunique()))
    timings: dict[str, float] = {}
    for p in parts:
        for k, t in (p.summary.get("timings_s") or {}).items():
            if k != "write" and t is not None:
                timings[k] = timings.get(k, 0.0) + float(t)
    s["timings_s"] = timings
    total = timings.get("total", 0.0)
    s["frames_per_s"] = s["frames_read"] / total if total > 0 else None
    notes = list(dict.fromkeys(n for p in parts for n in p.summary.get("notes", [])))
    notes.append(f"processed as {len(parts)} chunks of frames (overlap "
                 f"{parts[0].chunk.last_frame - parts[0].chunk.own_stop} frames); tracks "
                 f"joined across the borders: {joined}; frames_skipped scaled from each "
                 "chunk's processed range to its own")
    s["notes"] = notes
    s["skipped"] = dict(first.get("skipped", {}), empty_frames=s["frames_skipped"])
    s["chunks"] = [{"index": p.chunk.index, "own": [p.chunk.own_start, p.chunk.own_stop],
                    "processed": [p.chunk.first_frame, p.chunk.last_frame],
                    "joined_to_next": joined[i] if i < len(joined) else None}
                   for i, p in enumerate(parts)]
    if config is not None:
        s["config"] = config.to_dict()
    s.pop("outputs", None)
    return s


def _own_fraction(p: ChunkTables) -> float:
    processed = p.chunk.last_frame - p.chunk.first_frame
    return (p.chunk.own_stop - p.chunk.own_start) / processed if processed > 0 else 0.0
