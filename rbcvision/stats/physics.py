"""The paper's physics tables: maximum flow velocity (Eq. 1) and capillary number (Eq. 2).

Eq. 1 (Bruus, *Theoretical microfluidics*) gives the centre-line velocity of
pressure-driven flow in a rectangular channel of height ``h`` and width ``w``::

    v_max = 4 h^2 dP / (pi^3 eta L) * sum_{n odd} n^-3 [1 - sech(n pi w / 2h)] sin(n pi / 2)

Notes
-----
The series is split into its closed-form part and a fast-converging remainder:
``sum_{n odd} sin(n pi/2) / n^3 = pi^3 / 32`` exactly, and the sech terms decay
like ``exp(-n pi w / 2h)``, so a few dozen terms reach machine precision. sech is
computed as ``2 e^-x / (1 + e^-2x)``, which cannot overflow (``cosh`` overflows
for x > 710). The paper's printed values (Table ``tab:table0``) lie about 0.5 %
below the converged sum, consistent with a truncated series.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..errors import RbcVisionError

#: Table ``tab:table0`` of the paper: vmax in mm/s per (dp_mbar, solution).
PAPER_VMAX_MM_S = {
    (20, "BS"): 0.41,
    (50, "BS"): 1.03, (50, "BS+Dex70"): 0.62, (50, "BS+Dex150"): 0.57,
    (100, "BS"): 2.07, (100, "BS+Dex70"): 1.24, (100, "BS+Dex150"): 1.15,
    (1000, "BS"): 20.65, (1000, "BS+Dex70"): 12.37, (1000, "BS+Dex150"): 11.47,
}
#: Table ``tab:table1``: mean RBC velocity (mm/s) and its uncertainty.
PAPER_VMEAN_MM_S = {
    (20, "BS"): (0.25, 0.01),
    (50, "BS"): (0.73, 0.01), (50, "BS+Dex70"): (0.45, 0.01), (50, "BS+Dex150"): (0.35, 0.02),
    (100, "BS"): (1.39, 0.08), (100, "BS+Dex70"): (0.92, 0.07), (100, "BS+Dex150"): (0.76, 0.01),
    (1000, "BS"): (15.75, 0.50), (1000, "BS+Dex70"): (10.47, 0.40),
    (1000, "BS+Dex150"): (8.75, 0.42),
}
#: Table ``tab:tableca``: capillary number and its uncertainty.
PAPER_CA = {
    (20, "BS"): (5.6, 0.2),
    (50, "BS"): (16.4, 0.2), (50, "BS+Dex70"): (16.9, 0.4), (50, "BS+Dex150"): (14.2, 0.8),
    (100, "BS"): (31.3, 1.8), (100, "BS+Dex70"): (34.6, 2.6), (100, "BS+Dex150"): (30.8, 0.4),
    (1000, "BS"): (354.4, 11.3), (1000, "BS+Dex70"): (393.4, 15.0),
    (1000, "BS+Dex150"): (354.4, 17.0),
}
#: Viscosity of each suspending medium, mPa s (paper, Materials and methods).
VISCOSITY_MPAS = {"BS": 1.0, "BS+Dex70": 1.67, "BS+Dex150": 1.80}
SOLUTIONS = tuple(VISCOSITY_MPAS)


@dataclass(frozen=True)
class ChannelPhysics:
    """Channel and cell constants of the paper."""

    width_um: float = 11.9
    """Channel width w (um)."""
    height_um: float = 9.7
    """Channel height h (um)."""
    length_cm: float = 4.0
    """Channel length L (cm)."""
    cell_radius_um: float = 3.0
    """Characteristic length a of Eq. 2: the cell radius (um)."""
    bending_J: float = 4e-19
    """Bending rigidity kappa of the RBC membrane (J)."""


def _sech(x):
    """1 / cosh(x) without overflow for large x (x >= 0)."""
    e = np.exp(-np.abs(x))
    return 2.0 * e / (1.0 + e * e)


def series_sum(aspect: float, *, n_terms: int | None = None) -> float:
    """The series of Eq. 1 for ``aspect = w / h``.

    Parameters
    ----------
    aspect : float
        Width over height of the channel, > 0.
    n_terms : int, optional
        Sum only the first ``n_terms`` odd terms literally (to reproduce a truncated
        evaluation). Default: the converged value.

    Returns
    -------
    float
        ``sum_{n odd} n^-3 [1 - sech(n pi aspect / 2)] sin(n pi / 2)``.
    """
    if not (math.isfinite(aspect) and aspect > 0):
        raise RbcVisionError(f"channel aspect w/h must be positive, got {aspect!r}")
    if n_terms is not None:
        n = 2 * np.arange(n_terms) + 1.0
        sign = np.where(np.arange(n_terms) % 2 == 0, 1.0, -1.0)
        return float(np.sum(sign / n**3 * (1.0 - _sech(n * np.pi * aspect / 2))))
    # sech(n pi a / 2) < 1e-17 once n pi a / 2 > 40: enough terms for any aspect used here
    k = int(np.ceil(80.0 / (np.pi * aspect))) + 1
    n = 2 * np.arange(k) + 1.0
    sign = np.where(np.arange(k) % 2 == 0, 1.0, -1.0)
    remainder = np.sum(sign / n**3 * _sech(n * np.pi * aspect / 2))
    return float(np.pi**3 / 32 - remainder)


def vmax_mm_s(dp_mbar, viscosity_mPas, *, channel: ChannelPhysics = ChannelPhysics(),
              n_terms: int | None = None):
    """Maximum (centre-line) velocity of Eq. 1 in mm/s.

    Parameters
    ----------
    dp_mbar : float or array
        Pressure drop over the channel (mbar).
    viscosity_mPas : float or array
        Viscosity of the suspending medium (mPa s).
    channel : ChannelPhysics
        Channel dimensions.
    n_terms : int, optional
        Truncate the series (see :func:`series_sum`); default converged.
    """
    h = channel.height_um * 1e-6
    L = channel.length_cm * 1e-2
    dp = np.asarray(dp_mbar, dtype=float) * 100.0          # mbar -> Pa
    eta = np.asarray(viscosity_mPas, dtype=float) * 1e-3    # mPa s -> Pa s
    s = series_sum(channel.width_um / channel.height_um, n_terms=n_terms)
    v = 4 * h**2 * dp / (np.pi**3 * eta * L) * s             # m/s
    return v * 1e3


def capillary_number(viscosity_mPas, v_mm_s, *, channel: ChannelPhysics = ChannelPhysics()):
    """Capillary number of Eq. 2, ``Ca = eta v a^2 / kappa`` (dimensionless)."""
    a = channel.cell_radius_um * 1e-6
    eta = np.asarray(viscosity_mPas, dtype=float) * 1e-3
    v = np.asarray(v_mm_s, dtype=float) * 1e-3
    return eta * v * a**2 / channel.bending_J


def vmax_table(*, channel: ChannelPhysics = ChannelPhysics()) -> pd.DataFrame:
    """Table ``tab:table0``: converged Eq. 1 beside the paper's printed values.

    Returns
    -------
    DataFrame
        Columns dp_mbar (int64), solution (str), viscosity_mPas, vmax_mm_s (converged),
        paper_vmax_mm_s, diff_percent (ours vs paper).
    """
    rows = []
    for (dp, sol), paper in PAPER_VMAX_MM_S.items():
        eta = VISCOSITY_MPAS[sol]
        v = float(vmax_mm_s(dp, eta, channel=channel))
        rows.append({"dp_mbar": dp, "solution": sol, "viscosity_mPas": eta,
                     "vmax_mm_s": v, "paper_vmax_mm_s": paper,
                     "diff_percent": 100 * (v - paper) / paper})
    return pd.DataFrame(rows)


def capillary_table(velocities: pd.DataFrame, *,
                    channel: ChannelPhysics = ChannelPhysics()) -> pd.DataFrame:
    """Table ``tab:tableca`` from measured mean velocities.

    Parameters
    ----------
    velocities : DataFrame
        Columns dp_mbar, solution, v_mean_mm_s; optional v_err_mm_s (uncertainty,
        propagated linearly) and viscosity_mPas (else the paper's value for the solution).

    Returns
    -------
    DataFrame
        dp_mbar, solution, viscosity_mPas, v_mean_mm_s, ca, ca_err, paper_ca, paper_ca_err,
        diff_percent.
    """
    missing = [c for c in ("dp_mbar", "solution", "v_mean_mm_s") if c not in velocities]
    if missing:
        raise RbcVisionError(f"velocities table lacks columns {missing}; expected "
                             "dp_mbar, solution, v_mean_mm_s[, v_err_mm_s, viscosity_mPas]")
    df = velocities.copy()
    if "viscosity_mPas" not in df:
        unknown = sorted(set(df["solution"]) - set(VISCOSITY_MPAS))
        if unknown:
            raise RbcVisionError(f"no viscosity for solutions {unknown}; add a viscosity_mPas "
                                 f"column or use one of {list(VISCOSITY_MPAS)}")
        df["viscosity_mPas"] = df["solution"].map(VISCOSITY_MPAS)
    v = pd.to_numeric(df["v_mean_mm_s"], errors="coerce")
    if v.isna().any() or (v < 0).any():
        raise RbcVisionError("v_mean_mm_s must be non-negative numbers (mm/s)")
    err = pd.to_numeric(df["v_err_mm_s"], errors="coerce") if "v_err_mm_s" in df else np.nan
    df["ca"] = capillary_number(df["viscosity_mPas"], v, channel=channel)
    df["ca_err"] = capillary_number(df["viscosity_mPas"], err, channel=channel)
    keys = list(zip(df["dp_mbar"].astype(float).round().astype(int), df["solution"],
                    strict=True))
    df["paper_ca"] = [PAPER_CA.get(k, (np.nan, np.nan))[0] for k in keys]
    df["paper_ca_err"] = [PAPER_CA.get(k, (np.nan, np.nan))[1] for k in keys]
    df["diff_percent"] = 100 * (df["ca"] - df["paper_ca"]) / df["paper_ca"]
    cols = ["dp_mbar", "solution", "viscosity_mPas", "v_mean_mm_s", "ca", "ca_err",
            "paper_ca", "paper_ca_err", "diff_percent"]
    return df[cols]


def paper_velocities() -> pd.DataFrame:
    """The paper's Table ``tab:table1`` as a velocities table (for checks and the report)."""
    return pd.DataFrame([{"dp_mbar": dp, "solution": sol, "v_mean_mm_s": v, "v_err_mm_s": e}
                         for (dp, sol), (v, e) in PAPER_VMEAN_MM_S.items()])
