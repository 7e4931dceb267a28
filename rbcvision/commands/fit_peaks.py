"""``rbcvision fit-peaks FILE --column COL``: bi-Gaussian peak fits."""


def add_arguments(p):
    p.add_argument("file", help="CSV or Parquet table")
    p.add_argument("--column", required=True, help="column to fit, e.g. length_um")
    p.add_argument("--peaks", choices=("1", "2", "auto"), default="auto",
                   help="number of peaks, or auto (BIC)")
    p.add_argument("--where", default=None,
                   help="pandas query to select rows, e.g. \"n == 2 and kind == 'hydrodynamic'\"")
    p.add_argument("--bootstrap", type=int, default=200,
                   help="bootstrap resamples for the standard errors (default 200; 0: none)")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap (default 0)")


def run(args):
    from ..outputs import dumps_json, read_table
    from ..stats.peaks import PeakFitParams, fit_peaks
    from ..stats.statistics import numeric_column, select_rows

    table = read_table(args.file)
    if args.where:
        table = select_rows(table, args.where)
    samples = numeric_column(table, args.column)
    params = PeakFitParams(n_bootstrap=max(0, args.bootstrap), seed=args.seed)
    fit = fit_peaks(samples, args.peaks, params=params)
    print(dumps_json(fit.to_dict()))
    return 0
