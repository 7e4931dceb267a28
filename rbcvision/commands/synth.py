"""``rbcvision synth CONFIG.toml --out DIR``: a virtual experiment with known truth."""


def add_arguments(p):
    p.add_argument("config", help="TOML file with a [recording] table and optional [optics], "
                                  "[train]")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet",
                   help="format of the truth tables (default parquet)")


def run(args):
    from ..synth.config import SynthConfig
    from ..synth.experiment import run_experiment, write_experiment

    cfg = SynthConfig.from_toml(args.config)
    exp = run_experiment(cfg)
    write_experiment(exp, args.out, fmt=args.format)
    rec = cfg.recording
    clusters = exp.truth["clusters"]
    print(f"{rec.frames} frames of {rec.solution} at {rec.dp_mbar:g} mbar, "
          f"{rec.position_mm:g} mm from the entrance ({rec.v_mean_mm_s:g} mm/s, "
          f"{exp.condition.source} cells): {exp.truth['tracks'].shape[0]} cells, "
          f"{int((clusters['n'] > 1).sum())} cluster observations; in {args.out}")
    return 0
