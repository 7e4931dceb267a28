"""``rbcvision tables --out DIR``: maximum velocity (Eq. 1) and capillary numbers."""

from . import not_built


def add_arguments(p):
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--velocities", default=None,
                   help="CSV with dp_mbar, solution, v_mean_mm_s for capillary.csv")


def run(args):
    not_built("tables", "the statistics issue")
