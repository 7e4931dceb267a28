"""``rbcvision simulate CONFIG.toml --out DIR`` and ``--paper``: the vesicle simulator."""


def add_arguments(p):
    p.add_argument("config", nargs="?", default=None, help="TOML case file")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--paper", action="store_true",
                   help="run the paper's sweep of vesicle pairs instead of one case")
    p.add_argument("--workers", type=int, default=None,
                   help="parallel cases for --paper (default: the number of cores, max 2)")
    p.add_argument("--quick", action="store_true",
                   help="--paper with short runs (a smoke test, not the paper's result)")


def run(args):
    import logging

    from ..errors import RbcVisionError

    log = logging.getLogger("rbcvision.simulate")
    if args.paper:
        if args.config is not None:
            raise RbcVisionError("give either CONFIG.toml or --paper, not both")
        from ..sim.paper import run_paper

        table = run_paper(args.out, workers=args.workers, quick=args.quick)
        print(table.to_string(index=False))
        return 0
    if args.config is None:
        raise RbcVisionError("no case file: rbcvision simulate CONFIG.toml --out DIR "
                             "(or --paper --out DIR)")
    from ..sim import SimConfig, run_case, write_outputs

    cfg = SimConfig.from_toml(args.config)
    result = run_case(cfg)
    write_outputs(result, args.out)
    s = result.summary
    log.info("%d steps in %.1f s; steady: %s", s["steps"], s["wall_s"], s["steady"])
    if s["stopped"]:
        import sys

        print(f"rbcvision simulate: the run stopped early at t = {s['t_end_s']:.4g} s: "
              f"{s['stopped']}; what was saved is in {args.out}", file=sys.stderr)
        return 3
    return 0
