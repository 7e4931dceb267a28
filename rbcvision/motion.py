"""A 2D velocity field from the motion of the foreground: where no channel is found.

In a wide chamber cells move in two dimensions, along streamlines that bend
around obstacles and into slits, up to about one cell diameter per frame; the
linker needs the expected displacement at each cell's position before it can
pair detections. :mod:`rbcvision.flow` measures a single number per channel
from axial profiles; here the frame is cut into a coarse grid of overlapping
tiles (two cell sizes wide, half overlapping) and each tile's displacement is
the peak of an *ensemble* cross-correlation (particle image velocimetry): the
cross-spectra of the tile in frame ``k`` with the larger region around it in
frame ``k + 1`` are summed over many frame pairs before the one inverse FFT,
so the true shift (shared by every pair) stands out while the chance overlaps
of different cells (which vary from pair to pair) average away, and a tile
seen by a moving cell in only a few frames still gets a peak.

The field is assumed **steady** over a recording (one estimate from the first
frame pairs with cells, as the channel flow is): chambers fed at a constant
pressure or flow rate. Stuck cells sit in the background model, so their
foreground is ~0 and they pull no tile towards zero; tiles no cell crosses, or
whose peak does not stand out of the noise, are filled from their neighbours,
then from the median of all measured tiles (the global fallback). Outliers are
rejected by the normalised median test of PIV (Westerweel & Scarano 2005) and
the field is smoothed by a plane fitted over each tile's 3x3 neighbourhood,
which leaves a linear field (uniform, shear, rotation) unchanged.

The frames are block-averaged to ~12 px per cell before correlating (cells of
40 px: 3x3 blocks): the peak is as well defined, the FFTs ~10x cheaper, and the
sub-pixel peak (a parabola per axis) keeps the estimate within a few tenths of
a pixel, plenty for a predictor whose search range is half a cell.

Nothing here knows about cells: it works on any foreground in contrast units
(:meth:`rbcvision.background.Background.foreground`).

References
----------
J. Westerweel and F. Scarano, "Universal outlier detection for PIV data",
Exp. Fluids 39, 1096-1100 (2005).
C. D. Meinhart, S. T. Wereley and J. G. Santiago, "A PIV algorithm for
estimating time-averaged velocity fields", J. Fluids Eng. 122, 285-289 (2000).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import fft as sfft

from .errors import RbcVisionError

_MAD = 1.4826  # MAD to standard deviation for Gaussian noise
#: memory of the tiles' summed cross-spectra (complex64), and of one batch of frames'
#: regions and spectra: a 512 x 512 view of 40-px cells needs 3 MB and 45 MB
_SUM_BYTES = 96 * 2**20
_BATCH_BYTES = 192 * 2**20


@dataclass(frozen=True)
class MotionParams:
    """Settings of the velocity-field estimate (chambers: no channel found)."""

    tile_cells: float = 2.0
    """Side of a correlation tile, in cell sizes (>= 1); tiles overlap by half."""
    search_cells: float = 1.5
    """Largest displacement searched per frame, in cell sizes along each axis (> 0)."""
    pairs: int = 100
    """Consecutive frame pairs with cells combined (>= 1)."""
    block_cells: float = 12.0
    """Frames are block-averaged to about this many pixels per cell size before
    correlating (>= 4); a cell smaller than that is correlated at full resolution."""
    min_match: float = 0.3
    """A tile is measured when its correlation peak reaches this fraction of the
    energy of its template summed over the pairs (in (0, 1]): ~1 when everything in
    the tile moved rigidly, lower where cells at different speeds share a tile;
    noise alone gives ~0.1 or less."""
    outlier_threshold: float = 2.0
    """Normalised median test: a tile whose displacement departs from its neighbours'
    median by more than this many times their median residual is an outlier (> 0)."""
    smooth: bool = True
    """Replace each tile by a plane fitted over its 3x3 neighbourhood of measured tiles."""

    def __post_init__(self):
        for name, lo in (("tile_cells", 1.0), ("block_cells", 4.0)):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= lo):
                raise RbcVisionError(f"motion.{name} must be a number >= {lo}, got {value!r}")
        if not 0 < self.min_match <= 1:
            raise RbcVisionError(f"motion.min_match must be in (0, 1], got {self.min_match!r}")
        for name in ("search_cells", "outlier_threshold"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise RbcVisionError(f"motion.{name} must be a positive number, got {value!r}")
        if isinstance(self.pairs, bool) or not isinstance(self.pairs, int) or self.pairs < 1:
            raise RbcVisionError(f"motion.pairs must be an integer >= 1, got {self.pairs!r}")


@dataclass(frozen=True)
class VelocityField:
    """Displacement per frame on a coarse grid of tile centres, steady in time.

    Attributes
    ----------
    x_px : (nx,) float64 ndarray
        Columns of the tile centres (px, pixel centres at integers), increasing.
    y_px : (ny,) float64 ndarray
        Rows of the tile centres (px), increasing.
    vx : (ny, nx) float64 ndarray
        Displacement per input frame along x (px/frame).
    vy : (ny, nx) float64 ndarray
        Displacement per input frame along y (px/frame).
    measured : (ny, nx) bool ndarray
        Tiles whose own correlation peak passed the tests (the others are filled
        from their neighbours or the global median).
    n_pairs : int
        Frame pairs combined (0: nothing measured, the field is zero).
    tile_px : float
        Side of a tile (px).
    search_px : float
        Largest displacement searched per frame along each axis (px).
    at_limit : int
        Tiles whose peak sat at the edge of the search (left unmeasured: their cells
        may move further per frame than searched).
    """

    x_px: np.ndarray
    y_px: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    measured: np.ndarray
    n_pairs: int = 0
    tile_px: float = math.nan
    search_px: float = math.nan
    at_limit: int = 0

    @classmethod
    def uniform(cls, vx: float, vy: float) -> VelocityField:
        """The same displacement ``(vx, vy)`` (px/frame) everywhere."""
        return cls(np.zeros(1), np.zeros(1), np.full((1, 1), float(vx)),
                   np.full((1, 1), float(vy)), np.ones((1, 1), bool), n_pairs=1)

    @property
    def ok(self) -> bool:
        """At least one tile was measured."""
        return bool(self.n_pairs > 0 and self.measured.any())

    @property
    def median_px(self) -> tuple[float, float]:
        """Median displacement of the measured tiles (px/frame; zeros if none)."""
        if not self.measured.any():
            return 0.0, 0.0
        return (float(np.median(self.vx[self.measured])),
                float(np.median(self.vy[self.measured])))

    def at(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Displacement per frame (px) at image positions ``x``, ``y`` (px, any shape).

        Bilinear between tile centres, extended linearly past the outer centres
        (to the image border, half a tile away) so that a linear field stays exact.
        """
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        return _bilinear(self.x_px, self.y_px, self.vx, x, y), \
            _bilinear(self.x_px, self.y_px, self.vy, x, y)

    def to_dict(self) -> dict:
        """What ``summary.json`` says of the field."""
        mx, my = self.median_px
        speed = np.hypot(self.vx, self.vy)[self.measured]
        return {"n_pairs": int(self.n_pairs), "tile_px": float(self.tile_px),
                "search_px_frame": float(self.search_px),
                "grid": [int(len(self.y_px)), int(len(self.x_px))],
                "tiles_measured": int(self.measured.sum()),
                "tiles_at_search_limit": int(self.at_limit),
                "median_vx_px_frame": mx, "median_vy_px_frame": my,
                "median_speed_px_frame": float(np.median(speed)) if len(speed) else 0.0}


def _bilinear(xc: np.ndarray, yc: np.ndarray, grid: np.ndarray, x: np.ndarray,
              y: np.ndarray) -> np.ndarray:
    """``grid`` (ny, nx) on centres ``xc``, ``yc`` at ``x``, ``y``; linear past the ends."""
    def cell(c, p):
        if len(c) == 1:
            return np.zeros(p.shape, np.int64), np.zeros(p.shape)
        i = np.clip(np.searchsorted(c, p) - 1, 0, len(c) - 2)
        return i, (p - c[i]) / (c[i + 1] - c[i])

    i, fx = cell(xc, x)
    j, fy = cell(yc, y)
    i1 = np.minimum(i + 1, len(xc) - 1)
    j1 = np.minimum(j + 1, len(yc) - 1)
    top = grid[j, i] * (1 - fx) + grid[j, i1] * fx
    bottom = grid[j1, i] * (1 - fx) + grid[j1, i1] * fx
    return top * (1 - fy) + bottom * fy


@dataclass
class MotionEstimator:
    """Sum the tiles' cross-spectra chunk by chunk; :meth:`result` makes the field.

    Parameters
    ----------
    shape : tuple of int
        ``(H, W)`` of the foreground frames.
    cell_size_px : float
        Typical cell size (px, > 0): sets the tiles, the search and the blocks.
    params : MotionParams
        Tiles, search range, pairs and tests.
    noise : float, optional
        Per-pixel noise of the foreground (contrast units); a frame holds cells when
        a few blocks stand 6 noise sigmas out. Default: each frame's own robust spread.
    """

    shape: tuple[int, int]
    cell_size_px: float
    params: MotionParams = field(default_factory=MotionParams)
    noise: float | None = None
    n_pairs: int = field(init=False, default=0)

    def __post_init__(self):
        if not (math.isfinite(self.cell_size_px) and self.cell_size_px > 0):
            raise RbcVisionError(f"cell_size_px must be a positive number, got "
                                 f"{self.cell_size_px!r}")
        block = max(1, int(self.cell_size_px / self.params.block_cells))
        self._layout(block)
        # a large view of small cells: coarser blocks (down to 4 px per cell), then tiles
        # that do not overlap, until the summed spectra fit their budget
        while self._bytes() > _SUM_BYTES and self.cell_size_px / (block + 1) >= 4:
            block += 1
            self._layout(block)
        if self._bytes() > _SUM_BYTES:
            self._layout(block, overlap=False)
        n = self.nfft
        self._sum = np.zeros((len(self.y0), len(self.x0), n, n // 2 + 1), np.complex64)
        self._energy = np.zeros((len(self.y0), len(self.x0)))   # templates' sum of squares
        self._last = None   # (frame index, template spectra, energies) of the last frame
        self._step: int | None = None     # frame step of the pairs summed
        cell = self.cell_size_px / self.block
        self._min_blocks = max(1, int(0.25 * cell * cell))
        # frames per batch: their regions and two spectra within the batch budget
        per_frame = len(self.y0) * len(self.x0) * (
            4 * (self.tile + 2 * self.search) ** 2 + 16 * n * (n // 2 + 1))
        self._batch = int(max(1, min(16, _BATCH_BYTES // max(per_frame, 1))))

    def _layout(self, block: int, overlap: bool = True) -> None:
        """Blocks, tiles, search and FFT size for ``block`` x ``block`` block means."""
        p = self.params
        h, w = self.shape
        self.block = block
        hb, wb = h // block, w // block
        cell = self.cell_size_px / block
        self.tile = int(max(4, min(round(p.tile_cells * cell), hb, wb)))
        self.search = int(max(2, math.ceil(p.search_cells * cell)))
        step = self.tile / 2 if overlap else self.tile
        self.y0 = _starts(hb, self.tile, step)
        self.x0 = _starts(wb, self.tile, step)
        self.nfft = sfft.next_fast_len(self.tile + 2 * self.search, real=True)

    def _bytes(self) -> int:
        n = self.nfft
        return len(self.y0) * len(self.x0) * n * (n // 2 + 1) * 8

    @property
    def nbytes(self) -> int:
        """Memory held between chunks (the tiles' summed cross-spectra), bytes."""
        return int(self._sum.nbytes)

    @property
    def full(self) -> bool:
        """True once ``params.pairs`` pairs are in: more frames add nothing."""
        return self.n_pairs >= self.params.pairs

    def add(self, foreground: np.ndarray, frame_index: np.ndarray) -> None:
        """Add the consecutive pairs of one chunk (and the pair across from the last chunk).

        Parameters
        ----------
        foreground : (n, H, W) float ndarray
            Background-subtracted frames, cell signal away from 0.
        frame_index : (n,) int ndarray
            Input frame index of each frame; a pair's displacement is divided by
            its index difference, and only pairs at the most common one are kept.
        """
        foreground = np.asarray(foreground)
        index = np.asarray(frame_index, np.int64)
        if foreground.ndim != 3 or foreground.shape[1:] != tuple(self.shape):
            raise RbcVisionError(f"foreground must be (n, {self.shape[0]}, {self.shape[1]}), "
                                 f"got shape {foreground.shape}")
        if len(index) != len(foreground):
            raise RbcVisionError(f"frame_index has {len(index)} entries for "
                                 f"{len(foreground)} frames")
        k = self._batch   # bounded memory per batch
        for start in range(0, len(foreground), k):
            if self.full:
                return
            self._add_batch(foreground[start:start + k], index[start:start + k])

    def _add_batch(self, fg: np.ndarray, index: np.ndarray) -> None:
        small = _blocks(fg, self.block)
        signal = self._has_signal(small)
        region, template, energy = self._spectra(small, signal)
        prev = self._last
        for k in range(len(small)):
            if prev is not None and prev[1] is not None and region[k] is not None \
                    and not self.full:
                dt = int(index[k] - prev[0])
                if dt > 0:
                    self._add_pair(prev[1], region[k], prev[2], dt)
            prev = (int(index[k]), template[k], energy[k])
        self._last = prev

    def _add_pair(self, template: np.ndarray, region: np.ndarray, energy: np.ndarray,
                  dt: int) -> None:
        if self._step is None:
            self._step = dt
        elif dt != self._step:   # another frame step would blur the sum: keep the first
            return
        self._sum += np.conj(template) * region
        self._energy += energy
        self.n_pairs += 1

    def _has_signal(self, small: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: which block-averaged frames hold cells."""
        flat = small.reshape(len(small), -1)
        if self.noise is not None and math.isfinite(self.noise) and self.noise > 0:
            sigma = np.full(len(small), self.noise / self.block)
        else:
            med = np.median(flat, axis=1, keepdims=True)
            sigma = _MAD * np.median(np.abs(flat - med), axis=1)
        return (np.abs(flat) > 6.0 * sigma[:, None] + 1e-12).sum(axis=1) >= self._min_blocks

    def _spectra(self, small: np.ndarray, signal: np.ndarray):
        """Each frame's tile regions' and templates' spectra and the templates' sums of
        squares (None where the frame has no signal)."""
        m, t, n = self.search, self.tile, self.nfft
        keep = np.flatnonzero(signal)
        region = [None] * len(small)
        template = [None] * len(small)
        energy = [None] * len(small)
        if len(keep) == 0:
            return region, template, energy
        pad = np.pad(small[keep], ((0, 0), (m, m), (m, m)))
        win = sliding_window_view(pad, (t + 2 * m, t + 2 * m), axis=(1, 2))
        reg = win[:, self.y0[:, None], self.x0[None, :]]     # (k, ny, nx, t + 2m, t + 2m)
        tpl = reg[..., m:m + t, m:m + t]
        fr = sfft.rfft2(reg, s=(n, n), axes=(-2, -1), workers=1)
        ft = sfft.rfft2(tpl, s=(n, n), axes=(-2, -1), workers=1)
        en = np.einsum("kyxij,kyxij->kyx", tpl, tpl, dtype=np.float64)
        for i, k in enumerate(keep):
            region[k], template[k], energy[k] = fr[i], ft[i], en[i]
        return region, template, energy

    def result(self) -> VelocityField:
        """The field from the pairs so far (zero and unmeasured if there were none)."""
        b, t, m = self.block, self.tile, self.search
        xc = (self.x0 + (t - 1) / 2) * b + (b - 1) / 2
        yc = (self.y0 + (t - 1) / 2) * b + (b - 1) / 2
        shape = (len(yc), len(xc))
        if self.n_pairs == 0:
            zero = np.zeros(shape)
            return VelocityField(xc, yc, zero, zero.copy(), np.zeros(shape, bool), 0,
                                 float(t * b), float(m * b))
        step = self._step
        planes = sfft.irfft2(self._sum, s=(self.nfft, self.nfft), axes=(-2, -1),
                             workers=1)[..., :2 * m + 1, :2 * m + 1]
        dy, dx, peak, edge = _peaks(planes)
        match = peak / np.maximum(self._energy, 1e-30)
        good = (match >= self.params.min_match) & ~edge
        # a corner tile may depart from its few neighbours by a quarter cell at most
        far = 0.25 * self.cell_size_px / b
        good &= ~_outliers(dx, dy, good, self.params.outlier_threshold, far)
        dx, dy = (dx - m) * b / step, (dy - m) * b / step
        vx, vy = _fill(dx, good), _fill(dy, good)
        if self.params.smooth:
            vx, vy = _plane_smooth(vx, good), _plane_smooth(vy, good)
        return VelocityField(xc, yc, vx, vy, good, self.n_pairs, float(t * b), float(m * b),
                             int((edge & (match >= self.params.min_match)).sum()))


def _starts(n: int, tile: int, step: float) -> np.ndarray:
    """Tile origins along an axis of ``n`` pixels, about ``step`` apart, covering it."""
    if n <= tile:
        return np.zeros(1, np.int64)
    count = int(math.ceil((n - tile) / step)) + 1
    return np.round(np.linspace(0, n - tile, count)).astype(np.int64)


def _blocks(fg: np.ndarray, b: int) -> np.ndarray:
    """``(n, H // b, W // b)`` float32 block means (the remainder rows/columns dropped)."""
    fg = np.asarray(fg, np.float32)
    if b == 1:
        return fg
    n, h, w = fg.shape
    hb, wb = h // b, w // b
    return fg[:, :hb * b, :wb * b].reshape(n, hb, b, wb, b).mean(axis=(2, 4))


def _peaks(planes: np.ndarray):
    """Sub-pixel peak (row, column), its height and whether it sits on the edge.

    ``planes`` (ny, nx, L, L): the summed correlation per tile, lag ``m`` at index ``m``.
    """
    ny, nx, L, _ = planes.shape
    flat = planes.reshape(ny, nx, -1)
    k = np.argmax(flat, axis=-1)
    r, c = np.divmod(k, L)
    peak = np.take_along_axis(flat, k[..., None], axis=-1)[..., 0]
    edge = (r == 0) | (r == L - 1) | (c == 0) | (c == L - 1)
    rr, cc = np.clip(r, 1, L - 2), np.clip(c, 1, L - 2)
    jj, ii = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")

    def vertex(a, b0, b1):
        den = a - 2 * b0 + b1
        with np.errstate(invalid="ignore", divide="ignore"):
            off = np.where(den < 0, 0.5 * (a - b1) / den, 0.0)
        return np.clip(off, -0.5, 0.5)

    p0 = planes[jj, ii, rr, cc]
    dr = vertex(planes[jj, ii, rr - 1, cc], p0, planes[jj, ii, rr + 1, cc])
    dc = vertex(planes[jj, ii, rr, cc - 1], p0, planes[jj, ii, rr, cc + 1])
    return r + dr, c + dc, peak, edge


#: offsets (row, column) of a tile's 3x3 neighbourhood: the 8 neighbours, then itself
_OFFSETS = np.array([(dj, di) for dj in (-1, 0, 1) for di in (-1, 0, 1) if dj or di]
                    + [(0, 0)], float)


def _neighbourhood(a: np.ndarray, fill) -> np.ndarray:
    """``(ny, nx, 9)``: each cell's 8 neighbours (``fill`` off the grid), then itself."""
    p = np.pad(a, 1, constant_values=fill)
    ny, nx = a.shape
    return np.stack([p[1 + int(dj):1 + int(dj) + ny, 1 + int(di):1 + int(di) + nx]
                     for dj, di in _OFFSETS], axis=-1)


def _planes(vals: np.ndarray, w: np.ndarray):
    """Weighted least-squares planes over each 3x3 neighbourhood.

    ``vals``, ``w`` (ny, nx, 9) as :func:`_neighbourhood` orders them. Returns the
    (ny, nx, 3) coefficients (value at the centre, slope per row, per column) and
    where they are determined (weights on at least three non-collinear tiles).
    """
    basis = np.c_[np.ones(len(_OFFSETS)), _OFFSETS]                 # (9, 3)
    a = np.einsum("yxk,kp,kq->yxpq", w, basis, basis)
    rhs = np.einsum("yxk,kp,yxk->yxp", w, basis, vals)
    ok = np.linalg.det(a) > 1e-6
    coef = np.zeros(vals.shape[:2] + (3,))
    if ok.any():
        coef[ok] = np.linalg.solve(a[ok], rhs[ok][..., None])[..., 0]
    return coef, ok


def _outliers(dx: np.ndarray, dy: np.ndarray, good: np.ndarray, threshold: float,
              far: float, eps: float = 0.1) -> np.ndarray:
    """Normalised residual test against a plane through the measured neighbours.

    The normalised median test (Westerweel & Scarano 2005) compares a tile with the
    median of its neighbours, which a gradient biases at the border of the grid (a
    top-row tile of a shear: five neighbours, three of them a row further in). Here
    the reference is a plane fitted to the measured neighbours (refitted once without
    those far from it), exact for a linear field; the residual is normalised by the
    neighbours' median residual from that plane plus ``eps`` (block px, the noise
    floor). That needs four measured neighbours; a tile with two or three (a corner,
    where cells leave the view and the peak may be another cell's) is an outlier when
    it departs from their median by more than ``far`` (block px); with fewer it is kept.
    """
    bad = np.zeros(dx.shape, bool)
    w = _neighbourhood(good.astype(float), 0.0)
    w[..., -1] = 0.0                                   # the tile itself is on trial
    enough = (w.sum(-1) >= 4) & good
    basis = np.c_[np.ones(len(_OFFSETS)), _OFFSETS]
    for d in (dx, dy):
        vals = _neighbourhood(d, 0.0)
        wk = w
        for _ in range(2):
            coef, ok = _planes(vals, wk)
            res = np.abs(vals - coef @ basis.T)
            with np.errstate(all="ignore"), _quiet_nan():
                typical = np.nanmedian(np.where(wk[..., :-1] > 0, res[..., :-1], np.nan), -1)
            wk = w * (res <= threshold * (np.nan_to_num(typical)[..., None] + eps))
        bad |= enough & ok & (res[..., -1] / (np.nan_to_num(typical) + eps) > threshold)
        few = good & ~enough & (w.sum(-1) >= 2)
        with np.errstate(all="ignore"), _quiet_nan():
            med = np.nanmedian(np.where(w[..., :-1] > 0, vals[..., :-1], np.nan), -1)
        bad |= few & (np.abs(d - np.nan_to_num(med)) > far)
    return bad


def _fill(v: np.ndarray, good: np.ndarray) -> np.ndarray:
    """``v`` with unmeasured tiles set to the median of measured or filled neighbours,
    grown ring by ring; tiles no ring reaches take the median of all measured ones."""
    out = np.where(good, v, np.nan)
    known = good.copy()
    if not known.any():
        return np.zeros_like(v)
    while not known.all():
        nb = np.where(_neighbourhood(known, False)[..., :-1],
                      _neighbourhood(out, np.nan)[..., :-1], np.nan)
        with _quiet_nan():
            med = np.nanmedian(nb, axis=-1)
        new = ~known & np.isfinite(med)
        if not new.any():
            break
        out[new] = med[new]
        known |= new
    out[~known] = np.median(v[good])
    return out


def _plane_smooth(v: np.ndarray, good: np.ndarray) -> np.ndarray:
    """Each tile replaced by a least-squares plane through its measured 3x3 neighbourhood
    (itself included); where those do not fix a plane, their mean; where none is
    measured, unchanged."""
    w = _neighbourhood(good.astype(float), 0.0)
    vals = _neighbourhood(v, 0.0)
    coef, ok = _planes(vals, w)
    out = v.copy()
    out[ok] = coef[ok, 0]
    total = w.sum(-1)
    mean = ~ok & (total > 0)
    out[mean] = (w * vals).sum(-1)[mean] / total[mean]
    return out


class _quiet_nan:
    """Silence numpy's all-NaN slice warnings (expected: tiles without neighbours)."""

    def __enter__(self):
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)


def motion_notes(field: VelocityField) -> list[str]:
    """The summary's notes about a chamber's velocity field (none when all is well).

    Parameters
    ----------
    field : VelocityField
        The recording's field.

    Returns
    -------
    list of str
        Nothing measured; tiles whose peak sat at the search limit.
    """
    notes = []
    if not field.ok:
        notes.append("no velocity field measured (no frame pair with cells, or no peak "
                     "within the search): cells outside channels linked without a motion "
                     "prediction")
    if field.at_limit:
        notes.append(f"{field.at_limit} tiles of the velocity field peak at the edge of the "
                f"search ({field.search_px:.0f} px/frame): cells there may move further "
                "per frame than searched and their tracks break (record at a higher frame "
                "rate)")
    return notes


def estimate_motion(foreground: np.ndarray, *, cell_size_px: float, frame_index=None,
                    params: MotionParams = MotionParams(),
                    noise: float | None = None) -> VelocityField:
    """Velocity field of consecutive foreground frames (one call: :class:`MotionEstimator`).

    Parameters
    ----------
    foreground : (n, H, W) float ndarray
        Background-subtracted frames, cell signal away from 0, ~0 elsewhere.
    cell_size_px : float
        Typical cell size (px, > 0).
    frame_index : (n,) int array, optional
        Input index of each frame (default ``0..n-1``).
    params : MotionParams
        Tiles, search range, pairs and tests.
    noise : float, optional
        Per-pixel noise of the foreground (default: each frame's robust spread).

    Returns
    -------
    VelocityField
        Displacement per input frame on the tiles' grid.
    """
    foreground = np.asarray(foreground)
    if foreground.ndim != 3:
        raise RbcVisionError(f"foreground must be (n, H, W), got shape {foreground.shape}")
    if frame_index is None:
        frame_index = np.arange(len(foreground))
    est = MotionEstimator(foreground.shape[1:], cell_size_px, params, noise)
    est.add(foreground, np.asarray(frame_index))
    return est.result()
