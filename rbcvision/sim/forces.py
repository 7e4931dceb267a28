"""Membrane forces in units of kappa / R0^3 (force per length of membrane).

Bending: ``f_b = -X_ssss`` plus a tension-like term ``-(3/2)(c^2 X_s)_s`` that
is absorbed into the tension, so that with the Lagrange multiplier ``sigma``
``f = -X_ssss + (sigma X_s)_s``; on a closed curve this equals the paper's
``(c_ss + c^3/2) n - c zeta n + zeta_s t`` with ``zeta = sigma + 3 c^2 / 2``.
Written with the linear operators of the frozen geometry it is what the
semi-implicit scheme (Veerapaneni et al. 2009) treats implicitly.

Adhesion: the Lennard-Jones force density of the issue's dimensionless form,
``f(X) = -int phi'(|X - Y|) (X - Y)/|X - Y| ds(Y)`` over the other membranes,
``phi = 4 eps [(sig/r)^12 - (sig/r)^6]``, cut at ``rcut``. :func:`lj_line_work` is the
work to separate two flat membranes per unit length of contact, which calibrates
``eps`` to a surface energy (docs/simulator.md, "Adhesion calibration").
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .outline import Geometry, diff, diff_matrix


def operators(g: Geometry):
    """Dense operators of the frozen geometry ``g`` (N nodes).

    Returns
    -------
    B : (N, N) ndarray
        ``d^4/ds^4`` (apply to x and y separately).
    T : (2N, N) ndarray
        ``sigma -> (sigma X_s)_s`` stacked ``[x; y]``.
    Div : (N, 2N) ndarray
        ``u -> X_s . u_s``, the surface divergence.
    """
    d = diff_matrix(g.n)
    ds = d / g.speed[:, None]
    d2 = ds @ ds
    B = d2 @ d2
    T = np.vstack([ds * g.tx[None, :], ds * g.ty[None, :]])
    Div = np.hstack([g.tx[:, None] * ds, g.ty[:, None] * ds])
    return B, T, Div


def membrane_force(g: Geometry, sigma: np.ndarray) -> np.ndarray:
    """``(2, N)`` bending plus tension force density ``-X_ssss + (sigma X_s)_s``."""
    out = np.empty((2, g.n))
    for comp, (p, t) in enumerate(((g.x, g.tx), (g.y, g.ty))):
        v = p
        for _ in range(4):
            v = diff(v) / g.speed
        out[comp] = -v + diff(sigma * t) / g.speed
    return out


def bending_force_paper(g: Geometry) -> np.ndarray:
    """``(2, N)`` ``(c_ss + c^3/2) n``, the paper's bending force (for checks)."""
    c = g.curvature
    css = g.d_ds(g.d_ds(c))
    mag = css + 0.5 * c**3
    return np.stack([mag * g.nx, mag * g.ny])


@njit(cache=True, nogil=True, inline="always")
def _lj_terms(r2, eps, s6, rmin2):
    """``1/r^2``, ``-phi'(r)/r`` and ``phi''(r)`` of the Lennard-Jones potential at ``r^2``.

    Soft core below ``sqrt(rmin2)`` (0.9 sigma): the force stops growing like r^-13
    there, so one overshooting step cannot fling the membranes apart (equilibrium
    1.06 sigma).
    """
    ir2 = 1.0 / max(r2, rmin2)
    ir6 = ir2 * ir2 * ir2
    # -phi'(r)/r = 4 eps (12 s^12 r^-14 - 6 s^6 r^-8)
    mag = 4.0 * eps * (12.0 * s6 * s6 * ir6 * ir6 * ir2 - 6.0 * s6 * ir6 * ir2)
    # phi''(r) = 4 eps (156 s^12 r^-14 - 42 s^6 r^-8): the local spring constant
    d2 = 4.0 * eps * (156.0 * s6 * s6 * ir6 * ir6 * ir2 - 42.0 * s6 * ir6 * ir2)
    return ir2, mag, d2


@njit(cache=True)
def lj_force(tx, ty, sx, sy, w, vx, vy, eps, sig, rcut):
    """Lennard-Jones force density ``(2, T)`` at targets from a source membrane.

    Parameters
    ----------
    tx, ty : (T,) float64
        Target nodes.
    sx, sy, w : (S,) float64
        Source nodes and their arclength weights (upsampled for accuracy).
    vx, vy : (S,) float64
        Source velocities (for the partner term of the linearisation).
    eps, sig, rcut : float
        Well depth, length scale and cut-off (units of kappa / R0^2 and R0).

    Returns
    -------
    fx, fy : (T,) float64
        Force density.
    stiffness : (T,) float64
        ``sum |phi''| w``, the spring constant per length that limits explicit steps.
    jacobian : (T, 3) float64
        The stiff part of ``d f / d X_target`` (xx, xy, yy) with the sources
        fixed, for the semi-implicit treatment of the adhesion.
    jv : (T, 2) float64
        ``sum_l J_il v_l``: the same Jacobian applied to the source velocities, so
        that a pair moving together feels no linearised force.
    """
    nt = tx.shape[0]
    fx = np.zeros(nt)
    fy = np.zeros(nt)
    stiff = np.zeros(nt)
    jac = np.zeros((nt, 3))
    jv = np.zeros((nt, 2))
    s6 = sig**6
    rc2 = rcut * rcut
    rmin2 = (0.9 * sig) ** 2
    for i in range(nt):
        ax = 0.0
        ay = 0.0
        for j in range(sx.shape[0]):
            rx = tx[i] - sx[j]
            ry = ty[i] - sy[j]
            r2 = rx * rx + ry * ry
            if r2 > rc2:
                continue
            ir2, mag, d2 = _lj_terms(r2, eps, s6, rmin2)
            ax += mag * rx * w[j]
            ay += mag * ry * w[j]
            stiff[i] += abs(d2) * w[j]
            # stiff (radial, phi'' > 0) part of d f / d X = -sum w phi'' r r^T / r^2; the
            # tangential and negative parts are soft and would destabilise an implicit step
            c = max(d2, 0.0) * ir2 * w[j]
            jac[i, 0] -= c * rx * rx
            jac[i, 1] -= c * rx * ry
            jac[i, 2] -= c * ry * ry
            rv = c * (rx * vx[j] + ry * vy[j])
            jv[i, 0] -= rv * rx
            jv[i, 1] -= rv * ry
        fx[i] = ax
        fy[i] = ay
    return fx, fy, stiff, jac, jv


@njit(cache=True)
def lj_cross_jacobian(tx, ty, sx, sy, w, eps, sig, rcut):
    """Stiff part of ``d f(target) / d Y(source)``: the partner's side of the spring.

    Parameters
    ----------
    tx, ty : (T,) float64
        Target nodes.
    sx, sy, w : (S,) float64
        Source nodes and their weights.
    eps, sig, rcut : float
        Lennard-Jones depth, sigma and cut-off.

    Returns
    -------
    M : (2T, 2S) float64
        Blocks ``[x; y] x [x, y]``: ``delta f = M @ [delta Y_x, delta Y_y]``. It is
        ``+sum w phi'' r r^T / r^2`` (the same positive-``phi''`` part as the
        ``jacobian`` of :func:`lj_force`, opposite sign), so a pair translating
        together feels no linearised force: ``jacobian u + M (u, ..., u) = 0``.
    """
    nt = tx.shape[0]
    ns = sx.shape[0]
    M = np.zeros((2 * nt, 2 * ns))
    s6 = sig**6
    rc2 = rcut * rcut
    rmin2 = (0.9 * sig) ** 2
    for i in range(nt):
        for j in range(ns):
            rx = tx[i] - sx[j]
            ry = ty[i] - sy[j]
            r2 = rx * rx + ry * ry
            if r2 > rc2:
                continue
            ir2, _, d2 = _lj_terms(r2, eps, s6, rmin2)
            if d2 <= 0.0:
                continue
            c = d2 * ir2 * w[j]
            M[i, j] = c * rx * rx
            M[i, ns + j] = c * rx * ry
            M[nt + i, j] = c * rx * ry
            M[nt + i, ns + j] = c * ry * ry
    return M


def lj_energy_line(h: float, eps: float, sig: float) -> float:
    """Energy per length of a node at distance ``h`` from an infinite straight membrane."""
    # int phi(sqrt(h^2 + s^2)) ds, closed form with Gamma functions
    g6 = math.sqrt(math.pi) * math.gamma(5.5) / math.gamma(6.0)
    g3 = math.sqrt(math.pi) * math.gamma(2.5) / math.gamma(3.0)
    return 4 * eps * (sig**12 * g6 * h**-11 - sig**6 * g3 * h**-5)


def lj_line_equilibrium(sig: float) -> float:
    """Distance where a node feels no force from a straight membrane (~1.063 sig)."""
    g6 = math.gamma(5.5) / math.gamma(6.0)
    g3 = math.gamma(2.5) / math.gamma(3.0)
    return sig * (11 * g6 / (5 * g3)) ** (1 / 6)


#: Work to separate two flat membranes per unit length of contact, in units of
#: ``eps sig``, for the uncut potential: ``(9 pi / 11) (160 / 231)^(5/6)`` = 1.8927
#: (docs/simulator.md, "Adhesion calibration").
LJ_LINE_WORK_UNCUT = 9 * math.pi / 11 * (160 / 231) ** (5 / 6)


def _cos_power_integral(m: int, T: float) -> float:
    """``int_0^T cos^m t dt`` for even ``m`` (power reduction)."""
    c, s = math.cos(T), math.sin(T)
    out = T
    for k in range(2, m + 1, 2):
        out = c ** (k - 1) * s / k + (k - 1) / k * out
    return out


def _line_moment(p: int, h: float, rcut: float) -> float:
    """``int r^-2p dx`` along a straight line at distance ``h``, over ``r < rcut``."""
    T = math.pi / 2 if not math.isfinite(rcut) else math.acos(min(h / rcut, 1.0))
    return 2 * h ** (1 - 2 * p) * _cos_power_integral(2 * p - 2, T)


def _phi(r: float, sig: float) -> float:
    return 4 * ((sig / r) ** 12 - (sig / r) ** 6)


def lj_line_energy_cut(h: float, sig: float, rcut: float = math.inf) -> float:
    """Energy per length of contact of two flat membranes ``h`` apart, per unit ``eps``.

    The potential consistent with the force cut at ``rcut``: ``phi(r) - phi(rcut)`` for
    ``r < rcut``, 0 beyond (``rcut = inf``: :func:`lj_energy_line`).
    """
    if h >= rcut:
        return 0.0
    shift = 0.0 if not math.isfinite(rcut) else _phi(rcut, sig)
    a = math.sqrt(rcut * rcut - h * h) if math.isfinite(rcut) else 0.0
    return (4 * (sig**12 * _line_moment(6, h, rcut) - sig**6 * _line_moment(3, h, rcut))
            - 2 * a * shift)


def lj_line_pressure(h: float, sig: float, rcut: float = math.inf) -> float:
    """Force per length between two flat membranes ``h`` apart, per unit ``eps`` (> 0: repel)."""
    if h >= rcut:
        return 0.0
    # -dE/dh; the cut's boundary terms cancel because the shifted potential is 0 there
    return 4 * h * (12 * sig**12 * _line_moment(7, h, rcut) - 6 * sig**6 * _line_moment(4, h, rcut))


def lj_line_work(sig: float, rcut: float = math.inf) -> tuple[float, float]:
    """Work to separate two flat membranes per unit contact length, per unit ``eps``.

    Parameters
    ----------
    sig : float
        Lennard-Jones sigma (any length unit; the work is in eps times that unit).
    rcut : float
        Cut-off distance of the force (same unit); ``inf`` for the whole potential.

    Returns
    -------
    work : float
        ``-E(h_eq)``: the energy that brings the contact from its equilibrium distance to
        infinite separation, counted once per pair of membranes; ``LJ_LINE_WORK_UNCUT *
        sig`` without a cut, ``1.8014 sig`` at ``rcut = 2.5 sig``.
    h_eq : float
        The equilibrium distance (no force), ``(231 / 160)^(1/6) sig`` = 1.0633 sig uncut.
    """
    from scipy.optimize import brentq

    h_eq = brentq(lj_line_pressure, 0.95 * sig, min(1.5 * sig, 0.999 * rcut), args=(sig, rcut),
                  xtol=1e-14 * sig)
    return -lj_line_energy_cut(h_eq, sig, rcut), h_eq
