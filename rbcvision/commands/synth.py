"""``rbcvision synth CONFIG.toml --out DIR``: a virtual experiment with known truth."""

from . import not_built


def add_arguments(p):
    p.add_argument("config", help="TOML file with a [recording] table and optional [optics]")
    p.add_argument("--out", required=True, help="output folder")


def run(args):
    not_built("synth", "the virtual-experiment issue")
