"""``rbcvision validate TRUTH_DIR RESULT_DIR``: score results against truth."""

from . import not_built


def add_arguments(p):
    p.add_argument("truth", help="folder with truth tables (cells, pairs, clusters)")
    p.add_argument("result", help="folder written by 'rbcvision process'")
    p.add_argument("--table", action="store_true", help="a readable table instead of JSON")


def run(args):
    not_built("validate", "the virtual-experiment issue")
