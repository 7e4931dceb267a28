"""``rbcvision simulate CONFIG.toml --out DIR`` and ``--paper``: the vesicle simulator."""

from . import not_built


def add_arguments(p):
    p.add_argument("config", nargs="?", default=None, help="TOML case file")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--paper", action="store_true",
                   help="run the paper's sweep of vesicle pairs instead of one case")


def run(args):
    not_built("simulate", "the vesicle-simulator issue")
