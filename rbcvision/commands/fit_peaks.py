"""``rbcvision fit-peaks FILE --column COL``: bi-Gaussian peak fits."""

from . import not_built


def add_arguments(p):
    p.add_argument("file", help="CSV or Parquet table")
    p.add_argument("--column", required=True, help="column to fit, e.g. length_um")
    p.add_argument("--peaks", choices=("1", "2", "auto"), default="auto",
                   help="number of peaks, or auto (BIC)")
    p.add_argument("--where", default=None,
                   help="pandas query to select rows, e.g. \"n == 2 and kind == 'hydrodynamic'\"")


def run(args):
    not_built("fit-peaks", "the statistics issue")
