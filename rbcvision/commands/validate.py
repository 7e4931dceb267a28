"""``rbcvision validate TRUTH_DIR RESULT_DIR``: score results against truth."""


def add_arguments(p):
    p.add_argument("truth", help="folder with truth tables (cells, pairs, clusters)")
    p.add_argument("result", help="folder written by 'rbcvision process'")
    p.add_argument("--table", action="store_true", help="a readable table instead of JSON")
    p.add_argument("--check", action="store_true",
                   help="exit 1 if any accuracy target is missed, naming each on stderr")


def run(args):
    import sys

    from ..outputs import dumps_json
    from ..validate import format_table, missed_targets, score

    scores = score(args.truth, args.result)
    print(format_table(scores) if args.table else dumps_json(scores))
    if not args.check:
        return 0
    missed = missed_targets(scores)
    for line in missed:
        print(f"rbcvision validate: missed target: {line}", file=sys.stderr)
    return 1 if missed else 0
