"""Closed outlines as Fourier series: derivatives, arclength, curvature, normals.

An outline is ``(N, 2)`` nodes at equispaced parameter values
``theta_k = 2 pi k / N``, counter-clockwise. Derivatives are spectral (FFT);
with a parametrisation close to arclength every geometric quantity converges
exponentially in ``N`` for smooth shapes. Lengths are in units of ``R0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import optimize, special


def wavenumbers(n: int) -> np.ndarray:
    """Integer wavenumbers of an ``n``-point FFT, Nyquist set to 0 for odd derivatives."""
    k = np.fft.fftfreq(n, 1.0 / n)
    if n % 2 == 0:
        k[n // 2] = 0.0
    return k


def diff(f: np.ndarray, order: int = 1) -> np.ndarray:
    """Spectral ``d^order f / dtheta^order`` along the last axis (real periodic samples)."""
    n = f.shape[-1]
    k = np.fft.fftfreq(n, 1.0 / n)
    if order % 2 == 1 and n % 2 == 0:
        k[n // 2] = 0.0
    return np.real(np.fft.ifft((1j * k) ** order * np.fft.fft(f, axis=-1), axis=-1))


@lru_cache(maxsize=16)
def diff_matrix(n: int) -> np.ndarray:
    """Dense ``(n, n)`` first-derivative matrix in theta (circulant, Nyquist dropped)."""
    eye = np.eye(n)
    m = diff(eye, 1)  # rows are derivatives of the unit vectors
    m = m.T.copy()
    m.setflags(write=False)
    return m


def resample(f: np.ndarray, m: int) -> np.ndarray:
    """Fourier interpolation of periodic samples ``(..., n)`` to ``m`` points."""
    n = f.shape[-1]
    if m == n:
        return f.copy()
    c = np.fft.rfft(f, axis=-1)
    out = np.zeros(f.shape[:-1] + (m // 2 + 1,), dtype=complex)
    keep = min(c.shape[-1], out.shape[-1])
    out[..., :keep] = c[..., :keep]
    if n % 2 == 0 and keep == n // 2 + 1 and m > n:
        out[..., n // 2] *= 0.5  # split the Nyquist mode between +/- n/2
    return np.fft.irfft(out, n=m, axis=-1) * (m / n)


@dataclass(frozen=True)
class Geometry:
    """Derived quantities of one outline; arrays are ``(N,)`` float64.

    Attributes
    ----------
    x, y : nodes.
    xt, yt, xtt, ytt : first and second theta-derivatives.
    speed : ``|X'(theta)|`` (ds/dtheta).
    tx, ty : unit tangent (counter-clockwise).
    nx, ny : unit outward normal.
    curvature : signed curvature, ``1/R`` on a circle of radius ``R``.
    """

    x: np.ndarray
    y: np.ndarray
    xt: np.ndarray
    yt: np.ndarray
    xtt: np.ndarray
    ytt: np.ndarray
    speed: np.ndarray
    tx: np.ndarray
    ty: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    curvature: np.ndarray

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @property
    def weights(self) -> np.ndarray:
        """Trapezoid arclength weights ``ds`` per node."""
        return self.speed * (2.0 * np.pi / self.n)

    @property
    def length(self) -> float:
        return float(self.weights.sum())

    @property
    def area(self) -> float:
        """Enclosed area, ``1/2 oint (x dy - y dx)``."""
        return float(0.5 * np.sum(self.x * self.yt - self.y * self.xt) * 2.0 * np.pi / self.n)

    def d_ds(self, f: np.ndarray) -> np.ndarray:
        """Arclength derivative of node values ``f``."""
        return diff(f) / self.speed


def geometry(xy: np.ndarray) -> Geometry:
    """Spectral geometry of an ``(N, 2)`` counter-clockwise outline."""
    xy = np.asarray(xy, dtype=float)
    x, y = xy[:, 0].copy(), xy[:, 1].copy()
    d1 = diff(np.stack([x, y]), 1)
    d2 = diff(np.stack([x, y]), 2)
    xt, yt = d1
    xtt, ytt = d2
    speed = np.hypot(xt, yt)
    tx, ty = xt / speed, yt / speed
    curv = (xt * ytt - yt * xtt) / speed**3
    return Geometry(x, y, xt, yt, xtt, ytt, speed, tx, ty, ty.copy(), -tx, curv)


def reduced_area(xy: np.ndarray) -> float:
    """``4 pi A / L^2`` (1 for a circle)."""
    g = geometry(xy)
    return 4.0 * np.pi * g.area / g.length**2


def ellipse_axes(reduced: float, radius: float = 1.0) -> tuple[float, float]:
    """Semi-axes ``(a, b)``, ``a >= b``, of the ellipse of area ``pi radius^2`` and reduced area."""
    if reduced >= 1.0:
        return radius, radius

    def resid(log_q):
        q = np.exp(log_q)  # a / b
        a, b = radius * np.sqrt(q), radius / np.sqrt(q)
        perim = 4.0 * a * special.ellipe(1.0 - (b / a) ** 2)
        return 4.0 * np.pi * (np.pi * radius**2) / perim**2 - reduced

    log_q = optimize.brentq(resid, 0.0, 12.0, xtol=1e-14)
    q = np.exp(log_q)
    return radius * np.sqrt(q), radius / np.sqrt(q)


def equal_arclength(xy: np.ndarray, n: int | None = None, *, iterations: int = 6) -> np.ndarray:
    """Redistribute the nodes of a smooth outline to equal arclength (spectral).

    The outline's Fourier series gives the speed ``|X'(theta)|``; its Fourier
    series integrates exactly to the arclength ``s(theta)``, and Newton's method
    finds the parameters of equal ``s``. Spectrally accurate for smooth outlines.

    Parameters
    ----------
    xy : (M, 2) ndarray
        Counter-clockwise outline, smooth enough for Fourier interpolation.
    n : int, optional
        Number of output nodes (default ``M``).
    """
    xy = np.asarray(xy, float)
    n = n or xy.shape[0]
    m = xy.shape[0]
    z = xy[:, 0] + 1j * xy[:, 1]
    zc = np.fft.fft(z) / m
    k = np.fft.fftfreq(m, 1.0 / m)
    if m % 2 == 0:
        zc[m // 2] *= 0.0  # drop the unresolved Nyquist mode
    fine = 4 * m
    dz = np.zeros(fine, dtype=complex)  # zero-padded derivative series
    dk = 1j * k * zc
    dz[: (m + 1) // 2] = dk[: (m + 1) // 2]
    dz[fine - m // 2:] = dk[m - m // 2:]
    speed = np.abs(np.fft.ifft(dz) * fine)
    sc = np.fft.fft(speed) / fine
    kf = np.fft.fftfreq(fine, 1.0 / fine)
    keep = np.abs(sc) > 1e-17 * np.abs(sc[0])  # the speed's significant modes only
    sc, kf = sc[keep], kf[keep]
    total = 2 * np.pi * np.real(sc[0])
    # s(theta) = sc0 theta + sum_{k != 0} sc_k (e^{i k theta} - 1) / (i k)
    nz = kf != 0
    ic = np.zeros_like(sc)
    ic[nz] = sc[nz] / (1j * kf[nz])

    def arclength(t):
        e = np.exp(1j * np.outer(t, kf[nz]))
        return np.real(sc[0]) * t + np.real((e - 1.0) @ ic[nz])

    def speed_at(t):
        return np.real(np.exp(1j * np.outer(t, kf)) @ sc)

    target = np.arange(n) * total / n
    t = target / total * 2 * np.pi
    for _ in range(iterations):
        t = t - (arclength(t) - target) / speed_at(t)
    out = np.exp(1j * np.outer(t, k)) @ zc
    return np.ascontiguousarray(np.stack([out.real, out.imag], axis=1))


def ellipse(n: int, *, reduced: float, radius: float = 1.0, angle_deg: float = 90.0,
            center=(0.0, 0.0)) -> np.ndarray:
    """``(n, 2)`` equal-arclength ellipse of area ``pi radius^2`` and the given reduced area.

    ``angle_deg`` is the long axis measured from +x (the flow direction).
    """
    a, b = ellipse_axes(reduced, radius)
    m = max(4 * n, 256)
    t = np.arange(m) * 2 * np.pi / m
    base = np.stack([a * np.cos(t), b * np.sin(t)], axis=1)
    base = equal_arclength(base, n)
    phi = np.deg2rad(angle_deg)
    rot = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    return base @ rot.T + np.asarray(center, float)


def centroid(xy: np.ndarray) -> np.ndarray:
    """Area centroid ``(2,)`` of a smooth outline (spectral)."""
    g = geometry(xy)
    # A c = 1/2 oint x^2 dy e_x - 1/2 oint y^2 dx e_y
    h = 2 * np.pi / g.n
    cx = 0.5 * np.sum(g.x**2 * g.yt) * h
    cy = -0.5 * np.sum(g.y**2 * g.xt) * h
    return np.array([cx, cy]) / g.area
