"""Background model: what does not move (walls, dust, stuck debris).

The background is a robust temporal median of frames sampled across the
recording, computed twice: the second pass leaves out, pixel by pixel, the
samples where a cell covered that pixel in the first pass, so a crowded scene
(cells over a pixel in up to ~2/3 of the samples) still gives the empty channel.
What counts as empty is judged against a per-pixel level robust to bright halos
as well as dark cells (:func:`_reference`).
Illumination drift is followed two ways: a scalar gain per frame (median ratio
of the frame to the background, cheap and exact for lamp flicker and global
drift) and, for slow spatial changes, medians over consecutive time windows
interpolated linearly in time.

Foreground is in contrast units, ``1 - frame / background``: absorbing cells
are positive (a cell that takes 20 % of the light reads 0.2), halos negative,
empty pixels ~0 whatever the bit depth or light level.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import ndimage as ndi

from .errors import RbcVisionError
from .selection import median_inplace

log = logging.getLogger(__name__)

_MAD = 1.4826  # MAD to standard deviation for Gaussian noise


#: pixels per frame sampled for the per-frame gain (see Background)
_GAIN_SAMPLES = 4096

@dataclass(frozen=True)
class BackgroundParams:
    """Parameters of this stage; every field is a TOML key of its table."""

    n_samples: int = 16
    """Frames sampled for the temporal median (fewer if the recording is shorter or
    the frames are large, see ``max_sample_mb``); a fixed cost per recording (the
    measurements behind the default: docs/image_stages.md)."""
    n_windows: int = 1
    """Time windows with their own median, interpolated in time (slow spatial drift of
    the illumination); 1 = one median for the whole recording. The per-frame gain
    follows global drift in any case."""
    per_frame_gain: bool = True
    """Rescale the background of each frame by its median ratio to the frame."""
    mask_sigma: float = 4.0
    """Samples deviating by more than this many noise sigmas are left out of the
    second median pass (cells over that pixel)."""
    reference_quantile: float = 0.8
    """Quantile of each pixel's samples that the first pass compares against where no
    group of a quarter of them agrees within the noise (cells darken: a high quantile
    is empty channel while cells cover the pixel < 80 %)."""
    crowded_share: float = 0.5
    """A group of a pixel's samples brighter than its largest one is the empty channel
    when it holds at least this share of the largest's count (0-1; dark cells covering
    the pixel most of the time); bright halos are rarer and spread over more levels."""
    max_sample_mb: float = 512.0
    """Memory bound of the sampled frames (float32)."""

    def __post_init__(self):
        if self.n_samples < 1 or self.n_windows < 1:
            raise RbcVisionError("background.n_samples and n_windows must be >= 1, got "
                                 f"{self.n_samples} and {self.n_windows}")
        if not 0.0 < self.crowded_share <= 1.0:
            raise RbcVisionError("background.crowded_share must be in (0, 1], got "
                                 f"{self.crowded_share}")


class Background:
    """Background of one recording.

    Attributes
    ----------
    image : (H, W) float32
        Median background in the recording's grey levels.
    noise : float
        Robust standard deviation of the foreground of a frame that is not one of the
        samples (contrast units; :func:`_loo_noise`).
    activity : (H, W) float32
        Fraction of the sampled frames in which something moved over each pixel.
    cell_size_px : float
        Median equivalent diameter of the moving blobs in the samples (NaN if none).
    blob_size_px : float
        The same for blobs of contrast of either sign, filled (NaN if none): whole
        cells also under relief and defocus, where ``cell_size_px`` is the size of
        their dark part.
    sample_indices : (n,) int64
        Input frames the model was built from.
    """

    def __init__(self, windows: np.ndarray, centres: np.ndarray, *, step: int = 1,
                 per_frame_gain: bool = True, noise: float = 0.0,
                 activity: np.ndarray | None = None, cell_size_px: float = np.nan,
                 sample_indices: np.ndarray | None = None):
        self._windows = np.asarray(windows, np.float32)  # (n_windows, H, W)
        self._centres = np.asarray(centres, float)
        floor = max(float(np.median(self._windows)) * 1e-3, 1e-12)
        self._inv = (1.0 / np.maximum(self._windows, floor)).astype(np.float32)
        self.image = np.median(self._windows, axis=0).astype(np.float32) \
            if len(self._windows) > 1 else self._windows[0]
        self.step = int(step)
        self.per_frame_gain = per_frame_gain
        self.noise = float(noise)
        self.activity = (np.zeros(self.image.shape, np.float32) if activity is None
                         else activity.astype(np.float32))
        self.cell_size_px = float(cell_size_px)
        self.blob_size_px = float(cell_size_px)
        self.sample_indices = (np.zeros(0, np.int64) if sample_indices is None
                               else np.asarray(sample_indices, np.int64))
        # A median gain from ~4096 pixels spread over the frame (every 7th at least)
        # is within ~2 % of a noise sigma of the median of all (1.25 sigma / sqrt(n)),
        # and its cost no longer grows with the frame (a 2048 x 2048 frame had 600k).
        self._gain_sel = np.arange(0, self.image.size,
                                   max(7, self.image.size // _GAIN_SAMPLES))
        self._handover = None   # (indices, frames) kept by estimate_background

    def take_samples(self):
        """The sample frames :func:`estimate_background` kept for the optics'
        recognition, once: ``(indices, frames)`` (float32, ``(n, H, W)``; the samples'
        rows :func:`handover_rows`), or None (taken already, or built from samples
        in memory). Taking them frees them."""
        kept, self._handover = self._handover, None
        return kept

    def __getstate__(self):
        # the handed-over frames never travel to worker processes
        return {**self.__dict__, "_handover": None}

    @property
    def shape(self) -> tuple[int, int]:
        return self.image.shape

    def _weights(self, frame_indices):
        """Linear interpolation weights (n, n_windows) of the windows at these frames."""
        t = np.asarray(frame_indices, float)
        c = self._centres
        if len(c) == 1:
            return np.ones((len(t), 1))
        # linear in time, extrapolated by up to half a window beyond the end centres
        pos = np.interp(t, c, np.arange(len(c)))
        pos = np.where(t < c[0], (t - c[0]) / max(c[1] - c[0], 1e-9), pos)
        pos = np.where(t > c[-1], len(c) - 1 + (t - c[-1]) / max(c[-1] - c[-2], 1e-9), pos)
        pos = np.clip(pos, -0.5, len(c) - 0.5)
        lo = np.clip(np.floor(pos).astype(int), 0, len(c) - 2)
        frac = pos - lo
        w = np.zeros((len(t), len(c)))
        w[np.arange(len(t)), lo] = 1 - frac
        w[np.arange(len(t)), lo + 1] = frac
        return w

    def at(self, frame_index: int) -> np.ndarray:
        """Background at one input frame, (H, W) float32 (time windows interpolated;
        without the per-frame gain, which needs the frame itself)."""
        w = self._weights([frame_index])[0]
        return np.tensordot(w, self._windows, axes=1).astype(np.float32)

    def foreground(self, frames: np.ndarray, start_index: int, *,
                   indices=None, rows: tuple[int, int] | None = None) -> np.ndarray:
        """Cell signal of a chunk of frames in contrast units.

        Parameters
        ----------
        frames : (n, H, W) ndarray
            Grey frames, any dtype, as given by ``Recording.iter_chunks``.
        start_index : int
            Input index of ``frames[0]``; rows are ``step`` input frames apart.
        indices : (n,) ints, optional
            Input index of every row (overrides ``start_index`` and the step).
        rows : (first, stop), optional
            Compute only these image rows (the channels' band); the others are 0.
            The per-frame gain still comes from the whole frame.

        Returns
        -------
        (n, H, W) float32
            ``1 - frame / (gain * background)``: cells positive, ~0 where empty.
        """
        frames = np.asarray(frames)
        if frames.ndim == 2:
            frames = frames[None]
        if frames.shape[1:] != self.image.shape:
            raise RbcVisionError(f"frames are {frames.shape[1:]}, the background is "
                                 f"{self.image.shape}; use the same recording")
        n = len(frames)
        if indices is None:
            indices = start_index + self.step * np.arange(n)
        w = self._weights(indices)
        lo = np.argmax(w > 0, axis=1).astype(np.int64)
        hi = np.minimum(lo + 1, len(self._centres) - 1)
        frac = w[np.arange(n), hi] if len(self._centres) > 1 else np.zeros(n)
        flat = np.ascontiguousarray(frames).reshape(n, -1)
        h, w = self.image.shape
        r0, r1 = (0, h) if rows is None else (max(int(rows[0]), 0), min(int(rows[1]), h))
        out = _contrast(flat, self._inv.reshape(len(self._inv), -1), lo, hi,
                        frac.astype(np.float32), self._gain_sel, self.per_frame_gain,
                        r0 * w, max(r1, r0) * w)
        return out.reshape(frames.shape)


@njit(cache=True, nogil=True)
def _contrast(frames, inv, lo, hi, frac, gain_sel, per_frame_gain, p0, p1):
    """``1 - frame / (gain * background)`` per frame, in one pass (any input dtype).

    ``inv`` holds ``1 / background`` of each time window (n_windows, P); frame ``k``
    uses windows ``lo[k]``, ``hi[k]`` mixed by ``frac[k]``. Only pixels ``p0:p1``
    (flat) are computed, the others are 0.
    """
    n, p = frames.shape
    out = np.empty((n, p), np.float32)
    # float64 scratch holding float32 values: the selection kernels are compiled for
    # float64 buffers only (one compilation per run), and give the same values
    sample = np.empty(len(gain_sel))
    for k in range(n):
        for j in range(p0):   # (loops, not slice assignments: cheaper to compile)
            out[k, j] = 0.0
        for j in range(max(p1, p0), p):
            out[k, j] = 0.0
        a, b, t = lo[k], hi[k], frac[k]
        mix = t != 0.0
        gain = np.float32(1.0)
        if per_frame_gain:
            for m in range(len(gain_sel)):
                j = gain_sel[m]
                v = inv[a, j] if not mix else (1 - t) * inv[a, j] + t * inv[b, j]
                sample[m] = np.float32(np.float32(frames[k, j]) * v)
            gain = np.float32(median_inplace(sample, len(sample)))
            if not gain > 0:
                gain = np.float32(1.0)
        g = np.float32(1.0) / gain
        if mix:
            for j in range(p0, p1):
                v = (1 - t) * inv[a, j] + t * inv[b, j]
                out[k, j] = 1.0 - np.float32(frames[k, j]) * v * g
        else:
            for j in range(p0, p1):
                out[k, j] = 1.0 - np.float32(frames[k, j]) * inv[a, j] * g
    return out


def estimate_background(recording, *, params: BackgroundParams | None = None) -> Background:
    """Build the background model of a recording from sampled frames.

    Parameters
    ----------
    recording : Recording
        From :func:`rbcvision.reading.open_recording`; its frame selection is honoured.
    params : BackgroundParams, optional

    Returns
    -------
    Background

    Notes
    -----
    Samples are spread evenly over the frames (on keyframes for videos: one
    decode each instead of a group of pictures). Pass 1: per-sample gain and
    median. Pass 2: the median again without the
    samples that deviate by more than ``mask_sigma`` noise sigmas (dilated by
    a pixel), per time window. A pixel covered in every sample keeps the pass-1
    value.
    """
    params = params or BackgroundParams()
    idx = recording.frame_indices
    h, w = recording.shape
    budget = max(1, int(params.max_sample_mb * 2**20 // (4 * h * w)))
    n = int(min(params.n_samples, len(idx), budget))
    pick = idx[np.unique(np.linspace(0, len(idx) - 1, n).round().astype(int))]
    # A video decodes a random frame from the keyframe before it; samples moved to
    # the nearest keyframe (each by less than half the gap to its neighbours) stay
    # spread across the recording, which is all the median and the drift need.
    if hasattr(recording, "cheap_indices"):
        pick = recording.cheap_indices(pick)
    # (in the recording's dtype: background_from_samples converts, and the contrast
    # kernel then runs on the same dtype as the frames of the run, compiled once)
    samples = recording.read(pick)
    if len(samples) < 3:
        warnings.warn(f"background from {len(samples)} frame(s): moving cells cannot be "
                      "told from the background; give more frames", stacklevel=2)
    bg = background_from_samples(samples, pick, params=params, step=recording.params.step)
    # the optics' recognition reads a few of these samples next: they are handed
    # over (Background.take_samples) instead of read and decoded again
    rows = handover_rows(len(pick))
    bg._handover = (pick[rows].copy(), samples[rows].copy())
    return bg


#: sample frames of the background handed over to the optics' recognition
HANDOVER_SAMPLES = 8


def handover_rows(n: int) -> np.ndarray:
    """Rows of ``n`` background samples (spread evenly, at most
    :data:`HANDOVER_SAMPLES`) that :meth:`Background.take_samples` hands over."""
    if n <= 0:
        return np.zeros(0, np.int64)
    return np.unique(np.linspace(0, n - 1, min(HANDOVER_SAMPLES, n)).round().astype(np.int64))


def background_from_samples(samples: np.ndarray, indices, *,
                            params: BackgroundParams | None = None,
                            step: int = 1) -> Background:
    """Background model from frames already in memory.

    Parameters
    ----------
    samples : (n, H, W) ndarray
        Frames sampled across the recording.
    indices : (n,) ints
        Their input indices (increasing).
    params : BackgroundParams, optional
    step : int
        Input frames between consecutive rows of a chunk (``ReadParams.step``).
    """
    params = params or BackgroundParams()
    s = np.asarray(samples, np.float32)
    indices = np.asarray(indices, np.int64)
    if s.ndim != 3 or len(s) == 0 or len(s) != len(indices):
        raise RbcVisionError(f"expected (n, H, W) samples with n indices, got {s.shape} and "
                             f"{indices.shape}")
    n = len(s)
    flat = s.reshape(n, -1)
    # gain per sample against the median of a pixel subset (cheap, exact for flicker);
    # the gain-normalised samples decide what moved, even when the model keeps the drift
    sub = flat[:, ::7]
    floor = max(float(np.median(sub)) * 1e-3, 1e-12)
    gain = np.median(sub / np.maximum(np.median(sub, axis=0), floor), axis=1)
    gain = np.where(gain > 0, gain, 1.0).astype(np.float32)
    rows = np.sort((flat / gain[:, None]).T, axis=1)  # (P, n): each pixel's sorted samples
    b0 = _row_median(rows)
    # the input's grey-level step: an 8-bit camera's noise may be a grey level or less
    grey_step = _quantum(sub) / gain[:, None]
    noise = _robust_std(1.0 - sub / gain[:, None] / np.maximum(b0[::7], floor),
                        grey_step / np.maximum(b0[::7], floor))
    # Contrast noise grows where the light is dim (walls).
    dim = np.sqrt(np.clip(np.median(b0) / np.maximum(b0, floor), 1.0, 100.0))
    ref = _reference(rows, b0, max(noise, 1e-6) * dim, params, s.shape[1:])
    tol = params.mask_sigma * max(noise, 1e-6) * dim * ref
    band = (ref - tol, ref + tol)
    whole = _band_median(rows, *band, min_count=1, fallback=b0)
    n_windows = int(min(params.n_windows, max(1, n // 8)))  # a window needs ~8 samples
    edges = np.linspace(0, n, n_windows + 1).round().astype(int)
    windows, centres = [], []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        if n_windows == 1:
            win = whole
        else:
            part = np.sort((flat[lo:hi] / gain[lo:hi, None]).T, axis=1)
            win = _band_median(part, *band, min_count=max(1, min(3, (hi - lo) // 3)),
                               fallback=None)
            holes = np.isnan(win)  # too few free samples here: the whole-recording value
            win[holes] = whole[holes]
        if not params.per_frame_gain:  # keep the drift in the model itself
            win = win * np.median(gain[lo:hi])
        windows.append(win.reshape(s.shape[1:]))
        centres.append(indices[lo:hi].mean())
    windows = np.stack(windows).astype(np.float32)
    centres = np.asarray(centres, float)
    bg = Background(windows, centres, step=step, per_frame_gain=params.per_frame_gain)
    # noise and motion statistics from up to 24 of the samples: plenty, and cheap
    some = np.unique(np.linspace(0, n - 1, min(n, 24)).round().astype(int))
    fg = bg.foreground(samples[some], 0, indices=indices[some])
    bg.noise = _robust_std(fg) if n < 2 else _loo_noise(rows[::7], sub[some] / gain[some, None],
                                                        grey_step[some])
    # what moved, on lightly smoothed samples so that noisy cells come out whole
    smooth = ndi.gaussian_filter(fg, (0, 1.5, 1.5), truncate=3.0)
    cells = smooth > 5.0 * max(_robust_std(smooth), 1e-6)
    if cells.any():  # outline at half the typical contrast, so sizes are true sizes
        cells &= smooth > 0.5 * float(np.percentile(smooth[cells], 90))
    cells, bg.cell_size_px = _blobs(cells)
    # the same on contrast of either sign: under relief or defocus the darkness is
    # only part of a cell (a crescent, a ring) and cell_size_px its part's size
    # (the contrast energy, as the optics' recognition measures it: |G_1 * fg| smoothed
    # by 2.5 px joins a relief cell's dark and bright sides; less its median)
    either = ndi.gaussian_filter(np.abs(ndi.gaussian_filter(fg, (0, 1.0, 1.0), truncate=3.0)),
                                 (0, 2.5, 2.5), truncate=3.0)
    either -= np.median(either[:, ::2, ::2])
    blobs = either > 5.0 * max(_robust_std(either), 1e-6)
    if blobs.any():
        blobs &= either > 0.5 * float(np.percentile(either[blobs], 90))
    # (only where something moved: the smoothed energy of noise alone has blobs too)
    bg.blob_size_px = (_blobs(_filled(blobs))[1] if np.isfinite(bg.cell_size_px)
                       else float("nan"))
    bg.activity = cells.mean(axis=0).astype(np.float32)
    bg.sample_indices = indices
    log.debug("background: %d samples, noise %.4g, cell size %.3g px", len(s), bg.noise,
              bg.cell_size_px)
    return bg


def _loo_noise(rows: np.ndarray, samples: np.ndarray, step=0.0) -> float:
    """Noise of a frame's contrast against the median of the *other* samples.

    A sample's own contrast against a median it is part of is not a new frame's: the
    median follows it (one sample of an odd number is the median), so that noise came
    out 11 % low with 16 samples and 23 % with 8 (every condition of
    benchmarks/tradeoffs.py), and the detection threshold moved with the number of
    background samples. Leaving the sample out gives the noise of a frame not sampled
    (against n - 1 samples instead of n: 0.3 % high at n = 16).

    Parameters
    ----------
    rows : (P, n) float32
        Each pixel's gain-normalised samples, sorted (a subset of the pixels).
    samples : (m, P) float32
        Some of those samples, gain-normalised, on the same pixels.
    step : float or (m, 1) array
        Their grey-level step (:func:`_quantum`, gain-normalised); 0: continuous.
    """
    n = rows.shape[1]
    k = (n - 1) // 2  # the middle (n odd) or the lower middle (n even) of all n
    mid, up = rows[:, k], rows[:, k + 1]
    if n % 2:  # the others' median: the mean of their two middles, by where x ranks
        down = rows[:, k - 1]
        med = np.where(samples > mid, 0.5 * (down + mid),
                       np.where(samples < mid, 0.5 * (mid + up), 0.5 * (down + up)))
    else:  # the others' median is rank k or k + 1 of all
        med = np.where(samples > mid, mid, up)
    floor = max(float(np.median(rows[:, k])) * 1e-3, 1e-12)
    med = np.maximum(med, floor)
    return _robust_std(1.0 - samples / med, step / med)


def _quantum(values: np.ndarray) -> float:
    """The step between the values a recording's pixels take (1 for integer grey
    levels, 257 for 8-bit data scaled to 16 bits, ~0 for continuous ones): the
    smallest gap between distinct values of (a subset of) them."""
    levels = np.unique(values.ravel()[:: max(1, values.size // 200_000)])
    return float(np.diff(levels).min()) if len(levels) > 1 else 0.0


def _robust_std(x: np.ndarray, step=None) -> float:
    """Robust standard deviation (1.4826 x the median absolute deviation) of ``x``.

    ``step`` (broadcast to ``x``; 0 or None: continuous values) is the gap between the
    values each element can take (quantised frames: the grey level in contrast
    units). Medians then count each value as spread evenly over its step (the
    median of grouped data), since ties on a few levels make the plain median
    jump from level to level: with 8-bit frames whose noise is 0.3-0.7 grey levels
    the plain estimate was 0 (most differences exactly 0), with 1 level 37-45 % high,
    with 2 levels 25 % low; spread over the steps, within 8 % of the spread of
    frames not sampled from 0.4 levels on (tests/test_background_model.py). Below
    that it stays at ~0.4 levels (a bound: the noise is less than the step).
    """
    stride = max(1, x.size // 300_000)
    v = x.ravel()[::stride]
    med = float(np.median(v))
    mad = float(np.median(np.abs(v - med)))
    wide = 0.0 if step is None else float(np.max(step))
    if wide <= 0.01 * mad:  # continuous, or steps too fine to matter (< 0.5 %)
        return _MAD * mad
    # 100,000 values: the spread to ~0.3 % (its own sampling error)
    stride = max(1, x.size // 100_000)
    v = x.ravel()[::stride]
    q = np.broadcast_to(step, x.shape).ravel()[::stride].astype(np.float64)
    lo = v - 0.5 * q
    q = np.maximum(q, 1e-12)  # (continuous elements: a step function)

    def below(t):  # share of the spread values below t
        return float(np.mean(np.clip((t - lo) / q, 0.0, 1.0)))

    # grouping moves the median by at most half a step, the deviations' by a step
    med = _bisect(below, med - wide, med + wide)
    mad = _bisect(lambda t: below(med + t) - below(med - t), max(mad - wide, 0.0),
                  mad + wide)
    return _MAD * mad


def _bisect(f, a: float, b: float, iters: int = 14) -> float:
    """Where the increasing ``f`` crosses 1/2 in [a, b] (to ``(b - a) / 2**iters``)."""
    for _ in range(iters):
        mid = 0.5 * (a + b)
        a, b = (mid, b) if f(mid) < 0.5 else (a, mid)
    return 0.5 * (a + b)


def _nearest_window(indices, centres):
    return np.abs(np.asarray(indices)[:, None] - centres[None]).argmin(axis=1)


def _reference(rows, b0, rel_sigma, params, shape):
    """Per-pixel level of the empty channel, for judging which samples moved.

    Absorbing cells only darken, so where nothing is brighter than the empty
    channel its level is a pixel's brightest tight group of samples, even when cells
    cover the pixel most of the time (:func:`_brightest_group`). Bright halos and
    defocus rings (phase optics) break that: where they pass over a pixel in a
    quarter of the samples, their group is the brightest. So wherever samples
    stand out *above* that level near a pixel (within ``_HALO_REACH_PX``: halos are
    rings, and the pixels beside a halo's own group see it as outliers), the level
    is the pixel's most populated group instead (:func:`_mode_group`), robust to
    outliers of either sign.

    Parameters
    ----------
    rows : (P, n) float32
        Each pixel's gain-normalised samples, sorted.
    b0 : (P,) float32
        Their medians.
    rel_sigma : (P,) float
        Noise per pixel in contrast units (relative to ``b0``).
    params : BackgroundParams
    shape : (int, int)
        The image's ``(H, W)``, ``H * W = P``.

    Returns
    -------
    (P,) float32
    """
    n = rows.shape[1]
    if n < 4:
        return b0
    ref = _brightest_group(rows, b0, rel_sigma, params)
    above = rows[:, -_HALO_SAMPLES] > ref * (1 + params.mask_sigma * rel_sigma)
    near = ndi.maximum_filter(above.reshape(shape), size=2 * _HALO_REACH_PX + 1).ravel()
    if near.any():
        ref = ref.copy()
        ref[near] = _mode_group(rows[near], b0[near], rel_sigma[near], params)
    return ref


#: samples above a pixel's brightest group (by ``mask_sigma`` noise sigmas) that
#: show bright halos there (noise alone: ~3e-5 per sample; where it flags a pixel,
#: the mode finds the same level)
_HALO_SAMPLES = 1
#: how far a pixel's halo outliers reach its neighbours (px)
_HALO_REACH_PX = 5


def _brightest_group(rows, b0, rel_sigma, params):
    """The brightest run of a quarter of each pixel's sorted samples that spans
    less than ``2 mask_sigma`` noise sigmas (its middle sample); the
    ``reference_quantile`` where no run is that tight."""
    n = rows.shape[1]
    m = max(2, int(np.ceil(0.25 * n)))
    spans = rows[:, m - 1:] - rows[:, : n - m + 1]  # (P, n - m + 1), run j = rows[j:j+m]
    tight = spans <= 2 * params.mask_sigma * rel_sigma[:, None] * b0[:, None]
    last = tight.shape[1] - 1 - np.argmax(tight[:, ::-1], axis=1)  # brightest tight run
    has = tight.any(axis=1)
    r = np.arange(len(rows))
    mode = rows[r, np.clip(last + m // 2, 0, n - 1)]
    fallback = rows[:, int(round(params.reference_quantile * (n - 1)))]
    return np.where(has, mode, fallback)


def _mode_group(rows, b0, rel_sigma, params):
    """The level of each pixel's most populated group of samples (within
    ``_GROUP_SIGMAS`` noise sigmas of a sample), or of a brighter group holding
    ``crowded_share`` of its count; every group needs a quarter of the samples.
    The location is a median over the group's window, moved until it settles, so
    neither tail pulls it; the ``reference_quantile`` where no group is that large.
    """
    n = rows.shape[1]
    half = (_GROUP_SIGMAS * rel_sigma * b0).astype(np.float32)  # the window's half-width
    return _mode_kernel(np.ascontiguousarray(rows, np.float32), half,
                        float(params.crowded_share), max(2, int(np.ceil(0.25 * n))),
                        _SETTLE_STEPS, int(round(params.reference_quantile * (n - 1))))


#: half-width of a pixel's group of empty samples, in noise sigmas (95 % of them)
_GROUP_SIGMAS = 2.0
#: median steps from a group's edge to its middle (each halves the offset or better)
_SETTLE_STEPS = 3


@njit(cache=True, nogil=True)
def _mode_kernel(rows, half, share, min_count, steps, fallback_rank):
    """:func:`_mode_group` on sorted rows (P, n) float32, ``half`` (P,) float32.

    Each sample's window ``[x - half, x + half]`` is counted with two pointers
    (the rows are sorted: O(n) per pixel); the brightest sample whose count reaches
    ``max(min_count, ceil(share * largest count))`` starts the location, which then
    takes ``steps`` times the median of the samples in its own window.
    """
    p_count, n = rows.shape
    out = np.empty(p_count, np.float32)
    count = np.empty(n, np.int64)
    for p in range(p_count):
        r = rows[p]
        h = half[p]
        lo = 0
        hi = 0
        top = 0
        for j in range(n):
            while r[j] - r[lo] > h:
                lo += 1
            if hi < j:
                hi = j
            while hi + 1 < n and r[hi + 1] - r[j] <= h:
                hi += 1
            count[j] = hi - lo + 1
            top = max(top, count[j])
        need = max(min_count, int(np.ceil(share * top)))
        last = -1
        for j in range(n - 1, -1, -1):
            if count[j] >= need:
                last = j
                break
        if last < 0:  # no group of a quarter of the samples
            out[p] = r[fallback_rank]
            continue
        level = r[last]
        for _ in range(steps):
            a = 0
            while a < n and r[a] < level - h:
                a += 1
            b = a - 1
            while b + 1 < n and r[b + 1] <= level + h:
                b += 1
            k = b - a + 1
            if k > 0:
                level = np.float32(0.5) * (r[a + (k - 1) // 2] + r[a + k // 2])
        out[p] = level
    return out


def _row_median(rows: np.ndarray) -> np.ndarray:
    """Median of each row of a row-sorted (P, n) array."""
    n = rows.shape[1]
    return 0.5 * (rows[:, (n - 1) // 2] + rows[:, n // 2])


def _band_median(rows, lower, upper, *, min_count, fallback):
    """Median of each sorted row's values within ``[lower, upper]`` (per row).

    Rows with fewer than ``min_count`` such values get ``fallback`` (NaN if None).
    """
    lo = (rows < lower[:, None]).sum(axis=1)
    count = (rows <= upper[:, None]).sum(axis=1) - lo
    r = np.arange(len(rows))
    m = rows.shape[1] - 1
    med = 0.5 * (rows[r, np.clip(lo + (count - 1) // 2, 0, m)]
                 + rows[r, np.clip(lo + count // 2, 0, m)])
    bad = count < min_count
    med[bad] = np.nan if fallback is None else fallback[bad]
    return med.astype(np.float32)


def _filled(masks: np.ndarray) -> np.ndarray:
    """Each frame's mask with its holes filled (a ring's pale inside)."""
    return np.stack([ndi.binary_fill_holes(m) for m in masks]) if len(masks) else masks


def _blobs(cells: np.ndarray):
    """Drop noise specks from the moving masks; median blob diameter (px, NaN if none)."""
    structure = np.zeros((3, 3, 3), bool)
    structure[1] = ndi.generate_binary_structure(2, 1)
    labels, n = ndi.label(cells, structure=structure)
    if n == 0:
        return cells, float("nan")
    area = np.bincount(labels.ravel())
    keep = area >= 30  # noise specks are a few (correlated) pixels
    keep[0] = False
    cells = keep[labels]
    if not keep.any():
        return cells, float("nan")
    return cells, float(2 * np.sqrt(np.median(area[keep]) / np.pi))
