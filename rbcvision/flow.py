"""Flow along each channel from the motion of the intensity pattern.

Cells in a cluster sit 5-8 um apart but move up to ~50 um per frame, so the
linker needs the displacement per frame before it can pair detections. Each
channel's foreground is averaged across the channel into an axial profile; the
cross-correlations of consecutive profiles, each normalised, are combined by a
median over many frame pairs, so the true lag (shared by every pair) stands
out while the lags between different cells (which vary from pair to pair)
average away. The peak is refined to sub-pixel precision by a parabola.

Only pairs whose two profiles hold cells are combined. Sparse cells stand out
of a profile's own robust spread; cells covering most of the view (dense
rouleaux) do not, since the spread is then their contrast, so such profiles are
tested against the noise of the profile instead. A train of identical, evenly
spaced cells fits a shift by one period as well as the true one: the second
peak of the combined curve says how close that comes (``ChannelFlow.ambiguous``).

Nothing here knows about cells: it works on any foreground in contrast units
(:meth:`rbcvision.background.Background.foreground`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit
from scipy import fft as sfft

from .errors import RbcVisionError

_MAD = 1.4826  # MAD to standard deviation for Gaussian noise
#: A second peak of the combined correlation this high (relative to the main one)
#: makes the estimate ambiguous. Measured on trains of 4-cell rouleaux covering
#: 60 % of the axis: cells +-5 % in size give <= 0.67; identical cells with gaps
#: +-5 px give 0.94-0.97 (main peak still right); identical cells evenly spaced
#: (+-0.5 px) give >= 0.997, and the main peak is then a wrong alias as often as not.
AMBIGUOUS_PEAK_RATIO = 0.98


@dataclass(frozen=True)
class FlowParams:
    """Settings of the flow estimate; every field is a TOML key of its ``[flow]`` table."""

    max_fraction: float = 0.45
    """Largest displacement per frame searched, as a fraction of the channel length in
    view; in (0, 1)."""
    pairs: int = 400
    """Consecutive frame pairs with cells combined per channel (>= 2)."""

    def __post_init__(self):
        if not 0 < self.max_fraction < 1:
            raise RbcVisionError(
                f"flow.max_fraction must be in (0, 1), got {self.max_fraction!r}")
        if isinstance(self.pairs, bool) or not isinstance(self.pairs, int) or self.pairs < 2:
            raise RbcVisionError(f"flow.pairs must be an integer >= 2, got {self.pairs!r}")


@dataclass(frozen=True)
class ChannelFlow:
    """Displacement per frame in one channel.

    Attributes
    ----------
    channel : int
        Channel id.
    displacement_px : float
        Px per input frame along the channel's ``direction`` as given (signed;
        NaN when it could not be measured).
    uncertainty_px : float
        Robust spread of the per-pair displacements (px per frame); when the
        estimate is :attr:`ambiguous`, at least the distance to the other solution.
    n_pairs : int
        Frame pairs with signal in both frames that were combined.
    peak : float
        Height of the combined normalised correlation at the peak (~0-1);
        low values mean an unreliable estimate.
    at_limit : bool
        The peak sits at the edge of the searched lags: the true displacement
        may be larger than the search allows (too fast for this view).
    second_peak : float
        Height of the best other peak of the combined correlation (outside the
        main peak's lobe) relative to the main one (0 when there is none). Near
        1 the train looks periodic to within the noise (identical cells evenly
        spaced): ``second_peak_px`` would fit the frames about as well.
    second_peak_px : float
        Displacement at that peak (px per frame, same sign convention; NaN if none).
    """

    channel: int
    displacement_px: float
    uncertainty_px: float
    n_pairs: int
    peak: float
    at_limit: bool = False
    second_peak: float = 0.0
    second_peak_px: float = math.nan

    @property
    def measured(self) -> bool:
        return bool(np.isfinite(self.displacement_px))

    @property
    def ambiguous(self) -> bool:
        """A second displacement fits about as well (``second_peak >= AMBIGUOUS_PEAK_RATIO``)."""
        return bool(self.second_peak >= AMBIGUOUS_PEAK_RATIO)

    def to_dict(self) -> dict:
        return {"channel": self.channel, "displacement_px_frame": self.displacement_px,
                "uncertainty_px_frame": self.uncertainty_px, "n_pairs": self.n_pairs,
                "peak_correlation": self.peak, "at_search_limit": self.at_limit,
                "second_peak_ratio": self.second_peak,
                "second_peak_px_frame": self.second_peak_px}


@dataclass(frozen=True)
class ProfileWeights:
    """How the pixels of a frame add up into one channel's axial profile.

    Every pixel inside the walls adds to the two 1-px bins of ``s`` around its
    own ``s`` with linear weights; weights are normalised so each bin is a mean.
    """

    pixel: np.ndarray   # (m,) int64 flat pixel index
    bin: np.ndarray     # (m,) int64 profile bin
    weight: np.ndarray  # (m,) float32
    n_bins: int

    @classmethod
    def of(cls, channel, shape: tuple[int, int]) -> ProfileWeights:
        h, w = shape
        n_bins = max(int(math.floor(channel.length_px)) + 1, 2)
        ys, xs = np.mgrid[0:h, 0:w]
        s, off = channel.to_axis(xs.ravel(), ys.ravel())
        keep = (np.abs(off) <= channel.half_width_px) & (s >= 0) & (s <= n_bins - 1)
        pix = np.flatnonzero(keep)
        s = s[keep]
        b0 = np.minimum(np.floor(s).astype(np.int64), n_bins - 2)
        frac = s - b0
        pixel = np.r_[pix, pix]
        bins = np.r_[b0, b0 + 1]
        weight = np.r_[1.0 - frac, frac]
        total = np.bincount(bins, weight, minlength=n_bins)
        weight = weight / np.maximum(total[bins], 1e-12)
        order = np.argsort(pixel, kind="stable")   # memory order: cache-friendly reads
        return cls(pixel[order], bins[order], weight[order].astype(np.float32), n_bins)

    def profiles(self, frames: np.ndarray) -> np.ndarray:
        """``(n, n_bins)`` float64 axial profiles of ``(n, H, W)`` frames."""
        flat = np.ascontiguousarray(frames.reshape(len(frames), -1), dtype=np.float32)
        return _accumulate(flat, self.pixel, self.bin, self.weight, self.n_bins)


@njit(cache=True, nogil=True)
def _accumulate(flat, pixel, bins, weight, n_bins):
    # A scatter-add per frame: scipy's sparse product is ~10x slower here
    # because it walks the dense operand column by column.
    n = flat.shape[0]
    out = np.empty((n, n_bins))   # (zeroed row by row: np.zeros is one more compilation)
    for i in range(n):
        row = flat[i]
        acc = out[i]
        for b in range(n_bins):
            acc[b] = 0.0
        for k in range(pixel.shape[0]):
            acc[bins[k]] += row[pixel[k]] * weight[k]
    return out


@dataclass
class FlowEstimator:
    """Accumulate frame-pair correlations chunk by chunk; :meth:`result` combines them.

    Parameters
    ----------
    channels : sequence of Channel
        Channels as found (any sign of ``direction``).
    shape : tuple of int
        ``(H, W)`` of the foreground frames.
    max_fraction : float
        Largest displacement searched, as a fraction of each channel's length.
    max_pairs : int
        Frame pairs kept per channel (the first ones with signal).
    signal_sigma : float
        A profile has signal when its peak exceeds this many robust standard
        deviations of the profile (the test for sparse cells) ...
    crowded_sigma : float
        ... or when its peak stands this many noise sigmas above the profile's
        10th percentile (the test for cells covering most of the view, where
        the profile's own spread is the cells' contrast, not noise). The noise
        is the robust spread of the profile's second differences, which cells
        barely raise; it reads up to 1.7x low because the linear binning
        correlates neighbouring bins, so frames of noise alone score up to ~10
        (cells: 35-60 in sparse and crowded rendered scenes).
    """

    channels: list
    shape: tuple[int, int]
    max_fraction: float = 0.45
    max_pairs: int = 400
    signal_sigma: float = 6.0
    crowded_sigma: float = 16.0
    _weights: list = field(init=False, repr=False)
    _curves: list = field(init=False, repr=False)
    _pairs: list = field(init=False, repr=False)

    def __post_init__(self):
        self.channels = list(self.channels)
        self._weights = [ProfileWeights.of(c, self.shape) for c in self.channels]
        self._curves = [[] for _ in self.channels]
        self._pairs = [0 for _ in self.channels]

    @property
    def full(self) -> bool:
        """True once every channel has ``max_pairs`` pairs: more frames add nothing."""
        return all(n >= self.max_pairs for n in self._pairs)

    def add(self, foreground: np.ndarray, frame_index: np.ndarray) -> None:
        """Add the consecutive pairs of one chunk.

        Parameters
        ----------
        foreground : (n, H, W) float ndarray
            Background-subtracted frames, cell signal positive.
        frame_index : (n,) int ndarray
            Input frame index of each frame; pairs are formed between
            neighbours, and their lag is divided by the index difference.
        """
        if self.full or len(foreground) < 2 or not self.channels:
            return
        dt = np.diff(np.asarray(frame_index, dtype=np.int64))
        for k, weights in enumerate(self._weights):
            if self._pairs[k] >= self.max_pairs:
                continue
            p = weights.profiles(foreground)
            p = p - np.median(p, axis=1, keepdims=True)
            signal = _has_signal(p, self.signal_sigma, self.crowded_sigma)
            good = np.flatnonzero(signal[:-1] & signal[1:] & (dt > 0))
            good = good[: self.max_pairs - self._pairs[k]]
            if len(good) == 0:
                continue
            curves = _pair_correlations(p[good], p[good + 1], self.max_fraction)
            self._curves[k].append((curves, dt[good]))
            self._pairs[k] += len(good)

    def result(self) -> dict[int, ChannelFlow]:
        """Combined displacement per channel id (NaN where no pair had signal)."""
        out = {}
        for k, ch in enumerate(self.channels):
            out[ch.id] = _combine(ch.id, self._curves[k])
        return out


def _has_signal(p: np.ndarray, signal_sigma: float, crowded_sigma: float) -> np.ndarray:
    """``(n,)`` bool: which median-subtracted profiles ``(n, n_bins)`` hold cells.

    Sparse cells are outliers above the profile's robust spread. Once cells
    cover more than half of the view the median sits on them and that spread
    is their contrast (peak / spread ~1.4 in rouleaux covering 2/3 of the
    axis), so those profiles are tested against the noise instead.
    """
    spread = _MAD * np.median(np.abs(p), axis=1) + 1e-12
    signal = p.max(axis=1) > signal_sigma * spread
    rest = np.flatnonzero(~signal)
    if len(rest) and p.shape[1] >= 8:
        q = p[rest]
        noise = _MAD / math.sqrt(6.0) * _median_abs_dev(np.diff(q, 2, axis=1)) + 1e-12
        base = np.quantile(q, 0.1, axis=1)
        signal[rest] = q.max(axis=1) - base > crowded_sigma * noise
    return signal


def _median_abs_dev(x: np.ndarray) -> np.ndarray:
    return np.median(np.abs(x - np.median(x, axis=1, keepdims=True)), axis=1)


def _pair_correlations(a: np.ndarray, b: np.ndarray, max_fraction: float) -> np.ndarray:
    """Normalised cross-correlation of profile pairs, lags ``-m..m``; ``(n, 2m+1)``.

    ``c[lag]`` is high when ``b(s + lag) ~ a(s)``: positive lag = motion to +s.
    Each lag is divided by its overlap fraction so large displacements are not
    penalised for the cells that left the view.
    """
    n_bins = a.shape[1]
    m = max(1, min(n_bins - 2, int(max_fraction * n_bins)))
    nfft = sfft.next_fast_len(2 * n_bins)
    fa = sfft.rfft(a, nfft, axis=1)
    fb = sfft.rfft(b, nfft, axis=1)
    full = sfft.irfft(np.conj(fa) * fb, nfft, axis=1)
    lags = np.arange(-m, m + 1)
    c = full[:, lags % nfft]
    norm = np.sqrt((a**2).sum(1) * (b**2).sum(1))[:, None] + 1e-300
    overlap = (n_bins - np.abs(lags)) / n_bins
    return c / norm / overlap[None, :]


def _combine(channel_id: int, parts: list) -> ChannelFlow:
    if not parts:
        return ChannelFlow(channel_id, math.nan, math.nan, 0, 0.0)
    curves = np.concatenate([c for c, _ in parts])
    dts = np.concatenate([d for _, d in parts])
    m = (curves.shape[1] - 1) // 2
    # Pairs further apart in time than the common step would blur the median.
    step = int(np.median(dts))
    curves = curves[dts == step]
    combined = np.median(curves, axis=0) if len(curves) >= 3 else curves.mean(axis=0)
    i = int(np.argmax(combined))
    lag = _parabola_peak(combined, i) - m
    # Spread: each pair's own peak near the combined one (within the peak's half width).
    half = _half_width(combined, i)
    lo, hi = max(0, i - half), min(len(combined), i + half + 1)
    own = lo + np.argmax(curves[:, lo:hi], axis=1) - m
    mad = _MAD * float(np.median(np.abs(own - np.median(own))))
    uncertainty = max(mad, 0.5) / step
    j = _second_peak(combined, i)
    second, second_px = (0.0, math.nan) if j < 0 else (
        float(combined[j] / combined[i]), (_parabola_peak(combined, j) - m) / step)
    if second >= AMBIGUOUS_PEAK_RATIO:
        # A near-periodic train: nothing in the frames tells the aliases apart.
        uncertainty = max(uncertainty, abs(second_px - lag / step))
    return ChannelFlow(channel_id, float(lag) / step, uncertainty, len(curves),
                       float(combined[i]), bool(i <= 1 or i >= len(combined) - 2),
                       second, second_px)


def _second_peak(c: np.ndarray, i: int) -> int:
    """Index of the highest local maximum outside the lobe of ``c`` around ``i`` (-1 if none).

    The lobe is where ``c`` stays above half the main peak; the lesser maxima
    inside it are the spread of the cells' own velocities, not another solution.
    """
    if c[i] <= 0:
        return -1
    below = c < 0.5 * c[i]
    right = np.flatnonzero(below[i:])
    left = np.flatnonzero(below[: i + 1][::-1])
    hi = i + int(right[0]) if len(right) else len(c)
    lo = i - int(left[0]) if len(left) else -1
    k = np.arange(1, len(c) - 1)
    peaks = k[(c[k] > c[k - 1]) & (c[k] >= c[k + 1]) & ((k <= lo) | (k >= hi))]
    return int(peaks[np.argmax(c[peaks])]) if len(peaks) else -1


def _parabola_peak(c: np.ndarray, i: int) -> float:
    if i == 0 or i == len(c) - 1:
        return float(i)
    y0, y1, y2 = c[i - 1], c[i], c[i + 1]
    den = y0 - 2 * y1 + y2
    return float(i) if den >= 0 else float(i + 0.5 * (y0 - y2) / den)


def _half_width(c: np.ndarray, i: int) -> int:
    """Lags from the peak to where the curve falls below half its height (at least 2)."""
    level = 0.5 * c[i]
    right = np.flatnonzero(c[i:] < level)
    left = np.flatnonzero(c[: i + 1][::-1] < level)
    widths = [w for w in (right[:1], left[:1]) if len(w)]
    return max(2, int(min(int(w[0]) for w in widths)) if widths else 2)


def estimate_flow(foreground: np.ndarray, channels, *, frame_index=None,
                  max_fraction: float = 0.45) -> dict[int, ChannelFlow]:
    """Displacement per frame along each channel from consecutive frames.

    Parameters
    ----------
    foreground : (n, H, W) float ndarray
        Background-subtracted frames, cell signal positive, ~0 elsewhere.
    channels : sequence of Channel
        Channels as found (the sign of ``direction`` may be either way).
    frame_index : (n,) int array, optional
        Input index of each frame (default ``0..n-1``).
    max_fraction : float
        Largest displacement searched, as a fraction of the channel length.

    Returns
    -------
    dict
        Channel id -> :class:`ChannelFlow` (px per frame along ``direction``).
    """
    foreground = np.asarray(foreground)
    if foreground.ndim != 3:
        raise RbcVisionError(f"foreground must be (n, H, W), got shape {foreground.shape}")
    if not 0 < max_fraction < 1:
        raise RbcVisionError(f"max_fraction must be in (0, 1), got {max_fraction}")
    if frame_index is None:
        frame_index = np.arange(len(foreground))
    est = FlowEstimator(list(channels), foreground.shape[1:], max_fraction=max_fraction,
                        max_pairs=max(len(foreground), 1))
    est.add(foreground, np.asarray(frame_index))
    return est.result()


def orient_channels(channels, flow: dict[int, ChannelFlow]):
    """Reverse channels whose flow runs against ``direction``; flip the flow signs.

    Returns
    -------
    channels : list of Channel
        Oriented so that ``s`` increases downstream.
    flow : dict
        The same estimates with non-negative displacement.
    flipped : set of int
        Ids of the channels that were reversed.
    """
    out, new_flow, flipped = [], {}, set()
    for ch in channels:
        f = flow.get(ch.id)
        if f is not None and f.measured and f.displacement_px < 0:
            ch = ch.reversed()
            flipped.add(ch.id)
            f = replace(f, displacement_px=-f.displacement_px,
                        second_peak_px=-f.second_peak_px)
        out.append(ch)
        if f is not None:
            new_flow[ch.id] = f
    return out, new_flow, flipped


def orient_detections(detections, channels, flipped: set):
    """Detections' channel coordinates moved to the channels :func:`orient_channels` reversed.

    Parameters
    ----------
    detections : DataFrame
        With ``channel``, ``s``, ``offset``, ``front`` and ``rear`` (px) in the
        channels as found.
    channels : sequence of Channel
        The oriented channels (their ``length_px``).
    flipped : set of int
        Ids of the reversed channels (from :func:`orient_channels`).

    Returns
    -------
    DataFrame
        ``detections`` itself when nothing is reversed, else a copy where, in the
        reversed channels, ``s`` is ``L - s``, ``offset`` changes sign and ``front``
        and ``rear`` swap (``L - rear``, ``L - front``).
    """
    if not flipped or len(detections) == 0:
        return detections
    det = detections.copy()
    lengths = {c.id: c.length_px for c in channels}
    for cid in flipped:
        m = det["channel"].to_numpy() == cid
        if not m.any():
            continue
        L = lengths[cid]
        front = det.loc[m, "front"].to_numpy(float, copy=True)
        rear = det.loc[m, "rear"].to_numpy(float, copy=True)
        det.loc[m, "s"] = L - det.loc[m, "s"].to_numpy(float, copy=True)
        det.loc[m, "offset"] = -det.loc[m, "offset"].to_numpy(float, copy=True)
        det.loc[m, "front"] = L - rear
        det.loc[m, "rear"] = L - front
    return det
