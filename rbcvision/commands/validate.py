"""``rbcvision validate TRUTH_DIR RESULT_DIR``: score results against truth."""


def add_arguments(p):
    p.add_argument("truth", help="folder with truth tables (cells, pairs, clusters)")
    p.add_argument("result", help="folder written by 'rbcvision process'")
    p.add_argument("--table", action="store_true", help="a readable table instead of JSON")


def run(args):
    from ..outputs import dumps_json
    from ..validate import format_table, score

    scores = score(args.truth, args.result)
    print(format_table(scores) if args.table else dumps_json(scores))
    return 0
