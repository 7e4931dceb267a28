"""Outlines to bright-field microscope frames.

A frame is built in three steps, all whole-array operations:

1. **Coverage** (:func:`rasterise`): the fraction of each pixel inside the
   outlines, from a supersampled ``cv2.fillPoly`` with sub-pixel vertices
   (``shift``) averaged back to pixels. Motion blur averages the coverage of
   sub-steps spread over the exposure.
2. **Modulation** (:func:`modulation`, ``image_model="kernel"``, the default; the
   ``wave`` model of :mod:`~rbcvision.render.imaging` replaces this step by cells
   as absorbing phase objects under partially coherent bright-field optics, with
   the presets of :data:`OPTICS_PRESETS`): how much each pixel is darkened,
   ``contrast * cov`` (absorbing interior; each cell's coverage weighted by its
   own darkness factor) plus ``halo * (G_a * cov - G_2a * cov)``, a difference
   of Gaussians that darkens a rim just inside the edge and brightens a halo
   just outside, all seen through a Gaussian PSF; optionally an oblique
   ``relief`` (directional derivative) darkening one side of every edge.
3. **Camera** (:class:`Microscope`): ``I = B(x, y, t) (1 - M)`` with an
   illumination gradient, vignetting, a smooth uneven pattern and slow drift in
   ``B``, static walls and dust in ``M``, shot noise (Gaussian with variance
   ``I / photons``, the large-count limit of Poisson) plus read noise (one
   normal draw serves both, taken from a pre-drawn bank for speed), quantised
   to 8, 12 (in uint16) or 16 bit, or kept as float32.

Units: pixels and seconds; intensities are fractions of the camera's full scale.

One module a little over 600 lines on purpose: :class:`Optics` (the documented
settings of both image models, a third of it) and the :class:`Microscope` that
reads them are one concept; the wave model's physics is in ``imaging.py``, the
named presets in ``presets.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import RbcVisionError
from .imaging import (
    THICKNESS_PROFILES,
    aperture_fraction,
    image_change,
    thickness_patches,
    transfer_functions,
)

_SHIFT = 8  # fractional bits of fillPoly vertices: 1/256 sub-pixel
BIT_DEPTHS = (8, 12, 16, 32)
_BANK_FRAMES = 16  # frames of pre-drawn noise (see Microscope._unit_noise)
IMAGE_MODELS = ("kernel", "wave")
_WAVE_RANGES = (("um_per_px", 1e-3, 100.0), ("wavelength_um", 0.3, 1.2),
                ("medium_index", 1.0, 2.0), ("na_objective", 0.05, 1.5),
                ("na_condenser", 0.0, 1.5), ("defocus_um", -50.0, 50.0),
                ("tilt_na", 0.0, 1.5), ("tilt_angle_deg", -360.0, 360.0),
                ("thickness_um", 0.0, 10.0), ("index_contrast", -0.5, 0.5),
                ("absorption_per_um", 0.0, 10.0), ("vignetting", 0.0, 0.9),
                ("illumination_sd", 0.0, 0.5), ("illumination_scale_px", 1.0, 1e4))


@dataclass(frozen=True)
class Optics:
    """Bright-field optics and camera of a synthetic recording (pixels, seconds)."""

    background: float = 0.55
    """Mean background level, fraction of the camera's full scale."""
    contrast: float = 0.12
    """Darkening of a cell's interior, fraction of the local background."""
    halo: float = 0.7
    """Strength of the edge ring: dark rim inside, bright halo outside (negative:
    the other side of focus, a bright rim inside and a dark ring outside)."""
    halo_px: float = 1.2
    """Width (sigma) of the rim; the halo's outer Gaussian is twice as wide."""
    blur_px: float = 0.9
    """Gaussian PSF sigma (defocus widens it)."""
    contrast_sd: float = 0.1
    """Relative spread of the cells' darkness (hemoglobin, thickness): each cell
    keeps one factor ``1 + contrast_sd N(0, 1)`` (clipped to 0.5-1.5)."""
    relief: float = 0.0
    """Oblique-illumination relief: one side of each edge darker, the other
    brighter (the directional derivative of the blurred coverage, per pixel)."""
    relief_angle_deg: float = 225.0
    """Direction the relief darkens towards, degrees from +x (225 = upper left)."""
    membrane: float = 0.0
    """Darkening (about its peak) of a band just inside each cell's own outline. The
    halo, drawn on the summed coverage, shows nothing where adhering cells touch;
    this line does (as membranes in contact often do). 0 = contacts invisible."""
    membrane_px: float = 0.7
    """Width (sigma) of the membrane band."""
    gradient: float = 0.08
    """Relative illumination change across the image diagonal (linear ramp)."""
    gradient_angle_deg: float = 30.0
    """Direction of the illumination ramp, degrees from +x."""
    drift: float = 0.02
    """Relative amplitude of the slow illumination drift (sinusoid in time)."""
    drift_period_s: float = 20.0
    """Period of the drift."""
    wall_contrast: float = 0.35
    """Darkening of the channel walls."""
    dust: int = 8
    """Stationary dust specks in the view."""
    dust_contrast: float = 0.12
    """Darkening at a speck's centre."""
    dust_px: float = 1.5
    """Radius of a speck."""
    noise: float = 0.008
    """Read noise sigma, fraction of full scale."""
    photons: float = 5000.0
    """Photo-electrons at full scale, for shot noise; 0 = no shot noise."""
    exact_poisson: bool = False
    """Draw shot noise from the Poisson law itself (slower; matters below ~20
    electrons per pixel) instead of its Gaussian large-count limit."""
    bit_depth: int = 8
    """8 (uint8), 12 (uint16, 0-4095), 16 (uint16) or 32 (float32, full scale = 1)."""
    exposure_s: float = 0.0
    """Exposure time; a cell moving during it is motion-blurred. 0 = instantaneous."""
    supersample: int = 4
    """Sub-pixels per pixel side in the coverage rasteriser."""
    substep_px: float = 0.5
    """Largest motion between motion-blur sub-steps."""
    max_substeps: int = 24
    """Cap on the motion-blur sub-steps."""
    image_model: str = "kernel"
    """How cells become an image: ``kernel`` (the empirical absorbing interior, halo
    and relief above) or ``wave`` (absorbing phase objects imaged by partially
    coherent bright-field optics: the fields below; see
    :mod:`~rbcvision.render.imaging`)."""
    um_per_px: float = 0.25
    """Pixel size the ``wave`` model converts micrometres with (a
    :class:`Microscope` given ``um_per_px`` uses that instead)."""
    wavelength_um: float = 0.55
    """Illumination wavelength in vacuum, um (0.3-1.2)."""
    medium_index: float = 1.335
    """Refractive index of the medium around the cells (1-2)."""
    na_objective: float = 0.5
    """Objective numerical aperture (0.05-1.5): the pupil cut-off ``NA / lambda``."""
    na_condenser: float = 0.3
    """Condenser numerical aperture (0 = coherent, up to ``na_objective - tilt_na``):
    the spread of illumination directions; larger damps halos and defocus rings."""
    defocus_um: float = 0.0
    """Focal plane minus the cell's mid-plane along the light, um (-50-50): > 0 the
    objective focuses past the cell ("above" on an upright microscope)."""
    tilt_na: float = 0.0
    """Oblique illumination: the condenser's centre shifted off axis, in NA (0 = none,
    up to ``na_objective - na_condenser``); one side of each cell bright, one dark."""
    tilt_angle_deg: float = 0.0
    """Direction of that shift in the image, degrees from +x (+y down)."""
    thickness_um: float = 2.0
    """Peak thickness of a cell, um (0-10)."""
    thickness_profile: str = "dome"
    """``dome`` (convex: parachutes, slippers) or ``discocyte`` (biconcave, Evans-Fung)."""
    index_contrast: float = 0.06
    """Refractive index of the cell's haemoglobin solution minus the medium's (-0.5-0.5)."""
    absorption_per_um: float = 0.065
    """Intensity absorption coefficient of the cell at the wavelength, 1/um (natural
    log; ~0.065 for 33 g/dL haemoglobin at 550 nm, ~8x at 415 nm)."""
    refraction: bool = True
    """Lose the light that a cell's phase gradient turns out of the objective's
    aperture (ray optics; dark edges even in focus). False: the first-order model alone."""
    vignetting: float = 0.0
    """Fraction of the light lost at the image corners (quadratic in the distance
    from the centre), 0-0.9."""
    illumination_sd: float = 0.0
    """Relative spread of a smooth random illumination pattern (uneven lamp, dirty
    optics), 0-0.5; drawn once per view."""
    illumination_scale_px: float = 80.0
    """Correlation length (Gaussian sigma) of that pattern, pixels."""

    def __post_init__(self):
        if self.bit_depth not in BIT_DEPTHS:
            raise RbcVisionError(f"optics.bit_depth must be one of {BIT_DEPTHS}, "
                                 f"got {self.bit_depth}")
        if not 0 < self.background < 1:
            raise RbcVisionError(f"optics.background must lie in (0, 1), got {self.background}")
        if not (math.isfinite(self.halo) and abs(self.halo) <= 5):
            raise RbcVisionError(f"optics.halo must lie in [-5, 5], got {self.halo!r}")
        for name in ("contrast", "contrast_sd", "relief", "membrane", "membrane_px",
                     "halo_px", "blur_px",
                     "gradient", "drift",
                     "wall_contrast", "dust_contrast", "dust_px", "noise", "photons",
                     "exposure_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise RbcVisionError(f"optics.{name} must be a finite number >= 0, got {v!r}")
        if self.drift_period_s <= 0:
            raise RbcVisionError(f"optics.drift_period_s must be > 0, got {self.drift_period_s}")
        if self.dust < 0:
            raise RbcVisionError(f"optics.dust must be >= 0, got {self.dust}")
        if not 1 <= self.supersample <= 16:
            raise RbcVisionError(f"optics.supersample must lie in 1..16, got {self.supersample}")
        if self.substep_px <= 0 or self.max_substeps < 1:
            raise RbcVisionError("optics.substep_px must be > 0 and max_substeps >= 1")
        self._validate_wave()

    def _validate_wave(self):
        if self.image_model not in IMAGE_MODELS:
            raise RbcVisionError(f"optics.image_model must be one of {IMAGE_MODELS}, "
                                 f"got {self.image_model!r}")
        if self.thickness_profile not in THICKNESS_PROFILES:
            raise RbcVisionError(f"optics.thickness_profile must be one of "
                                 f"{THICKNESS_PROFILES}, got {self.thickness_profile!r}")
        for name, lo, hi in _WAVE_RANGES:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise RbcVisionError(f"optics.{name} must lie in [{lo}, {hi}], got {v!r}")
        if self.na_objective > self.medium_index:
            raise RbcVisionError(f"optics.na_objective ({self.na_objective}) cannot exceed "
                                 f"the medium's index ({self.medium_index})")
        if self.na_condenser + self.tilt_na > self.na_objective + 1e-9:
            raise RbcVisionError(
                f"optics.na_condenser + tilt_na ({self.na_condenser} + {self.tilt_na}) must "
                f"not exceed na_objective ({self.na_objective}): bright field needs the "
                f"condenser's cone inside the objective's; lower one of them")

    @property
    def full_scale(self) -> float:
        """Largest pixel value of the output dtype (1.0 for float32)."""
        return {8: 255.0, 12: 4095.0, 16: 65535.0, 32: 1.0}[self.bit_depth]

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(np.float32 if self.bit_depth == 32 else
                        np.uint8 if self.bit_depth == 8 else np.uint16)


# ---------------------------------------------------------------------------
# coverage
# ---------------------------------------------------------------------------
def _inset_all(outlines, d: float):
    """Move every vertex of each closed polygon ``d`` inwards along its normal.

    Returns the moved vertices of all polygons concatenated, ``(sum K, 2)``, and
    the start index of each polygon in it.
    """
    sizes = np.array([len(o) for o in outlines])
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    xy = np.concatenate([np.asarray(o, float) for o in outlines])
    first = np.repeat(starts, sizes)
    k = np.repeat(sizes, sizes)
    local = np.arange(len(xy)) - first
    nxt = xy[first + (local + 1) % k]
    t = nxt - xy[first + (local - 1) % k]
    n = np.stack([-t[:, 1], t[:, 0]], 1)  # left of the walking direction
    n /= np.maximum(np.hypot(n[:, 0], n[:, 1]), 1e-12)[:, None]
    area2 = np.add.reduceat(xy[:, 0] * nxt[:, 1] - nxt[:, 0] * xy[:, 1], starts)
    side = np.where(area2 > 0, d, -d)  # the left is inside for counter-clockwise
    return xy + np.repeat(side, sizes)[:, None] * n, starts


def rasterise(outlines, shape, *, supersample: int = 4, motion_px=None,
              substep_px: float = 0.5, max_substeps: int = 24, weights=None) -> np.ndarray:
    """Area coverage of closed outlines on the pixel grid.

    Parameters
    ----------
    outlines : sequence of (K, 2) ndarray
        Polygons of ``(x, y)`` in pixels (pixel centres at integers). They may
        leave the image; overlapping outlines add up (clipped at 1).
    shape : (int, int)
        ``(H, W)`` of the image.
    supersample : int
        Sub-pixels per pixel side.
    motion_px : (N, 2) array_like, optional
        Displacement of each outline during the exposure; the coverage is the
        mean over sub-steps centred on the given position.
    substep_px, max_substeps : float, int
        Sub-step spacing and cap for ``motion_px``.
    weights : (N,) array_like, optional
        Multiply each outline's coverage (e.g. per-cell optical density).

    Returns
    -------
    (H, W) float32
        Coverage in ``[0, 1]`` (times the weights, clipped at the largest weight).

    Notes
    -----
    ``cv2.fillPoly`` fills every sub-pixel its edges touch, which grows a shape
    by about half a sub-pixel (measured: 0.5-0.6 on discs); the vertices are
    moved that far inwards first so areas and lengths are unbiased. Parts
    thinner than a sub-pixel are therefore not drawn faithfully.
    """
    h, w = int(shape[0]), int(shape[1])
    out = np.zeros((h, w), np.float32)
    if len(outlines) == 0:
        return out
    for y0, x0, cov in coverage_patches(outlines, shape, supersample=supersample,
                                        motion_px=motion_px, substep_px=substep_px,
                                        max_substeps=max_substeps, weights=weights):
        out[y0:y0 + cov.shape[0], x0:x0 + cov.shape[1]] += cov
    wmax = 1.0 if weights is None or not len(weights) else float(np.max(weights))
    np.minimum(out, max(1.0, wmax), out=out)
    return out


def coverage_patches(outlines, shape, *, supersample: int = 4, motion_px=None,
                     substep_px: float = 0.5, max_substeps: int = 24, weights=None,
                     margin_px: int = 0):
    """Coverage of each outline on its own patch of the image (see :func:`rasterise`).

    Yields
    ------
    y0, x0 : int
        Top-left pixel of the patch.
    cov : (h, w) float32
        The outline's (weighted, motion-averaged) coverage; the patch holds the
        outline plus ``margin_px`` pixels around it, clipped to the image.
    """
    h, w = int(shape[0]), int(shape[1])
    if len(outlines) == 0:
        return
    ss = int(supersample)
    motion = (np.zeros((len(outlines), 2)) if motion_px is None
              else np.asarray(motion_px, float).reshape(len(outlines), 2))
    n_sub = np.clip(np.ceil(np.hypot(motion[:, 0], motion[:, 1]) / substep_px),
                    1, max_substeps).astype(int)
    wts = np.ones(len(outlines)) if weights is None else np.asarray(weights, float)
    xy_all, starts = _inset_all(outlines, 0.5 / ss)
    lo = np.minimum.reduceat(xy_all, starts) - np.abs(motion) / 2 - 1 - margin_px
    hi = np.maximum.reduceat(xy_all, starts) + np.abs(motion) / 2 + 1 + margin_px
    lo = np.maximum(np.floor(lo).astype(int), 0)
    hi = np.minimum(np.ceil(hi).astype(int), (w - 1, h - 1))
    ends = np.append(starts[1:], len(xy_all))
    for i in range(len(outlines)):
        (x0, y0), (x1, y1) = lo[i], hi[i]
        if x1 < x0 or y1 < y0:
            continue
        ph, pw = y1 - y0 + 1, x1 - x0 + 1
        # sub-pixel centres at integers: X = (x - x0 + 0.5) ss - 0.5
        base = (xy_all[starts[i]:ends[i]] - (x0 - 0.5, y0 - 0.5)) * ss - 0.5
        u = (np.arange(n_sub[i]) + 0.5) / n_sub[i] - 0.5
        shifts = u[:, None] * motion[i][None, :]
        buf = np.zeros((ph * ss, pw * ss), np.uint8)
        acc = None if n_sub[i] == 1 else np.zeros(buf.shape, np.float32)
        for sh in shifts:
            pts = np.round((base + sh * ss) * (1 << _SHIFT)).astype(np.int32)
            if acc is not None:
                buf[:] = 0
            cv2.fillPoly(buf, [pts], 1, lineType=cv2.LINE_8, shift=_SHIFT)
            if acc is not None:
                acc += buf
        acc = buf.astype(np.float32) if acc is None else acc
        # INTER_AREA on an exact integer factor is the block mean
        cov = cv2.resize(acc, (pw, ph), interpolation=cv2.INTER_AREA)
        yield int(y0), int(x0), cov * np.float32(wts[i] / n_sub[i])


# ---------------------------------------------------------------------------
# optics
# ---------------------------------------------------------------------------
def _blur(img: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0:
        return img
    return cv2.GaussianBlur(img, (0, 0), sigmaX=sigma, sigmaY=sigma,
                            borderType=cv2.BORDER_REPLICATE)


def modulation(cov: np.ndarray, *, contrast: float, halo: float, halo_px: float,
               blur_px: float, relief: float = 0.0,
               relief_angle_deg: float = 225.0) -> np.ndarray:
    """Darkening ``M`` (H, W) float32 of objects of coverage ``cov`` seen through the optics.

    ``M = G_psf * (contrast cov + halo (G_a * cov - G_2a * cov))
    + relief d/du (G_psf * cov)``; the Gaussians compose, so it costs three blurs of
    ``cov`` (and a Sobel filter with relief); ``u`` is the unit vector of
    ``relief_angle_deg``, so the side of an edge facing ``u`` is darkened.
    """
    blurred = _blur(cov, blur_px)
    m = blurred * np.float32(contrast)
    if relief > 0:
        a = math.radians(relief_angle_deg)
        gx = cv2.Sobel(blurred, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
        gy = cv2.Sobel(blurred, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
        # coverage falls outwards: -grad points out, so -grad . u > 0 on the u side
        m -= np.float32(relief) * (gx * np.float32(math.cos(a)) + gy * np.float32(math.sin(a)))
    if halo != 0 and halo_px > 0:
        sa = math.hypot(halo_px, blur_px)
        sb = math.hypot(2 * halo_px, blur_px)
        m += np.float32(halo) * (_blur(cov, sa) - _blur(cov, sb))
    return m


def membrane_band(cov: np.ndarray, width_px: float, blur_px: float) -> np.ndarray:
    """A band just inside one object's outline, about 1 at its peak, through the PSF.

    ``4 cov (1 - G * cov / max)``: 0 outside and deep inside, largest at the edge.
    Not linear in ``cov``, so it is computed per cell: where two cells touch, both
    bands stay (a line) instead of cancelling as the halo does.
    """
    top = float(cov.max())
    if top <= 0:
        return np.zeros_like(cov)
    band = cov * (1.0 - _blur(cov, max(width_px, 0.3)) * np.float32(1.0 / top))
    return _blur(band * np.float32(4.0 / top), blur_px)


class Microscope:
    """The static parts of a view (illumination, walls, dust) and a camera.

    Parameters
    ----------
    shape : (int, int)
        ``(H, W)`` of the frames.
    optics : Optics
    walls : sequence of (K, 2) ndarray
        Wall polygons in pixels (drawn dark, with the same halo as cells).
    stuck : sequence of (K, 2) ndarray
        Outlines in pixels of cells or debris that never move: drawn like cells,
        into the static part of the view.
    rng : numpy.random.Generator
        Places the dust and draws the noise of every frame.
    um_per_px : float, optional
        Pixel size for the ``wave`` image model (default ``optics.um_per_px``).
    """

    def __init__(self, shape, *, optics: Optics, walls=(), rng: np.random.Generator,
                 stuck=(), um_per_px: float | None = None):
        self.shape = (int(shape[0]), int(shape[1]))
        self.optics = optics
        self.rng = rng
        self.um_per_px = float(optics.um_per_px if um_per_px is None else um_per_px)
        if not (math.isfinite(self.um_per_px) and self.um_per_px > 0):
            raise RbcVisionError(f"um_per_px must be > 0, got {um_per_px!r}")
        h, w = self.shape
        o = optics
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        a = math.radians(o.gradient_angle_deg)
        ramp = (xx - w / 2) * math.cos(a) + (yy - h / 2) * math.sin(a)
        self.illumination = (o.background * (1 + o.gradient * ramp / math.hypot(h, w))
                             ).astype(np.float32)
        if o.vignetting > 0:
            r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2
                                                                         + ((h - 1) / 2) ** 2)
            self.illumination *= (1 - np.float32(o.vignetting) * r2).astype(np.float32)
        if o.image_model == "wave":
            static = self._static_wave(walls, stuck)
        else:
            static = self._static_kernel(walls, stuck)
        if o.dust:
            static += self._dust(rng)
        if o.illumination_sd > 0:  # drawn last: the other draws keep their streams
            self.illumination *= self._uneven(rng)
        self.static = static
        self._noise_bank = None

    def _static_kernel(self, walls, stuck) -> np.ndarray:
        o = self.optics
        static = np.zeros(self.shape, np.float32)
        if len(walls):
            cov = rasterise(list(walls), self.shape, supersample=o.supersample)
            static += modulation(cov, contrast=o.wall_contrast, halo=o.halo,
                                 halo_px=o.halo_px, blur_px=o.blur_px)
        if len(stuck):
            cov = rasterise(list(stuck), self.shape, supersample=o.supersample)
            static += modulation(cov, contrast=o.contrast, halo=o.halo, halo_px=o.halo_px,
                                 blur_px=o.blur_px, relief=o.relief,
                                 relief_angle_deg=o.relief_angle_deg)
        return static

    def _static_wave(self, walls, stuck) -> np.ndarray:
        """Walls (absorbing bands) and stuck cells through the wave model, as ``M``."""
        o = self.optics
        if not len(walls) and not len(stuck):
            return np.zeros(self.shape, np.float32)
        dt, ph = self._cell_objects(stuck)
        if len(walls):
            dt -= rasterise(list(walls), self.shape, supersample=o.supersample) \
                * np.float32(o.wall_contrast)
        return -image_change(dt, ph, *self.transfer())

    def _uneven(self, rng) -> np.ndarray:
        """A smooth random illumination factor, mean 1, relative sd ``illumination_sd``."""
        o = self.optics
        z = _blur(rng.standard_normal(self.shape, dtype=np.float32), o.illumination_scale_px)
        z -= z.mean()
        sd = float(z.std())
        return 1 + np.float32(o.illumination_sd / sd if sd > 0 else 0.0) * z

    def transfer(self):
        """The wave model's absorption and phase transfer functions of this view's shape."""
        o = self.optics
        try:
            return transfer_functions(
                self.shape, um_per_px=self.um_per_px, wavelength_um=o.wavelength_um,
                medium_index=o.medium_index, na_objective=o.na_objective,
                na_condenser=o.na_condenser, defocus_um=o.defocus_um, tilt_na=o.tilt_na,
                tilt_angle_deg=o.tilt_angle_deg, blur_px=o.blur_px)
        except ValueError as exc:
            raise RbcVisionError(f"optics: {exc}") from None

    def _cell_objects(self, outlines, *, motion_px=None, density=None):
        """``exp(-mu h) - 1`` and the phase (rad) of cells, (H, W) float32 each."""
        o = self.optics
        dt = np.zeros(self.shape, np.float32)
        ph = np.zeros(self.shape, np.float32)
        if not len(outlines):
            return dt, ph
        mu_h = np.float32(o.absorption_per_um * o.thickness_um)
        k_h = np.float32(2 * math.pi * o.index_contrast * o.thickness_um / o.wavelength_um)
        for y0, x0, rel in thickness_patches(outlines, self.shape,
                                             profile=o.thickness_profile,
                                             supersample=o.supersample, motion_px=motion_px,
                                             substep_px=o.substep_px,
                                             max_substeps=o.max_substeps, weights=density,
                                             margin_px=1):
            sl = np.s_[y0:y0 + rel.shape[0], x0:x0 + rel.shape[1]]
            phase = k_h * rel
            if o.refraction:
                kept = aperture_fraction(phase, um_per_px=self.um_per_px,
                                         wavelength_um=o.wavelength_um,
                                         na_objective=o.na_objective,
                                         na_condenser=o.na_condenser, tilt_na=o.tilt_na,
                                         tilt_angle_deg=o.tilt_angle_deg)
                dt[sl] += np.exp(-mu_h * rel) * kept - 1
            else:
                dt[sl] += np.expm1(-mu_h * rel)
            ph[sl] += phase
        return dt, ph

    def _dust(self, rng) -> np.ndarray:
        o = self.optics
        h, w = self.shape
        centres = rng.uniform((0, 0), (w - 1, h - 1), size=(o.dust, 2))
        radii = o.dust_px * rng.uniform(0.6, 1.4, size=o.dust)
        t = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        circle = np.stack([np.cos(t), np.sin(t)], 1)
        specks = [c + r * circle for c, r in zip(centres, radii, strict=True)]
        cov = rasterise(specks, self.shape, supersample=o.supersample)
        return _blur(cov, max(o.blur_px, 0.5)) * np.float32(o.dust_contrast)

    def clean(self, outlines, *, t_s: float = 0.0, motion_px=None, density=None
              ) -> np.ndarray:
        """Noise-free intensity (H, W) float32, fraction of full scale.

        ``density``: per-outline darkness factors (see ``Optics.contrast_sd``).
        Outlines that overlap add their darkness (no clipping, unlike
        :func:`rasterise`): cells of a scene never overlap.
        """
        o = self.optics
        if o.image_model == "wave":
            dt, ph = self._cell_objects(outlines, motion_px=motion_px, density=density)
            m = self.static - image_change(dt, ph, *self.transfer())
            level = 1.0 + o.drift * math.sin(2 * math.pi * t_s / o.drift_period_s)
            return self.illumination * np.float32(level) * (1.0 - m)
        m = self.static.copy()
        # the modulation is linear in the coverage: each cell's patch is blurred alone,
        # with a margin past the widest Gaussian's reach (4 sigma, as cv2 truncates it)
        reach = int(math.ceil(4 * math.hypot(2 * o.halo_px if o.halo else 0.0,
                                             max(o.blur_px, o.membrane_px)))) + 2
        for y0, x0, cov in coverage_patches(outlines, self.shape, supersample=o.supersample,
                                            motion_px=motion_px, substep_px=o.substep_px,
                                            max_substeps=o.max_substeps, weights=density,
                                            margin_px=reach):
            patch = m[y0:y0 + cov.shape[0], x0:x0 + cov.shape[1]]
            patch += modulation(cov, contrast=o.contrast, halo=o.halo, halo_px=o.halo_px,
                                blur_px=o.blur_px, relief=o.relief,
                                relief_angle_deg=o.relief_angle_deg)
            if o.membrane > 0:
                patch += membrane_band(cov, o.membrane_px, o.blur_px) * np.float32(o.membrane)
        level = 1.0 + o.drift * math.sin(2 * math.pi * t_s / o.drift_period_s)
        return self.illumination * np.float32(level) * (1.0 - m)

    def frame(self, outlines, *, t_s: float = 0.0, motion_px=None, density=None
              ) -> np.ndarray:
        """One camera frame (H, W) in the dtype of ``optics.bit_depth``."""
        return self.expose(self.clean(outlines, t_s=t_s, motion_px=motion_px,
                                      density=density))

    def densities(self, n: int) -> np.ndarray:
        """``n`` per-cell darkness factors ``1 + contrast_sd N(0, 1)``, clipped to 0.5-1.5."""
        sd = self.optics.contrast_sd
        if sd == 0 or n == 0:
            return np.ones(n)
        return np.clip(1 + sd * self.rng.standard_normal(n), 0.5, 1.5)

    def _unit_noise(self, shape) -> np.ndarray:
        """Standard normal noise of ``shape``: a random window of a bank, random sign.

        Drawing 10^5 normals costs more than the rest of a frame, so a bank of
        ``_BANK_FRAMES`` frames is drawn once and each frame reads it from a random
        start: pixels stay independent within a frame and nearly so between frames.
        """
        n = int(np.prod(shape))
        if self._noise_bank is None or self._noise_bank.size < 2 * n:
            self._noise_bank = self.rng.standard_normal(_BANK_FRAMES * n, dtype=np.float32)
        start = int(self.rng.integers(0, self._noise_bank.size - n + 1))
        z = self._noise_bank[start:start + n].reshape(shape)
        return -z if self.rng.random() < 0.5 else z

    def expose(self, intensity: np.ndarray) -> np.ndarray:
        """Add shot and read noise to an intensity image and quantise it."""
        o = self.optics
        if o.exact_poisson and o.photons > 0:
            electrons = self.rng.poisson(np.maximum(intensity, 0) * o.photons)
            img = (electrons * (1.0 / o.photons)).astype(np.float32)
            img += np.float32(o.noise) * self._unit_noise(intensity.shape)
        else:
            var = np.float32(o.noise**2)
            if o.photons > 0:
                var = var + np.maximum(intensity, 0) * np.float32(1.0 / o.photons)
            img = intensity + np.sqrt(var) * self._unit_noise(intensity.shape)
        if o.bit_depth == 32:
            return img.astype(np.float32, copy=False)
        img *= np.float32(o.full_scale)
        np.clip(img, 0, o.full_scale, out=img)
        return np.rint(img).astype(o.dtype)


def render_frame(outlines, shape, *, optics: Optics | None = None, walls=(), seed: int = 0,
                 motion_px=None) -> np.ndarray:
    """One frame of outlines (pixels) with ``optics``; see :class:`Microscope`.

    Returns
    -------
    (H, W) ndarray of the dtype of ``optics.bit_depth``.
    """
    optics = optics or Optics()
    mic = Microscope(shape, optics=optics, walls=walls, rng=np.random.default_rng(seed))
    return mic.frame(outlines, motion_px=motion_px, density=mic.densities(len(outlines)))


# Named presets live in rbcvision.render.presets (re-exported here for old imports).
from .presets import OPTICS_PRESETS, optics_preset  # noqa: E402, F401
