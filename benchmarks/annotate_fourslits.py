"""Annotate the 86 real four-slits frames: a box, a track id and flags for every cell.

The annotation must not depend on rbcvision's segmentation (it is what the annotation
scores), so the proposals come from a different detector and a separate linker, and every
human decision is an explicit, reasoned entry of a corrections file:

1. **Proposals** per frame: Hough circles at the cells' radius (an open crescent still
   votes for its centre; touching cells give two centres), dropped inside the device's
   bars; each circle's box is the extent of the edge pixels (local standard deviation of
   the grey level: the dark crescent and the bright half both have strong local contrast,
   the device's walls and bars masked out on the clip's temporal median) it claims. A cell
   squeezed in a slit is an elongated low-contrast object between two bars: these are
   found from the difference to the temporal median, inside the slit bands only.
2. **Corrections to boxes** (``add``, ``delete``, ``move``, ``merge``, ``split``), each
   naming a detection by a point inside its box, never by an id.
3. **Linking**: a Hungarian assignment between consecutive frames on the distance to each
   track's predicted position (its last displacement, else the median of its neighbours',
   else the clip's median motion), across gaps of up to two frames.
4. **Corrections to tracks** (``relink``, ``unlink``), again by points.
5. **Flags**: ``cut`` when the box touches the image border, ``stuck`` when the track's
   median step is under 1.5 px over at least 20 frames (its box is then its median
   box), ``in_slit`` when the box centre is in a slit band (or as corrected).

Usage (from the repository root)::

    python benchmarks/annotate_fourslits.py [--frames DIR] [--sheets OUT_DIR]
        [--proposals-only]

writes ``tests/data/fourslits_annotation.csv`` from the frames and
``tests/data/fourslits_corrections.toml``; ``--sheets`` also renders contact sheets
(4 frames per PNG, boxes and track ids drawn) for checking by eye.
"""

from __future__ import annotations

import argparse
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import ndimage as ndi
from scipy.optimize import linear_sum_assignment

REPO = Path(__file__).resolve().parents[1]
FRAMES = REPO.parent / "shared" / "real" / "rbcdataset_fourslits"
CORRECTIONS = REPO / "tests" / "data" / "fourslits_corrections.toml"
ANNOTATION = REPO / "tests" / "data" / "fourslits_annotation.csv"
COLUMNS = ["frame", "x0", "y0", "x1", "y1", "track", "stuck", "cut", "in_slit"]
CORRECTION_KINDS = ("add", "delete", "move", "merge", "split", "relink", "unlink", "slit")


@dataclass(frozen=True)
class ProposalParams:
    """Settings of the proposal detector.

    Parameters
    ----------
    std_radius_px : int
        Half-width of the square window of the local standard deviation, px (>= 1).
    std_threshold : float
        Local standard deviation above which a pixel is an edge, grey levels (> 0).
    device_min_extent_px : int
        A component of the median's edge map at least this long (x or y) is device, px.
    device_dilate_px : int
        Margin removed around the device, px (>= 0).
    dark_level : float
        Grey level below which the median is a bar's or wall's dark outline.
    min_distance_px : int
        Least distance between two circle centres, px (touching cells: ~ one diameter).
    canny_high : float
        Upper edge threshold of the Hough transform's edge detector, grey levels x 2.7.
    accumulator_threshold : float
        Least accumulator vote of a circle (lower finds more circles).
    min_radius_px, max_radius_px : int
        Range of the cells' radii searched, px.
    claim_margin_px : float
        Edge pixels up to this far beyond a circle's radius belong to its cell, px.
    min_edge_pixels : int
        Least number of edge pixels of a cell (a circle on nothing is dropped).
    min_size_px : int
        Least width and height of a box, px (a cell cut by the border to a sliver is not
        proposed).
    """

    std_radius_px: int = 2
    std_threshold: float = 4.0
    device_min_extent_px: int = 70
    device_dilate_px: int = 2
    dark_level: float = 85.0
    min_distance_px: int = 22
    canny_high: float = 40.0
    accumulator_threshold: float = 14.0
    min_radius_px: int = 13
    max_radius_px: int = 21
    claim_margin_px: float = 5.0
    min_edge_pixels: int = 60
    min_size_px: int = 8


@dataclass(frozen=True)
class LinkParams:
    """Settings of the track linker.

    Parameters
    ----------
    max_step_px : float
        Largest distance between a prediction and a detection that may link, px.
    max_first_step_px : float
        Same, for a track with no displacement yet (predicted by its neighbours), px.
    neighbour_radius_px : float
        Radius within which other tracks' displacements predict a new track's, px.
    gap_frames : int
        Largest number of frames between a track's end and the start it is joined to.
    gap_reach_px : float
        Largest distance between them per frame of the gap, px.
    gap_back_px : float
        Largest move against the flow (-x) of such a join, px.
    stuck_step_px : float
        A track whose median step between frames is at most this is stuck, px.
    stuck_min_frames : int
        Least length of a stuck track, frames.
    """

    max_step_px: float = 16.0
    max_first_step_px: float = 30.0
    neighbour_radius_px: float = 80.0
    gap_frames: int = 3
    gap_reach_px: float = 30.0
    gap_back_px: float = 5.0
    stuck_step_px: float = 1.5
    stuck_min_frames: int = 20


# ---------------------------------------------------------------------------- frames


def load_frames(folder: Path = FRAMES) -> np.ndarray:
    """The clip as an (86, 512, 512) float32 array of grey levels (first channel)."""
    from PIL import Image

    files = sorted(Path(folder).glob("frame_*.png"))
    if not files:
        raise FileNotFoundError(f"no frame_*.png in {folder}")
    return np.stack([np.asarray(Image.open(f))[..., 0] for f in files]).astype(np.float32)


def local_std(img: np.ndarray, radius: int) -> np.ndarray:
    """Standard deviation of the grey level in a (2r+1)² window, same shape as ``img``."""
    size = 2 * radius + 1
    m = ndi.uniform_filter(img, size)
    m2 = ndi.uniform_filter(img * img, size)
    return np.sqrt(np.maximum(m2 - m * m, 0.0))


def device_parts(median: np.ndarray, params: ProposalParams) -> tuple[np.ndarray, list]:
    """The device on the temporal median: its edge mask (dilated) and the bars as boxes.

    The device is the long components of the median's edge map (a stuck cell is short);
    a bar is one not spanning the image width (the channel walls do), holes filled.
    """
    edges = local_std(median, params.std_radius_px) > params.std_threshold
    lab, n = ndi.label(edges)
    keep = np.zeros(n + 1, bool)
    for i, sl in enumerate(ndi.find_objects(lab), start=1):
        keep[i] = max(sl[0].stop - sl[0].start, sl[1].stop - sl[1].start) \
            >= params.device_min_extent_px
    mask = ndi.binary_dilation(keep[lab], iterations=params.device_dilate_px)
    # the bars' dark outlines, separate where the edge map joins them across a slit
    bars = []
    for sl in ndi.find_objects(ndi.label(median < params.dark_level)[0]):
        h, w = sl[0].stop - sl[0].start, sl[1].stop - sl[1].start
        if w >= params.device_min_extent_px and h >= 15 and w < median.shape[1] - 2:
            bars.append((sl[1].start, sl[0].start, sl[1].stop - 1, sl[0].stop - 1))
    return mask, sorted(bars, key=lambda b: b[1])


def channel_interior(median: np.ndarray, params: ProposalParams) -> tuple[int, int]:
    """First and last row between the channel's walls (dark lines spanning the width), px."""
    lab, _ = ndi.label(median < params.dark_level)
    walls = [(sl[0].start, sl[0].stop - 1) for sl in ndi.find_objects(lab)
             if sl[1].stop - sl[1].start >= median.shape[1] - 2]
    mid = median.shape[0] / 2
    above = [b for a, b in walls if b < mid]
    below = [a for a, b in walls if a > mid]
    return (max(above) + 1 if above else 0,
            min(below) - 1 if below else median.shape[0] - 1)


def slit_bands(bars: list) -> list[tuple[int, int, int, int]]:
    """The slits as boxes (x0, y0, x1, y1): the gaps between two bars one above the other."""
    return [(max(a[0], b[0]), a[3] + 1, min(a[2], b[2]), b[1] - 1)
            for a, b in zip(bars, bars[1:], strict=False) if 0 < b[1] - a[3] < 30]


def _inside_bars(x: float, y: float, bars: list, margin: float = 4.0) -> bool:
    """Whether a point is inside a bar's outline (deeper than ``margin`` px)."""
    return any(b[0] + margin <= x <= b[2] - margin and b[1] + margin <= y <= b[3] - margin
               for b in bars)


# ---------------------------------------------------------------------------- proposals


def circles(img: np.ndarray, params: ProposalParams) -> np.ndarray:
    """Hough circles at the cells' radius, (n, 3) array of x, y, r in px."""
    import cv2

    g = cv2.GaussianBlur(img, (0, 0), 1.5)
    g8 = np.clip((g - 55.0) * 255.0 / 95.0, 0, 255).astype(np.uint8)
    found = cv2.HoughCircles(g8, cv2.HOUGH_GRADIENT, dp=1, minDist=params.min_distance_px,
                             param1=params.canny_high, param2=params.accumulator_threshold,
                             minRadius=params.min_radius_px, maxRadius=params.max_radius_px)
    return np.zeros((0, 3)) if found is None else found[0].astype(float)


def propose_frame(img: np.ndarray, device: np.ndarray, bars: list,
                  params: ProposalParams) -> pd.DataFrame:
    """Cell boxes of one frame: columns x0, y0, x1, y1 (px, inclusive pixel centres).

    Each Hough circle not inside a bar claims the edge pixels (local standard deviation
    above threshold, not device) within its radius + a margin and nearer to it than to any
    other circle; the box is their extent (less the window's reach beyond the edge)
    joined with the circle's box.
    """
    r = params.std_radius_px
    edges = (local_std(img, r) > params.std_threshold) & ~device
    # a cell cut by the border has its centre outside: look for circles on a frame
    # extended by background grey
    pad = params.max_radius_px
    found = circles(np.pad(img, pad, constant_values=float(np.median(img))), params)
    found[:, :2] -= pad
    cs = np.array([c for c in found if not _inside_bars(c[0], c[1], bars)]).reshape(-1, 3)
    rows = []
    if len(cs) == 0:
        return pd.DataFrame(rows, columns=["x0", "y0", "x1", "y1"], dtype=int)
    yy, xx = np.nonzero(edges)
    d = np.hypot(xx[:, None] - cs[None, :, 0], yy[:, None] - cs[None, :, 1])
    owner = np.argmin(d, axis=1)
    h, w = img.shape
    for k, cr in enumerate(cs[:, 2]):
        sel = (owner == k) & (d[:, k] <= cr + params.claim_margin_px)
        if sel.sum() < params.min_edge_pixels:
            continue
        # the bright half's edge is weak: the circle, which the crescent fixes, covers it
        cx, cy = cs[k, 0], cs[k, 1]
        x0 = int(min(xx[sel].min() + r, np.floor(cx - cr)))
        x1 = int(max(xx[sel].max() - r, np.ceil(cx + cr)))
        y0 = int(min(yy[sel].min() + r, np.floor(cy - cr)))
        y1 = int(max(yy[sel].max() - r, np.ceil(cy + cr)))
        x0 = 0 if xx[sel].min() <= r else max(x0, 0)
        y0 = 0 if yy[sel].min() <= r else max(y0, 0)
        x1 = w - 1 if xx[sel].max() >= w - 1 - r else min(x1, w - 1)
        y1 = h - 1 if yy[sel].max() >= h - 1 - r else min(y1, h - 1)
        if min(x1 - x0, y1 - y0) >= params.min_size_px:
            rows.append((x0, y0, x1, y1))
    return pd.DataFrame(rows, columns=["x0", "y0", "x1", "y1"], dtype=int)


def propose_slit_cells(img: np.ndarray, median: np.ndarray,
                       slits: list[tuple[int, int, int, int]]) -> pd.DataFrame:
    """Cells squeezed in a slit: runs along x of a changed slit band, as boxes."""
    rows = []
    diff = np.abs(ndi.gaussian_filter(img - median, 1.0))
    for x0, y0, x1, y1 in slits:
        band = diff[y0:y1 + 1, x0:x1 + 1]
        # a cell's dark ends and bright middle change the band: close the gaps between
        on = ndi.binary_closing(band.mean(axis=0) > 4.0, np.ones(9))
        lab, _ = ndi.label(on)
        for sl in ndi.find_objects(lab):
            if sl[0].stop - sl[0].start >= 12:
                # the squeezed cell fills the slit's height, up to the bars' outlines
                rows.append((x0 + sl[0].start, y0 - 2, x0 + sl[0].stop - 1, y1 + 2))
    return pd.DataFrame(rows, columns=["x0", "y0", "x1", "y1"], dtype=int)


def join_slit_entries(cells: pd.DataFrame, slit_cells: pd.DataFrame, *,
                      max_run_px: int = 30, max_offset_px: float = 12.0) -> pd.DataFrame:
    """One box per cell half in a slit: a short slit run touching a cell's box joins it.

    A cell entering or leaving a slit shows as a round part outside and a short elongated
    part inside; both are one cell. A run longer than ``max_run_px`` is a whole cell in the
    slit (the cell touching it is the next one queueing), and a cell whose centre is more
    than ``max_offset_px`` off the slit's axis is at another slit.
    """
    cells = cells.copy()
    keep = []
    for s in slit_cells.itertuples(index=False):
        band_y = (s.y0 + s.y1) / 2
        hit = cells[(cells.x1 >= s.x0 - 2) & (cells.x0 <= s.x1 + 2)
                    & ((cells.y0 + cells.y1) / 2 - band_y).abs().le(max_offset_px)]
        if hit.empty or s.x1 - s.x0 + 1 > max_run_px:
            keep.append(s)
            continue
        i = hit.index[0]
        cells.loc[i, ["x0", "y0", "x1", "y1"]] = [min(cells.at[i, "x0"], s.x0),
                                                  min(cells.at[i, "y0"], s.y0),
                                                  max(cells.at[i, "x1"], s.x1),
                                                  max(cells.at[i, "y1"], s.y1)]
    return pd.concat([cells, pd.DataFrame(keep, columns=slit_cells.columns)],
                     ignore_index=True).astype(int)


def propose(frames: np.ndarray, params: ProposalParams = ProposalParams()) -> tuple[
        pd.DataFrame, list[tuple[int, int, int, int]]]:
    """Proposed boxes of every frame (columns frame, x0, y0, x1, y1) and the slit boxes."""
    median = np.median(frames, axis=0)
    device, bars = device_parts(median, params)
    slits = slit_bands(bars)
    top, bottom = channel_interior(median, params)
    parts = []
    for f, img in enumerate(frames):
        boxes = join_slit_entries(propose_frame(img, device, bars, params),
                                  propose_slit_cells(img, median, slits))
        # a circle's box may reach into a wall: no cell is inside one
        boxes["y0"] = boxes.y0.clip(lower=top)
        boxes["y1"] = boxes.y1.clip(upper=bottom)
        boxes.insert(0, "frame", f)
        parts.append(boxes)
    return pd.concat(parts, ignore_index=True), slits


# ---------------------------------------------------------------------------- corrections


def load_corrections(path: Path = CORRECTIONS) -> list[dict]:
    """The reviewed corrections, in file order; each has ``kind`` and ``reason``."""
    if not Path(path).exists():
        return []
    with open(path, "rb") as fh:
        items = tomllib.load(fh).get("correction", [])
    for c in items:
        if c.get("kind") not in CORRECTION_KINDS:
            raise ValueError(f"correction kind {c.get('kind')!r} is not one of "
                             f"{', '.join(CORRECTION_KINDS)}: {c}")
        if not c.get("reason"):
            raise ValueError(f"correction without a reason: {c}")
    return items


def _centres(df: pd.DataFrame) -> np.ndarray:
    return np.c_[(df.x0 + df.x1) / 2.0, (df.y0 + df.y1) / 2.0]


def _find(boxes: pd.DataFrame, frame: int, at, what: dict) -> int:
    """Index of the box of ``frame`` containing point ``at`` (nearest centre if several)."""
    x, y = at
    cand = boxes[(boxes.frame == frame) & (boxes.x0 <= x) & (boxes.x1 >= x)
                 & (boxes.y0 <= y) & (boxes.y1 >= y)]
    if cand.empty:
        raise ValueError(f"no box of frame {frame} contains ({x}, {y}): {what}")
    d = np.hypot(*(_centres(cand) - np.array([x, y])).T)
    return int(cand.index[np.argmin(d)])


def apply_box_corrections(boxes: pd.DataFrame, corrections: list[dict]) -> pd.DataFrame:
    """Boxes after the ``add``/``delete``/``move``/``merge``/``split`` corrections."""
    boxes = boxes.copy()
    if "slit" not in boxes:
        boxes["slit"] = pd.NA
    for c in corrections:
        kind, f = c["kind"], c.get("frame")
        if kind == "add":
            row = pd.DataFrame([[f, *c["box"], c.get("in_slit", pd.NA)]],
                               columns=["frame", "x0", "y0", "x1", "y1", "slit"])
            boxes = pd.concat([boxes, row], ignore_index=True)
        elif kind == "delete":
            boxes = boxes.drop(index=_find(boxes, f, c["at"], c)).reset_index(drop=True)
        elif kind == "move":
            boxes.loc[_find(boxes, f, c["at"], c), ["x0", "y0", "x1", "y1"]] = c["box"]
        elif kind == "merge":
            i, j = _find(boxes, f, c["at"], c), _find(boxes, f, c["with"], c)
            if i == j:
                raise ValueError(f"merge names one box twice: {c}")
            bi, bj = boxes.loc[i, ["x0", "y0", "x1", "y1"]], boxes.loc[j, ["x0", "y0", "x1", "y1"]]
            u = [min(bi.x0, bj.x0), min(bi.y0, bj.y0), max(bi.x1, bj.x1), max(bi.y1, bj.y1)]
            boxes.loc[i, ["x0", "y0", "x1", "y1"]] = u
            boxes = boxes.drop(index=j).reset_index(drop=True)
        elif kind == "split":
            i = _find(boxes, f, c["at"], c)
            boxes.loc[i, ["x0", "y0", "x1", "y1"]] = c["boxes"][0]
            extra = pd.DataFrame([[f, *b, pd.NA] for b in c["boxes"][1:]],
                                 columns=["frame", "x0", "y0", "x1", "y1", "slit"])
            boxes = pd.concat([boxes, extra], ignore_index=True)
        elif kind == "slit":
            boxes.loc[_find(boxes, f, c["at"], c), "slit"] = bool(c["value"])
    boxes[["frame", "x0", "y0", "x1", "y1"]] = boxes[["frame", "x0", "y0", "x1", "y1"]].astype(int)
    return boxes.sort_values(["frame", "x0", "y0"]).reset_index(drop=True)


# ---------------------------------------------------------------------------- linking


def _predict(tracks: dict, last: dict, pos: np.ndarray, v0: np.ndarray,
             params: LinkParams) -> tuple[np.ndarray, np.ndarray]:
    """Predicted positions of the live tracks and the largest step each may take."""
    ids = list(last)
    vel = {t: tracks[t][-1][1] - tracks[t][-2][1] for t in ids if len(tracks[t]) >= 2}
    pred, reach = [], []
    for t in ids:
        p = tracks[t][-1][1]
        gap = last[t]
        if t in vel:
            v, m = vel[t], params.max_step_px
        else:
            near = [vel[u] for u in vel
                    if np.hypot(*(tracks[u][-1][1] - p)) < params.neighbour_radius_px]
            v = np.median(near, axis=0) if near else v0
            m = params.max_first_step_px
        pred.append(p + v * gap)
        reach.append(m * (1 + 0.5 * (gap - 1)))
    return np.array(pred).reshape(-1, 2), np.array(reach)


def link(boxes: pd.DataFrame, params: LinkParams = LinkParams(), v0=(0.0, 0.0),
         max_gap: int = 2) -> np.ndarray:
    """Track id of each row of ``boxes`` (sorted by frame): Hungarian frame-to-frame links."""
    v0 = np.asarray(v0, float)
    centres = _centres(boxes)
    track_of = np.full(len(boxes), -1)
    tracks: dict[int, list] = {}
    live: dict[int, int] = {}  # track -> frames since its last detection
    next_id = 0
    for f in sorted(boxes.frame.unique()):
        rows = np.flatnonzero(boxes.frame.to_numpy() == f)
        pos = centres[rows]
        ids = list(live)
        assigned = set()
        if ids and len(rows):
            pred, reach = _predict(tracks, live, pos, v0, params)
            d = np.hypot(pred[:, None, 0] - pos[None, :, 0], pred[:, None, 1] - pos[None, :, 1])
            cost = np.where(d <= reach[:, None], d, 1e6)
            ti, ri = linear_sum_assignment(cost)
            for a, b in zip(ti, ri, strict=True):
                if cost[a, b] < 1e6:
                    t = ids[a]
                    track_of[rows[b]] = t
                    tracks[t].append((f, pos[b]))
                    live[t] = 0
                    assigned.add(b)
        for b in range(len(rows)):
            if b not in assigned:
                track_of[rows[b]] = next_id
                tracks[next_id] = [(f, pos[b])]
                live[next_id] = 0
                next_id += 1
        for t in list(live):
            live[t] += 1
            if live[t] > max_gap:
                del live[t]
    return track_of


def close_gaps(boxes: pd.DataFrame, track: np.ndarray, params: LinkParams) -> np.ndarray:
    """Join a track's end to a later track's start a few frames on, nearby, downstream.

    A cell slowing down at a slit's entrance (or speeding up at its exit) or missed for a
    frame leaves its prediction: ends and starts up to ``gap_frames`` apart, within
    ``gap_reach_px`` per frame and not moving back against the flow (x) by more than
    ``gap_back_px``, are matched one to one (Hungarian on distance).
    """
    c = _centres(boxes)
    df = pd.DataFrame({"f": boxes.frame.to_numpy(), "x": c[:, 0], "y": c[:, 1], "t": track})
    for _ in range(2):  # a track joined once may be joined again
        g = df.sort_values("f").groupby("t")
        end, start = g.last(), g.first()
        end = end[end.f < df.f.max()]
        start = start[start.f > df.f.min()]
        if end.empty or start.empty:
            break
        gap = start.f.to_numpy()[None, :] - end.f.to_numpy()[:, None]
        dx = start.x.to_numpy()[None, :] - end.x.to_numpy()[:, None]
        dy = start.y.to_numpy()[None, :] - end.y.to_numpy()[:, None]
        d = np.hypot(dx, dy)
        ok = ((gap >= 1) & (gap <= params.gap_frames) & (d <= params.gap_reach_px * gap)
              & (dx >= -params.gap_back_px)
              & (end.index.to_numpy()[:, None] != start.index.to_numpy()[None, :]))
        cost = np.where(ok, d, 1e6)
        ei, si = linear_sum_assignment(cost)
        joins = {start.index[b]: end.index[a] for a, b in zip(ei, si, strict=True)
                 if cost[a, b] < 1e6}
        if not joins:
            break
        df["t"] = df.t.replace(joins)
    return df.t.to_numpy()


def median_motion(boxes: pd.DataFrame) -> np.ndarray:
    """The clip's median displacement of a moving cell per frame, px (from a first link)."""
    tr = link(boxes, LinkParams(max_step_px=25.0, max_first_step_px=40.0))
    c = pd.DataFrame(_centres(boxes), columns=["x", "y"]).assign(frame=boxes.frame.to_numpy(),
                                                                 track=tr)
    c = c.sort_values(["track", "frame"])
    step = c.groupby("track")[["x", "y", "frame"]].diff().dropna()
    step = step[step.frame == 1]
    moving = step[np.hypot(step.x, step.y) > 5]
    return moving[["x", "y"]].median().to_numpy() if len(moving) else np.zeros(2)


def apply_track_corrections(boxes: pd.DataFrame, corrections: list[dict]) -> pd.DataFrame:
    """Tracks after the ``relink`` / ``unlink`` corrections (by points, in file order).

    ``relink``: the detection at (frame, at) and its track from there on take the track of
    the detection at (to_frame, to_at), whose own detections from that frame on take the
    first track's where both go on in the same frames (an identity switch: the tails
    swap), else the tail just joins (a track broken by a gap); ``unlink``: from the detection at
    (frame, at) on, its track is a new track.
    """
    boxes = boxes.copy()
    for c in corrections:
        if c["kind"] not in ("relink", "unlink"):
            continue
        i = _find(boxes, c["frame"], c["at"], c)
        old = boxes.at[i, "track"]
        later = (boxes.track == old) & (boxes.frame >= c["frame"])
        if c["kind"] == "relink":
            j = _find(boxes, c["to_frame"], c["to_at"], c)
            new = boxes.at[j, "track"]
            # an identity switch (both tracks go on in the same frames): the target
            # track's own detections from this frame on take this track's place (the
            # tails swap); a track broken by a gap (frames apart): the tail simply joins
            clash = (boxes.track == new) & (boxes.frame >= c["frame"])
            if set(boxes.frame[clash]) & set(boxes.frame[later]):
                boxes.loc[clash, "track"] = old
        else:
            new = boxes.track.max() + 1
        boxes.loc[later, "track"] = new
    return boxes


# ---------------------------------------------------------------------------- flags & table


def finish(boxes: pd.DataFrame, slits, shape=(512, 512),
           params: LinkParams = LinkParams()) -> pd.DataFrame:
    """The annotation table: renumbered tracks (by first frame, then x) and flags."""
    b = boxes.copy()
    c = _centres(b)
    b["cx"], b["cy"] = c[:, 0], c[:, 1]
    first = b.groupby("track").agg(f=("frame", "min"), x=("cx", "first")).sort_values(["f", "x"])
    b["track"] = b.track.map({t: k for k, t in enumerate(first.index)})
    # a stuck cell does not move: its box is the median of its proposals in every frame
    stuck = {}
    for t, g in b.sort_values("frame").groupby("track"):
        step = np.hypot(g.cx.diff(), g.cy.diff()).median()
        stuck[t] = len(g) >= params.stuck_min_frames and step <= params.stuck_step_px
        if stuck[t]:
            b.loc[g.index, ["x0", "y0", "x1", "y1"]] = \
                g[["x0", "y0", "x1", "y1"]].median().round().to_numpy()
    b["stuck"] = b.track.map(stuck)
    b["cx"], b["cy"] = (b.x0 + b.x1) / 2.0, (b.y0 + b.y1) / 2.0
    b["cut"] = (b.x0 <= 0) | (b.y0 <= 0) | (b.x1 >= shape[1] - 1) | (b.y1 >= shape[0] - 1)
    in_band = np.zeros(len(b), bool)
    for x0, y0, x1, y1 in slits:
        in_band |= (b.cx >= x0) & (b.cx <= x1) & (b.cy >= y0 - 3) & (b.cy <= y1 + 3)
    manual = b["slit"] if "slit" in b else pd.Series(pd.NA, index=b.index)
    b["in_slit"] = [bool(m) if m is not pd.NA and not pd.isna(m) else bool(a)
                    for m, a in zip(manual, in_band, strict=True)]
    out = b[COLUMNS].sort_values(["frame", "track"]).reset_index(drop=True)
    return out.astype({"frame": int, "x0": int, "y0": int, "x1": int, "y1": int, "track": int,
                       "stuck": bool, "cut": bool, "in_slit": bool})


def build(frames: np.ndarray, corrections: list[dict],
          proposal: ProposalParams = ProposalParams(),
          linking: LinkParams = LinkParams()) -> pd.DataFrame:
    """The annotation from the frames and the corrections (the whole reproducible method)."""
    boxes, slits = propose(frames, proposal)
    boxes = apply_box_corrections(boxes, corrections)
    v0 = median_motion(boxes)
    boxes["track"] = close_gaps(boxes, link(boxes, linking, v0), linking)
    boxes = apply_track_corrections(boxes, corrections)
    return finish(boxes, slits, frames.shape[1:], linking)


# ---------------------------------------------------------------------------- sheets


def render_sheets(frames: np.ndarray, table: pd.DataFrame, out: Path, per_sheet: int = 4,
                  region=None, scale: int = 1) -> list[Path]:
    """Contact sheets: ``per_sheet`` frames per PNG (2 across), boxes and track ids drawn.

    ``region`` (x0, y0, x1, y1) crops every frame and ``scale`` enlarges it.
    """
    from PIL import Image, ImageDraw

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    x0r, y0r, x1r, y1r = region or (0, 0, frames.shape[2] - 1, frames.shape[1] - 1)
    paths = []
    for start in range(0, len(frames), per_sheet):
        tiles = []
        for f in range(start, min(start + per_sheet, len(frames))):
            g = frames[f, y0r:y1r + 1, x0r:x1r + 1]
            g = np.clip((g - 55) * 255.0 / (150 - 55), 0, 255).astype(np.uint8)
            im = Image.fromarray(g).convert("RGB").resize((g.shape[1] * scale, g.shape[0] * scale),
                                                         Image.NEAREST)
            d = ImageDraw.Draw(im)
            for r in table[table.frame == f].itertuples():
                col = (255, 60, 60) if r.stuck else (60, 160, 255) if r.in_slit else (60, 255, 60)
                box = [(r.x0 - x0r) * scale, (r.y0 - y0r) * scale,
                       (r.x1 - x0r + 1) * scale - 1, (r.y1 - y0r + 1) * scale - 1]
                d.rectangle(box, outline=col)
                d.text((box[0] + 2, box[1] + 1), str(r.track), fill=(255, 255, 0))
            d.text((4, 4), f"frame {f} (file {151 + f})", fill=(255, 128, 0))
            tiles.append(np.asarray(im))
        while len(tiles) % 2:
            tiles.append(np.zeros_like(tiles[0]))
        rows = [np.hstack(tiles[i:i + 2]) for i in range(0, len(tiles), 2)]
        p = out / f"sheet_{start:03d}.png"
        Image.fromarray(np.vstack(rows)).save(p)
        paths.append(p)
    return paths


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=Path, default=FRAMES, help="folder of frame_*.png")
    ap.add_argument("--corrections", type=Path, default=CORRECTIONS)
    ap.add_argument("--out", type=Path, default=ANNOTATION, help="annotation CSV to write")
    ap.add_argument("--sheets", type=Path, help="also render contact sheets into this folder")
    ap.add_argument("--region", help="X0,Y0,X1,Y1: crop the sheets to this region")
    ap.add_argument("--scale", type=int, default=1, help="enlarge the sheets' frames")
    ap.add_argument("--proposals-only", action="store_true",
                    help="ignore the corrections (to review the detector alone)")
    a = ap.parse_args(argv)
    frames = load_frames(a.frames)
    corr = [] if a.proposals_only else load_corrections(a.corrections)
    table = build(frames, corr)
    if not a.proposals_only:
        table.to_csv(a.out, index=False)
    kinds = pd.Series([c["kind"] for c in corr], dtype=object).value_counts().to_dict()
    per = table.groupby("frame").size()
    print(f"{len(table)} boxes in {table.frame.nunique()} frames ({per.min()}-{per.max()} "
          f"per frame, median {per.median():.0f}); {table.track.nunique()} tracks; "
          f"{table[table.stuck].track.nunique()} stuck; {int(table.in_slit.sum())} in a slit; "
          f"{int(table.cut.sum())} cut; corrections {kinds}")
    if a.sheets:
        region = tuple(int(v) for v in a.region.split(",")) if a.region else None
        render_sheets(frames, table, a.sheets, region=region, scale=a.scale)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
