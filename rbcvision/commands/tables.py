"""``rbcvision tables --out DIR``: maximum velocity (Eq. 1) and capillary numbers."""


def add_arguments(p):
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--velocities", default=None,
                   help="CSV with dp_mbar, solution, v_mean_mm_s[, v_err_mm_s, viscosity_mPas] "
                        "for capillary.csv")


def run(args):
    from pathlib import Path

    from ..errors import RbcVisionError
    from ..outputs import read_table, write_table
    from ..stats import physics

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise RbcVisionError(f"--out {out} exists and is not a folder; give a folder path")
    # compute (and read) everything first: a bad --velocities file leaves no output
    vmax = physics.vmax_table()
    ca = None
    if args.velocities is not None:
        ca = physics.capillary_table(read_table(args.velocities))
    write_table(vmax, out / "vmax.csv")
    print("vmax (Eq. 1, converged series) beside the paper (tab:table0):")
    print(vmax.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    if ca is not None:
        write_table(ca, out / "capillary.csv")
        print("\ncapillary number Ca = eta v a^2 / kappa beside the paper (tab:tableca):")
        print(ca.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    return 0
