"""Two flat no-slip walls ``y = +-H`` of a channel periodic in x with period ``L``.

Why discretised periodic walls (Marple et al. 2016 style) rather than the
two-wall Green's function of Liron & Mochon (1976): the walls never move, so
their operator is built and factorised once, and each step costs two dense
products (membranes -> wall nodes, wall nodes -> membranes) with the closed-form
periodic Stokeslet; the Liron-Mochon kernel needs a Fourier integral per pair of
points per step. docs/simulator.md gives the measured numbers.

The wall density ``eta`` (force per length) is a single layer of periodic
Stokeslets. On a flat wall the log kernel ``log|2 sin(k x / 2)|`` is diagonal
in Fourier space (eigenvalue ``-L / (2|m|)``), so the self-interaction is exact
for band-limited densities. The two walls carry a null space (a uniform normal
density on either wall is a pure pressure); a bordered system removes it.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla

from . import kernels


class Walls:
    """Wall nodes, their factorised operator, and the flux correction.

    Parameters
    ----------
    half_width : float
        ``H``, half the distance between the walls (units of R0).
    period : float
        ``L``, the box length (units of R0).
    points_per_wall : int
        ``M`` equispaced nodes on each wall.
    """

    def __init__(self, half_width: float, period: float, points_per_wall: int):
        self.H = float(half_width)
        self.L = float(period)
        self.M = int(points_per_wall)
        self.k = 2.0 * math.pi / self.L
        self.h = self.L / self.M
        xs = np.arange(self.M) * self.h
        self.x = np.concatenate([xs, xs])
        self.y = np.concatenate([np.full(self.M, self.H), np.full(self.M, -self.H)])
        self.w = np.full(2 * self.M, self.h)
        self._lu = sla.lu_factor(self._bordered())

    def _log_matrix(self) -> np.ndarray:
        """``(M, M)`` quadrature of ``int log|2 sin(k (x - x')/2)| phi(x') dx'``."""
        m = np.fft.fftfreq(self.M, 1.0 / self.M)
        lam = np.zeros(self.M)
        nz = m != 0
        lam[nz] = -self.L / (2.0 * np.abs(m[nz]))
        col = np.real(np.fft.ifft(lam))
        idx = (np.arange(self.M)[:, None] - np.arange(self.M)[None, :]) % self.M
        return col[idx]

    def _bordered(self) -> np.ndarray:
        M = self.M
        n = 2 * M  # nodes
        A = np.zeros((2 * n, 2 * n))  # ordering: [fx all nodes, fy all nodes]
        logm = self._log_matrix()
        ones = np.full((M, M), self.h)
        for a in range(2):
            for b in range(2):
                ra = slice(a * M, (a + 1) * M)
                rb = slice(b * M, (b + 1) * M)
                if a == b:
                    A[ra, rb] = kernels.INV4PI * (-logm + ones)
                    A[n + a * M:n + (a + 1) * M, n + b * M:n + (b + 1) * M] = (
                        kernels.INV4PI * -logm)
                else:
                    dy = self.y[a * M] - self.y[b * M]
                    sxx, sxy, syy = _periodic_block(self.x[ra], self.x[rb], dy, self.k)
                    A[ra, rb] = kernels.INV4PI * sxx * self.h
                    A[ra, n + b * M:n + (b + 1) * M] = kernels.INV4PI * sxy * self.h
                    A[n + a * M:n + (a + 1) * M, rb] = kernels.INV4PI * sxy * self.h
                    A[n + a * M:n + (a + 1) * M, n + b * M:n + (b + 1) * M] = (
                        kernels.INV4PI * syy * self.h)
        null = np.zeros((2 * n, 2))
        null[n:n + M, 0] = 1.0
        null[n + M:, 1] = 1.0
        top = np.hstack([A, null])
        bottom = np.hstack([null.T, np.zeros((2, 2))])
        return np.vstack([top, bottom])

    def density(self, u_x: np.ndarray, u_y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Wall density that cancels the velocity ``(u_x, u_y)`` induced at the wall nodes."""
        rhs = np.concatenate([-u_x, -u_y, [0.0, 0.0]])
        sol = sla.lu_solve(self._lu, rhs)
        n = 2 * self.M
        return sol[:n], sol[n:2 * n]

    def velocity(self, tx, ty, eta_x, eta_y) -> tuple[np.ndarray, np.ndarray]:
        """Velocity at targets ``(tx, ty)`` of the wall density."""
        return kernels.sl_apply(tx, ty, self.x, self.y, eta_x, eta_y, self.w, self.k)

    def flux(self, fx_w: float, y_fw: float) -> float:
        """Flux through a cross-section of x-forces: ``sum f_x w`` and ``sum f_x w y0^2``.

        The x-mean of the periodic Stokeslet is ``1 - 2 pi |y - y0| / L``; its
        integral over ``[-H, H]`` is ``2H - 2 pi (H^2 + y0^2) / L``.
        """
        return kernels.INV4PI * (fx_w * (2 * self.H - 2 * math.pi * self.H**2 / self.L)
                                 - 2 * math.pi * y_fw / self.L)

    def wall_flux(self, eta_x: np.ndarray) -> float:
        """Flux of the wall density's x-forces (nodes at ``y0 = +-H``)."""
        fx = float(np.sum(eta_x) * self.h)
        return self.flux(fx, fx * self.H**2)


def _periodic_block(xa, xb, dy, k):
    rx = xa[:, None] - xb[None, :]
    ry = np.full_like(rx, dy)
    sx = np.sin(0.5 * k * rx)
    sy = np.sinh(0.5 * k * ry)
    d = 2.0 * (sy * sy + sx * sx)
    a = 0.5 * np.log(2.0 * d)
    ax = 0.5 * k * np.sin(k * rx) / d
    ay = 0.5 * k * np.sinh(k * ry) / d
    return -a - ry * ay + 1.0, ry * ax, -a + ry * ay


def double_layer_flux(y0, nx, ny, qx, qy, w, period: float) -> float:
    """Flux through a cross-section of a double layer (principal part, viscosity 1).

    The x-mean of ``-1/(4 pi) T_xjk n_k q_j`` is ``(1/(2L)) sgn(y - y0) (n_x q_y + n_y q_x)``,
    whose integral over ``[-H, H]`` is ``-(y0 / L) (n_x q_y + n_y q_x)``.
    """
    return float(-np.sum(y0 * (nx * qy + ny * qx) * w) / period)
