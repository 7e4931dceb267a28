"""How cells look under the recording's optics, and the image the segmenter traces.

The segmenter outlines cells as regions darker than the background: the image of an
absorbing cell in focus. Under other bright-field optics a cell is mostly a phase
object and its contrast changes sign across it: with oblique light (relief) one side
is dark and the other bright and the inside is near the background; out of focus a
bright ring lies just inside the edge and a dark one outside (or the reverse on the
other side of focus). Thresholding the darkness then outlines the dark crescent or
ring only: half cells.

What every such image has is contrast of *either* sign over the whole cell and none
outside it. :func:`recognise_optics` measures, per blob of that contrast energy on a
few sample frames, how much of it the darkness alone covers (``dark_cover``: about 1
for absorbing cells, less for a defocused cell's dark ring) and how far the
darkness' centroid lies from the blob's, the same way in every cell (``dark_offset``
and ``agreement``: relief). :class:`CellOptics` then gives the segmenter an image in
which every cell is one positive blob (:meth:`CellOptics.transform`, then
:meth:`CellOptics.saturate` once the detection threshold is known): the contrast
energy ``G_s * |G_1 * fg|`` less its background level, its enclosed basins filled,
its mask closed and filled, saturated at twice the threshold, so that the traced
outline lies at the threshold around the whole cell. That outline lies outside the
physical boundary; :meth:`CellOptics.inset` moves it inward by an inset calibrated on
the renderer's wave-model truth. The measurements behind the thresholds and insets
are in docs/image_stages.md, "Cells under other optics".
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np
from scipy import ndimage as ndi

from ..geometry import edge_distance, shift_clip
from .morphology import fill_basins, h_maxima

#: smoothing of the contrast energy the segmenter traces (px): wider joins a cell's
#: dark and bright parts more surely, and nearby cells too (1.5-2.5 px tried, see
#: docs/image_stages.md)
_ENERGY_SIGMA_PX = 1.5
# recognise_optics' smoothing (px) and the cells' size (px across) it was measured on
_RECOGNITION_SIGMA_PX = 2.5
_RECOGNITION_CELL_PX = 30.0
#: the values of ``[segment] optics``; "auto" recognises one per recording
OPTICS = ("auto", "dark", "relief", "defocus")
#: a median ``dark_cover`` below this: the darkness covers only part of each cell
_PHASE_COVER = 0.7
#: a median ``dark_offset`` at least this (and agreeing): the darkness lies to one side
_RELIEF_OFFSET = 0.04
#: blobs smaller than this fraction of the 90th percentile of the blobs' areas are
#: debris, not cells
_CELL_AREA_FRACTION = 0.25
#: the dark-to-bright offsets of the cells agree in direction at least this much
#: (length of the mean unit vector): relief
_RELIEF_AGREEMENT = 0.5
#: fewer measured blobs than this: too few to say, the cells are taken as dark
_MIN_CELLS = 3
#: blobs of the energy image above this many of its noise sigmas are measured
_BLOB_SIGMAS = 6.0
#: outward bias of the energy's half-level contour (px) at the default energy sigma,
#: per kind, from benchmarks/optics_accuracy.py on the wave model's presets at
#: 0.25 um/px (relief; defocus: defocus_above)
_INSET_PX = {"relief": 3.9, "defocus": 4.8}
#: the pixel size those insets were calibrated at (um); with a known pixel size the
#: inset is ``_INSET_FIXED_PX`` (the energy's own smoothing and closing, in px) plus
#: the rest as a physical length (the optics' blur and rings): on defocus_above
#: singles with the true channel the best insets were ~5.2, 4.8 and ~3.5 px at 0.2,
#: 0.25 and 0.35 um/px, ~1.2 px + 0.8 um (docs/image_stages.md)
_INSET_CALIBRATED_UM_PER_PX = 0.25
_INSET_FIXED_PX = 1.2
#: supersampling of the mask an outline is eroded in (px per px)
_INSET_SUPERSAMPLE = 4
#: further inset of a relief cell's dark and bright sides (px), from the same benchmark
_RELIEF_INSET_PX = (0.0, 0.0)


@dataclass(frozen=True)
class CellOptics:
    """The optics of a recording as far as segmentation needs them.

    Attributes
    ----------
    kind : str
        One of ``dark``, ``relief``, ``defocus``.
    dark_cover : float
        Median over the blobs of the area the darkness covers over the blob's area
        (about 1 for absorbing cells; NaN if none was measured).
    dark_offset : float
        Median offset of the darkness' centroid from the blob's, over the blob's
        equivalent radius (NaN if none was measured).
    agreement : float
        Length of the mean unit vector of the cells' bright-to-dark directions, [0, 1].
    relief_direction_deg : float
        Direction of that mean (image x, y; degrees), NaN unless ``kind`` is ``relief``.
    cells : int
        Blobs the recognition measured.
    energy_sigma_px : float
        Smoothing of the contrast energy (phase optics), px.
    forced : bool
        Set by ``[segment] optics`` rather than recognised.
    um_per_px : float
        Pixel size (um; NaN unknown): the inset is then mostly a physical length.
    """

    kind: str = "dark"
    dark_cover: float = math.nan
    dark_offset: float = math.nan
    agreement: float = math.nan
    relief_direction_deg: float = math.nan
    cells: int = 0
    energy_sigma_px: float = _ENERGY_SIGMA_PX
    forced: bool = False
    um_per_px: float = math.nan

    @property
    def phase(self) -> bool:
        """Cells seen by their contrast of either sign (relief, defocus)."""
        return self.kind in ("relief", "defocus")

    #: the traced image saturates at this many detection thresholds (the outline at
    #: ``edge_level`` of it: with 0.5, at 1 threshold)
    level_sigmas: float = 2.0
    #: radius of the closing that bridges a ring's faint side, px
    close_px: float = 3.0
    #: ... in a channel, where the notch split reads the outline's width profile: a
    #: relief cell's pale middle, pinched to 2-4 px of ~22 at 3 px, reads there as the
    #: junction of two cells (rendered relief pairs in a channel, 0.2-0.35 um/px, seeds
    #: 2-6: found once 312 -> 322 of 330 at 0.25 um/px, 151 -> 156 of 156 at 0.2, 179 ->
    #: 208 of 284 at 0.35; defocus unchanged). Not outside channels: neighbours in a
    #: chamber merge at 4 px (four-slits frames: false detections 0.52 -> 0.74 per frame)
    channel_close_px: float = 4.0

    @property
    def inset_px(self) -> float:
        """How far inside the traced outline the cell's physical edge lies, px (the
        part in every direction): where ``um_per_px`` is known, 1.2 px plus a
        physical length, else the pixels calibrated at 0.25 um/px."""
        px = _INSET_PX.get(self.kind, 0.0)
        if px > 0 and math.isfinite(self.um_per_px) and self.um_per_px > 0:
            fixed = min(_INSET_FIXED_PX, px)
            return fixed + (px - fixed) * _INSET_CALIBRATED_UM_PER_PX / self.um_per_px
        return px

    @property
    def relief_inset_px(self) -> tuple[float, float]:
        """Further inset on the dark and on the bright side of a relief cell (px, at
        an edge whose outward normal points along and against the relief direction,
        scaled by their cosine); zeros unless the direction is known."""
        if self.kind != "relief" or not math.isfinite(self.relief_direction_deg):
            return (0.0, 0.0)
        return _RELIEF_INSET_PX

    def inset(self, xy: np.ndarray) -> np.ndarray:
        """A traced outline ``(K, 2)`` moved to the physical boundary (px): the
        largest of :meth:`inset_pieces`."""
        return self.inset_pieces(xy)[0]

    def inset_pieces(self, xy: np.ndarray) -> list:
        """Every piece a traced outline ``(K, 2)`` leaves when moved to the physical
        boundary (px): touching cells joined by a thin bridge come apart."""
        dark, bright = self.relief_inset_px
        direction = math.radians(self.relief_direction_deg) if dark or bright else None
        return inset_pieces(xy, self.inset_px, along=direction, dark_px=dark,
                            bright_px=bright, close_px=self.close_px)

    def saturate(self, work: np.ndarray, thr: float, *, in_channels: bool = False) -> None:
        """Make each cell of the traced image ``work`` (n, H, W; in place) one solid
        blob: its mask above ``thr`` closed (a disc of radius ``close_px``, or
        ``channel_close_px`` where ``in_channels``: the gaps of a ring's faint side)
        and filled, set to at least, and everything capped at, ``level_sigmas * thr``
        (the outline then lies at ``thr`` with ``edge_level`` 0.5)."""
        import cv2

        cap = np.float32(self.level_sigmas * thr)
        r = int(round(self.channel_close_px if in_channels else self.close_px))
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        for f in work:
            mask = (f > thr).astype(np.uint8)
            if r > 0:
                mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, disc)
            solid = ndi.binary_fill_holes(mask)
            np.minimum(f, cap, out=f)
            f[solid] = cap

    def transform(self, fg: np.ndarray) -> np.ndarray:
        """The image the segmenter traces: every cell one positive blob.

        Parameters
        ----------
        fg : (n, H, W) or (H, W) float32
            Foreground, contrast units (dark > 0).

        Returns
        -------
        ndarray
            Same shape, float32: ``fg`` itself (dark), or the filled contrast energy
            (phase optics, :func:`filled_energy`).
        """
        if not self.phase:
            return fg
        return filled_energy(fg, self.energy_sigma_px)

    def to_dict(self) -> dict:
        """The summary's ``optics`` entry (NaN as None)."""
        d = {**asdict(self), "inset_px": self.inset_px}
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in d.items()}


def contrast_energy(fg: np.ndarray, sigma_px: float) -> np.ndarray:
    """``G_sigma * |G_1 * fg|`` per frame, less its median (the background's level).

    The inner Gaussian keeps single-pixel noise from adding up in ``|.|``; the outer
    one joins a cell's dark and bright parts into one blob.

    Parameters
    ----------
    fg : (n, H, W) or (H, W) float32
        Foreground, contrast units.
    sigma_px : float
        Outer smoothing, px (> 0).

    Returns
    -------
    ndarray
        Same shape, float32.
    """
    import cv2

    fg = np.asarray(fg, np.float32)
    frames = fg[None] if fg.ndim == 2 else fg
    out = np.empty(frames.shape, np.float32)
    for i, f in enumerate(frames):
        inner = np.abs(cv2.GaussianBlur(np.ascontiguousarray(f), (0, 0), 1.0,
                                        borderType=cv2.BORDER_REPLICATE))
        e = cv2.GaussianBlur(inner, (0, 0), sigma_px, borderType=cv2.BORDER_REPLICATE)
        out[i] = e - np.median(e[::2, ::2]) if e.size else e
    return out[0] if fg.ndim == 2 else out


def filled_energy(fg: np.ndarray, sigma_px: float) -> np.ndarray:
    """:func:`contrast_energy` with its enclosed basins filled, per frame.

    Grey-level reconstruction by erosion from the image border (4-connected): a
    basin enclosed by higher values (the pale inside of a ring-shaped cell's energy)
    rises to the lowest point of its rim; a valley open to the border (between two
    cells) keeps its values, so touching cells still narrow where they meet.
    """
    e = contrast_energy(fg, sigma_px)
    frames = e[None] if e.ndim == 2 else e
    for i in range(len(frames)):
        if frames[i].size:
            frames[i] = fill_basins(frames[i])
    return e


def recognise_optics(fg: np.ndarray, *, energy_sigma_px: float = _RECOGNITION_SIGMA_PX,
                     min_area_px: float = 40.0) -> CellOptics:
    """Recognise the optics from sample foreground frames.

    Parameters
    ----------
    fg : (n, H, W) float32
        Foreground of a few frames (contrast units, dark > 0); frames without cells
        add nothing.
    energy_sigma_px : float
        Smoothing of the contrast energy whose blobs are measured, px (> 0; the
        thresholds below were measured at 2.5).
    min_area_px : float
        Smaller blobs are noise or debris, not cells (px^2).

    Returns
    -------
    CellOptics
        ``dark`` (nothing changes) when fewer than 3 blobs were measured.

    Notes
    -----
    Per frame, the blobs of the energy ``E = G_s * |G_1 * fg|`` above 6 of its noise
    sigmas (MAD), filled; of those at least a quarter of the 90th percentile of their
    areas (cells, not debris), two numbers:

    - ``dark_cover``: the area of the darkness ``D = G_s * G_1 * fg`` above half its
      95th percentile in the blob, filled, over the same for ``E``. An absorbing cell's
      ``|fg|`` is ``fg``: about 1; a defocused cell's dark ring or disc covers less;
    - ``dark_offset``: the offset of the darkness' centroid from the blob's, over the
      blob's equivalent radius, and the agreement of its direction over the blobs:
      small on absorbing cells, larger and one way under relief.

    Median cover below 0.7: defocus; else a median offset of at least 0.04 that
    agrees (>= 0.5): relief; else dark (the values measured on the render presets
    and real frames: docs/image_stages.md).
    """
    fg = np.asarray(fg, np.float32)
    fg = fg[None] if fg.ndim == 2 else fg
    rows = [r for f in fg for r in _blob_features(f, energy_sigma_px, min_area_px)]
    if rows:
        big = np.asarray(rows)
        rows = big[big[:, 0] >= _CELL_AREA_FRACTION * np.percentile(big[:, 0], 90)]
    if len(rows) < _MIN_CELLS:
        return CellOptics(cells=len(rows))
    cover = float(np.median(rows[:, 1]))
    offsets = rows[:, 2:4]
    norm = np.hypot(offsets[:, 0], offsets[:, 1])
    unit = offsets[norm > 0] / norm[norm > 0, None]
    mean = unit.mean(axis=0) if len(unit) else np.zeros(2)
    agreement = float(np.hypot(*mean))
    offset = float(np.median(norm))
    if cover < _PHASE_COVER:
        kind = "defocus"
    elif offset >= _RELIEF_OFFSET and agreement >= _RELIEF_AGREEMENT:
        kind = "relief"
    else:
        kind = "dark"
    direction = (math.degrees(math.atan2(mean[1], mean[0])) if kind == "relief"
                 else math.nan)
    return CellOptics(kind, cover, offset, agreement, direction, len(rows))


def _blob_features(f: np.ndarray, sigma: float, min_area: float) -> list:
    """Per blob of one frame's energy: area (px^2), dark cover, dark offset (x, y)
    over the blob's equivalent radius (see :func:`recognise_optics`)."""
    import cv2

    inner = cv2.GaussianBlur(np.ascontiguousarray(f), (0, 0), 1.0,
                             borderType=cv2.BORDER_REPLICATE)
    dark = cv2.GaussianBlur(inner, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
    energy = cv2.GaussianBlur(np.abs(inner), (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
    sub = energy[::2, ::2]
    med = float(np.median(sub))
    mad = 1.4826 * float(np.median(np.abs(sub - med)))
    if not mad > 0:
        return []
    energy -= med
    blobs, n = ndi.label(ndi.binary_fill_holes(energy > _BLOB_SIGMAS * mad))
    out = []
    for i, sl in enumerate(ndi.find_objects(blobs)):
        m = blobs[sl] == i + 1
        area = int(m.sum())
        if area < min_area:
            continue
        e, d = energy[sl], dark[sl]
        half_e = ndi.binary_fill_holes(m & (e > 0.5 * np.percentile(e[m], 95))).sum()
        half_d = ndi.binary_fill_holes(m & (d > 0.5 * np.percentile(d[m], 95))).sum()
        w = np.clip(inner[sl], 0, None) * m
        if not (half_e > 0 and w.sum() > 0):
            continue
        yy, xx = np.nonzero(m)
        wy, wx = np.nonzero(w)
        ww = w[wy, wx]
        r = math.sqrt(area / math.pi)
        out.append((area, half_d / half_e, (np.dot(ww, wx) / ww.sum() - xx.mean()) / r,
                    (np.dot(ww, wy) / ww.sum() - yy.mean()) / r))
    return out


def resolve_optics(setting: str, recognised: CellOptics) -> CellOptics:
    """The optics the segmenter uses: ``recognised``, or the kind ``[segment] optics``
    forces (``setting`` one of :data:`OPTICS`)."""
    if setting == "auto":
        return recognised
    return replace(recognised, kind=setting, forced=True)


def phase_cells(cells: list, optics: CellOptics, channels, measure, params,
                shape: tuple[int, int] | None = None) -> list:
    """A chunk's traced cells (phase optics) moved to the physical boundary; outside
    the channels, touching cells then split (:func:`split_outline`) and crescents
    completed (:func:`crescent_cell`); those then smaller than ``params.min_area_px``
    or than ``params.min_area_fraction`` of the chunk's median whole cell (specks of
    a neighbour's ring, a cell's tip entering the view) dropped. ``shape``: the
    image's ``(h, w)``, to which completed cells are clipped."""
    from ..measure import measure_cell

    def measured(cell, xy, cut):
        ch = next((c for c in channels if c.id == cell.channel), None)
        return replace(cell.moved(xy, measure_cell(xy, ch, params=measure)),
                       cut=cell.cut or cut)

    moved, completed = [], []
    # outside the channels every piece the inset leaves is kept (a cell joined to
    # its neighbours by a thin bridge comes apart there); in a channel the largest
    parts = [optics.inset_pieces(c.outline) if c.channel < 0 else [optics.inset(c.outline)]
             for c in cells]
    insets = [p[0] for p in parts]
    free = [abs(_shoelace(xy)) for c, xy in zip(cells, insets, strict=True)
            if c.channel < 0 and not c.border]
    typical = _typical_area(free)
    # a crescent's hull is nearer its cell's disc than its own area is
    disc_radius = math.sqrt(_typical_area(
        [_hull_area(xy) for c, xy in zip(cells, insets, strict=True)
         if c.channel < 0 and not c.border]) / math.pi)
    for c, part in zip(cells, parts, strict=True):
        if c.channel >= 0:
            moved.append(measured(c, part[0], False))
            completed.append(None)
            continue
        pieces = [q for xy in part
                  for q in _free_pieces(xy, typical, disc_radius, shape, params)]
        cut = len(pieces) > 1
        for q in pieces:
            moved.append(measured(c, q, cut))
            whole = crescent_cell(q, shape=shape, chords=not (cut or c.cut))
            completed.append(None if whole is q else measured(c, whole, cut))
    # a completion much larger than the chunk's median cell (the arc of touching
    # cells' joined crescents) keeps its crescent
    best = [w or m for m, w in zip(moved, completed, strict=True)]
    sizes = np.array([c.measures["area"] for c in best if not c.border])
    limit = _MAX_COMPLETED_CELLS * float(np.median(sizes)) if sizes.size else math.inf
    moved = _distinct([w if w is not None and w.measures["area"] <= limit else m
                       for m, w in zip(moved, completed, strict=True)])
    areas = np.array([c.measures["area"] for c in moved])
    whole = np.array([not c.border for c in moved], bool)
    typical = float(np.median(areas[whole])) if whole.any() else 0.0
    floor = max(params.min_area_px, params.min_area_fraction * typical)
    return [c for c, a in zip(moved, areas, strict=True) if a >= floor]


#: an outline at least this many times the chunk's typical (lower-quartile) free
#: outline ...
_SHALLOW_SPLIT_SIZE = 1.5
#: ... is also split at saddles this shallow (a fraction of the largest distance to
#: its edge: the contrast energy of touching relief cells fills their neck) ...
_SHALLOW_SPLIT_DEPTH = 0.05
#: ... if every piece is at least this fraction of the typical outline (whole cells,
#: not the halves of one cell that a shallow saddle also cuts)
_SHALLOW_PIECE = 0.6


def _free_pieces(xy: np.ndarray, typical: float, disc_radius: float, shape,
                 params) -> list:
    """A moved outline outside the channels as its cells: where no axis orders
    them, touching round cells are the circles along their outline; else it is
    split where the distance to its edge has a saddle (the traced outline, outside
    the cells by the inset, narrows too little between them)."""
    if not params.split:
        return [xy]
    pieces = _disc_split(xy, typical, disc_radius, shape)
    if len(pieces) == 1:
        pieces = split_outline(xy, depth=_FREE_SPLIT_DEPTH, apart=params.min_piece_widths)
    if len(pieces) == 1:
        pieces = _shallow_split(xy, typical, params.min_piece_widths)
    return pieces


def _typical_area(areas) -> float:
    """A lone cell's area among outline ``areas`` (px^2; NaN if none): the lower
    quartile of those over half the median (merged touching cells raise the median,
    pieces and specks lower the quartile)."""
    a = np.asarray(areas, float)
    if a.size == 0:
        return math.nan
    return float(np.percentile(a[a >= 0.5 * np.median(a)], 25))


def _shallow_split(xy: np.ndarray, typical: float, apart: float) -> list:
    """An outline of several cells' size split at shallow saddles of the distance
    to its edge when each piece is cell-sized (``typical``: a typical outline's
    area, px^2); else ``[xy]``."""
    area = abs(_shoelace(xy))
    if not (typical > 0 and area >= _SHALLOW_SPLIT_SIZE * typical):
        return [xy]
    pieces = split_outline(xy, depth=_SHALLOW_SPLIT_DEPTH, apart=apart)
    if len(pieces) > 1 and all(abs(_shoelace(q)) >= _SHALLOW_PIECE * typical
                               for q in pieces):
        return pieces
    return [xy]


#: an outline at least this many times the typical one's area (two touching cells'
#: crescents under relief: each is about a third of its cell) ...
_DISC_SPLIT_SIZE = 0.5
#: ... and at most this solid (its area over its hull's: touching discs meet at a
#: neck; one oval cell of the same area is convex) is read as touching discs
_DISC_SPLIT_SOLIDITY = 0.95


def _hull_area(xy: np.ndarray) -> float:
    import cv2

    return abs(_shoelace(cv2.convexHull(xy.astype(np.float32)).reshape(-1, 2)
                         .astype(np.float64)))


def _disc_split(xy: np.ndarray, typical: float, radius: float, shape) -> list:
    """An outline with a neck, as the circles along it when there are at least two
    (:func:`~rbcvision.segment.discs.outline_circles`; ``typical``: a typical
    outline's area, px^2; ``radius``: a typical cell's, px); else ``[xy]``."""
    from .discs import circle_outline, outline_circles

    area = abs(_shoelace(xy))
    if not (typical > 0 and radius > 0 and area >= _DISC_SPLIT_SIZE * typical):
        return [xy]
    if area > _DISC_SPLIT_SOLIDITY * _hull_area(xy):
        return [xy]
    circles = outline_circles(xy, radius, image_shape=shape)
    if len(circles) < 2:
        return [xy]
    pieces = [circle_outline(*c) for c in circles]
    if shape is None:
        return pieces
    return [shift_clip(q, 0, 0, shape[1], shape[0]) for q in pieces]


def _distinct(cells: list) -> list:
    """``cells`` less those outside the channels that share more than
    :data:`_MAX_SHARED` of their equivalent disc with a larger one's of the same
    frame: two pieces of one cell's crescent, each completed to the cell (and two
    circles read off one outline less than ~1.5 radii apart: counting them as one
    cell costs the four-slits frames recall 0.877 -> 0.865 but keeps 0.19 false
    detections per frame off single cells)."""
    order = sorted(range(len(cells)), key=lambda i: -cells[i].measures["area"])
    disc = [(c.measures["x"], c.measures["y"], math.sqrt(c.measures["area"] / math.pi))
            for c in cells]
    kept: list[int] = []
    for i in order:
        c = cells[i]
        if c.channel < 0 and any(
                cells[j].channel < 0 and cells[j].frame == c.frame
                and _disc_overlap(disc[j], disc[i]) > _MAX_SHARED for j in kept):
            continue
        kept.append(i)
    return [cells[i] for i in sorted(kept)]


#: a cell outside the channels sharing more than this fraction of its equivalent
#: disc with a larger one's is a second piece of that cell
_MAX_SHARED = 0.15


def _disc_overlap(big, small) -> float:
    """Area shared by two discs ``(x, y, r)`` over the second one's area."""
    (x1, y1, r1), (x2, y2, r2) = big, small
    d = math.hypot(x1 - x2, y1 - y2)
    if not r2 > 0 or d >= r1 + r2:
        return 0.0
    if d <= abs(r1 - r2):
        return 1.0 if r2 <= r1 else (r1 / r2) ** 2
    a1 = r1 * r1 * math.acos((d * d + r1 * r1 - r2 * r2) / (2 * d * r1))
    a2 = r2 * r2 * math.acos((d * d + r2 * r2 - r1 * r1) / (2 * d * r2))
    k = 0.5 * math.sqrt(max((-d + r1 + r2) * (d + r1 - r2) * (d - r1 + r2) * (d + r1 + r2),
                            0.0))
    return (a1 + a2 - k) / (math.pi * r2 * r2)


def inset_candidate(cell, optics: CellOptics, channels, measure):
    """``cell`` (a :class:`~rbcvision.segment.candidate.Candidate`) with its outline
    moved to the physical boundary (:meth:`CellOptics.inset`), measured again."""
    from ..measure import measure_cell

    xy = optics.inset(cell.outline)
    ch = next((c for c in channels if c.id == cell.channel), None)
    return cell.moved(xy, measure_cell(xy, ch, params=measure))


#: outside the channels, a saddle of the distance to a moved outline's edge this
#: fraction of its largest value below both maxima separates two cells (two
#: touching discs' saddle lies >= 0.3 radius lower unless they overlap by over a
#: third of their diameter; a crescent's bumps are shallower)
_FREE_SPLIT_DEPTH = 0.14


def _raster(xy: np.ndarray, ss: int) -> tuple[np.ndarray, np.ndarray]:
    """An outline filled on a grid ``ss`` times finer than the pixels, with a 2-px
    margin: the (uint8) mask and the pixel position ``lo`` of its corner (grid point
    ``g`` is pixel ``lo + (g + 0.5) / ss - 0.5``)."""
    import cv2

    lo = np.floor(xy.min(axis=0)) - 2
    size = np.ceil(xy.max(axis=0) - lo).astype(int) + 3
    grid = (xy - lo + 0.5) * ss - 0.5
    mask = np.zeros((size[1] * ss, size[0] * ss), np.uint8)
    cv2.fillPoly(mask, [np.round(grid * 16).astype(np.int32)], 1, lineType=cv2.LINE_8,
                 shift=4)
    return mask, lo


def split_outline(xy: np.ndarray, *, depth: float, apart: float) -> list:
    """A closed outline ``(K, 2)`` (px) split by a distance-transform watershed of its
    inside: the pieces' outlines, or ``[xy]``.

    Markers are the maxima of the distance to the edge that stand ``depth`` x its
    largest value ``D`` above their saddles, at least ``apart`` x ``2 D`` from a
    higher one; each basin, supersampled 2x and smoothed by half a pixel, is traced
    at half its level.
    """
    import cv2
    from skimage.segmentation import watershed

    from ..edges import outer_contours
    from .split import spaced_markers

    xy = np.asarray(xy, np.float64)
    if len(xy) < 8:
        return [xy]
    ss = 2
    mask, lo = _raster(xy, ss)
    dist = edge_distance(mask)
    dmax = float(dist.max())
    if dmax <= 0:
        return [xy]
    local = (dist >= cv2.dilate(dist, np.ones((3, 3), np.uint8))) & (mask > 0)
    ys, xs = np.nonzero(local)
    y0, x0 = np.unravel_index(int(np.argmax(dist)), dist.shape)
    far = apart * 2 * dmax
    if not np.any(np.hypot(ys - y0, xs - x0) >= far):
        return [xy]   # one maximum region (most lone cells): no reconstruction
    peaks, n = ndi.label(h_maxima(dist, depth * dmax))
    if n < 2:
        return [xy]
    spaced = spaced_markers(dist, peaks, n, far)
    if spaced is None:
        return [xy]
    basins = watershed(-dist, spaced[0], mask=mask > 0)
    pieces = []
    for k in spaced[1]:
        soft = cv2.GaussianBlur((basins == k).astype(np.float32), (0, 0), 0.5 * ss)
        loops = outer_contours(soft, 0.5, 1.0)
        if loops:
            q = max(loops, key=lambda v: abs(_shoelace(v)))
            pieces.append((q + 0.5) / ss - 0.5 + lo)
    return pieces if len(pieces) > 1 else [xy]


#: an outline whose convex hull is at least this many times its area is a crescent
_CRESCENT_HULL = 1.25
#: ... or, from this many times, a cell with a dent
_DENT_HULL = 1.05
#: hull edges longer than this fraction of the hull's perimeter are a crescent's chord
_CHORD_FRACTION = 0.2
#: the completed cell is at most this many times the crescent's hull (else kept)
_MAX_COMPLETION = 8.0
#: an ellipse fitted to a crescent's arc with axes further apart than this ratio is
#: replaced by a circle fitted to the arc
_MAX_AXES = 1.6
#: a chord-cut disc's arc is completed when it lies within this fraction of the
#: fitted ellipse's mean semi-axis of it (rms)
_MAX_ARC_RMS = 0.1
#: a completed cell larger than this many times the chunk's median cell keeps its
#: crescent (the arc of touching cells' joined crescents)
_MAX_COMPLETED_CELLS = 1.8


def crescent_cell(xy: np.ndarray, *, shape: tuple[int, int] | None = None,
                  chords: bool = True) -> np.ndarray:
    """The whole cell of a crescent-shaped outline ``(K, 2)`` (px): an ellipse fitted
    to the crescent's outer arc; other outlines as they are.

    Under relief the cell's dark side shows and its bright side, where absorption and
    phase contrast cancel, may stay below the threshold: the outline is the dark
    side's crescent, whose outer arc is the cell's own edge. Its hull is at least
    1.25 times its area; the arc is the outline's points on the hull, less those on
    the hull's long edges (the chord across the pale side). A fit that is not a
    plausible cell (axes over 2.5:1, more than 3 times the hull, centre outside the
    hull's box) keeps the outline.

    A convex outline with one long straight side (a hull edge over a fifth of the
    hull's perimeter) is a disc cut by a chord: the crescent's faint side was below
    the threshold and the fill closed it straight. Its arc is completed the same way
    when the arc lies on the fitted ellipse (rms off it at most a tenth of the mean
    semi-axis), unless ``chords`` is False (a piece split off a touching neighbour,
    whose straight side is the cut). With the image's ``shape`` ``(h, w)`` a
    completion is clipped to the image (a cell cut by the border is its part in
    view, as a traced one is).
    """
    import cv2

    from ..geometry import densify
    from .discs import circle_fit

    xy = np.asarray(xy, np.float64)
    if len(xy) < 8:
        return xy
    hull = cv2.convexHull(xy.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    hull_area = abs(_shoelace(hull))
    area = abs(_shoelace(xy))
    if not area > 0:
        return xy
    edges = np.roll(hull, -1, axis=0) - hull
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    long_edges = lengths > _CHORD_FRACTION * lengths.sum()
    chord_cut = chords and hull_area < _CRESCENT_HULL * area and long_edges.any()
    if not chord_cut:
        if hull_area < _DENT_HULL * area:
            return xy
        if hull_area < _CRESCENT_HULL * area:
            return densify(hull, 1.0)   # a dent: the hull is the cell
    # distance of each outline point to each hull edge (segment)
    rel = xy[:, None, :] - hull[None, :, :]
    t = np.clip((rel * edges[None]).sum(-1) / np.maximum(lengths ** 2, 1e-12), 0, 1)
    dist = np.hypot(*(rel - t[..., None] * edges[None]).transpose(2, 0, 1))
    nearest = dist.argmin(axis=1)
    on_hull = dist[np.arange(len(xy)), nearest] <= 1.0
    arc = xy[on_hull & ~long_edges[nearest]]
    if len(arc) < 6:
        return xy
    (cx, cy), (a, b), angle = cv2.fitEllipse(arc.astype(np.float32))
    if not (min(a, b) > 0 and max(a, b) <= _MAX_AXES * min(a, b)):
        # a short arc leaves the ellipse's width free: a circle is the safer cell
        cx, cy, r = circle_fit(arc)
        a = b = 2 * r
        angle = 0.0
    if not (math.isfinite(a) and math.pi / 4 * a * b <= _MAX_COMPLETION * hull_area):
        return xy
    if chord_cut and _ellipse_rms(arc, cx, cy, a, b, angle) > _MAX_ARC_RMS * (a + b) / 4:
        return xy
    k = max(16, int(math.pi * (a + b) / 2))
    phi = np.linspace(0, 2 * math.pi, k, endpoint=False)
    ca, sa = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    ex, ey = 0.5 * a * np.cos(phi), 0.5 * b * np.sin(phi)
    out = np.column_stack([cx + ex * ca - ey * sa, cy + ex * sa + ey * ca])
    if shape is not None:
        # the ellipse is convex: clamped to the image's extent it is the part in view
        out = shift_clip(out, 0, 0, shape[1], shape[0])
    return out


def _ellipse_rms(xy: np.ndarray, cx: float, cy: float, a: float, b: float,
                 angle: float) -> float:
    """Root-mean-square distance (px, to first order) of points ``(K, 2)`` from the
    ellipse of centre ``(cx, cy)``, axes ``a``, ``b`` (px, full lengths) and
    ``angle`` (degrees, OpenCV's convention)."""
    ca, sa = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    dx, dy = xy[:, 0] - cx, xy[:, 1] - cy
    u, v = (dx * ca + dy * sa) / (0.5 * a), (-dx * sa + dy * ca) / (0.5 * b)
    rho = np.hypot(u, v)
    return float(np.sqrt(np.mean(((rho - 1.0) * np.hypot(dx, dy) / np.maximum(rho, 1e-9))
                                 ** 2)))


def inset_outline(xy: np.ndarray, d: float, **kw) -> np.ndarray:
    """The largest of :func:`inset_pieces` (same parameters)."""
    return inset_pieces(xy, d, **kw)[0]


def inset_pieces(xy: np.ndarray, d: float, *, along: float | None = None,
                 dark_px: float = 0.0, bright_px: float = 0.0,
                 close_px: float = 0.0) -> list:
    """A closed outline ``(K, 2)`` moved inward: its inside eroded, the new edges traced.

    Parameters
    ----------
    xy : (K, 2) float64
        Outline, x, y px (either orientation).
    d : float
        Inset in every direction, px (a disc erosion: cusps and thin tips stay
        valid outlines, where moving vertices along their normals would cross).
    along : float, optional
        The relief direction ``u`` (radians, image x, y; towards the dark side) ...
    dark_px, bright_px : float
        ... along which the outline's vertices then move in further (along ``u``,
        so that a thin tip across ``u`` keeps its length): by ``dark_px (o . u)``
        where the outward normal ``o`` points along ``u``, by ``bright_px |o . u|``
        where against it, px.
    close_px : float
        The eroded inside is closed by a disc of this radius (px): a dent the
        erosion cut where the outline was a thin bridge (a ring's faint side) is
        filled again.

    Returns
    -------
    list of (K, 2) float64
        The pieces left, largest first; an outline too small for the inset keeps
        its centroid and shrinks to a tenth of its size instead.
    """
    import cv2

    from ..edges import outer_contours

    xy = np.asarray(xy, np.float64)
    half = 0.5 * (dark_px + bright_px) if along is not None else 0.0
    if len(xy) < 3 or (d <= 0 and half <= 0):
        return [xy]
    ss = _INSET_SUPERSAMPLE
    mask, lo = _raster(xy, ss)
    if d > 0:
        dist = edge_distance(mask)
        mask = (dist > d * ss).astype(np.uint8)
        if close_px > 0:
            r = int(round(close_px * ss))
            disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, disc)
        soft = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), 0.5 * ss)
        loops = outer_contours(soft, 0.5, 1.0)
        if not loops:
            c = xy.mean(axis=0)
            return [c + 0.1 * (xy - c)]
        pieces = [(q + 0.5) / ss - 0.5 + lo for q in loops]
    else:
        pieces = [xy]
    if half > 0:
        u = np.array([math.cos(along), math.sin(along)])
        pieces = [_moved_along(q, u, dark_px, bright_px) for q in pieces]
    return sorted(pieces, key=lambda q: -abs(_shoelace(q)))


def _moved_along(xy: np.ndarray, u: np.ndarray, dark_px: float, bright_px: float):
    """Vertices moved along ``u`` (not along their normals: a thin tip across ``u``
    keeps its length): by ``-dark_px (o . u)`` where the outward normal ``o`` points
    along ``u``, by ``+bright_px |o . u|`` where against it."""
    tangent = np.roll(xy, -2, axis=0) - np.roll(xy, 2, axis=0)
    norm = np.hypot(tangent[:, 0], tangent[:, 1])
    norm[norm == 0] = 1.0
    out = np.column_stack([tangent[:, 1], -tangent[:, 0]]) / norm[:, None]
    if _shoelace(xy) < 0:   # then (ty, -tx) points inward
        out = -out
    cos = out @ u
    step = -dark_px * np.clip(cos, 0, None) + bright_px * np.clip(-cos, 0, None)
    return xy + step[:, None] * u


def _shoelace(xy: np.ndarray) -> float:
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def optics_of_recording(recording, background, setting: str = "auto",
                        mask: np.ndarray | None = None) -> CellOptics:
    """The optics the segmenter uses for a recording (before its frames stream).

    Parameters
    ----------
    recording : Recording
        The recording (as cropped to the view).
    background : Background
        Its background; up to 8 of its sample frames are measured (those
        :func:`~rbcvision.background.estimate_background` kept, else read again).
    setting : str
        ``[segment] optics``: ``"auto"`` recognises (:func:`recognise_optics`);
        ``"dark"`` forces dark cells without reading a frame; ``"relief"`` or
        ``"defocus"`` force that kind with the recognised numbers.
    mask : (H, W) bool ndarray, optional
        Pixels measured (``[view] mask``).

    Returns
    -------
    CellOptics
    """
    if setting == "dark":
        return CellOptics(kind="dark", forced=True)
    from ..background import handover_rows

    idx = np.asarray(background.sample_indices, np.int64)
    if idx.size == 0:
        return CellOptics()
    idx = np.unique(idx[handover_rows(idx.size)])
    kept = background.take_samples() if hasattr(background, "take_samples") else None
    if kept is not None and np.array_equal(kept[0], idx):
        frames = kept[1]   # the background's own samples: not read again
    else:
        frames = recording.read(idx)
    fg = background.foreground(frames, int(idx[0]), indices=idx)
    if mask is not None:
        fg *= mask
    # a forced phase kind keeps the measured numbers (the relief direction)
    return resolve_optics(setting, recognise_optics(
        fg, energy_sigma_px=recognition_sigma_px(getattr(background, "blob_size_px", None))))


def recognition_sigma_px(cell_px: float | None) -> float:
    """Smoothing of :func:`recognise_optics` for cells ``cell_px`` across (the
    background's ``blob_size_px``; None or NaN: unknown).

    The recognition's thresholds hold with 2.5 px on cells ~30 px across
    (0.25 um/px); the same smoothing in pixels blurs a small cell's defocus ring or
    relief over its inside (at 0.35 um/px defocus and relief were taken for dark), so
    it scales with the cells' size, which needs no calibration.
    """
    if cell_px is None or not math.isfinite(cell_px) or cell_px <= 0:
        return _RECOGNITION_SIGMA_PX
    return float(np.clip(_RECOGNITION_SIGMA_PX * cell_px / _RECOGNITION_CELL_PX, 1.0, 8.0))
