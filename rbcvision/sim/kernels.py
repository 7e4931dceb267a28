"""Stokes kernels in 2D: free space and a row of images with period ``L`` along x.

Conventions (viscosity 1; divide by the real viscosity outside):

- single layer ``u(x) = 1/(4 pi) sum_y S(x - y) f(y) w(y)`` with the Stokeslet
  ``S(r) = -log|r| I + r r^T / |r|^2``;
- double layer ``u(x) = sum_y K(x - y, n_y) q(y) w(y)`` with
  ``K = -1/(4 pi) T_ijk n_k`` and the stresslet ``T_ijk = -4 r_i r_j r_k / |r|^4``
  in free space, so that ``K[1] = -1/2`` on a smooth closed curve (``n`` outward).

The periodic kernels are the closed-form sums over the images at ``x + m L``
(Pozrikidis, *Boundary integral and singularity methods*, 1992, sec. 4.?):
``A = 1/2 log(2 cosh k y - 2 cos k x)``, ``k = 2 pi / L``,
``S_xx = -A - y A_y + 1``, ``S_xy = y A_x``, ``S_yy = -A + y A_y``, pressure
``P_j = 2 A_j`` and ``T_ijk = -delta_ik P_j + d_k S_ij + d_i S_kj``. They are
written with ``sinh^2(k y / 2) + sin^2(k x / 2)`` so that nothing cancels at
small ``r``. numba compiles them because the layer operators evaluate them
``O(N^2)`` times a step and no library offers periodic Stokes kernels.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

INV4PI = 1.0 / (4.0 * math.pi)


@njit(cache=True, inline="always")
def _free_parts(rx, ry):
    """Free-space Stokeslet entries and the 8 stresslet entries T_ijk at ``r``."""
    r2 = rx * rx + ry * ry
    lg = 0.5 * math.log(r2)
    sxx = -lg + rx * rx / r2
    sxy = rx * ry / r2
    syy = -lg + ry * ry / r2
    c = -4.0 / (r2 * r2)
    return sxx, sxy, syy, c * rx * rx * rx, c * rx * rx * ry, c * rx * ry * ry, c * ry * ry * ry


@njit(cache=True, inline="always")
def _periodic_parts(rx, ry, k):
    """Periodic Stokeslet entries and the 8 entries of the stresslet ``T_ijk``.

    The periodic stresslet is not fully symmetric in (i, j, k); the double layer
    only needs ``T_ijk n_k`` and it is assembled in :func:`_dl_block`.
    """
    ha = 0.5 * k * rx
    hb = 0.5 * k * ry
    return _periodic_trig(ry, math.sin(ha), math.cos(ha), math.sinh(hb), math.cosh(hb), k)


@njit(cache=True, inline="always")
def _periodic_trig(ry, sx, cx, sy, cy, k):
    """:func:`_periodic_parts` from ``sin, cos (k rx / 2)`` and ``sinh, cosh (k ry / 2)``.

    Taking these as arguments lets the callers build them from per-point values
    with the addition theorems: one logarithm per pair instead of six
    transcendental functions.
    """
    dp = sy * sy + sx * sx  # (cosh k y - cos k x) / 2
    d = 2.0 * dp
    a = 0.5 * math.log(4.0 * dp)
    skx = 2.0 * sx * cx
    shy = 2.0 * sy * cy
    ax = 0.5 * k * skx / d
    ay = 0.5 * k * shy / d
    axx = 0.5 * k * k * ((1.0 - 2.0 * sx * sx) * d - skx * skx) / (d * d)
    axy = -0.5 * k * k * skx * shy / (d * d)
    ayy = -axx
    sxx = -a - ry * ay + 1.0
    sxy = ry * ax
    syy = -a + ry * ay
    # derivatives of S and the pressure P_j = 2 A_j
    dx_sxx = -ax - ry * axy
    dy_sxx = -2.0 * ay - ry * ayy
    dx_sxy = ry * axx
    dy_sxy = ax + ry * axy
    dx_syy = -ax + ry * axy
    dy_syy = ry * ayy
    px = 2.0 * ax
    py = 2.0 * ay
    # T_ijk = -delta_ik P_j + d_k S_ij + d_i S_kj
    txxx = -px + 2.0 * dx_sxx
    txxy = dy_sxx + dx_sxy          # i=x j=x k=y
    txyx = -py + 2.0 * dx_sxy       # i=x j=y k=x
    txyy = dy_sxy + dx_syy          # i=x j=y k=y
    tyxx = dx_sxy + dy_sxx          # i=y j=x k=x
    tyxy = -px + 2.0 * dy_sxy       # i=y j=x k=y
    tyyx = dx_syy + dy_sxy          # i=y j=y k=x
    tyyy = -py + 2.0 * dy_syy
    return sxx, sxy, syy, txxx, txxy, txyx, txyy, tyxx, tyxy, tyyx, tyyy


@njit(cache=True, inline="always")
def _periodic_minus_free(rx, ry, k):
    """Smooth remainder (periodic - free) of S and of T n, with its r -> 0 limit."""
    r2 = rx * rx + ry * ry
    if r2 < 1e-28:
        lk = math.log(k)
        return -lk, 0.0, -lk, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    p = _periodic_parts(rx, ry, k)
    f = _free_parts(rx, ry)
    sx = math.sin(0.5 * k * rx)
    sy = math.sinh(0.5 * k * ry)
    # -(A - log r), computed without cancellation
    dlog = -0.5 * math.log(4.0 * (sy * sy + sx * sx) / r2)
    a_per = 0.5 * math.log(4.0 * (sy * sy + sx * sx))
    a_free = 0.5 * math.log(r2)
    # (S_per + A) - (S_free + log r) holds no log; the log parts differ by dlog
    sxx = (p[0] + a_per) - (f[0] + a_free) + dlog
    sxy = p[1] - f[1]
    syy = (p[2] + a_per) - (f[2] + a_free) + dlog
    txxx = p[3] - f[3]
    txxy = p[4] - f[4]
    txyx = p[5] - f[4]
    txyy = p[6] - f[5]
    tyxx = p[7] - f[4]
    tyxy = p[8] - f[5]
    tyyx = p[9] - f[5]
    tyyy = p[10] - f[6]
    return sxx, sxy, syy, txxx, txxy, txyx, txyy, tyxx, tyxy, tyyx, tyyy


@njit(cache=True)
def _half_angles(x, y, k):
    ha = 0.5 * k * x
    hb = 0.5 * k * y
    return np.sin(ha), np.cos(ha), np.sinh(hb), np.cosh(hb)


@njit(cache=True)
def sl_apply(tx, ty, sx, sy, fx, fy, w, k):
    """Velocity ``(2, T)`` of a single layer of force ``f`` with weights ``w``.

    ``k = 2 pi / L`` for the periodic kernel, 0 for free space. Targets must not
    coincide with sources (no self term here).
    """
    nt = tx.shape[0]
    ns = sx.shape[0]
    ux = np.zeros(nt)
    uy = np.zeros(nt)
    gx = fx * w
    gy = fy * w
    if k > 0.0:
        ts, tc, tsh, tch = _half_angles(tx, ty, k)
        ss, sc, ssh, sch = _half_angles(sx, sy, k)
    for i in range(nt):
        ax = 0.0
        ay = 0.0
        for j in range(ns):
            ry = ty[i] - sy[j]
            if k > 0.0:
                p = _periodic_trig(ry, ts[i] * sc[j] - tc[i] * ss[j], tc[i] * sc[j] + ts[i] * ss[j],
                                   tsh[i] * sch[j] - tch[i] * ssh[j],
                                   tch[i] * sch[j] - tsh[i] * ssh[j], k)
                sxx, sxy, syy = p[0], p[1], p[2]
            else:
                q = _free_parts(tx[i] - sx[j], ry)
                sxx, sxy, syy = q[0], q[1], q[2]
            ax += sxx * gx[j] + sxy * gy[j]
            ay += sxy * gx[j] + syy * gy[j]
        ux[i] = ax * INV4PI
        uy[i] = ay * INV4PI
    return ux, uy


@njit(cache=True)
def dl_apply(tx, ty, sx, sy, nx, ny, qx, qy, w, k):
    """Velocity ``(2, T)`` of a double layer of density ``q`` (normals ``n``, weights ``w``)."""
    nt = tx.shape[0]
    ns = sx.shape[0]
    ux = np.zeros(nt)
    uy = np.zeros(nt)
    gx = qx * w
    gy = qy * w
    if k > 0.0:
        ts, tc, tsh, tch = _half_angles(tx, ty, k)
        ss, sc, ssh, sch = _half_angles(sx, sy, k)
    for i in range(nt):
        ax = 0.0
        ay = 0.0
        for j in range(ns):
            ry = ty[i] - sy[j]
            if k > 0.0:
                p = _periodic_trig(ry, ts[i] * sc[j] - tc[i] * ss[j], tc[i] * sc[j] + ts[i] * ss[j],
                                   tsh[i] * sch[j] - tch[i] * ssh[j],
                                   tch[i] * sch[j] - tsh[i] * ssh[j], k)
                kxx, kxy, kyx, kyy = _dl_periodic_block(p, nx[j], ny[j])
            else:
                kxx, kxy, kyx, kyy = _dl_block(tx[i] - sx[j], ry, nx[j], ny[j], 0.0)
            ax += kxx * gx[j] + kxy * gy[j]
            ay += kyx * gx[j] + kyy * gy[j]
        ux[i] = ax
        uy[i] = ay
    return ux, uy


@njit(cache=True)
def _dl_periodic_block(p, nx, ny):
    """Periodic double-layer 2x2 block from :func:`_periodic_trig`'s terms and the
    source normal (shared by :func:`dl_apply` and :func:`dl_matrix`)."""
    return (-INV4PI * (p[3] * nx + p[4] * ny), -INV4PI * (p[5] * nx + p[6] * ny),
            -INV4PI * (p[7] * nx + p[8] * ny), -INV4PI * (p[9] * nx + p[10] * ny))


@njit(cache=True)
def dl_matrix(tx, ty, sx, sy, nx, ny, w, k):
    """Dense double-layer matrix ``(2T, 2S)``, blocks ``[x; y]``, of sources at targets."""
    nt = tx.shape[0]
    ns = sx.shape[0]
    M = np.zeros((2 * nt, 2 * ns))
    if k > 0.0:
        # per-point half angles and the addition theorems, as in dl_apply
        ts, tc, tsh, tch = _half_angles(tx, ty, k)
        ss, sc, ssh, sch = _half_angles(sx, sy, k)
    for i in range(nt):
        for j in range(ns):
            if k > 0.0:
                p = _periodic_trig(ty[i] - sy[j], ts[i] * sc[j] - tc[i] * ss[j],
                                   tc[i] * sc[j] + ts[i] * ss[j],
                                   tsh[i] * sch[j] - tch[i] * ssh[j],
                                   tch[i] * sch[j] - tsh[i] * ssh[j], k)
                kxx, kxy, kyx, kyy = _dl_periodic_block(p, nx[j], ny[j])
            else:
                kxx, kxy, kyx, kyy = _dl_block(tx[i] - sx[j], ty[i] - sy[j], nx[j], ny[j], k)
            M[i, j] = kxx * w[j]
            M[i, ns + j] = kxy * w[j]
            M[nt + i, j] = kyx * w[j]
            M[nt + i, ns + j] = kyy * w[j]
    return M


@njit(cache=True, inline="always")
def _dl_block(rx, ry, nx, ny, k):
    """2x2 double-layer kernel ``-1/(4 pi) T_ijk n_k`` at separation ``r``."""
    if k > 0.0:
        p = _periodic_parts(rx, ry, k)
        txxx, txxy, txyx, txyy, tyxx, tyxy, tyyx, tyyy = (
            p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10])
    else:
        q = _free_parts(rx, ry)
        txxx, txxy, txyx, txyy, tyxx, tyxy, tyyx, tyyy = (
            q[3], q[4], q[4], q[5], q[4], q[5], q[5], q[6])
    kxx = -INV4PI * (txxx * nx + txxy * ny)
    kxy = -INV4PI * (txyx * nx + txyy * ny)
    kyx = -INV4PI * (tyxx * nx + tyxy * ny)
    kyy = -INV4PI * (tyyx * nx + tyyy * ny)
    return kxx, kxy, kyx, kyy


@njit(cache=True)
def self_matrices(x, y, xt, yt, xtt, ytt, k, with_dl):
    """Dense self operators of one closed curve with N equispaced parameter nodes.

    Parameters
    ----------
    x, y : (N,) float64
        Nodes.
    xt, yt, xtt, ytt : (N,) float64
        First and second derivatives with respect to the parameter in [0, 2 pi).
    k : float
        ``2 pi / L`` for the periodic kernel (adds the smooth image remainder), 0 for free space.
    with_dl : bool
        Also build the double layer (skipped when the viscosity contrast is 1).

    Returns
    -------
    S, D : (2N, 2N) float64
        Blocks ordered ``[x nodes, y nodes]``: ``u = S @ f`` and ``u = D @ q``
        (principal value; the jump ``(1 + lambda)/2`` is added by the caller).

    Notes
    -----
    The log part of the Stokeslet uses Kress's spectral quadrature for
    ``log(4 sin^2((t - s)/2))``; the remaining parts are smooth with the
    diagonal limits ``log|X'|`` and ``t t^T``, and ``-(c / 2 pi) t t^T`` for the
    double layer (Kress, *Linear integral equations*, 1999, sec. 12.3).
    """
    n = x.shape[0]
    h = 2.0 * math.pi / n
    S = np.zeros((2 * n, 2 * n))
    D = np.zeros((2 * n, 2 * n))
    sp = np.sqrt(xt * xt + yt * yt)
    # Kress weights R(d) for d = 0..n-1 (circulant)
    half = n // 2
    R = np.zeros(n)
    for d in range(n):
        ang = h * d
        acc = 0.0
        for m in range(1, half):
            acc += math.cos(m * ang) / m
        R[d] = -2.0 * h * acc - (4.0 * math.pi / (n * n)) * math.cos(half * ang)
    for i in range(n):
        for j in range(n):
            wj = h * sp[j]
            rj = R[(i - j) % n]
            rx = x[i] - x[j]
            ry = y[i] - y[j]
            if i == j:
                tx = xt[i] / sp[i]
                ty = yt[i] / sp[i]
                # log|x_i - x_j| = 1/2 log(4 sin^2) + log(|r| / |2 sin|), limit log|X'|
                smooth_log = math.log(sp[i])
                sxx = tx * tx
                sxy = tx * ty
                syy = ty * ty
                cur = (xt[i] * ytt[i] - yt[i] * xtt[i]) / sp[i] ** 3
                dxx = -cur / (2.0 * math.pi) * tx * tx
                dxy = -cur / (2.0 * math.pi) * tx * ty
                dyy = -cur / (2.0 * math.pi) * ty * ty
                kxx, kxy, kyx, kyy = dxx, dxy, dxy, dyy
            else:
                r2 = rx * rx + ry * ry
                s2 = 2.0 * math.sin(0.5 * h * (i - j))
                smooth_log = 0.5 * math.log(r2 / (s2 * s2))
                sxx = rx * rx / r2
                sxy = rx * ry / r2
                syy = ry * ry / r2
                if with_dl:
                    nx = yt[j] / sp[j]
                    ny = -xt[j] / sp[j]
                    kxx, kxy, kyx, kyy = _dl_block(rx, ry, nx, ny, 0.0)
                else:
                    kxx = kxy = kyx = kyy = 0.0
            # -log r = -1/2 * log(4 sin^2) - smooth_log ; Kress handles the first
            lw = -0.5 * rj * sp[j] - smooth_log * wj
            S[i, j] += INV4PI * (lw + sxx * wj)
            S[i, n + j] += INV4PI * sxy * wj
            S[n + i, j] += INV4PI * sxy * wj
            S[n + i, n + j] += INV4PI * (lw + syy * wj)
            if with_dl:
                D[i, j] += kxx * wj
                D[i, n + j] += kxy * wj
                D[n + i, j] += kyx * wj
                D[n + i, n + j] += kyy * wj
            if k > 0.0:
                p = _periodic_minus_free(rx, ry, k)
                S[i, j] += INV4PI * p[0] * wj
                S[i, n + j] += INV4PI * p[1] * wj
                S[n + i, j] += INV4PI * p[1] * wj
                S[n + i, n + j] += INV4PI * p[2] * wj
                if with_dl:
                    nx = yt[j] / sp[j]
                    ny = -xt[j] / sp[j]
                    D[i, j] += -INV4PI * (p[3] * nx + p[4] * ny) * wj
                    D[i, n + j] += -INV4PI * (p[5] * nx + p[6] * ny) * wj
                    D[n + i, j] += -INV4PI * (p[7] * nx + p[8] * ny) * wj
                    D[n + i, n + j] += -INV4PI * (p[9] * nx + p[10] * ny) * wj
    return S, D
