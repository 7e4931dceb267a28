"""Find the channels: walls, axis, orientation, several per view.

Channel walls are the strongest straight features of the background image. The
dominant direction of its edges (a histogram of gradient orientations weighted by
the squared gradient) proposes the channel's direction at any angle; the
background is projected onto the normal of trial directions (near that proposal
and near the image axes, within ``max_tilt_deg`` of an axis, or every degree up to
it when no direction dominates); the direction whose projection profile has the
sharpest edges is the channel direction. In that profile the
walls are dark bands; every bright gap bounded by walls on both sides is a
candidate channel, kept if cells move through it (the background's activity
map) and if it is no wider than a few cells (otherwise it is a wide chamber,
not a single-file channel). Walls are located to sub-pixel precision at half
the contrast between the channel's interior and the wall.
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi

from .errors import RbcVisionError, RecordingNote
from .geometry import Channel

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ChannelParams:
    """Parameters of this stage; every field is a TOML key of its table."""

    max_tilt_deg: float = 45.0
    """Largest tilt of a channel from the nearer image axis that is searched for, in
    [0, 45] degrees (45: any angle). A channel found at the limit is reported."""
    orientation: str = "auto"
    """"auto", "horizontal" or "vertical"."""
    min_wall_contrast: float = 0.03
    """A wall must darken the background by at least this fraction (and 6 noise sigmas)."""
    max_width_cells: float = 3.0
    """A gap wider than this many cell sizes is a chamber, not a single-file channel."""
    min_width_px: float = 4.0
    """Narrower gaps are not channels."""
    min_activity: float = 0.002
    """Fraction of sampled frames with a moving object over the gap for it to count as a
    channel (ignored when nothing moved in the samples)."""

    def __post_init__(self):
        if self.orientation not in ("auto", "horizontal", "vertical"):
            raise RbcVisionError("channel.orientation must be 'auto', 'horizontal' or "
                                 f"'vertical', got {self.orientation!r}")
        if not 0 <= self.max_tilt_deg <= 45:
            raise RbcVisionError(f"channel.max_tilt_deg must lie in [0, 45], got "
                                 f"{self.max_tilt_deg}")


def find_channels(background, *, params: ChannelParams | None = None) -> list[Channel]:
    """Channels of a view from its background model.

    Parameters
    ----------
    background : Background
        From :func:`rbcvision.background.estimate_background` (uses ``image``,
        ``activity``, ``noise``, ``cell_size_px`` and ``blob_size_px``).
    params : ChannelParams, optional

    Returns
    -------
    list of Channel
        In order across the view (top to bottom, or left to right); the sign of
        ``direction`` is +x (horizontal) or +y (vertical), to be oriented with
        the flow by the caller. Empty when no wall-bounded channel is found.
    """
    params = params or ChannelParams()
    image = np.asarray(background.image, np.float32)
    activity = getattr(background, "activity", None)
    if activity is None:
        activity = np.zeros_like(image)
    # noise of the median image, not of one frame (a median of n samples: 1.25/sqrt(n))
    n_samples = max(1, len(getattr(background, "sample_indices", ())))
    noise = float(getattr(background, "noise", 0.0)) * 1.2533 / math.sqrt(n_samples)
    # a cell's size: under relief and defocus its dark part is only a piece of it
    cell = float(np.nanmax([getattr(background, "cell_size_px", np.nan),
                            getattr(background, "blob_size_px", np.nan), -np.inf]))
    cell = cell if math.isfinite(cell) else math.nan
    orientations = (("horizontal", "vertical") if params.orientation == "auto"
                    else (params.orientation,))
    proposal = dominant_direction(image)
    best = None
    for orient in orientations:
        img = image if orient == "horizontal" else image.T
        act = activity if orient == "horizontal" else activity.T
        candidates = _candidate_tilts(proposal, orient, params.max_tilt_deg)
        angle, score = _coarse_angle(img, candidates)
        if best is None or score > best[2]:
            best = (orient, img, score, angle, act)
    orient, img, _, angle, act = best
    angle = _refine_angle(img, angle, params.max_tilt_deg)
    _report_limit(angle, proposal, params.max_tilt_deg)
    profile, n0, act_profile = _profile(img, angle, act)
    spans = _segment_darkness(img, angle, profile, n0)
    gaps = _bright_gaps(profile, params, noise, spans)
    channels = []
    for lo, hi in gaps:
        width = (hi - lo) * _BIN
        if width < params.min_width_px:
            continue
        if math.isfinite(cell) and width > params.max_width_cells * cell:
            log.info("gap of %.1f px is %.1f cells wide: a chamber, not a channel",
                     width, width / cell)
            continue
        a, b = int(math.floor(lo)), int(math.ceil(hi))
        if act.max() > 0 and act_profile[a:b + 1].mean() < params.min_activity:
            continue
        channels.append(_channel(len(channels), n0 + (lo + hi) / 2 * _BIN, width / 2,
                                 angle, img.shape, orient))
    log.debug("channels: %s at %.2f deg, %d found", orient, angle, len(channels))
    return channels


_BIN = 0.5  # profile bin, px


def _coords(shape, angle_deg, step=1):
    h, w = shape
    yy, xx = np.mgrid[0:h:step, 0:w:step].astype(np.float32)
    a = math.radians(angle_deg)
    # distance across a line of direction (cos a, sin a)
    return yy * math.cos(a) - xx * math.sin(a), (slice(0, h, step), slice(0, w, step))


def _profile(img, angle_deg, weights_img=None, step=1, bin_px=None):
    """Mean of ``img`` (and of ``weights_img``) in bins of ``bin_px`` (default ``_BIN``)
    across the direction."""
    n, sl = _coords(img.shape, angle_deg, step)
    n0 = float(n.min())
    pos = (n - n0) / (bin_px or _BIN)
    i0 = np.floor(pos).astype(np.int64).ravel()
    f = (pos.ravel() - i0).astype(np.float32)
    size = int(i0.max()) + 2
    w0, w1 = 1 - f, f  # linear splat: a tilted line is not aliased into steps
    count = np.bincount(i0, w0, size) + np.bincount(i0 + 1, w1, size)
    v = img[sl].ravel()
    prof = (np.bincount(i0, w0 * v, size) + np.bincount(i0 + 1, w1 * v, size)) / np.maximum(
        count, 1e-9)
    # few pixels: corners of a tilted projection (dropped) and, near 0 deg, the bins
    # between pixel rows (interpolated)
    low = count < 0.2 * count.max()
    ok = np.flatnonzero(~low)
    inner = low & (np.arange(size) > ok[0]) & (np.arange(size) < ok[-1])
    prof[inner] = np.interp(np.flatnonzero(inner), ok, prof[ok])
    prof[low & ~inner] = np.nan
    act = None
    if weights_img is not None:
        a = weights_img[sl].ravel()
        act = (np.bincount(i0, w0 * a, size) + np.bincount(i0 + 1, w1 * a, size)) / np.maximum(
            count, 1e-9)
        act[inner] = np.interp(np.flatnonzero(inner), ok, act[ok])
        act[low & ~inner] = 0.0
    return prof, n0, act


def _sharpness(img, angle_deg, step):
    # 1-px bins: at 0 deg each bin is one pixel row, so no tilt is favoured by the binning
    prof, _, _ = _profile(img, angle_deg, step=step, bin_px=1.0)
    prof = prof[np.isfinite(prof)]
    if prof.size < 8:
        return 0.0
    # light smoothing removes the bin-to-bin ripple that an illumination gradient
    # along the channel leaves in a tilted projection
    prof = ndi.gaussian_filter1d(prof, 0.5)
    # a well-aligned wall projects to a sharp step: the profile's gradient energy peaks
    return float(np.mean(np.diff(prof) ** 2))


#: whole degrees searched around each image axis whatever the proposal (today's
#: channels are mostly aligned with the camera), and around the proposal
_AXIS_TILTS, _PROPOSAL_REACH = 5, 2
#: a direction "dominates" when its orientation histogram peak is this many times the
#: histogram's median (round cells and noise spread over every angle)
_MIN_PROMINENCE = 4.0


def dominant_direction(image: np.ndarray) -> tuple[float, float]:
    """Dominant direction of straight edges, degrees in (-90, 90], and its prominence.

    Parameters
    ----------
    image : (H, W) ndarray
        A background image (walls as dark bands).

    Returns
    -------
    angle_deg : float
        Direction along the edges, (cos a, sin a) in image x, y (y down); within
        about 1 degree of the walls' (a proposal that the projection search refines).
    prominence : float
        Peak of the orientation histogram (1-degree bins, gradient-squared
        weights) over its median; below ``_MIN_PROMINENCE`` no direction dominates.
    """
    img = ndi.gaussian_filter(np.asarray(image, np.float32), 1.5)
    gy, gx = np.gradient(img)
    weight = (gx * gx + gy * gy).ravel()
    if not np.any(weight > 0):
        return 0.0, 0.0
    # orientation of the gradient (normal to the edge) folded onto [0, 180) degrees
    normal = np.degrees(np.arctan2(gy, gx)).ravel() % 180.0
    hist = np.bincount(np.minimum((normal + 0.5).astype(np.int64) % 180, 179), weight, 180)
    hist = ndi.uniform_filter1d(hist, 3, mode="wrap")
    i = int(np.argmax(hist))
    prominence = float(hist[i] / max(np.median(hist), 1e-30))
    # parabolic peak on the circular histogram
    lo, mid, hi = hist[(i - 1) % 180], hist[i], hist[(i + 1) % 180]
    den = lo - 2 * mid + hi
    peak = i + (0.5 * (lo - hi) / den if den < 0 else 0.0)
    angle = (peak + 90.0) % 180.0           # along the edge
    return (angle - 180.0 if angle > 90.0 else angle), prominence


def _tilt_in(orient: str, angle_deg: float) -> float:
    """Tilt, in the (maybe transposed) image of ``orient``, of an image-space direction."""
    if orient == "horizontal":
        return (angle_deg + 90.0) % 180.0 - 90.0
    return (90.0 - angle_deg + 90.0) % 180.0 - 90.0


def _candidate_tilts(proposal, orient: str, max_tilt: float) -> np.ndarray:
    """Whole-degree tilts to score for one orientation."""
    if max_tilt <= 0:
        return np.zeros(1)
    angle, prominence = proposal
    if prominence < _MIN_PROMINENCE:   # no dominant direction: every degree
        return np.arange(-math.floor(max_tilt), math.floor(max_tilt) + 1.0)
    tilts = set(np.arange(-_AXIS_TILTS, _AXIS_TILTS + 1.0))
    t = round(_tilt_in(orient, angle))
    tilts |= set(np.arange(t - _PROPOSAL_REACH, t + _PROPOSAL_REACH + 1.0))
    return np.array(sorted(a for a in tilts if abs(a) <= max_tilt) or [0.0])


def _report_limit(tilt: float, proposal, max_tilt: float) -> None:
    """Say so when the search limit, not the image, decided the channel's tilt."""
    angle, prominence = proposal
    axis = min(("horizontal", "vertical"), key=lambda o: abs(_tilt_in(o, angle)))
    wanted = abs(_tilt_in(axis, angle))
    # the proposal is good to ~1 degree
    if max_tilt < 45 and prominence >= _MIN_PROMINENCE and wanted > max_tilt + 1.0:
        warnings.warn(f"the channel's walls run at {angle:.1f} deg, {wanted:.1f} deg from "
                      f"the {axis} axis, beyond channel.max_tilt_deg = {max_tilt:g}: the "
                      f"search stopped at {tilt:.1f} deg (raise max_tilt_deg, up to 45)",
                      RecordingNote, stacklevel=3)


def _coarse_angle(img, angles):
    """Best of the tilts ``angles`` (degrees) and its sharpness (decides the orientation)."""
    step = max(1, int(math.sqrt(img.size / 250_000)))  # subsample large frames
    norm = img / max(float(np.median(img)), 1e-12)
    scores = [_sharpness(norm, a, step) for a in angles]
    i = int(np.argmax(scores))
    return float(angles[i]), float(scores[i])


def _refine_angle(img, best, max_tilt):
    """Tilt refined around ``best`` at 0.2, 0.04 and 0.01 degree steps."""
    if max_tilt == 0:
        return best
    step = max(1, int(math.sqrt(img.size / 250_000)))
    norm = img / max(float(np.median(img)), 1e-12)
    for res in (0.2, 0.04, 0.01):
        fine = np.clip(np.arange(best - 4 * res, best + 4 * res + 1e-9, res),
                       -max_tilt, max_tilt)
        scores = [_sharpness(norm, a, step) for a in fine]
        best = float(fine[int(np.argmax(scores))])
    return best


def _segment_darkness(img, angle_deg, profile, n0, n_segments=6):
    """Profiles (n_segments, bins) of consecutive stretches along the direction.

    A channel wall runs through the whole view; a short structure (a slit, a
    post) darkens only some stretches.
    """
    a = math.radians(angle_deg)
    yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]].astype(np.float32)
    t = xx * math.cos(a) + yy * math.sin(a)
    n = yy * math.cos(a) - xx * math.sin(a)
    edges = np.linspace(t.min(), t.max() + 1e-3, n_segments + 1)
    seg = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, n_segments - 1)
    size = len(profile)
    i = np.clip(np.rint((n - n0) / _BIN).astype(np.int64), 0, size - 1)
    key = (seg * size + i).ravel()
    total = np.bincount(key, img.ravel(), n_segments * size)
    count = np.bincount(key, None, n_segments * size)
    out = (total / np.maximum(count, 1)).reshape(n_segments, size)
    out[(count == 0).reshape(n_segments, size)] = np.nan
    return out


def _bright_gaps(profile, params, noise, spans=None):
    """(lo, hi) bin positions of bright gaps bounded by dark walls on both sides.

    ``spans`` (segments, bins): profiles of stretches along the direction; a wall
    must be dark in all but one of them.
    """
    finite = np.isfinite(profile)
    if finite.sum() < 5:
        return []
    p = profile.copy()
    p[~finite] = np.interp(np.flatnonzero(~finite), np.flatnonzero(finite), p[finite])
    p = ndi.gaussian_filter1d(p, 1.0)
    # the flat level: above the walls, below the bright halos beside them
    bright = float(np.percentile(p[finite], 75))
    dark = 1.0 - p / max(bright, 1e-12)  # darkening relative to the bright level
    depth = float(dark[finite].max())
    need = max(params.min_wall_contrast, 6 * noise)
    if depth < need:
        return []
    # walls: bins darker than half of the typical wall depth (half-contrast edges)
    level = 0.5 * _wall_depth(dark, need)
    is_wall = (dark > level) & finite
    labels, n = ndi.label(is_wall)
    if n < 2:
        return []
    gaps = []
    objs = ndi.find_objects(labels)
    full = [_spans_view(spans, o[0], bright, level) for o in objs]
    for k in range(n - 1):
        if not (full[k] and full[k + 1]):
            continue
        end = objs[k][0].stop - 1  # last wall bin of wall k
        start = objs[k + 1][0].start  # first wall bin of wall k+1
        lo = _steepest(dark, _crossing(dark, end, end + 1, level), -1)
        hi = _steepest(dark, _crossing(dark, start - 1, start, level), +1)
        gaps.append((lo, hi))
    return gaps


def _spans_view(spans, sl, bright, level):
    """True if the wall in bins ``sl`` is dark in all stretches of the view but one."""
    if spans is None:
        return True
    seg_dark = 1.0 - spans[:, sl] / max(bright, 1e-12)
    with np.errstate(invalid="ignore"):
        hit = np.nanmax(np.where(np.isfinite(seg_dark), seg_dark, -np.inf), axis=1) > level
    return bool(hit.sum() >= len(spans) - 1)


def _wall_depth(dark, need):
    """Typical darkening of a wall: median depth of the prominent dark maxima."""
    top = float(dark.max())
    peaks = ((dark > np.roll(dark, 1)) & (dark >= np.roll(dark, -1))
             & (dark > max(need, 0.5 * top)))
    return float(np.median(dark[peaks])) if peaks.any() else top


def _steepest(dark, near, sign, reach_px=2.0):
    """Sub-bin position of the steepest flank of a wall near bin ``near``.

    A blurred edge is steepest at the true edge whatever the wall's contrast
    and width (the point spread function, halo included, peaks at its centre),
    while a half-depth crossing shifts with the depth of a thin wall.
    ``sign`` = +1 where darkness rises with the bin index (wall after the gap).
    """
    g = np.gradient(dark) * sign
    reach = int(round(reach_px / _BIN))
    a, b = max(1, int(near) - reach), min(len(g) - 1, int(near) + reach + 2)
    if b - a < 3:
        return near
    i = a + int(np.argmax(g[a:b]))
    if i <= 0 or i >= len(g) - 1:
        return float(i)
    y0, y1, y2 = g[i - 1], g[i], g[i + 1]
    den = y0 - 2 * y1 + y2
    return float(i + (0.5 * (y0 - y2) / den if den < 0 else 0.0))


def _crossing(v, i, j, level):
    """Sub-bin position where ``v`` crosses ``level`` between bins i and j = i + 1."""
    a, b = v[i], v[j]
    if a == b:
        return i + 0.5
    return i + (level - a) / (b - a)


def _channel(cid, n_axis, half_width, angle_deg, shape, orient):
    """Channel of axis ``n = n_axis`` (px) at ``angle_deg`` in the (maybe transposed) image."""
    a = math.radians(angle_deg)
    d = np.array([math.cos(a), math.sin(a)])
    p = np.array([0.0, 0.0]) + n_axis * np.array([-math.sin(a), math.cos(a)])
    h, w = shape
    t0, t1 = _clip_line(p, d, (-0.5, w - 0.5), (-0.5, h - 0.5))
    origin = p + t0 * d
    length = t1 - t0
    if orient == "vertical":
        origin, d = origin[::-1], d[::-1]
    return Channel(cid, (float(origin[0]), float(origin[1])), (float(d[0]), float(d[1])),
                   float(half_width), float(length))


def _clip_line(p, d, xr, yr):
    """Parameter range of the line ``p + t d`` inside the rectangle ``xr x yr``."""
    t0, t1 = -np.inf, np.inf
    for k, (lo, hi) in enumerate((xr, yr)):
        if abs(d[k]) < 1e-12:
            continue
        ta, tb = (lo - p[k]) / d[k], (hi - p[k]) / d[k]
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    return float(t0), float(max(t1, t0))
