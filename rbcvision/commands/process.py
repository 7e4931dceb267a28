"""``rbcvision process VIDEO --out DIR``: the main job on one recording."""

from . import not_built


def add_arguments(p):
    p.add_argument("video", help="AVI/MP4 file, multi-page TIFF, or a folder of PNG/TIFF frames")
    p.add_argument("--out", required=True, help="folder for the output tables")
    p.add_argument("--um-per-px", type=float, default=None, help="pixel size in micrometres")
    p.add_argument("--fps", type=float, default=None, help="frame rate in frames per second")
    p.add_argument("--config", default=None, help="TOML file, one table per stage")
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet",
                   help="table format (default parquet)")
    p.add_argument("--viscosity-mpas", type=float, default=None,
                   help="suspending-medium viscosity, for the capillary number")
    p.add_argument("--overlay", action="store_true",
                   help="also write an annotated video/PNG strip of what was measured")


def run(args):
    not_built("process", "the measurement-pipeline issue")
