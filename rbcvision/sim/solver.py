"""Time stepping of vesicles in Stokes flow (dimensionless: R0, kappa, eta_out).

One step solves, for every vesicle ``i`` with its geometry frozen at ``X^n``,

    (1+lam)/2 u - (1-lam) D_ii u - S_ii f(X^n + theta dt u, sigma) = u_ext,
    X_s . u_s = (s_ref - |X'|) / (dt |X'|),

with ``f = -X_ssss + (sigma X_s)_s``, then ``X^{n+1} = X^n + dt u``.
``theta = 1`` is the semi-implicit scheme of Veerapaneni et al. (2009) — bending
and tension implicit, no bending step limit — and ``theta = 0`` the explicit
Euler scheme of the paper (still with the tension as a Lagrange multiplier).
The right side of the constraint pulls every element back to its reference
length, so the perimeter does not drift. ``u_ext`` holds the imposed flow, the
walls, the other vesicles, the Lennard-Jones force and the flux correction, all
from step ``n`` (explicit coupling, as in Veerapaneni et al. 2009), except for
close pairs: their double-layer coupling and the stiff adhesion Jacobian (both
sides of the spring, ``StepParams.lj_joint``) enter one joint solve.

Accuracy near contact: a source membrane closer than a few node spacings to a
target is Fourier-upsampled before the trapezoid rule (the error of the
trapezoid rule falls like ``exp(-2 pi d / h)``), which is the cheap form of the
near-singular quadrature of Quaife & Biros (2014). The step adapts to the area
error per unit time (first-order schemes) or to a Milne error estimate (adaptive
variable-step SBDF2, ``scheme = 'sbdf2'``), and to the smallest gap, so the
Lennard-Jones stiffness cannot blow a step up: a step that fails is retried smaller.

Kept as one module of ~970 lines: its schemes (explicit, semi-implicit, adaptive
SBDF2) share one frozen-geometry step, its operator cache and its stability
checks; the physics it assembles (forces, walls, kernels, adhesion) is in modules
of its own.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from . import blas, forces, kernels
from .outline import Geometry, geometry, resample
from .walls import Walls, double_layer_flux

log = logging.getLogger(__name__)


class SimulationError(RuntimeError):
    """A run that cannot continue (the step fell below its floor, NaN, crossing).

    Attributes
    ----------
    t : float
        Time reached, in tau.
    cause : str
        What failed (the last rejected step's reason).
    state : dict
        Diagnostics at the stop, solver units: ``max_u`` (largest node speed),
        ``max_u_vmax`` (the same over the centreline velocity, NaN without flow),
        ``max_sigma`` (largest |tension|, kappa / R0^2), ``area_drift`` (max relative).
    """

    def __init__(self, message: str, *, t: float = math.nan, cause: str = "",
                 state: dict | None = None):
        super().__init__(message)
        self.t = t
        self.cause = cause
        self.state = state or {}

    def describe(self, tau_s: float) -> str:
        """The message with the time in seconds and tau (``tau_s``: tau in seconds)."""
        d = self.state
        if not d:
            return f"{self.cause or self} at t = {self.t * tau_s:.4g} s ({self.t:.4g} tau)"
        return (f"{self.cause} at t = {self.t * tau_s:.4g} s ({self.t:.4g} tau): "
                + _state_text(d))


@dataclass(frozen=True)
class Model:
    """Dimensionless physics of a case (lengths R0, time eta_out R0^3/kappa)."""

    viscosity_ratio: float = 1.0
    """lambda = eta_in / eta_out."""
    flow: str = "poiseuille"
    """'poiseuille' (needs walls), 'parabolic' (unbounded Poiseuille, free space),
    'shear' (u = shear_rate * y) or 'none'."""
    vmax: float = 0.0
    """Centreline velocity of the undisturbed Poiseuille flow (= Ca)."""
    shear_rate: float = 0.0
    """For flow = 'shear'."""
    curvature: float = 0.0
    """For flow = 'parabolic': ``u = -curvature * y^2``, the unbounded Poiseuille flow
    in the frame of its centreline (Kaoui et al., PRL 103 (2009) 188101), whose
    centreline velocity is a Galilean shift; = eta c R0^4 / kappa for ``u = -c y^2``."""
    half_width: float | None = 2.0
    """H, half the wall distance; None for free space."""
    period: float | None = 20.0
    """L, length of the periodic box; None for free space (requires no walls)."""
    wall_spacing: float = 0.15
    """Target node spacing on the walls."""
    eps: float = 0.0
    """Lennard-Jones well depth eps R0^2 / kappa."""
    sig: float = 0.428 / 3.0
    """Lennard-Jones sigma / R0."""
    lj_cutoff: float = 2.5
    """Cut-off of the Lennard-Jones force in units of sig."""

    @property
    def walls(self) -> bool:
        return self.half_width is not None


#: Background flows of :class:`Model`.
FLOWS = ("poiseuille", "parabolic", "shear", "none")


@dataclass(frozen=True)
class StepParams:
    """Time-stepping controls (dimensionless times)."""

    scheme: str = "semi-implicit"
    """'semi-implicit' (default, first order), 'sbdf2' (second order, Veerapaneni et
    al. 2009) or 'explicit' (the paper's reference)."""
    dt: float = 1e-3
    """First (or fixed) step."""
    adaptive: bool = True
    """Adapt dt to the local error (``tol``); otherwise keep dt fixed."""
    tol: float = 1e-3
    """Allowed local error when adaptive. First-order schemes: the relative area change
    of a step beyond its first-order part, per unit time. 'sbdf2': the largest node
    error of one step (units of R0, estimated against a quadratic predictor)."""
    safety: float = 0.7
    """'sbdf2', adaptive: the next step is ``safety (tol / err)^(1/3)`` times this one
    (channel, 0.5 mm/s, 0.5 tau at tol 1e-6: 0.9 rejected 81 of 275 steps, 0.7 5 of 278)."""
    dt_min: float = 1e-9
    """Below this a run stops with SimulationError."""
    dt_max: float = 0.05
    """Largest step."""
    gap_fraction: float = 0.2
    """A step may close at most this fraction of the smallest gap."""
    upsample_near: float = 4.0
    """Upsample a source closer than this many of its node spacings."""
    implicit_near: bool = True
    """Couple the double layers of close membranes implicitly (one joint solve)."""
    filter: bool = True
    """Damp the top Fourier modes of the adhesion force (anti-aliasing; _spectral_filter)."""
    lj_step_factor: float = 0.5
    """Explicit scheme: dt <= lj_step_factor / (adhesion relaxation rate of the stiffest node)."""
    lj_step_factor_implicit: float = 8.0
    """The same bound for the semi-implicit scheme, with ``lj_joint``; 4-8 measured
    safe over the paper sweep's cases, 16 not (docs/simulator_benchmarks.md, section
    6). With the partner lagged (``lj_joint=False``) keep it <= 1."""
    lj_joint: bool = True
    """Take the partner's side of the adhesion Jacobian implicitly too: a close pair's
    unknowns go into one joint solve with the cross terms ``d f_i / d X_j`` (as Quaife &
    Biros 2014 couple close vesicles), so the gap mode is backward Euler in the relative
    motion. False: the partner's motion is lagged, ``J (u_i - v_j^n)``."""
    lj_targets: bool = True
    """Evaluate the adhesion force on upsampled targets and project it on the N modes:
    the contact edge bends on sqrt(kappa / 2W) (0.08 R0 for Dex150), below the node
    spacing, and the force sampled at the nodes aliased (Dex150 runs died < 1 tau)."""
    length_relax: float = 1e-2
    """Time over which a local length error is pulled back (at least dt; adaptive SBDF2
    keeps its steps below ``SBDF2_RELAX_STEPS`` times this)."""
    correct_area: bool = False
    """After every accepted step move each membrane along its normal by
    ``(A0 - A) / L`` so that its enclosed area returns to the initial one (the
    area correction of Kabacaoglu, Quaife & Biros 2018). The continuous flow keeps
    the area exactly; the discrete steps do not, and unequal drifts of two
    vesicles make them unequal in size and speed (docs/simulator.md, "Area
    correction")."""
    filter_velocity: bool = True
    """Damp the top Fourier modes of every membrane velocity (``VELOCITY_FILTER_ORDER``):
    without it the grid-scale modes of the outline grow (x10 in 4 tau at Ca = 50, N = 48)
    until the outline breaks and the step collapses (docs/simulator.md, "Grid-scale
    instability"). Only the top ~10 % of the modes are touched."""


@dataclass
class State:
    """Positions, tensions and last velocities of every vesicle."""

    t: float
    X: list[np.ndarray]
    sigma: list[np.ndarray]
    u: list[np.ndarray]
    s_ref: list[float] = field(default_factory=list)
    area0: list[float] = field(default_factory=list)
    length0: list[float] = field(default_factory=list)


class Simulation:
    """Vesicles in a periodic channel (or free space), advanced by :meth:`advance`.

    Parameters
    ----------
    model : Model
    outlines : list of (N, 2) ndarray
        Initial counter-clockwise outlines, equal arclength, units of R0.
    params : StepParams
    """

    def __init__(self, model: Model, outlines, params: StepParams | None = None):
        self.model = model
        self.params = params or StepParams()
        _validate_outlines(model, outlines)
        if self.params.scheme not in ("semi-implicit", "explicit", "sbdf2"):
            raise ValueError(f"scheme must be 'semi-implicit', 'explicit' or 'sbdf2', got "
                             f"{self.params.scheme!r}")
        if model.flow not in FLOWS:
            raise ValueError(f"flow must be one of {FLOWS}, got {model.flow!r}")
        if model.flow == "poiseuille" and not model.walls:
            raise ValueError("flow = 'poiseuille' needs walls (half_width); use flow = "
                             "'parabolic' for an unbounded Poiseuille flow")
        if model.flow == "parabolic" and model.walls:
            raise ValueError("flow = 'parabolic' is unbounded (half_width None); between "
                             "walls use flow = 'poiseuille'")
        self.theta = 0.0 if self.params.scheme == "explicit" else 1.0
        # sbdf2: the accepted states before the current one, latest first (at most 2)
        self._history: list[State] = []
        self.lam = float(model.viscosity_ratio)
        self.k = 2 * math.pi / model.period if model.period else 0.0
        self.walls = None
        if model.walls:
            m = int(2 * math.ceil(model.period / model.wall_spacing / 2))
            self.walls = Walls(model.half_width, model.period, m)
        X = [np.ascontiguousarray(o, dtype=float) for o in outlines]
        g = [geometry(x) for x in X]
        self.state = State(
            t=0.0, X=X, sigma=[np.zeros(x.shape[0]) for x in X],
            u=[np.zeros_like(x) for x in X],
            s_ref=[gi.length / (2 * math.pi) for gi in g],
            area0=[gi.area for gi in g], length0=[gi.length for gi in g])
        self.dt = self.params.dt
        self.lj_rate = 0.0
        self.steps = 0
        self.rejected = 0
        # Consistent tension and velocity at t = 0: iterate the coupling at rest.
        for _ in range(3):
            _, sig, u = self._solve(self.state, self.dt, move=False)
            self.state.sigma, self.state.u = sig, u

    # ------------------------------------------------------------------ physics
    def background(self, x, y):
        m = self.model
        if m.flow == "poiseuille":
            return m.vmax * (1 - (y / m.half_width) ** 2), np.zeros_like(y)
        if m.flow == "parabolic":
            return -m.curvature * y**2, np.zeros_like(y)
        if m.flow == "shear":
            return m.shear_rate * y, np.zeros_like(y)
        return np.zeros_like(x), np.zeros_like(y)

    def _pair_shift(self, Xi, Xj) -> float:
        if not self.k:
            return 0.0
        L = self.model.period
        return L * round((Xi[:, 0].mean() - Xj[:, 0].mean()) / L)

    def _near_source(self, gj: Geometry, Xj_shifted, targets, factor_floor=1):
        """Source nodes, weights, normals (upsampled if any target is close)."""
        h = gj.length / gj.n
        p = factor_floor
        if _bbox_gap(targets, Xj_shifted) >= self.params.upsample_near * h:
            return p  # far apart: no node-to-node distances needed
        d = _min_distance(targets, Xj_shifted)
        if d < self.params.upsample_near * h:
            p = max(p, int(min(16, math.ceil(self.params.upsample_near * h / max(d, 1e-3)))))
        return p

    def lj_forces(self, X, G, U=None):
        """``(2, N)`` Lennard-Jones force density on each vesicle."""
        m = self.model
        out = [np.zeros((2, x.shape[0])) for x in X]
        self.lj_rate = 0.0
        self.lj_jac = [None] * len(X)
        self.lj_jv = [np.zeros((x.shape[0], 2)) for x in X]
        self.lj_cross = {}
        if m.eps == 0 or len(X) < 2:
            return out
        rcut = m.lj_cutoff * m.sig
        for i in range(len(X)):
            for j in range(len(X)):
                if i == j:
                    continue
                shift = self._pair_shift(X[i], X[j])
                Xj = X[j] + np.array([shift, 0.0])
                if _bbox_gap(X[i], Xj) > rcut:
                    continue  # neighbour list: far pairs skipped
                h = G[j].length / G[j].n
                p = max(1, int(math.ceil(4 * h / m.sig)))
                src = resample(Xj.T, p * X[j].shape[0])
                w = np.full(src.shape[1], G[j].length / src.shape[1])
                v = resample(U[j].T, src.shape[1]) if U is not None else np.zeros_like(src)
                fx, fy, stiff, jac, jv = forces.lj_force(X[i][:, 0], X[i][:, 1], src[0],
                                                         src[1], w, v[0], v[1], m.eps, m.sig,
                                                         rcut)
                if self.params.lj_joint and self.theta:
                    # the partner's side of the spring, implicit in the joint solve
                    M = forces.lj_cross_jacobian(X[i][:, 0], X[i][:, 1], src[0], src[1], w,
                                                 m.eps, m.sig, rcut)
                    R = _resample_matrix(X[j].shape[0], src.shape[1])
                    ns = src.shape[1]
                    self.lj_cross[(i, j)] = np.hstack([M[:, :ns] @ R, M[:, ns:] @ R])
                else:
                    self.lj_jv[i] += jv
                if self.params.lj_targets:
                    # the force density varies on the scale sig < node spacing: evaluate it
                    # on upsampled targets and keep its band-limited part (an L2 projection
                    # onto the N modes) instead of sampling it at the nodes (aliasing)
                    nt = p * X[i].shape[0]
                    tgt = resample(X[i].T, nt)
                    fxu, fyu = forces.lj_force(tgt[0], tgt[1], src[0], src[1], w, v[0], v[1],
                                               m.eps, m.sig, rcut)[:2]
                    fx, fy = resample(np.stack([fxu, fyu]), X[i].shape[0])
                out[i] += np.stack([fx, fy])
                self.lj_jac[i] = jac if self.lj_jac[i] is None else self.lj_jac[i] + jac
                # relaxation rate of a node-scale gap mode: spring constant times the
                # mobility of the shortest mode (h / 4 pi per membrane, both move),
                # reduced by 2 / (1 + lam) for the inner viscosity
                hi = G[i].length / G[i].n
                rate = float(stiff.max()) * hi / (2 * math.pi) * 2 / (1 + self.lam)
                self.lj_rate = max(self.lj_rate, rate)
        return out

    def _source(self, X, gj, f, q, p):
        """Upsampled source data for vesicle ``j`` (nodes, weights, normals, f, q)."""
        if p == 1:
            return gj.x, gj.y, gj.weights, gj.nx, gj.ny, f[0], f[1], q[:, 0], q[:, 1]
        n = gj.n * p
        xy = resample(X.T, n)
        gu = geometry(xy.T)
        fu = resample(f, n)
        qu = resample(q.T, n)
        return gu.x, gu.y, gu.weights, gu.nx, gu.ny, fu[0], fu[1], qu[0], qu[1]

    def _external(self, state: State, G, F):
        """Velocity on every vesicle from everything but its own layer operators.

        ``F``: ``(2, N)`` force density per vesicle (unused, may be None, without walls
        and with one vesicle).
        """
        m, lam, k = self.model, self.lam, self.k
        X, Q = state.X, state.u
        nv = len(X)
        self._couple = {}
        ext = []
        for i in range(nv):
            ux, uy = self.background(X[i][:, 0], X[i][:, 1])
            ext.append(np.stack([ux, uy]))
        if self.walls is not None:
            W = self.walls
            wu = np.zeros(W.x.shape[0])
            wv = np.zeros(W.x.shape[0])
            flux = 0.0
            for j in range(nv):
                gj = G[j]
                Xj = X[j] - np.array([m.period * math.floor(X[j][:, 0].mean() / m.period), 0])
                # nearness to a flat wall is the distance in y
                dwall = m.half_width - float(np.max(np.abs(Xj[:, 1])))
                p = 1
                if dwall < self.params.upsample_near * gj.length / gj.n:
                    p = int(min(16, math.ceil(self.params.upsample_near * gj.length / gj.n
                                              / max(dwall, 1e-3))))
                sx, sy, w, nx, ny, fx, fy, qx, qy = self._source(Xj, gj, F[j], Q[j], p)
                a = kernels.sl_apply(W.x, W.y, sx, sy, fx, fy, w, k)
                wu += a[0]
                wv += a[1]
                flux += W.flux(float(np.sum(fx * w)), float(np.sum(fx * w * sy**2)))
                if lam != 1.0:
                    b = kernels.dl_apply(W.x, W.y, sx, sy, nx, ny, qx, qy, w, k)
                    wu += (1 - lam) * b[0]
                    wv += (1 - lam) * b[1]
                    flux += (1 - lam) * double_layer_flux(sy, nx, ny, qx, qy, w, m.period)
                    # inside a vesicle the representation gives lam * u, not u: remove
                    # the excess (lam - 1) int u_x dA = (lam - 1) oint x (u . n) ds
                    # (about the mean node: x is unwrapped, and the spatial error of
                    # oint u.n times |x| would leak into the flux)
                    inner = float(np.sum((gj.x - gj.x.mean())
                                         * (Q[j][:, 0] * gj.nx + Q[j][:, 1] * gj.ny)
                                         * gj.weights))
                    flux -= (lam - 1) * inner / m.period
            ex, ey = W.density(wu, wv)
            self.last_wall_density = (ex, ey)
            flux += W.wall_flux(ex)
            # keep the flux of the undisturbed flow (an isolated channel, as the paper's
            # two-wall Green's function): add the Poiseuille flow that cancels it
            delta = -flux / (4 * m.half_width / 3)
            self.last_flux_correction = delta
            for i in range(nv):
                near = m.half_width - self.params.upsample_near * W.h
                need_up = np.max(np.abs(X[i][:, 1])) > near
                if need_up:
                    p = 4
                    xs = np.concatenate([np.arange(W.M * p) * W.h / p] * 2)
                    ys = np.concatenate([np.full(W.M * p, W.H), np.full(W.M * p, -W.H)])
                    exu = np.concatenate([resample(ex[:W.M], W.M * p), resample(ex[W.M:], W.M * p)])
                    eyu = np.concatenate([resample(ey[:W.M], W.M * p), resample(ey[W.M:], W.M * p)])
                    a = kernels.sl_apply(X[i][:, 0], X[i][:, 1], xs, ys, exu, eyu,
                                         np.full(xs.shape[0], W.h / p), k)
                else:
                    a = W.velocity(X[i][:, 0], X[i][:, 1], ex, ey)
                ext[i] += np.stack(a)
                ext[i][0] += delta * (1 - (X[i][:, 1] / m.half_width) ** 2)
        for i in range(nv):
            for j in range(nv):
                if i == j:
                    continue
                shift = self._pair_shift(X[i], X[j])
                Xj = X[j] + np.array([shift, 0.0])
                p = self._near_source(G[j], Xj, X[i])
                sx, sy, w, nx, ny, fx, fy, qx, qy = self._source(Xj, G[j], F[j], Q[j], p)
                a = kernels.sl_apply(X[i][:, 0], X[i][:, 1], sx, sy, fx, fy, w, k)
                ext[i] += np.stack(a)
                if lam != 1.0 and p > 1 and self.params.implicit_near:
                    # close membranes: their double-layer coupling goes into the joint
                    # solve (lagged, it amplifies near contact and blew runs up)
                    R = _resample_matrix(G[j].n, sx.shape[0])
                    Dm = kernels.dl_matrix(X[i][:, 0], X[i][:, 1], sx, sy, nx, ny, w, k)
                    ns = sx.shape[0]
                    self._couple[(i, j)] = (1 - lam) * np.hstack(
                        [Dm[:, :ns] @ R, Dm[:, ns:] @ R])
                elif lam != 1.0:
                    b = kernels.dl_apply(X[i][:, 0], X[i][:, 1], sx, sy, nx, ny, qx, qy, w, k)
                    ext[i] += (1 - lam) * np.stack(b)
        return ext

    def velocity_at(self, points: np.ndarray) -> np.ndarray:
        """Fluid velocity ``(P, 2)`` at ``points`` ``(P, 2)`` away from the membranes.

        Uses the current positions, forces and membrane velocities (plain
        trapezoid rule: keep the points a few node spacings from any membrane).
        """
        pts = np.asarray(points, dtype=float)
        tx, ty = np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])
        st = self.state
        G = [geometry(x) for x in st.X]
        flj = self.lj_forces(st.X, G)
        F = [forces.membrane_force(g, s) + f for g, s, f in zip(G, st.sigma, flj, strict=True)]
        ux, uy = self.background(tx, ty)
        ux, uy = ux.copy(), uy.copy()
        if self.walls is not None:
            self._external(st, G, F)  # sets the wall density and the flux correction
            a = self.walls.velocity(tx, ty, *self.last_wall_density)
            ux += a[0] + self.last_flux_correction * (1 - (ty / self.model.half_width) ** 2)
            uy += a[1]
        for g, f, q in zip(G, F, st.u, strict=True):
            a = kernels.sl_apply(tx, ty, g.x, g.y, f[0], f[1], g.weights, self.k)
            ux += a[0]
            uy += a[1]
            if self.lam != 1.0:
                b = kernels.dl_apply(tx, ty, g.x, g.y, g.nx, g.ny, q[:, 0].copy(),
                                     q[:, 1].copy(), g.weights, self.k)
                ux += (1 - self.lam) * b[0]
                uy += (1 - self.lam) * b[1]
        return np.stack([ux, uy], axis=1)

    def _folded(self, state: State) -> State:
        """``state`` with every vesicle moved by whole periods into the first box.

        The outlines are kept unwrapped (``state.X``), but the physics is periodic:
        computing in the first box keeps the round-off of |x| ~ 1000 R0 (long runs
        at high flow) out of the spectral derivatives and the kernels.
        """
        if not self.k:
            return state
        L = self.model.period
        X = [x - np.array([L * math.floor(x[:, 0].mean() / L), 0.0]) for x in state.X]
        return State(state.t, X, state.sigma, state.u, state.s_ref, state.area0,
                     state.length0)

    def _solve(self, state: State, dt: float, *, move: bool = True, base=None,
               h: float | None = None, current: State | None = None):
        """One step from ``state``: new positions, tensions and velocities.

        ``base``, ``h``: the new positions are ``base + h u`` with the implicit forces
        at them (default ``state.X`` and ``dt``: backward Euler in the membrane force);
        SBDF2 passes ``(4 X^n - X^{n-1}) / 3`` and ``2 dt / 3`` with ``state`` at the
        extrapolated ``2 X^n - X^{n-1}`` and ``current`` at ``X^n``.

        The adhesion force is linearised about ``current`` (default ``state``):
        ``f(X^{n+1}) ~ f(X^n) + J (X^{n+1} - X^n)``, second order as well, and it keeps
        the r^-13 core away from extrapolated positions (an SBDF2 Dex150 pair at fixed
        dt = 2e-5 touched at 0.027 tau instead of 0.016; what stopped it for good is
        the lagged coupling of :meth:`_step`).
        """
        lam, theta = self.lam, self.theta
        h = dt if h is None else h
        given = state
        state = self._folded(state)
        G = [geometry(x) for x in state.X]
        lj_at = state if current is None else current
        Xl, Gl = state.X, G
        if current is not None and self.model.eps:
            # current folded by the same whole periods as the extrapolation
            Xl = [c - np.array([a[0, 0] - f[0, 0], 0.0])
                  for c, a, f in zip(current.X, given.X, state.X, strict=True)]
            Gl = [geometry(x) for x in Xl]
        flj = self.lj_forces(Xl, Gl, lj_at.u)
        if self.params.filter and self.model.eps:
            flj = [_spectral_filter(f.T).T for f in flj]
        F = None  # the explicit forces only act through the walls and the other vesicles
        if self.walls is not None or len(G) > 1:
            F = [forces.membrane_force(g, s) + f
                 for g, s, f in zip(G, state.sigma, flj, strict=True)]
        ext = self._external(state, G, F)
        newX, newS, newU = [], [], []
        systems = []
        # SBDF2: displacement base - X^n of every vesicle, [x..., y...] (shift-invariant)
        delta = None if base is None else [np.concatenate([b[:, 0] - x[:, 0], b[:, 1] - x[:, 1]])
                                           for b, x in zip(base, (current or given).X,
                                                           strict=True)]
        lj_rhs = [0.0] * len(G)
        for i, g in enumerate(G):
            n = g.n
            S, D = kernels.self_matrices(g.x, g.y, g.xt, g.yt, g.xtt, g.ytt, self.k, lam != 1.0)
            B, T, Div = forces.operators(g)
            SB = np.hstack([S[:, :n] @ B, S[:, n:] @ B])
            A11 = (0.5 * (1 + lam)) * np.eye(2 * n)
            if lam != 1.0:
                A11 -= (1 - lam) * D
            if theta:
                if base is not None and self.params.filter_velocity:
                    # SBDF2: the nodes move by h F u (F: the velocity filter), so the
                    # implicit bending must act on base + h F u. Against base + h u, a
                    # stiff mode partly cut by F relaxed by a fixed fraction per step,
                    # not per unit time: order ~1.3 (docs/simulator.md, "Adaptive SBDF2")
                    BF = B @ _filter_matrix(n)
                    A11 += (theta * h) * np.hstack([S[:, :n] @ BF, S[:, n:] @ BF])
                else:
                    A11 += (theta * h) * SB
                jac = self.lj_jac[i] if self.model.eps else None
                if jac is not None:
                    # adhesion stiffness implicit in the vesicle's own motion (the partner
                    # explicit): the gap mode then decays for any dt, (1-a)/(1+a) per step
                    J = np.zeros((2 * n, 2 * n))
                    idx = np.arange(n)
                    J[idx, idx] = jac[:, 0]
                    J[idx, n + idx] = jac[:, 1]
                    J[n + idx, idx] = jac[:, 1]
                    J[n + idx, n + idx] = jac[:, 2]
                    A11 -= (theta * h) * (S @ J)
                    if delta is not None:
                        # SBDF2: the new position is base + h u, the force linearised
                        # about X^n: f = f(X^n) + J (base - X^n + h u)
                        lj_rhs[i] = lj_rhs[i] + S @ (J @ delta[i])
                    # partner motion: f(X + dt u, Y + dt v) ~ f + dt (J u + K v), K v in the
                    # joint solve (lj_joint) or lagged, K v ~ -J v^n (lj_jv, zero if joint)
                    ext[i] = ext[i] - (theta * h) * (S @ self.lj_jv[i].T.ravel()).reshape(2, n)
                    for (a, j), K in self.lj_cross.items():
                        if a == i:
                            C = (theta * h) * (S @ K)
                            if delta is not None:
                                lj_rhs[i] = lj_rhs[i] + S @ (K @ delta[j])
                            prev = self._couple.get((i, j))
                            self._couple[(i, j)] = C if prev is None else prev + C
            A = np.block([[A11, -S @ T], [Div, np.zeros((n, n))]])
            Xv = np.concatenate([g.x, g.y])
            if base is not None:  # folded into the first box by the same whole periods
                shift = given.X[i][0, 0] - state.X[i][0, 0]
                Xv = np.concatenate([base[i][:, 0] - shift, base[i][:, 1]])
            rhs1 = ext[i].ravel() + S @ flj[i].ravel() - SB @ Xv + lj_rhs[i]
            # pull each element back to its reference length over a few steps, at a
            # rate that does not grow without bound as dt -> 0 (keeps the error O(dt))
            relax = max(h, self.params.length_relax)
            # SBDF2: the new element lengths are those of base + h u
            speed = g.speed if base is None else geometry(base[i]).speed
            rhs2 = (state.s_ref[i] - speed) / (relax * g.speed)
            systems.append((A, np.concatenate([rhs1, rhs2])))
        sols = _solve_coupled(systems, self._couple)
        for i, (g, sol) in enumerate(zip(G, sols, strict=True)):
            n = g.n
            u = np.stack([sol[:n], sol[n:2 * n]], axis=1)
            if self.params.filter_velocity:
                # anti-aliasing: no grid-scale mode can grow (StepParams.filter_velocity)
                u = _filter_velocity(u, g)
            newU.append(u)
            newS.append(sol[2 * n:])
            start = given.X[i] if base is None else base[i]
            newX.append(start + h * u if move else given.X[i])
        return newX, newS, newU

    # ------------------------------------------------------------------ stepping
    def _gap_limit(self, X, U) -> float:
        """Largest dt that closes at most ``gap_fraction`` of the smallest gap."""
        if len(X) < 2 and self.walls is None:
            return math.inf
        best = math.inf
        for i in range(len(X)):
            if self.walls is not None:
                gap = self.model.half_width - np.abs(X[i][:, 1])
                vy = np.abs(U[i][:, 1])
                rate = np.max(vy / np.maximum(gap, 1e-12))
                if rate > 0:
                    best = min(best, self.params.gap_fraction / rate)
            for j in range(i + 1, len(X)):
                shift = self._pair_shift(X[i], X[j])
                Xj = X[j] + np.array([shift, 0.0])
                if _bbox_gap(X[i], Xj) > 1.0:
                    continue
                d = np.sqrt(((X[i][:, None, :] - Xj[None, :, :]) ** 2).sum(-1))
                a, b = np.unravel_index(np.argmin(d), d.shape)
                rel = np.abs(U[i][a] - U[j][b]).sum()
                if rel > 0:
                    best = min(best, self.params.gap_fraction * d[a, b] / rel)
        return best

    def _check(self, X) -> str | None:
        for x in X:
            if not np.all(np.isfinite(x)):
                return "non-finite positions"
            if self.walls is not None and np.max(np.abs(x[:, 1])) >= self.model.half_width:
                return "a membrane crossed a wall"
        floor = 0.3 * self.model.sig if self.model.eps > 0 else 0.01
        for i in range(len(X)):
            for j in range(i + 1, len(X)):
                shift = self._pair_shift(X[i], X[j])
                Xj = X[j] + np.array([shift, 0.0])
                if _bbox_gap(X[i], Xj) > floor:
                    continue
                if _min_distance(X[i], Xj) < floor:
                    return "two membranes touched"
        return None

    def advance(self, t_stop: float) -> None:
        """Advance to ``t_stop`` (exactly), adapting the step if asked."""
        with blas.single_thread():
            self._advance(t_stop)

    def _advance(self, t_stop: float) -> None:
        P = self.params
        bdf2 = P.scheme == "sbdf2"
        while t_stop - self.state.t > 1e-12 * max(1.0, abs(t_stop)):
            remaining = t_stop - self.state.t
            dt = min(self.dt, P.dt_max)
            if bdf2 and P.adaptive and self._history:
                # variable-step BDF2 is zero-stable only for step ratios below 1 + sqrt(2)
                dt = min(dt, MAX_STEP_RATIO * (self.state.t - self._history[0].t))
                # above length_relax the length constraint switches to a one-step
                # pull-back (relax = h), another model: keep h = 2/3 dt below it
                dt = min(dt, SBDF2_RELAX_STEPS * P.length_relax)
            # land on t_stop without a sliver of a step at the end
            dt = remaining if remaining <= 1.2 * dt else min(dt, 0.5 * remaining)
            if P.adaptive:
                dt = min(dt, self._gap_limit(self.state.X, self.state.u))
                if self.lj_rate > 0:
                    factor = P.lj_step_factor_implicit if self.theta else P.lj_step_factor
                    dt = min(dt, factor / self.lj_rate)
            while True:
                if dt < P.dt_min:
                    cause = f"time step fell below {P.dt_min:g} ({self._last_reason})"
                    d = self.diagnostics()
                    raise SimulationError(
                        f"{cause} at t = {self.state.t:.6g} tau: {_state_text(d)}",
                        t=self.state.t, cause=cause, state=d)
                X, S, U = self._step(dt)
                reason = self._check(X)
                err, local = 0.0, bdf2 and len(self._history) == 2
                if reason is None and P.adaptive:
                    if local:
                        err = self._bdf2_error(X, dt)
                        if err > P.tol:
                            reason = f"local error {err:.2e} R0 in one step"
                    else:
                        err = max(_time_error(x0, x, dt) / a0
                                  for x, x0, a0 in zip(X, self.state.X, self.state.area0,
                                                       strict=True))
                        # 1e-11: round-off of the area itself, so tiny steps always pass
                        if err > P.tol * dt + 1e-11:
                            reason = f"area error {err:.2e} in one step"
                if reason is None:
                    break
                self._last_reason = reason
                log.debug("t = %.6g dt = %.3g rejected: %s", self.state.t, dt, reason)
                if not P.adaptive:
                    d = self.diagnostics()
                    raise SimulationError(
                        f"step failed ({reason}) at t = {self.state.t:.6g} tau: "
                        f"{_state_text(d)}", t=self.state.t, cause=f"step failed ({reason})",
                        state=d)
                self.rejected += 1
                if reason.startswith("local"):
                    dt *= max(0.2, P.safety * (P.tol / err) ** (1 / 3))
                else:
                    dt *= 0.5
            if P.correct_area:
                X = [_restore_area(x, a0) for x, a0 in zip(X, self.state.area0, strict=True)]
            if bdf2:
                self._history = [self.state, *self._history[:1]]
            self.state = State(self.state.t + dt, X, S, U, self.state.s_ref,
                               self.state.area0, self.state.length0)
            self.steps += 1
            if P.adaptive and local:
                # second order: local error ~ dt^3 (error per step: an error per unit
                # time cannot be met at any dt while the start-up transient decays)
                grow = P.safety * (P.tol / max(err, 1e-300)) ** (1 / 3)
                self.dt = dt * min(2.0, max(0.2, grow))
            elif P.adaptive:
                # first-order scheme: error per step ~ dt^2, per unit time ~ dt
                grow = 0.9 * P.tol * dt / max(err, 1e-300)
                self.dt = max(min(self.dt * 2.0, dt * min(2.0, max(0.3, grow))), dt * 0.3)

    _last_reason = ""

    def _bdf2_error(self, X, dt: float) -> float:
        """Local error estimate (R0) of an SBDF2 step to ``X`` (Milne's device).

        The quadratic through the last three accepted outlines (steps ``h1``, ``h2``
        before this one), extrapolated to ``t + dt``, is off by ``Kp X'''``, ``Kp =
        dt (dt + h1) (dt + h1 + h2) / 6``, the variable-step BDF2 step by ``-Kc X'''``,
        ``Kc = dt^2 (dt + h1) (1 + w) / (6 (1 + 2 w))``, ``w = dt / h1``, so the step's
        error is ``Kc / (Kp + Kc)`` of their difference (``2/11`` at equal steps): the
        estimate of BDF codes such as CVODE, free of any extra solve. Each Fourier
        mode ``k`` of the difference is divided by ``1 + dt r_k``, ``r_k`` the bending
        relaxation rate of the mode on a circle of the same perimeter: the stiff modes
        are damped by the implicit step, and their start-up mismatch is not an error
        that grows (Shampine's filtered estimate for stiff problems, Hairer & Wanner,
        Solving ODEs II, IV.8). Largest node distance over the vesicles.
        """
        t0, (s1, s2) = self.state.t, self._history
        t, t1, t2 = t0 + dt, s1.t, s2.t
        w0 = (t - t1) * (t - t2) / ((t0 - t1) * (t0 - t2))
        w1 = (t - t0) * (t - t2) / ((t1 - t0) * (t1 - t2))
        w2 = (t - t0) * (t - t1) / ((t2 - t0) * (t2 - t1))
        err = 0.0
        for x, a, b, c, l0 in zip(X, self.state.X, s1.X, s2.X, self.state.length0,
                                  strict=True):
            d = x - (w0 * a + w1 * b + w2 * c)
            n = d.shape[0]
            k = np.abs(np.fft.fftfreq(n, 1.0 / n))
            # mode k of a circle of radius R: bending force k^4 / R^4 (kappa = 1) times
            # the mobility R / (4 k) of the single layer, over (1 + lam) / 2
            radius = l0 / (2 * math.pi)
            rate = k**3 / (4 * radius**3) * 2 / (1 + self.lam)
            d = np.fft.ifft(np.fft.fft(d[:, 0] + 1j * d[:, 1]) / (1 + dt * rate))
            err = max(err, float(np.abs(d).max()))
        h1, h2 = t0 - t1, t1 - t2
        w = dt / h1
        kp = dt * (dt + h1) * (dt + h1 + h2) / 6
        kc = dt * dt * (dt + h1) * (1 + w) / (6 * (1 + 2 * w))
        return kc / (kp + kc) * err

    def _step(self, dt: float):
        """New positions, tensions, velocities after ``dt`` (not yet accepted).

        SBDF2 (``scheme = 'sbdf2'``, Veerapaneni et al. 2009), variable step with the
        ratio ``w = dt / dt_prev``: ``((1+2w) X^{n+1} - (1+w)^2 X^n + w^2 X^{n-1})
        / ((1+w) dt) = u`` with bending and tension implicit at ``X^{n+1}`` and
        everything else (geometry, operators, walls, other vesicles) at the linear
        extrapolation ``(1+w) X^n - w X^{n-1}`` (``w = 1``: ``(3 X^{n+1} - 4 X^n +
        X^{n-1}) / (2 dt)`` at ``2 X^n - X^{n-1}``); its first step is the
        first-order one. The implicit bending acts on ``base + h F u``, ``F`` the
        velocity filter, since that is where the nodes go (second order with the filter).
        """
        st = self.state
        if self.params.scheme != "sbdf2" or not self._history:
            return self._solve(st, dt)
        old = self._history[0]
        w = dt / (st.t - old.t)
        if len(st.X) == 1:
            # one vesicle: the explicit coupling (walls) at the extrapolated tension and
            # velocity too, second order. Not with several: the tension answers the
            # partner (and the r^-13 core) at once and its extrapolation amplified a
            # step-to-step oscillation (a Dex150 pair touched at 0.016 tau even at fixed
            # dt = 2e-5; BS pairs 0.8 and 1.6 um apart blew up at 0.2-4 tau); lagged,
            # the vesicle-vesicle and wall coupling is first order
            sig = [(1 + w) * a - w * b for a, b in zip(st.sigma, old.sigma, strict=True)]
            vel = [(1 + w) * a - w * b for a, b in zip(st.u, old.u, strict=True)]
        else:
            sig, vel = st.sigma, st.u
        ext = State(st.t, [(1 + w) * a - w * b for a, b in zip(st.X, old.X, strict=True)],
                    sig, vel, st.s_ref, st.area0, st.length0)
        base = [((1 + w) ** 2 * a - w * w * b) / (1 + 2 * w)
                for a, b in zip(st.X, old.X, strict=True)]
        return self._solve(ext, dt, base=base, h=dt * (1 + w) / (1 + 2 * w), current=st)

    # ---------------------------------------------------------------- diagnostics
    def diagnostics(self) -> dict:
        """Largest node speed (also over vmax), largest |tension| and area drift now."""
        st = self.state
        umax = max(float(np.max(np.hypot(u[:, 0], u[:, 1]))) for u in st.u)
        smax = max(float(np.max(np.abs(s))) for s in st.sigma)
        m = self.model
        v = {"poiseuille": m.vmax, "parabolic": m.curvature}.get(m.flow, m.shear_rate)
        return {"max_u": umax, "max_u_vmax": umax / v if v else math.nan,
                "max_sigma": smax, "area_drift": self.drift()[0]}

    def drift(self) -> tuple[float, float]:
        """Largest relative area and perimeter change since t = 0 over vesicles."""
        da = max(abs(geometry(x).area - a0) / a0
                 for x, a0 in zip(self.state.X, self.state.area0, strict=True))
        dl = max(abs(geometry(x).length - l0) / l0
                 for x, l0 in zip(self.state.X, self.state.length0, strict=True))
        return da, dl


MAX_STEP_RATIO = 2.0
"""Largest ratio of consecutive adaptive SBDF2 steps (zero-stable below 1 + sqrt(2))."""

SBDF2_RELAX_STEPS = 1.5
"""Adaptive SBDF2: dt <= this times ``StepParams.length_relax`` (SBDF2's ``h`` is 2/3 dt at
equal steps). The length error the velocity filter leaves in the top modes settles at
``relax`` times its source, and ``relax = max(h, length_relax)``: larger steps changed
it and the shape with it. Relaxation, N = 64, 2 tau, tol 1e-5: 180 steps, error 5.9e-7
R0, against 109 steps and 2.8e-5 without the cap (docs/simulator.md, "Adaptive SBDF2")."""

VELOCITY_FILTER_ORDER = 64
"""Velocity filter exp(-36 (|m| / (N/2))^64); at N = 48 modes 21, 22, 23, 24 keep 0.993,
0.87, 0.094, e^-36. Broader ones harmed resolved runs at N = 32: order 16 moved the shear
angle by 0.2 deg, order 36 broke the length constraint (relaxation area drift 5.9e-4)."""


def _state_text(d: dict) -> str:
    u = (f"max |u| = {d['max_u_vmax']:.3g} vmax" if math.isfinite(d["max_u_vmax"])
         else f"max |u| = {d['max_u']:.3g} R0/tau")
    hint = ""
    if d["max_u_vmax"] > 3 or d["max_sigma"] > 1e4:
        hint = "; the velocity blew up: try more points per vesicle"
    return (f"{u}, max |sigma| = {d['max_sigma']:.3g} kappa/R0^2, "
            f"area drift {d['area_drift']:.2g}{hint}")


def _validate_outlines(model: Model, outlines) -> None:
    """Reject outlines a run cannot start from (RbcVisionError, one line each)."""
    from ..errors import RbcVisionError

    if len(outlines) == 0:
        raise RbcVisionError("Simulation needs at least one outline, got none")
    X = []
    for i, o in enumerate(outlines):
        x = np.asarray(o, dtype=float)
        if x.ndim != 2 or x.shape[1] != 2 or x.shape[0] < 8 or not np.all(np.isfinite(x)):
            raise RbcVisionError(f"outline {i} must be a finite (N, 2) array with N >= 8, "
                                 f"got shape {x.shape}; build one with outline.ellipse")
        X.append(x)
        if model.walls:
            top = float(np.max(np.abs(x[:, 1])))
            if top >= model.half_width:
                raise RbcVisionError(
                    f"outline {i} reaches |y| = {top:.4g} R0 but the walls are at "
                    f"+-{model.half_width:g} R0; move it towards the axis, turn it or shrink it")
    L = model.period
    for i in range(len(X)):
        for j in range(i + 1, len(X)):
            shift = L * round((X[i][:, 0].mean() - X[j][:, 0].mean()) / L) if L else 0.0
            Xj = X[j] + np.array([shift, 0.0])
            if _bbox_gap(X[i], Xj) > 0:
                continue
            if _inside(X[i], Xj).any() or _inside(Xj, X[i]).any():
                where = f" (the box is periodic with period {L:g} R0)" if L else ""
                raise RbcVisionError(f"outlines {i} and {j} overlap at the start; move them "
                                     f"apart{where}")


def _inside(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Which of ``(P, 2)`` points lie inside the closed polygon ``(N, 2)`` (even-odd rule)."""
    x, y = points[:, 0:1], points[:, 1:2]
    ax, ay = poly[:, 0], poly[:, 1]
    bx, by = np.roll(ax, -1), np.roll(ay, -1)
    crosses = (ay > y) != (by > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = ax + (y - ay) * (bx - ax) / (by - ay)
    return (crosses & (x < xc)).sum(axis=1) % 2 == 1


def _solve_coupled(systems, couple):
    """Solve the vesicles' systems, jointly where close pairs couple their velocities.

    ``systems`` holds ``(A_i, b_i)`` with unknowns ``[u_x, u_y, sigma]``; ``couple``
    maps ``(i, j)`` to the ``(2N_i, 2N_j)`` double-layer block of ``u_j`` in
    vesicle ``i``'s equation (moved to the left side).
    """
    if not couple:
        return [np.linalg.solve(A, b) for A, b in systems]
    sizes = [b.shape[0] for _, b in systems]
    off = np.concatenate([[0], np.cumsum(sizes)])
    big = np.zeros((off[-1], off[-1]))
    rhs = np.concatenate([b for _, b in systems])
    for i, (A, _) in enumerate(systems):
        big[off[i]:off[i + 1], off[i]:off[i + 1]] = A
    for (i, j), C in couple.items():
        big[off[i]:off[i] + C.shape[0], off[j]:off[j] + C.shape[1]] -= C
    sol = np.linalg.solve(big, rhs)
    return [sol[off[i]:off[i + 1]] for i in range(len(systems))]


@lru_cache(maxsize=32)
def _resample_matrix(n: int, m: int) -> np.ndarray:
    """``(m, n)`` Fourier interpolation matrix from ``n`` to ``m`` periodic samples."""
    return np.ascontiguousarray(resample(np.eye(n), m).T)


def _time_error(x0: np.ndarray, x1: np.ndarray, dt: float) -> float:
    """Area change of a step beyond its first-order part ``dt oint u . n ds``.

    The area is quadratic in the nodes, ``A(X + dt u) = A + dt oint u.n ds +
    dt^2 A(u)``; the first term is the spatial error of the velocity (it does not
    shrink with dt), the second the time-stepping error the step size controls.
    """
    # centred: x is unwrapped (hundreds of R0 at high flow), keep its round-off out
    c = x0.mean(axis=0)
    x0, x1 = x0 - c, x1 - c
    g0 = geometry(x0)
    u = (x1 - x0) / dt
    first = dt * float(np.sum((u[:, 0] * g0.nx + u[:, 1] * g0.ny) * g0.weights))
    return abs(geometry(x1).area - g0.area - first)


@lru_cache(maxsize=16)
def _filter_matrix(n: int) -> np.ndarray:
    """``(n, n)`` matrix of the velocity filter (``VELOCITY_FILTER_ORDER``) on node values."""
    m = np.abs(np.fft.fftfreq(n, 1.0 / n)) / (n / 2)
    phi = np.exp(-36.0 * m**VELOCITY_FILTER_ORDER)
    out = np.real(np.fft.ifft(np.fft.fft(np.eye(n), axis=0) * phi[:, None], axis=0))
    out.setflags(write=False)
    return out


def _restore_area(x: np.ndarray, area0: float) -> np.ndarray:
    """``x`` moved along its normals by ``(area0 - A) / L``: the area becomes ``area0``.

    A uniform normal shift ``a`` changes the area by ``a L + pi a^2``; the second
    term is ~1e-11 for the per-step errors of the adaptive step, so one pass is
    enough. The perimeter changes by ``2 pi a``, which the local-length constraint
    of the next steps pulls back.
    """
    g = geometry(x)
    a = (area0 - g.area) / g.length
    return x + a * np.stack([g.nx, g.ny], axis=1)


def _filter_velocity(u: np.ndarray, g: Geometry) -> np.ndarray:
    """``(N, 2)`` membrane velocity without its grid-scale modes, at the same area rate.

    The filter (``VELOCITY_FILTER_ORDER``) alone changes ``oint u . n ds``: the top
    modes it removes meet the top modes of ``n |X'|``. Relaxation at rest, N = 32,
    lambda = 1, 2 tau: area drift 2.6e-6 unfiltered, 1.15e-5 filtered. A uniform
    normal velocity gives the area rate back; it moves no mode but the 0th of
    ``u . n`` (docs/simulator.md, "Area drift of the filter").
    """
    uf = _spectral_filter(u, VELOCITY_FILTER_ORDER)
    n = np.stack([g.nx, g.ny], axis=1)
    lost = float(np.sum(np.sum((u - uf) * n, axis=1) * g.weights))
    return uf + (lost / g.length) * n


def _spectral_filter(u: np.ndarray, order: int = 16) -> np.ndarray:
    """Exponential filter ``exp(-36 (|m| / (N/2))^order)`` on the modes of ``(N, 2)`` values.

    The Lennard-Jones force density is not band-limited at the edge of a contact;
    sampled at the nodes it aliases into the top modes, which then grow. The
    filter removes them; at order 16 the modes below ~N/4 are untouched (> 0.9995).
    """
    n = u.shape[0]
    m = np.abs(np.fft.fftfreq(n, 1.0 / n)) / (n / 2)
    return np.real(np.fft.ifft(np.fft.fft(u, axis=0) * np.exp(-36.0 * m**order)[:, None],
                               axis=0))


def _bbox_gap(a: np.ndarray, b: np.ndarray) -> float:
    dx = max(a[:, 0].min() - b[:, 0].max(), b[:, 0].min() - a[:, 0].max(), 0.0)
    dy = max(a[:, 1].min() - b[:, 1].max(), b[:, 1].min() - a[:, 1].max(), 0.0)
    return math.hypot(dx, dy)


def _min_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest node-to-node distance between ``(N, 2)`` and ``(M, 2)``."""
    if a.shape[0] * b.shape[0] > 4e6:
        from scipy.spatial import cKDTree

        return float(cKDTree(b).query(a)[0].min())
    d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    return float(np.sqrt(d2.min()))
