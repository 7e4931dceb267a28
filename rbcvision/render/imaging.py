"""Partially coherent bright-field image formation of thin absorbing phase objects.

A cell is a thin specimen of thickness ``h(x, y)``: it transmits the intensity
fraction ``exp(-mu h)`` (haemoglobin absorption) and delays the wave by
``phi = 2 pi dn h / lambda`` (the refractive index of the haemoglobin solution
above the medium's). The microscope images it with a condenser (a uniform disc of
source directions, possibly shifted off axis) and a defocused objective pupil.
The image is linear in the object (the weak-object transfer, first order in the
scattered wave), with the absorption term taken on the intensity transmission so
that an in-focus absorber keeps its exact transmission:

``I = 1 + F^-1[ F[exp(-mu h) - 1] T_A + F[phi] T_P ]``

with the absorption and phase transfer functions ``T_A = (H(f) + H*(-f)) / 2``,
``T_P = i (H(f) - H*(-f))`` of the transmission cross-coefficient at zero
frequency, ``H(f) = sum_q S(q) P*(q) P(q + f) / sum_q S(q) |P(q)|^2`` (Streibl
1985), ``S`` the condenser's disc of directions and ``P`` the pupil
``circ(|q| <= NA / lambda) exp(i 2 pi z (sqrt((n / lambda)^2 - q^2) - n / lambda))``
at defocus ``z``. A symmetric source in focus gives ``T_P = 0`` (a phase object is
invisible) and defocus gives ``T_P ~ 2 sin(pi lambda z f^2 / n)`` damped by the
partial-coherence envelope; for small ``z`` that is the transport-of-intensity
equation ``I = 1 - (z lambda / 2 pi n) laplacian(phi)`` (Teague 1983). A shifted
source makes ``T_P`` odd in ``f``: relief.

Units: micrometres and cycles per micrometre inside, pixels at the edges.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np
import scipy.fft

_SHIFT = 8  # fractional bits of fillPoly vertices (as in optics.rasterise)
_SOURCE_POINTS = 16  # directions sampling a quarter of the condenser's disc (mirrored)
THICKNESS_PROFILES = ("dome", "discocyte")

# Evans & Fung (1972) discocyte thickness: h(r) ~ sqrt(1 - r^2) (C0 + C1 r^2 + C2 r^4),
# r the radius over the cell's; C in um for R = 3.91 um; only their ratios matter here
_EF = (0.81, 7.83, -4.39)
_EF_PEAK = max(math.sqrt(1 - r * r) * (_EF[0] + _EF[1] * r * r + _EF[2] * r**4)
               for r in np.linspace(0, 1, 2001))


def thickness_profile(u: np.ndarray, kind: str) -> np.ndarray:
    """Relative thickness (peak 1) at the inward distance ``u`` from the edge.

    Parameters
    ----------
    u : ndarray
        Distance from the outline over the largest distance in the cell, 0 at the
        edge, 1 at the most inward point (the centre of a disc).
    kind : {"dome", "discocyte"}
        ``dome``: ``sqrt(1 - r^2)`` with ``r = 1 - u`` (a deformed, convex cell:
        parachutes, slippers); ``discocyte``: the Evans-Fung biconcave profile
        (thick rim, dimpled centre; a resting cell seen face on).
    """
    r = 1.0 - np.clip(u, 0.0, 1.0)
    r2 = r * r
    dome = np.sqrt(np.maximum(1.0 - r2, 0.0))
    if kind == "dome":
        return dome
    return dome * (_EF[0] + _EF[1] * r2 + _EF[2] * r2 * r2) * (1.0 / _EF_PEAK)


def _inset(xy: np.ndarray, d: float) -> np.ndarray:
    """Move the vertices of one closed polygon ``d`` inwards along their normals."""
    nxt = np.concatenate([xy[1:], xy[:1]])
    t = nxt - np.concatenate([xy[-1:], xy[:-1]])
    n = np.stack([-t[:, 1], t[:, 0]], 1)
    n /= np.maximum(np.hypot(n[:, 0], n[:, 1]), 1e-12)[:, None]
    area2 = np.sum(xy[:, 0] * nxt[:, 1] - nxt[:, 0] * xy[:, 1])
    return xy + (d if area2 > 0 else -d) * n


def thickness_patches(outlines, shape, *, profile: str = "dome", supersample: int = 4,
                      motion_px=None, substep_px: float = 0.5, max_substeps: int = 24,
                      weights=None, margin_px: int = 0):
    """Relative thickness of each outline on its own patch of the image.

    Parameters
    ----------
    outlines : sequence of (K, 2) ndarray
        Closed polygons of ``(x, y)`` in pixels (pixel centres at integers).
    shape : (int, int)
        ``(H, W)`` of the image.
    profile : {"dome", "discocyte"}
        See :func:`thickness_profile`; the inward distance is measured from each
        outline on a supersampled grid.
    supersample, motion_px, substep_px, max_substeps, weights, margin_px
        As in :func:`rbcvision.render.optics.coverage_patches`; the motion is
        sampled to ``1 / supersample`` px.

    Yields
    ------
    y0, x0 : int
        Top-left pixel of the patch.
    h : (h, w) float32
        Pixel mean of the relative thickness (peak 1 times the outline's weight),
        averaged over the exposure's sub-steps.
    """
    h_img, w_img = int(shape[0]), int(shape[1])
    ss = int(supersample)
    n = len(outlines)
    motion = (np.zeros((n, 2)) if motion_px is None
              else np.asarray(motion_px, float).reshape(n, 2))
    wts = np.ones(n) if weights is None else np.asarray(weights, float)
    for i, xy in enumerate(outlines):
        xy = _inset(np.asarray(xy, float), 0.5 / ss)
        m = motion[i]
        # the cell is drawn whole on its own grid (not clipped at the border, so a
        # cell cut by the border keeps its thickness), with room for the motion
        pad = np.abs(m) / 2 + 2 + margin_px
        gx0, gy0 = np.floor(xy.min(0) - pad).astype(int)
        gx1, gy1 = np.ceil(xy.max(0) + pad).astype(int)
        if gx1 < 0 or gy1 < 0 or gx0 >= w_img or gy0 >= h_img:
            continue
        gw, gh = gx1 - gx0 + 1, gy1 - gy0 + 1
        base = (xy - (gx0 - 0.5, gy0 - 0.5)) * ss - 0.5
        # fillPoly's scan lines treat left and right edges differently (~1/8 px): the
        # profile is the mean of the outline's and of its mirror image's, mirrored back
        mirrored = base * (-1, 1) + (gw * ss - 1, 0)
        rel = 0.5 * (_relative_thickness(base, (gh * ss, gw * ss), profile)
                     + _relative_thickness(mirrored, (gh * ss, gw * ss), profile)[:, ::-1])
        k = int(np.clip(np.ceil(np.hypot(*m) / substep_px), 1, max_substeps))
        if k > 1:  # the mean over the exposure's sub-steps: one sparse line kernel
            offs = np.round(((np.arange(k) + 0.5) / k - 0.5)[:, None] * m * ss).astype(int)
            r = np.abs(offs).max(0)
            kern = np.zeros((2 * r[1] + 1, 2 * r[0] + 1), np.float32)
            np.add.at(kern, (offs[:, 1] + r[1], offs[:, 0] + r[0]), 1.0 / k)
            rel = cv2.filter2D(rel, -1, kern, borderType=cv2.BORDER_CONSTANT)
        cov = cv2.resize(rel, (gw, gh), interpolation=cv2.INTER_AREA)
        x0, y0 = max(gx0, 0), max(gy0, 0)
        x1, y1 = min(gx1, w_img - 1), min(gy1, h_img - 1)
        patch = cov[y0 - gy0:y1 - gy0 + 1, x0 - gx0:x1 - gx0 + 1]
        yield int(y0), int(x0), patch * np.float32(wts[i])


def _relative_thickness(xy_sub: np.ndarray, shape, profile: str) -> np.ndarray:
    """The thickness profile (peak 1) of one polygon given in sub-pixels, on its grid."""
    mask = np.zeros(shape, np.uint8)
    cv2.fillPoly(mask, [np.round(xy_sub * (1 << _SHIFT)).astype(np.int32)], 1,
                 lineType=cv2.LINE_8, shift=_SHIFT)
    # the 5x5 chamfer metric is within ~1 % of the Euclidean distance, 6x faster
    dist = cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_5)
    out = np.zeros(shape, np.float32)
    inside = np.flatnonzero(mask)
    d = dist.ravel()[inside] - np.float32(0.5)  # from the edge, not the outer sub-pixel
    top = float(d.max()) if d.size else 0.0
    if top > 0:
        out.ravel()[inside] = thickness_profile(d * np.float32(1 / top), profile)
    return out


def source_directions(na_condenser: float, tilt_na: float, tilt_angle_deg: float,
                      wavelength_um: float) -> np.ndarray:
    """Transverse spatial frequencies (cycles/um) sampling the condenser's disc, (N, 2).

    A sunflower (Vogel) spiral and its mirror images across the tilt's axis and the
    axis across it fill the disc of radius ``na_condenser / lambda`` evenly, centred
    ``tilt_na / lambda`` off axis towards ``tilt_angle_deg``; one point (coherent,
    possibly oblique) when ``na_condenser`` is 0.
    """
    a = math.radians(tilt_angle_deg)
    u = np.array([math.cos(a), math.sin(a)])
    v = np.array([-u[1], u[0]])
    centre = u * tilt_na / wavelength_um
    if na_condenser <= 0:
        return centre[None, :]
    k = np.arange(_SOURCE_POINTS) + 0.5
    r = np.sqrt(k / _SOURCE_POINTS) * na_condenser / wavelength_um
    t = k * math.pi * (3 - math.sqrt(5))
    pu, pv = r * np.cos(t), r * np.sin(t)
    # mirrored across both axes: the source keeps the disc's symmetries exactly, so an
    # in-focus phase object stays invisible and relief is antisymmetric along the tilt
    pu = np.concatenate([pu, -pu, pu, -pu])
    pv = np.concatenate([pv, pv, -pv, -pv])
    return centre + pu[:, None] * u + pv[:, None] * v


def _pupil(qx, qy, *, na: float, wavelength_um: float, medium_index: float,
           defocus_um: float) -> np.ndarray:
    """Objective pupil at transverse frequencies ``(qx, qy)``: cut-off and defocus."""
    q2 = qx * qx + qy * qy
    inside = q2 <= (na / wavelength_um) ** 2
    k = medium_index / wavelength_um
    kz = np.sqrt(np.maximum(k * k - q2, 0.0)) - k
    return np.where(inside, np.exp(2j * np.pi * defocus_um * kz), 0.0)


@functools.lru_cache(maxsize=16)
def transfer_functions(shape, *, um_per_px: float, wavelength_um: float, medium_index: float,
                       na_objective: float, na_condenser: float, defocus_um: float,
                       tilt_na: float, tilt_angle_deg: float, blur_px: float):
    """Absorption and phase transfer functions on the ``rfft2`` grid of ``shape``.

    Returns
    -------
    t_a, t_p : (H, W // 2 + 1) complex64
        Multiply the spectra of ``exp(-mu h) - 1`` and of ``phi`` (radians); their
        sum is the spectrum of the image's relative change ``I / B - 1``. A residual
        Gaussian blur of sigma ``blur_px`` (camera, aberrations) is included.
        Read-only (cached per frame shape and optics).
    """
    h, w = int(shape[0]), int(shape[1])
    fy = np.fft.fftfreq(h, d=um_per_px)[:, None]
    fx = np.fft.rfftfreq(w, d=um_per_px)[None, :]
    pupil = functools.partial(_pupil, na=na_objective, wavelength_um=wavelength_um,
                              medium_index=medium_index, defocus_um=defocus_um)
    src = source_directions(na_condenser, tilt_na, tilt_angle_deg, wavelength_um)
    p0 = pupil(src[:, 0], src[:, 1])
    if not np.any(np.abs(p0) > 0):
        raise ValueError("no condenser direction passes the objective: dark field")
    h_plus = np.zeros((h, fx.shape[1]), complex)
    h_minus = np.zeros_like(h_plus)
    for (qx, qy), c in zip(src, np.conj(p0), strict=True):
        if c == 0:
            continue  # a direction outside the pupil adds no direct light (dark field)
        h_plus += c * pupil(qx + fx, qy + fy)
        h_minus += c * pupil(qx - fx, qy - fy)
    norm = float(np.sum(np.abs(p0) ** 2))
    h_plus /= norm
    h_minus /= norm
    blur = np.exp(-2 * (np.pi * blur_px * um_per_px) ** 2 * (fx * fx + fy * fy))
    t_a = (0.5 * (h_plus + np.conj(h_minus)) * blur).astype(np.complex64)
    t_p = (1j * (h_plus - np.conj(h_minus)) * blur).astype(np.complex64)
    t_a.setflags(write=False)
    t_p.setflags(write=False)
    return t_a, t_p


def aperture_fraction(phase: np.ndarray, *, um_per_px: float, wavelength_um: float,
                      na_objective: float, na_condenser: float, tilt_na: float,
                      tilt_angle_deg: float) -> np.ndarray:
    """Fraction of the light a phase gradient keeps inside the objective's aperture.

    Parameters
    ----------
    phase : (h, w) float32
        Phase delay (radians) of one cell's patch.
    um_per_px, wavelength_um, na_objective, na_condenser, tilt_na, tilt_angle_deg
        As in :func:`transfer_functions`.

    Returns
    -------
    (h, w) float32
        In ``[0, 1]``: 1 where no light leaves the aperture.

    Notes
    -----
    Ray optics of refraction: a phase gradient ``g`` turns the light by
    ``g / 2 pi`` in spatial frequency, so the condenser's disc (radius
    ``NA_c / lambda``, centred on the tilt) moves by that; the part of it left
    outside the pupil (radius ``NA_o / lambda``) is lost. This is the
    second-order loss of the light a strong phase object scatters past the
    aperture, which the (first-order) transfer functions do not hold: it darkens
    steep edges even in focus, and on the far side of an oblique beam more.
    """
    phase = np.asarray(phase, np.float32)
    # a patch one pixel thin (a cell's sliver entering the view) has no gradient
    # across it: np.gradient needs two samples along an axis
    gy, gx = (np.gradient(phase, um_per_px, axis=k) if phase.shape[k] > 1
              else np.zeros_like(phase) for k in (0, 1))
    a = math.radians(tilt_angle_deg)
    cx = gx / (2 * np.pi) + tilt_na * math.cos(a) / wavelength_um
    cy = gy / (2 * np.pi) + tilt_na * math.sin(a) / wavelength_um
    d = np.hypot(cx, cy)
    ra, rb = na_condenser / wavelength_um, na_objective / wavelength_um
    if ra <= 0:
        return (d <= rb).astype(np.float32)
    out = np.where(d <= rb - ra, 1.0, 0.0)
    part = (d > rb - ra) & (d < ra + rb)
    if np.any(part):
        dd = d[part]
        # the area of two overlapping discs, over the source's
        c1 = np.clip((dd * dd + ra * ra - rb * rb) / (2 * dd * ra), -1, 1)
        c2 = np.clip((dd * dd + rb * rb - ra * ra) / (2 * dd * rb), -1, 1)
        k = np.sqrt(np.maximum((-dd + ra + rb) * (dd + ra - rb) * (dd - ra + rb)
                               * (dd + ra + rb), 0))
        lens = ra * ra * np.arccos(c1) + rb * rb * np.arccos(c2) - 0.5 * k
        out[part] = np.clip(lens / (np.pi * ra * ra), 0, 1)
    return out.astype(np.float32)


def image_change(transmission_change: np.ndarray, phase: np.ndarray, t_a: np.ndarray,
                 t_p: np.ndarray) -> np.ndarray:
    """Relative intensity change ``I / B - 1`` (H, W) float32 of an object.

    Parameters
    ----------
    transmission_change : (H, W) float32
        ``exp(-mu h) - 1``: the intensity transmission's change (<= 0).
    phase : (H, W) float32
        Phase delay, radians.
    t_a, t_p : (H, W // 2 + 1) complex64
        From :func:`transfer_functions` for this shape.

    Notes
    -----
    Two real FFTs and one inverse per call; the frame is periodic (an object at
    one border leaks its halo onto the opposite border only as far as the halo
    reaches).
    """
    spec = scipy.fft.rfft2(np.stack([transmission_change, phase]), workers=1)
    out = spec[0] * t_a + spec[1] * t_p
    return scipy.fft.irfft2(out, s=transmission_change.shape, workers=1).astype(
        np.float32, copy=False)
