"""``rbcvision figures MANIFEST --results DIR --out FIGDIR``: the paper's figures."""


def add_arguments(p):
    p.add_argument("manifest", help="CSV: path, um_per_px, fps[, solution, dp_mbar, ...]")
    p.add_argument("--results", required=True, help="folder written by 'rbcvision batch'")
    p.add_argument("--out", required=True, help="folder for figures and tables")
    p.add_argument("--sim", default=None, help="folder written by 'rbcvision simulate --paper'")
    p.add_argument("--per-frame", action="store_true",
                   help="count every cluster in every frame (default: each passing cluster once)")
    p.add_argument("--bootstrap", type=int, default=100,
                   help="bootstrap resamples for the peak-fit errors (default 100)")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap (default 0)")


def run(args):
    from ..figures import make_figures
    from ..stats.peaks import PeakFitParams
    from ..stats.statistics import StatsParams

    params = StatsParams(per_frame=args.per_frame,
                         peaks=PeakFitParams(n_bootstrap=max(0, args.bootstrap), seed=args.seed))
    res = make_figures(args.manifest, args.results, args.out, sim_dir=args.sim, params=params)
    figs = sorted({p.stem for p in res.files if p.suffix == ".png"})
    print(f"wrote {len(res.files)} files to {res.out}: figures {', '.join(figs)}")
    for note in res.notes:
        print(f"note: {note}")
    return 0
