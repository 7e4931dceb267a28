"""``rbcvision figures MANIFEST --results DIR --out FIGDIR``: the paper's figures."""

from . import not_built


def add_arguments(p):
    p.add_argument("manifest", help="CSV: path, um_per_px, fps[, solution, dp_mbar, ...]")
    p.add_argument("--results", required=True, help="folder written by 'rbcvision batch'")
    p.add_argument("--out", required=True, help="folder for figures and tables")
    p.add_argument("--sim", default=None, help="folder written by 'rbcvision simulate --paper'")


def run(args):
    not_built("figures", "the statistics issue")
