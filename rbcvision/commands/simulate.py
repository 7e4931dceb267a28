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
    p.add_argument("--critical", action="store_true",
                   help="bisect the break-up velocity of the adhering pairs (+-10 %%) from "
                        "an adhered and a separated start: critical_scan.csv/.png")
    p.add_argument("--from", dest="start_from", default=None,
                   help="--critical: a --paper output folder whose 1 mm/s adhered pairs "
                        "start the trials (default: run them first)")
    p.add_argument("--points", type=int, default=64,
                   help="--critical: nodes per vesicle (default 64)")
    p.add_argument("--scheduler", default=None,
                   help="--paper on dask: a scheduler address or file, 'local' for a "
                        "LocalCluster (default: local processes without dask)")


def run(args):
    import logging

    from ..errors import RbcVisionError

    log = logging.getLogger("rbcvision.simulate")
    if args.scheduler is not None and not args.paper:
        raise RbcVisionError("--scheduler goes with --paper (one case runs here)")
    if args.critical:
        if args.config is not None or args.paper:
            raise RbcVisionError("give one of CONFIG.toml, --paper or --critical")
        return _critical(args)
    if args.paper:
        if args.config is not None:
            raise RbcVisionError("give either CONFIG.toml or --paper, not both")
        from ..sim.paper import run_paper

        mapper = None
        if args.scheduler is not None:
            from ..batch import as_mapper

            address = None if args.scheduler == "local" else args.scheduler
            mapper = as_mapper(scheduler=address, workers=args.workers, progress=True,
                               description="cases")
        table = run_paper(args.out, workers=args.workers, quick=args.quick, mapper=mapper)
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


def _critical(args):
    from pathlib import Path

    from ..sim.critical import ScanSetting, adhered_start, run_scan, sweep_pair

    sols = ("BS+Dex70", "BS+Dex150")
    starts = {s: sweep_pair(Path(args.start_from), s) if args.start_from else
              adhered_start(s, points=args.points) for s in sols}
    settings = [ScanSetting(s, args.points, start=st) for s in sols
                for st in ("adhered", "separated")]
    table = run_scan(args.out, settings, starts)
    print(table.to_string(index=False))
    return 0
