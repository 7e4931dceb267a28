"""One or two bi-Gaussian (split-normal) peaks fitted by maximum likelihood.

The paper's Table ``tab:table3`` characterises the length distribution of
hydrodynamic n = 2 clusters by a "double-peak function": the sum of two
bi-Gaussians, each with a centre L_i and left/right widths w_i-, w_i+. We fit
that model as a probability density (a mixture of split normals, weights summing
to 1) to the raw samples, not to histogram bins, so the result does not depend on
a bin width.

A split normal with centre c and widths w-, w+ has density
``2 / (sqrt(2 pi) (w- + w+)) * exp(-(x - c)^2 / (2 w^2))`` with ``w = w-`` left of
c and ``w+`` right of it; it is continuous at c and integrates to 1.

Notes
-----
No library provides a split-normal mixture MLE (scipy.stats has no split normal;
scikit-learn's mixtures are Gaussian), hence this module. The likelihood is
maximised with SLSQP and its analytic gradient (a numba kernel) over bounded parameters
(centres within the data range, log-widths above a floor that keeps a component
from collapsing onto a few samples, a logit weight), from several starts split at
data quantiles; the best optimum is kept. Uncertainties are the root-mean-square
deviations of the estimates over seeded bootstrap resamples (standard deviation and
bias in quadrature), each resample refitted from the best estimate and from fresh
quantile starts, keeping the best likelihood (the two-peak likelihood has several
optima along a ridge), with peaks sorted by centre in every replicate. The number of
peaks is chosen by BIC, ``k ln n - 2 ln L`` (3 parameters for one peak, 7 for two).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.optimize import minimize

from ..errors import RbcVisionError

_LOG_NORM = np.log(2.0) - 0.5 * np.log(2 * np.pi)
PEAK_KEYS = ("center", "w_minus", "w_plus", "weight")


@dataclass(frozen=True)
class PeakFitParams:
    """Settings of :func:`fit_peaks`."""

    n_bootstrap: int = 200
    """Bootstrap resamples for the standard errors (0: no errors, NaN)."""
    seed: int = 0
    """Seed of the bootstrap resampling."""
    min_samples_per_param: int = 5
    """At least this many samples per free parameter (3 per peak + 1 weight)."""
    min_width_fraction: float = 0.02
    """Floor of every width as a fraction of the samples' standard deviation: the
    likelihood is unbounded as a width goes to 0 on repeated values."""
    start_quantiles: tuple = (0.2, 0.35, 0.5, 0.65, 0.8)
    """Where the data are split into two halves to start a two-peak fit."""
    bootstrap_restarts: bool = True
    """Refit each bootstrap resample from the ``bootstrap_start_quantiles`` starts
    as well as from the best estimate, keeping the best likelihood. The two-peak
    likelihood has several optima along a ridge (inner width vs weight); refits from
    the best estimate alone stay in its basin in ~10 % of resamples and understate
    the errors of the inner widths and weights (benchmarks/peaks_coverage.py)."""
    se_includes_bias: bool = True
    """Report as ``_se`` the root-mean-square deviation of the bootstrap replicates
    from the estimate, sqrt(sd^2 + bias^2), rather than their standard deviation: the
    inner widths' estimates are biased along the likelihood ridge (by ~half an SE at
    n = 2000); the bias term brings the +-1.96 SE coverage of w1+ from 82 % to 85 %
    and barely changes the others (benchmarks/peaks_coverage.py)."""
    bootstrap_start_quantiles: tuple = (0.2, 0.5, 0.8)
    """Split quantiles of the restarts of each bootstrap resample: over 200 resamples
    of 10 draws (n = 2000) these three and the best estimate always reached the best
    optimum of all five ``start_quantiles``, at 2/3 of the cost."""


@dataclass(frozen=True)
class PeakFit:
    """Result of :func:`fit_peaks`.

    ``peaks`` is a list of dicts with keys center, w_minus, w_plus, weight and their
    ``_se`` twins (same unit as the samples; weights dimensionless), sorted by centre.
    """

    peaks: list
    n: int
    bic: float
    loglik: float
    bic_by_peaks: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The JSON of ``rbcvision fit-peaks``: {"peaks": [...], "n", "bic"}."""
        return {"peaks": [dict(p) for p in self.peaks], "n": self.n, "bic": self.bic}

    def pdf(self, x):
        """Fitted mixture density at ``x`` (array)."""
        return mixture_pdf(x, self.peaks)


def split_normal_pdf(x, center, w_minus, w_plus):
    """Density of a split normal (bi-Gaussian normalised to unit area).

    Parameters
    ----------
    x : array_like
        Where to evaluate.
    center, w_minus, w_plus : float
        Mode and the left/right standard deviations (> 0), in the unit of ``x``.
    """
    x = np.asarray(x, dtype=float)
    w = np.where(x < center, w_minus, w_plus)
    return np.exp(_LOG_NORM - np.log(w_minus + w_plus) - 0.5 * ((x - center) / w) ** 2)


def sample_mixture(rng: np.random.Generator, n: int, peaks) -> np.ndarray:
    """``n`` samples of a mixture of split normals (for truth tests and benchmarks).

    Parameters
    ----------
    rng : Generator
        Seeded random generator.
    n : int
        Number of samples.
    peaks : sequence of (center, w_minus, w_plus, weight)
        The components; weights sum to 1.

    Notes
    -----
    Each sample picks a component by weight, then its side with probability
    ``w_minus / (w_minus + w_plus)`` (the split normal's mass left of the mode),
    then a half-normal distance scaled by that side's width.
    """
    peaks = np.asarray(peaks, dtype=float).reshape(-1, 4)
    comp = rng.choice(len(peaks), n, p=peaks[:, 3])
    x = np.empty(n)
    for j, (c, wm, wp, _) in enumerate(peaks):
        idx = np.flatnonzero(comp == j)
        left = rng.random(idx.size) < wm / (wm + wp)
        z = np.abs(rng.normal(size=idx.size))
        x[idx] = np.where(left, c - wm * z, c + wp * z)
    return x


def mixture_pdf(x, peaks):
    """Density of a weighted sum of split normals; ``peaks`` as in :class:`PeakFit`."""
    x = np.asarray(x, dtype=float)
    total = np.zeros_like(x)
    for p in peaks:
        total = total + p["weight"] * split_normal_pdf(x, p["center"], p["w_minus"], p["w_plus"])
    return total


def check_samples(samples, *, n_peaks: int = 1, params: PeakFitParams = PeakFitParams()):
    """Return ``samples`` as a finite 1-D float array or raise a one-line error."""
    x = np.asarray(samples, dtype=float).ravel()
    if not np.isfinite(x).all():
        bad = int((~np.isfinite(x)).sum())
        raise RbcVisionError(f"{bad} of {x.size} samples are NaN or infinite; drop them first "
                             "(e.g. --where \"COL == COL\") or calibrate the recording")
    need = params.min_samples_per_param * _n_params(n_peaks)
    if x.size < need:
        raise RbcVisionError(f"{n_peaks} peak(s) need at least {need} samples, got {x.size}; "
                             "pool more recordings or fit fewer peaks")
    if np.ptp(x) == 0:
        raise RbcVisionError(f"all {x.size} samples equal {x[0]:g}: no peak width to fit")
    return x


def fit_peaks(samples, n_peaks="auto", *, params: PeakFitParams = PeakFitParams()) -> PeakFit:
    """Fit one or two split-normal peaks to raw samples by maximum likelihood.

    Parameters
    ----------
    samples : (n,) array_like of float
        The values (e.g. cluster lengths in um). NaN is an error.
    n_peaks : 1, 2 or "auto"
        Number of peaks; "auto" fits both and keeps the lower BIC.
    params : PeakFitParams

    Returns
    -------
    PeakFit
        Peaks sorted by centre, with bootstrap standard errors.

    Raises
    ------
    RbcVisionError
        Too few samples, all equal, NaN, or a bad ``n_peaks``.
    """
    if n_peaks not in (1, 2, "auto", "1", "2"):
        raise RbcVisionError(f"n_peaks must be 1, 2 or 'auto', got {n_peaks!r}")
    choices = [1, 2] if n_peaks == "auto" else [int(n_peaks)]
    x = check_samples(samples, n_peaks=min(choices), params=params)
    if n_peaks == "auto" and x.size < params.min_samples_per_param * _n_params(2):
        choices = [1]
    fits = {k: _fit(x, k, params) for k in choices}
    bics = {k: _n_params(k) * np.log(x.size) - 2 * ll for k, (_, ll) in fits.items()}
    best = min(bics, key=bics.get)
    theta, loglik = fits[best]
    se = _bootstrap_se(x, best, theta, params)
    peaks = []
    for j, values in enumerate(_unpack(theta, best)):
        peak = dict(zip(PEAK_KEYS, map(float, values), strict=True))
        peak.update({f"{k}_se": float(se[j, i]) for i, k in enumerate(PEAK_KEYS)})
        peaks.append(peak)
    return PeakFit(peaks=peaks, n=int(x.size), bic=float(bics[best]), loglik=float(loglik),
                   bic_by_peaks={k: float(v) for k, v in bics.items()})


# --- likelihood ------------------------------------------------------------------------
# theta = [c_1, log w-_1, log w+_1, ..., c_K, log w-_K, log w+_K, (alpha)]; weights are
# softmax([0, alpha]) for K = 2.

def _n_params(k: int) -> int:
    return 3 * k + (k - 1)


def _weights(theta, k):
    if k == 1:
        return np.ones(1)
    a = theta[-1]
    p2 = 1.0 / (1.0 + np.exp(-a))
    return np.array([1.0 - p2, p2])


def _unpack(theta, k):
    """Rows (center, w_minus, w_plus, weight) sorted by centre."""
    w = _weights(theta, k)
    rows = np.array([[theta[3 * j], np.exp(theta[3 * j + 1]), np.exp(theta[3 * j + 2]), w[j]]
                     for j in range(k)])
    return rows[np.argsort(rows[:, 0], kind="stable")]


def _nll_and_grad(theta, x, k, counts=None):
    """Negative log-likelihood and its gradient; ``counts`` weight each sample."""
    if counts is None:
        counts = np.ones(x.size)
    return _nll_grad_kernel(np.asarray(theta, dtype=np.float64), x, counts, k)


@njit(cache=True, fastmath={"nsz", "arcp", "contract", "afn", "reassoc"})
def _nll_grad_kernel(theta, x, counts, k):
    # One pass over the samples for value and gradient (numpy would build ~20
    # temporaries of n per evaluation; the bootstrap makes thousands of evaluations).
    grad = np.zeros(theta.size)
    logw = np.zeros(k)
    p2 = 0.0
    if k == 2:
        a = theta[3 * k]
        logw[0] = -np.logaddexp(0.0, a)
        logw[1] = -np.logaddexp(0.0, -a)
        p2 = np.exp(logw[1])
    c = np.empty(k)
    wm = np.empty(k)
    wp = np.empty(k)
    base = np.empty(k)
    for j in range(k):
        c[j] = theta[3 * j]
        wm[j] = np.exp(theta[3 * j + 1])
        wp[j] = np.exp(theta[3 * j + 2])
        base[j] = logw[j] + _LOG_NORM - np.log(wm[j] + wp[j])
    lc = np.empty(k)
    d = np.empty(k)
    z2 = np.empty(k)
    e = np.empty(k)
    nll = 0.0
    total = 0.0
    for i in range(x.size):
        ci = counts[i]
        if ci == 0:
            continue
        top = -np.inf
        for j in range(k):
            d[j] = x[i] - c[j]
            w = wm[j] if d[j] < 0 else wp[j]
            z2[j] = (d[j] / w) ** 2
            lc[j] = base[j] - 0.5 * z2[j]
            top = max(top, lc[j])
        acc = 0.0
        for j in range(k):
            # the largest term is exp(0) = 1: one exp per sample instead of k (the
            # kernel's cost is its transcendental calls)
            e[j] = 1.0 if lc[j] == top else np.exp(lc[j] - top)
            acc += e[j]
        logp = top + np.log(acc)
        nll -= ci * logp
        total += ci
        for j in range(k):
            r = ci * e[j] / acc           # responsibility of component j
            left = d[j] < 0
            w = wm[j] if left else wp[j]
            grad[3 * j] -= r * d[j] / (w * w)
            # d/d(log w-) of log f = -w-/(w- + w+) + [x < c] z^2, and likewise for w+
            grad[3 * j + 1] -= r * (-wm[j] / (wm[j] + wp[j]) + (z2[j] if left else 0.0))
            grad[3 * j + 2] -= r * (-wp[j] / (wm[j] + wp[j]) + (0.0 if left else z2[j]))
            if k == 2 and j == 1:
                grad[3 * k] -= r
    if k == 2:
        grad[3 * k] += p2 * total
    return nll, grad


def _bounds(x, k, params):
    sd = np.std(x)
    lo_w, hi_w = np.log(params.min_width_fraction * sd), np.log(max(np.ptp(x), sd))
    b = [(float(x.min()), float(x.max())), (lo_w, hi_w), (lo_w, hi_w)] * k
    if k == 2:
        b.append((-8.0, 8.0))
    return b


def _starts(x, k, params, quantiles=None):
    xs = np.sort(x)
    floor = params.min_width_fraction * np.std(x)

    def piece(v):
        q1, q2, q3 = np.quantile(v, [0.16, 0.5, 0.84])
        return [q2, np.log(max(q2 - q1, floor)), np.log(max(q3 - q2, floor))]

    if k == 1:
        return [np.array(piece(xs))]
    starts = []
    for q in params.start_quantiles if quantiles is None else quantiles:
        cut = max(2, min(xs.size - 2, int(round(q * xs.size))))
        a, b = xs[:cut], xs[cut:]
        starts.append(np.array(piece(a) + piece(b) + [np.log(b.size / a.size)]))
    return starts


def _optimise(x, k, theta0, bounds, counts=None):
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    counts = np.ones(x.size) if counts is None else counts
    # SLSQP rather than L-BFGS-B: same optima from the same starts here, but L-BFGS-B's
    # many tiny BLAS calls run 20-30x slower when OpenBLAS threads share a busy machine.
    res = minimize(_nll_grad_kernel, np.clip(theta0, lo, hi), args=(x, counts, k), jac=True,
                   method="SLSQP", bounds=bounds, options={"maxiter": 500})
    return res.x, -res.fun


def _fit(x, k, params):
    bounds = _bounds(x, k, params)
    best = None
    for theta0 in _starts(x, k, params):
        theta, ll = _optimise(x, k, theta0, bounds)
        if np.isfinite(ll) and (best is None or ll > best[1]):
            best = (theta, ll)
    if best is None:
        raise RbcVisionError(f"the {k}-peak fit did not converge on {x.size} samples")
    return best


def _bootstrap_se(x, k, theta, params):
    """(k, 4) standard deviations of (center, w_minus, w_plus, weight) over resamples."""
    if params.n_bootstrap <= 0:
        return np.full((k, 4), np.nan)
    reps, _ = _bootstrap_fits(x, k, theta, params)
    se = np.nanstd(reps, axis=0, ddof=1)
    if params.se_includes_bias:
        bias = np.nanmean(reps, axis=0) - _unpack(theta, k)
        se = np.sqrt(se**2 + bias**2)
    if k == 1:
        se[:, 3] = 0.0
    return se


def _bootstrap_fits(x, k, theta, params):
    """Refits of ``params.n_bootstrap`` seeded resamples.

    Returns (B, k, 4) rows (center, w_minus, w_plus, weight) sorted by centre within
    each replicate, and the (B,) maximised log-likelihoods (NaN for a degenerate
    resample).
    """
    rng = np.random.default_rng(params.seed)
    reps = np.full((params.n_bootstrap, k, 4), np.nan)
    logliks = np.full(params.n_bootstrap, np.nan)
    uniform = np.full(x.size, 1.0 / x.size)
    restarts = params.bootstrap_restarts and k > 1
    for b in range(params.n_bootstrap):
        # a resample with replacement is a multinomial count per original sample
        counts = rng.multinomial(x.size, uniform).astype(np.float64)
        drawn = counts > 0
        xb, cb = x[drawn], counts[drawn]
        if np.ptp(xb) == 0:
            continue
        bounds = _bounds(xb, k, params)
        starts = [theta, *(_starts(xb, k, params, params.bootstrap_start_quantiles)
                           if restarts else [])]
        tb, logliks[b] = max((_optimise(xb, k, t0, bounds, cb) for t0 in starts),
                             key=lambda f: f[1])
        reps[b] = _unpack(tb, k)
    return reps, logliks
