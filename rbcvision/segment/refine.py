"""Outline refinement through the optics: deblending close cells and the outline fit.

Two cells' images add. Near a neighbour the half-contrast contour of a cell moves
(the neighbour's blur raises it, its halo lowers it), so gaps come out too wide by up
to ~0.5 um; and blur and halo pull a thin or concave cell's contour inwards (a
slipper's trailing rear, a parachute's cup) by up to 0.4 px. The optics' kernel is
measured on the chunk (:func:`rbcvision.edges.kernel_from_cells`); each cell of a
chain of close cells is re-traced after subtracting the others' predicted images,
iteratively, and each whole cell's outline is moved until its own predicted image's
contour lies where the frame's does (:func:`rbcvision.edges.fit_step`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..edges import (
    blurred,
    cell_contrast,
    contour_arrays,
    coverage,
    fit_step,
    kernel_from_cells,
    outline_box,
)
from ..geometry import Channel
from ..measure import MeasureParams, measure_cell
from .candidate import Candidate
from .settings import SegmentParams

#: cells whose fitted outlines give the chunk's kernel its second estimate
_KERNEL_CELLS = 60
#: cells alone in a chunk enough for its kernel without groups of close cells
_KERNEL_MIN_ALONE = 8
#: share of a fit step taken at the second and later re-tracings of a chain: the
#: junction of two nearly touching cells is poorly fixed by their summed image, and
#: full steps wander along it (two chunkings of one recording differed by up to
#: 0.07 px at the cells' centroids, 0.026 px with half steps; gaps as accurate)
_CHAIN_FIT_DAMPING = 0.5


@dataclass(frozen=True)
class RefineSettings:
    """What the refinement of one chunk does, resolved from :class:`SegmentParams`.

    Parameters
    ----------
    gap_px : (float, float)
        Facing gaps (px) that make two cells a chain deblended together
        (``neighbour_gap_px``; ``(inf, inf)`` without ``correct_neighbours``).
    fit_outlines : bool
        Fit outlines through the optics.
    fit_alone : bool
        Fit also cells with no close neighbour (``"auto"`` resolved).
    fit_steps, deblend_iterations : int
        Fit steps of a lone cell; re-tracings of a chain (>= 1).
    deblend_tol_px : float
        A chain's re-tracing stops once no extreme point moved more (px).
    edge_level : float
        Outline level, fraction of a cell's interior contrast.
    """

    gap_px: tuple[float, float]
    fit_outlines: bool
    fit_alone: bool
    fit_steps: int
    deblend_iterations: int
    deblend_tol_px: float
    edge_level: float

    @classmethod
    def resolve(cls, p: SegmentParams, edge_um: float) -> RefineSettings:
        """The settings for a chunk whose cells' median edge width is ``edge_um``
        (um; NaN if unknown), which decides ``fit_alone = "auto"``."""
        fit_alone = (bool(edge_um > p.fit_alone_edge_um) if p.fit_alone == "auto"
                     else bool(p.fit_alone))
        return cls(gap_px=p.neighbour_gap_px if p.correct_neighbours else (math.inf, math.inf),
                   fit_outlines=p.fit_outlines, fit_alone=fit_alone, fit_steps=p.fit_steps,
                   deblend_iterations=p.deblend_iterations, deblend_tol_px=p.deblend_tol_px,
                   edge_level=p.edge_level)


def refine_outlines(cells: list[Candidate], work, origin, channels, r: RefineSettings,
                    m: MeasureParams) -> tuple[list[Candidate], int, int]:
    """Deblend nearly touching cells and fit outlines to the frame through the optics.

    Parameters
    ----------
    cells : list of Candidate
        The chunk's cells, as traced.
    work : (n, h, w) float32
        The smoothed foreground crop they were traced on.
    origin : (x0, y0)
        Image position of ``work[:, 0, 0]``.
    channels : list of Channel
        The view's channels (cells outside them are left as they are).
    r, m : RefineSettings, MeasureParams

    Returns
    -------
    cells : list of Candidate
        ``cells`` with refined outlines and measurements, in the same order.
    n_deblended, n_fitted : int
        Cells re-traced in chains of close cells; outlines fitted.
    """
    by_id = {ch.id: ch for ch in channels}
    groups: dict = {}
    for i, c in enumerate(cells):
        if c.channel >= 0:
            groups.setdefault((c.row, c.channel), []).append(i)
    chains = [(k, by_id[cid], chain) for (k, cid), members in groups.items()
              for chain in _close_chains(cells, members, by_id[cid], r.gap_px)]
    if not (r.fit_alone and r.fit_outlines) and all(len(c[2]) == 1 for c in chains):
        return cells, 0, 0  # no close cells in this chunk: no kernel to measure
    kernel = _chunk_kernel(work, origin, cells, chains, r)
    if kernel is None:
        return cells, 0, 0
    cells = list(cells)
    by_frame: dict = {}
    for i, c in enumerate(cells):
        by_frame.setdefault(c.row, []).append(i)
    done = fitted = 0
    for k, ch, chain in chains:
        fit = [_fit_this(cells[i], len(chain), r) for i in chain]
        if not (len(chain) > 1 or fit[0]):
            continue
        # (the outlines near it as they are now: those of chains refined before included)
        near = _near_chain(cells, chain, by_frame[k]) if len(chain) > 1 else []
        moved = _deblend(work[k], origin, [cells[i] for i in chain], kernel, r, fit, near)
        if moved is None:
            continue
        for i, xy in zip(chain, moved, strict=True):
            cells[i] = cells[i].moved(xy, measure_cell(xy, ch, params=m))
        done += len(chain) if len(chain) > 1 else 0
        fitted += sum(fit)
    return cells, done, fitted


def _near_chain(cells, chain, frame_cells, margin: float = 8.0) -> list:
    """Outlines of the other cells of the frame (indices ``frame_cells`` into ``cells``)
    within ``margin`` px of the box of the chain (indices ``chain``): their images reach
    into its crop (they are subtracted, not re-traced)."""
    box = np.array([outline_box(cells[i].outline) for i in chain])
    x0, x1 = box[:, 0].min() - margin, box[:, 1].max() + margin
    y0, y1 = box[:, 2].min() - margin, box[:, 3].max() + margin
    ids = set(chain)
    out = []
    for i in frame_cells:
        if i in ids:
            continue
        bx0, bx1, by0, by1 = outline_box(cells[i].outline)
        if bx0 < x1 and bx1 > x0 and by0 < y1 and by1 > y0:
            out.append(cells[i].outline)
    return out


def _chunk_kernel(work, origin, cells, chains, r: RefineSettings):
    """The optics' kernel of a chunk (:func:`kernel_from_cells`), or None.

    Estimated from the whole cells' traced outlines first (those alone first: no
    neighbour's image near), whose ends carry the very bias the fit removes, so
    with ``fit_outlines`` the first ``_KERNEL_CELLS`` cells alone are fitted with
    it and the kernel estimated again from their fitted outlines (halves the
    remaining bias of close pairs' gaps).
    """
    whole = sorted((c for c in chains if all(cells[i].whole for i in c[2])),
                   key=lambda c: len(c[2]))
    alone = [c for c in whole if len(c[2]) == 1]
    # close cells' traced outlines carry their neighbours' images: only if few are alone
    whole = alone if len(alone) >= _KERNEL_MIN_ALONE else whole
    kernel = kernel_from_cells(work, [(k, [cells[i].outline for i in chain])
                                      for k, _, chain in whole], origin=origin)
    if kernel is None or not r.fit_outlines:
        return kernel
    sample = []
    for k, _, chain in whole:
        if len(chain) > 1 or len(sample) >= _KERNEL_CELLS:
            break
        # (the cell itself is fitted later, with the final kernel)
        moved = _deblend(work[k], origin, [cells[chain[0]]], kernel, r, [True])
        if moved is not None:
            sample.append((k, moved))
    return kernel_from_cells(work, sample, origin=origin) or kernel


def _fit_this(c: Candidate, n_chain: int, r: RefineSettings) -> bool:
    """Whether to fit cell ``c`` of a chain of ``n_chain`` close cells: a whole cell
    or (in a chain) a piece of a cut cluster, not on the border, not a ring."""
    if not r.fit_outlines or (n_chain == 1 and not r.fit_alone):
        return False
    return c.whole or (n_chain > 1 and c.cut and not (c.border or c.ring))


def _close_chains(cells, members, ch: Channel, gap_range):
    """The cells ``members`` (indices into ``cells``) of one frame and channel in runs
    whose consecutive facing gaps lie in ``gap_range`` (px), in order along the axis."""
    lo_gap, hi_gap = gap_range
    members = sorted(members, key=lambda i: cells[i].measures["s"])
    chains, chain = [], [members[0]]
    frame_of = (float(ch.origin[0]), float(ch.origin[1]),
                float(ch.direction[0]), float(ch.direction[1]))
    for i_back, i_ahead in zip(members[:-1], members[1:], strict=True):
        back, ahead = cells[i_back], cells[i_ahead]
        at = 0.5 * (back.measures["offset"] + ahead.measures["offset"])
        gap = _facing_gap(back.outline, ahead.outline, *frame_of, at)
        # below the lower bound the two touch (pieces of a cut meet at it)
        # pieces cut from one region along a tilted contact line touch there: the cut
        # follows the free rear's template, which fits a slipper's lopsided cup poorly,
        # so deblending moves each piece to its own image's edge (cuts across the axis,
        # nested parachutes', fit well: moved, their cells came out 0.2 px upstream)
        cut = (back.cut and ahead.cut and back.blob == ahead.blob
               and back.tilted and ahead.tilted and not (back.border or ahead.border))
        if (lo_gap <= gap or cut) and gap <= hi_gap:
            chain.append(i_ahead)
        else:
            chains.append(chain)
            chain = [i_ahead]
    chains.append(chain)
    return chains


@njit(cache=True, nogil=True)
def _crossing_range(xy, ox, oy, dx, dy, at):
    """Smallest and largest ``s`` where outline ``xy`` crosses ``offset = at``."""
    lo, hi = np.inf, -np.inf
    k = len(xy)
    for i in range(k):
        j = (i + 1) % k
        o0 = (xy[i, 0] - ox) * dy - (xy[i, 1] - oy) * dx - at
        o1 = (xy[j, 0] - ox) * dy - (xy[j, 1] - oy) * dx - at
        if (o0 <= 0.0) != (o1 <= 0.0):
            s0 = (xy[i, 0] - ox) * dx + (xy[i, 1] - oy) * dy
            s1 = (xy[j, 0] - ox) * dx + (xy[j, 1] - oy) * dy
            sc = s0 + o0 / (o0 - o1) * (s1 - s0)
            lo = min(lo, sc)
            hi = max(hi, sc)
    return lo, hi


@njit(cache=True, nogil=True)
def _facing_gap(back, ahead, ox, oy, dx, dy, at):
    """Gap on the line ``offset = at`` from ``back``'s front-most crossing to
    ``ahead``'s rear-most one (px; inf if the line misses either outline)."""
    _, hi = _crossing_range(back, ox, oy, dx, dy, at)
    lo, _ = _crossing_range(ahead, ox, oy, dx, dy, at)
    if hi == -np.inf or lo == np.inf:
        return np.inf
    return lo - hi


def _deblend(img, origin, chain: list[Candidate], kernel, r: RefineSettings, fit,
             near=()):
    """Each outline of ``chain`` re-traced without the others' images (and those of the
    cells ``near`` it, outlines), those flagged in ``fit`` fitted to their own image:
    the new outlines (image px), or None where they stay as they were."""
    h, w = img.shape
    pts = np.vstack([c.outline for c in chain]) - origin
    x0, y0 = max(int(pts[:, 0].min()) - 8, 0), max(int(pts[:, 1].min()) - 8, 0)
    x1, y1 = min(int(pts[:, 0].max()) + 9, w), min(int(pts[:, 1].max()) + 9, h)
    crop = img[y0:y1, x0:x1]
    shift = np.asarray(origin, float) + (x0, y0)
    local = [c.outline - shift for c in chain]
    covs = [coverage(o, crop.shape) for o in local]
    contrast = [cell_contrast(crop, cov) for cov in covs]  # pixels well inside
    if min(contrast) <= 0:
        return None
    weight = np.asarray(contrast, np.float32)
    extent = _extents(local)
    fixed = _fixed_image(crop, near, shift, kernel)
    # a cell alone: its own image is the frame, whose contour the detection traced
    alone = local[0] if len(chain) == 1 else None
    steps = r.fit_steps if len(chain) == 1 else r.deblend_iterations
    for it in range(steps):
        # all the chain's cells in one (H, W, n) stack: one blur call per Gaussian
        fields = blurred(np.dstack(covs), *kernel) * weight
        total = (fields[..., 0] if len(covs) == 1 else
                 fields.sum(axis=2) if len(covs) > 2 else fields[..., 0] + fields[..., 1])
        if fixed is not None:
            total = total + fixed
        new, failed = [], 0
        for i, o in enumerate(local):
            # (a cell alone: the level its outline was traced at)
            level = r.edge_level * contrast[i] if alone is None else chain[0].level
            if len(chain) > 1:
                traced = _retrace_near(crop, total, fields[..., i], level, o, extent[i])
            else:
                traced = alone
            if traced is not None and fit[i]:
                model = _trace_near(fields[..., i], level, o, extent[i])
                traced = None if model is None else fit_step(o, traced, model)
                if traced is not None and it > 0 and len(chain) > 1:
                    traced = o + _CHAIN_FIT_DAMPING * (traced - o)
            if traced is None:  # (its own image runs into a cell outside the chain)
                failed += 1
                if len(chain) == 1 or failed == len(chain):
                    return None
                traced = o  # it stays; the others are still deblended
            new.append(traced)
        local, before, extent = new, extent, _extents(new)
        if it + 1 == steps or np.abs(extent - before).max() <= r.deblend_tol_px:
            break
        covs = [coverage(o, crop.shape) for o in local]
    return [o + shift for o in local]


def _fixed_image(crop, near, shift, kernel):
    """The predicted image (on ``crop``) of the cells ``near`` a chain, which are not
    re-traced (outlines in image px; ``shift`` the crop's corner), or None."""
    fixed = None
    for o in near:
        cov = coverage(o - shift, crop.shape)
        contrast = cell_contrast(crop, cov)
        if contrast > 0:
            fixed = cov * np.float32(contrast) + (0 if fixed is None else fixed)
    return None if fixed is None else blurred(fixed, *kernel)


def _extents(outlines) -> np.ndarray:
    """(n, 4) smallest and largest x and y of each outline."""
    return np.array([outline_box(o) for o in outlines])


#: margin (px) of the window around an outline in which it is re-traced (the first
#: re-tracing moves an end by ~0.3 px, rarely 2; one that reaches the margin is
#: re-traced in the whole crop)
_RETRACE_MARGIN = 6


def _retrace_near(crop, total, own_field, level, near, extent):
    """:func:`_retrace` of ``crop - (total - own_field)`` around ``near`` only."""
    return _trace_near(crop, level, near, extent, minus=(total, own_field))


def _trace_near(img, level, near, extent, *, minus=None):
    """:func:`_retrace` of ``img`` (less ``minus[0] - minus[1]``) around ``near``.

    The contours are local: in a window of ``_RETRACE_MARGIN`` px around the
    outline's extent they are those of the whole crop, unless the new outline
    reaches the window's edge (then the whole crop is traced).
    """
    def part(win):
        return img[win] if minus is None else img[win] - (minus[0][win] - minus[1][win])

    h, w = img.shape
    m = _RETRACE_MARGIN
    c0, r0 = max(int(extent[0]) - m, 0), max(int(extent[2]) - m, 0)
    c1, r1 = min(int(extent[1]) + m + 2, w), min(int(extent[3]) + m + 2, h)
    traced = _retrace(part((slice(r0, r1), slice(c0, c1))), level, near - (c0, r0))
    if traced is not None:
        x0, x1, y0, y1 = outline_box(traced)
        if ((x0 > 1 or c0 == 0) and (y0 > 1 or r0 == 0)
                and (x1 < c1 - c0 - 2 or c1 == w) and (y1 < r1 - r0 - 2 or r1 == h)):
            return traced + (c0, r0)
    return _retrace(part((slice(None), slice(None))), level, near)


def _retrace(img, level, near):
    """The contour of ``img`` at ``level`` that matches outline ``near`` (or None)."""
    pad = 2
    vals = np.zeros((img.shape[0] + 2 * pad, img.shape[1] + 2 * pad))
    vals[pad:-pad, pad:-pad] = img
    xy, starts, area, mean = contour_arrays(vals, level)
    best = _pick_loop(starts, area, mean, near, float(pad))
    return None if best < 0 else xy[starts[best]:starts[best + 1]] - pad


@njit(cache=True, nogil=True)
def _pick_loop(starts, area, mean, near, pad):
    """Index of the outer loop nearest ``near`` (vertex means) of 0.6-1.6x its area,
    if nearer than a quarter of its size; else -1."""
    k = len(near)
    cx, cy, a2 = 0.0, 0.0, 0.0
    for i in range(k):
        j = (i + 1) % k
        cx += near[i, 0]
        cy += near[i, 1]
        a2 += near[i, 0] * near[j, 1] - near[j, 0] * near[i, 1]
    cx, cy, a0 = cx / k, cy / k, abs(0.5 * a2)
    best, best_d = -1, np.inf
    for m in range(len(area)):
        if starts[m + 1] - starts[m] < 4 or not 0.6 * a0 <= -area[m] <= 1.6 * a0:
            continue
        d = math.hypot(mean[m, 0] - pad - cx, mean[m, 1] - pad - cy)
        if d < best_d:
            best, best_d = m, d
    return best if best_d < 0.25 * math.sqrt(a0) else -1
