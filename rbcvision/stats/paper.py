"""Numbers printed in Claveria et al., Soft Matter 2016, for side-by-side comparison.

Tables ``tab:table0`` (vmax), ``tab:table1`` (mean velocity) and ``tab:tableca``
(capillary number) live in :mod:`rbcvision.stats.physics`, next to the equations.
Keys are (solution, dp_mbar[, n]).
"""

from __future__ import annotations

from .physics import PAPER_CA, PAPER_VMAX_MM_S, PAPER_VMEAN_MM_S

__all__ = ["CLASS_AT_PEAKS", "GAP_100MBAR_N2", "HYDRO_SHARE_PERCENT", "MEDIAN",
           "OFFSET_PEAK_1000MBAR_BS", "PAPER_CA", "PAPER_VMAX_MM_S", "PAPER_VMEAN_MM_S", "TABLE3"]

#: Table ``tab:tablemedian``: (solution, dp_mbar, n) -> (median, +(Q3-median), -(median-Q1)) um.
MEDIAN = {}
for _sol, _rows in {
    "BS": {20: [(7.96, 1.76, 1.48), (15.00, 3.52, 2.59), (21.85, 4.07, 3.33)],
           50: [(8.15, 1.48, 1.11), (15.59, 1.39, 1.57), (23.70, 1.67, 2.69)],
           100: [(8.61, 2.07, 1.65), (16.66, 4.54, 2.04), (25.78, 4.28, 1.44)],
           1000: [(11.11, 3.15, 1.85), (19.48, 3.15, 3.33), (28.00, 4.63, 4.63)]},
    "BS+Dex70": {50: [(5.85, 2.04, 2.22), (10.78, 3.52, 2.59), (19.26, 5.37, 4.82)],
                 100: [(7.24, 2.44, 2.14), (13.73, 2.22, 2.04), (22.78, 2.89, 1.78)],
                 1000: [(10.26, 2.78, 1.11), (18.43, 4.63, 3.80), (26.96, 2.65, 6.05)]},
    "BS+Dex150": {50: [(4.44, 1.86, 0.64), (8.80, 1.29, 1.30), (12.41, 2.03, 0.74)],
                  100: [(6.03, 2.41, 1.29), (11.37, 1.67, 1.11), (18.00, 2.89, 1.78)],
                  1000: [(9.44, 2.41, 1.29), (16.48, 3.15, 1.66), (25.19, 5.00, 3.52)]},
}.items():
    for _dp, _vals in _rows.items():
        for _n, _v in zip((2, 3, 4), _vals, strict=True):
            MEDIAN[(_sol, _dp, _n)] = _v

#: Table ``tab:table3``: (solution, dp_mbar) -> peaks [(L, w-, w+), ...] in um.
TABLE3 = {
    ("BS", 20): [(6.61, 1.64, 3.47)],
    ("BS", 50): [(7.67, 1.37, 1.52), (11.56, 1.61, 1.64)],
    ("BS", 100): [(6.98, 0.93, 1.48), (10.43, 1.75, 2.63)],
    ("BS", 1000): [(8.4, 1.47, 2.04), (13.44, 2.94, 2.92)],
    ("BS+Dex70", 50): [(7.00, 0.94, 1.72), (10.69, 3.06, 1.70)],
    ("BS+Dex70", 100): [(6.72, 1.33, 1.68), (10.14, 1.62, 2.77)],
    ("BS+Dex70", 1000): [(8.56, 1.27, 1.76), (13.51, 2.59, 2.96)],
    ("BS+Dex150", 50): [(6.52, 1.03, 2.92), (11.26, 2.14, 2.41)],
    ("BS+Dex150", 100): [(7.30, 1.62, 1.66), (10.46, 1.59, 1.96)],
    ("BS+Dex150", 1000): [(9.46, 1.49, 1.80), (13.54, 1.41, 2.55)],
}

#: Text, "Separating hydrodynamic and macromolecule induced clusters": % hydrodynamic n = 2.
HYDRO_SHARE_PERCENT = {("BS+Dex70", 50): 41.0, ("BS+Dex70", 1000): 59.0,
                       ("BS+Dex150", 50): 29.0, ("BS+Dex150", 1000): 55.0}
#: Text, "Span wise positions": off-centre distance at 1000 mbar in BS (um, +- 0.35).
OFFSET_PEAK_1000MBAR_BS = (1.45, 0.35)
#: Text, "Cluster length characterization": gap I of n = 2 at 100 mbar (median, +, -) um.
GAP_100MBAR_N2 = {"BS": (4.1, 6.3, 2.6), "BS+Dex70": (2.2, 4.4, 0.0),
                  "BS+Dex150": (0.0, 0.4, 0.0)}
#: Text, discussion of Fig. pure_hydro_clas_shape (BS): % of a class under a peak,
#: (solution, dp_mbar, peak, class) -> percent.
CLASS_AT_PEAKS = {("BS", 50, 1, "PP"): 52.0, ("BS", 50, 2, "PS"): 40.0,
                  ("BS", 100, 1, "PP"): 66.0, ("BS", 100, 2, "PP"): 36.0,
                  ("BS", 100, 2, "PS"): 32.0, ("BS", 1000, 2, "SS"): 89.0,
                  ("BS", 1000, 1, "SS"): 14.0, ("BS", 1000, 1, "Other"): 71.0}
