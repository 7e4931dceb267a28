"""Regenerate the paper's figures and tables end to end on virtual experiments.

    python pipelines/paper/run.py --out DIR [--quick] [--scheduler ADDRESS]

1. ``rbcvision synth``: one virtual recording per solution, pressure drop of
   Table 1 and channel position (0, 1, 2, 10 mm) -> ``DIR/recordings/``, with
   their truth, and ``DIR/manifest.csv``;
2. ``rbcvision batch``: the pipeline on every recording -> ``DIR/results/``;
3. ``rbcvision simulate --paper``: the simulator's pair sweep -> ``DIR/sim/``
   (``--quick`` reuses ``sample_data/sim_paper`` when it is there, else runs the
   reduced sweep);
4. ``rbcvision figures`` -> ``DIR/figures/``;
5. ``DIR/report.md``: each of our numbers beside the paper's (Tables 1, 3,
   "median", Ca, and numbers of the text) with the difference, and how long
   every step took.

``--quick`` shortens the recordings and uses parametric cells (no simulator
runs for the cell shapes) so that the whole run fits in about five minutes on
a 2-core machine; the full run uses cells measured with the simulator.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
POSITIONS_MM = (0.0, 1.0, 2.0, 10.0)
VISCOSITY_MPAS = {"BS": 1.0, "BS+Dex70": 1.67, "BS+Dex150": 1.80}


def recording_configs(*, quick: bool) -> list[dict]:
    """One synth config per (solution, pressure drop, position) of the paper."""
    from rbcvision.synth.config import TABLE1_V_MEAN_MM_S

    configs = []
    for i, ((solution, dp), _) in enumerate(sorted(TABLE1_V_MEAN_MM_S.items())):
        for j, position in enumerate(POSITIONS_MM):
            rec = {"solution": solution, "dp_mbar": dp, "position_mm": position,
                   "frames": 240 if quick else 3000, "width_px": 1000,
                   "hematocrit_pct": 0.8 if quick else 0.6, "seed": 1000 * i + j}
            configs.append({"recording": rec,
                            "train": {"shapes": "parametric" if quick else "simulator"}})
    return configs


def name_of(cfg: dict) -> str:
    r = cfg["recording"]
    return f"{r['solution'].replace('+', '-')}_{r['dp_mbar']:g}mbar/pos{r['position_mm']:g}mm"


def synth_one(cfg: dict, folder: str) -> dict:
    """Render one virtual recording (a dask task)."""
    from rbcvision.synth.config import SynthConfig
    from rbcvision.synth.experiment import run_experiment, write_experiment

    exp = run_experiment(SynthConfig.from_dict(cfg))
    write_experiment(exp, folder)
    return {"folder": folder, "frames": int(exp.frames.shape[0])}


def build_recordings(out: Path, *, quick: bool, client) -> Path:
    """Write every recording and the manifest; returns the manifest's path."""
    from rbcvision.batch import map_tasks

    configs = recording_configs(quick=quick)
    folders = [str(out / "recordings" / name_of(c)) for c in configs]
    todo = [(c, f) for c, f in zip(configs, folders, strict=True)
            if not (Path(f) / "recording.json").is_file()]
    outcomes = map_tasks(lambda item: synth_one(*item), todo, client=client)
    failed = [o for o in outcomes if not o.ok]
    if failed:
        raise SystemExit(f"{len(failed)} recordings failed to render: {failed[0].error}")
    rows = ["path,um_per_px,fps,solution,dp_mbar,position_mm,viscosity_mPas"]
    from rbcvision.synth.config import SynthConfig

    for c, f in zip(configs, folders, strict=True):
        rec = SynthConfig.from_dict(c).recording
        rel = Path(f).relative_to(out) / "recording.tif"
        rows.append(f"{rel},{rec.um_per_px},{rec.frame_rate},{rec.solution},{rec.dp_mbar:g},"
                    f"{rec.position_mm:g},{VISCOSITY_MPAS[rec.solution]}")
    manifest = out / "manifest.csv"
    manifest.write_text("\n".join(rows) + "\n")
    return manifest


def simulations(out: Path, *, quick: bool) -> Path | None:
    """The simulator's paper sweep (reused from sample_data in --quick when shipped)."""
    sim = out / "sim"
    shipped = REPO / "sample_data" / "sim_paper"
    if quick and shipped.is_dir():
        shutil.copytree(shipped, sim, dirs_exist_ok=True)
        return sim
    if (sim / "paper_pairs.csv").is_file():
        return sim
    from rbcvision.sim.paper import run_paper

    run_paper(sim, quick=quick)
    return sim


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--quick", action="store_true", help="the reduced run (about 5 minutes)")
    ap.add_argument("--scheduler", default=None, help="dask scheduler address (default: local)")
    ap.add_argument("--no-sim", action="store_true", help="skip the simulator sweep")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    from rbcvision.batch import open_client, run_batch
    from rbcvision.figures import make_figures
    from rbcvision.stats.report import write_report

    timings = {}
    t0 = time.perf_counter()
    with open_client(scheduler=args.scheduler) as client:
        manifest = build_recordings(out, quick=args.quick, client=client)
        timings["virtual recordings"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        report = run_batch(manifest, out / "results", client=client, progress=True)
        timings["pipeline (batch)"] = time.perf_counter() - t1
    if len(report.failures):
        print(f"warning: {len(report.failures)} recordings failed; see results/failures.csv")
    sim = None
    if not args.no_sim:
        t1 = time.perf_counter()
        sim = simulations(out, quick=args.quick)
        timings["simulator sweep"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    figs = make_figures(manifest, out / "results", out / "figures", sim_dir=sim)
    timings["figures and statistics"] = time.perf_counter() - t1
    timings["total"] = time.perf_counter() - t0
    notes = [f"{k}: {v:.0f} s" for k, v in timings.items()]
    notes.append("virtual experiments: " + ("quick run, parametric cells" if args.quick
                                             else "cells measured with the simulator"))
    notes += figs.notes
    path = write_report(figs.stats, out / "report.md", figures_dir=out / "figures",
                        notes=notes)
    print(f"report: {path}  ({timings['total']:.0f} s in all)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
