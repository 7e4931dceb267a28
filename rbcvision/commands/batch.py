"""``rbcvision batch MANIFEST --out DIR``: many recordings on dask.distributed."""

from . import not_built


def add_arguments(p):
    p.add_argument("manifest", help="CSV: path, um_per_px, fps[, solution, dp_mbar, ...]")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--scheduler", default=None,
                   help="address of an existing dask scheduler (default: a LocalCluster)")
    p.add_argument("--workers", type=int, default=None, help="LocalCluster workers")
    p.add_argument("--config", default=None, help="TOML pipeline config for every recording")


def run(args):
    not_built("batch", "the scale-out issue")
