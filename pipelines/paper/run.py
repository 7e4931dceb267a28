"""Regenerate the paper's figures and tables end to end on virtual experiments.

    python pipelines/paper/run.py --out DIR [--quick] [--scheduler ADDRESS]
        [--sim-from SIMDIR | --no-sim] [--frames N] [--shapes simulator|parametric]

0. (full run) the cells of every (solution, pressure drop) of Table 1 measured
   with the vesicle simulator, one dask task per condition
   (:func:`rbcvision.synth.library.from_simulator`, cached on disk; written to
   ``DIR/conditions/``); a condition whose runs fail gets parametric cells and
   the report says so;
1. ``rbcvision synth``: one virtual recording per solution, pressure drop of
   Table 1 and channel position (0, 1, 2, 10 mm) -> ``DIR/recordings/``, with
   their truth, and ``DIR/manifest.csv``;
2. ``rbcvision batch``: the pipeline on every recording -> ``DIR/results/``;
3. ``rbcvision simulate --paper``: the simulator's pair sweep -> ``DIR/sim/``
   on the same dask workers (``--quick`` copies ``sample_data/sim_paper`` when
   it is shipped, else runs the cheap low-velocity part of the sweep);
4. ``rbcvision figures`` -> ``DIR/figures/``;
5. ``DIR/report.md``: each of our numbers beside the paper's (Tables 1, 3,
   "median", Ca, and numbers of the text) with the difference, how long every
   step took, and where the simulator output came from.

``--quick`` keeps every condition and position but gives each recording only
the frames in which about 3 mm of train passes the view (100-300 frames, half
at 0 mm, which only feeds the occurrence figure), uses parametric cells (no
simulator runs for the cell shapes) and 150 dpi figures, so that the whole run
fits in about five minutes on an idle 2-core machine.

The full run uses 3000 frames per recording (``FULL_FRAMES``; 10 s at 300 fps,
100 s at 30 fps: 25-160 mm of train per recording, some 190-1200 cells), a
hematocrit of 0.6 %, cells measured with the simulator at 96 nodes per vesicle,
300 dpi figures, and the simulator's full paper sweep.

Why 3000 frames: ``pipelines/paper/convergence.py DIR`` re-derives the
statistics from the first N frames of a full run's results. On the run of
2026-12-13 the mean velocities (Table 1) are within 1 % of the 3000-frame value
from 750 frames on and the median n = 2 lengths within 0.04 um, but the
double-peak fits (Table 3) need the clusters: 47-165 hydrodynamic n = 2
clusters per condition at 3000 frames against 20-130 at 1500 and 11-80 at 750,
and a second peak is found in 4 of the 10 conditions at 750 frames, 8 at 1500
and 9 at 3000. Fewer frames would drop peaks of Table 3; the second peaks
still move between 1500 and 3000 frames (BS 50 mbar: 10.2 -> 6.8 um), so more
frames would still help them. That run took 40 min wall, 37 min CPU, on the
2-core machine shared with other jobs (1-min load 5.3 on average): 12 min of
it the one-off simulator cells (8 of the 10 conditions computed then), 9 min
rendering, 9 min the pipeline on the 120000 frames, 9 min the simulator
sweep, 1 min figures; ``report.md`` states the time of each run.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
POSITIONS_MM = (0.0, 1.0, 2.0, 10.0)
VISCOSITY_MPAS = {"BS": 1.0, "BS+Dex70": 1.67, "BS+Dex150": 1.80}


#: --quick: the train length (um) each recording sees, which sets its frame count
#: from the displacement per frame (slow conditions need more frames for the
#: same number of cells); clipped to QUICK_FRAMES. Position 0 only feeds the
#: occurrence figure and gets half.
QUICK_TRAIN_UM = 3000.0
QUICK_FRAMES = (100, 300)


def quick_frames(v_mm_s: float, fps: float, position_mm: float) -> int:
    """Frames of a --quick recording: about QUICK_TRAIN_UM of train passing the view."""
    step_um = v_mm_s * 1000.0 / fps
    frames = min(max(round(QUICK_TRAIN_UM / step_um), QUICK_FRAMES[0]), QUICK_FRAMES[1])
    return frames // 2 if position_mm == 0 else frames


#: Full run: frames per recording (see the module docstring for the choice).
FULL_FRAMES = 3000


def recording_configs(*, quick: bool, frames: int | None = None,
                      shapes: str | None = None) -> list[dict]:
    """One synth config per (solution, pressure drop, position) of the paper.

    ``frames`` overrides the frames of every full-run recording (default
    :data:`FULL_FRAMES`); ``shapes`` the cells ("simulator" in the full run,
    "parametric" in --quick).
    """
    from rbcvision.synth.config import TABLE1_V_MEAN_MM_S, RecordingParams

    shapes = shapes or ("parametric" if quick else "simulator")
    configs = []
    for i, ((solution, dp), v) in enumerate(sorted(TABLE1_V_MEAN_MM_S.items())):
        fps = RecordingParams(solution=solution, dp_mbar=dp).frame_rate
        for j, position in enumerate(POSITIONS_MM):
            n = quick_frames(v, fps, position) if quick else (frames or FULL_FRAMES)
            rec = {"solution": solution, "dp_mbar": dp, "position_mm": position,
                   "frames": n, "width_px": 1000,
                   "hematocrit_pct": 0.8 if quick else 0.6, "seed": 1000 * i + j}
            configs.append({"recording": rec, "train": {"shapes": shapes}})
    return configs


def name_of(cfg: dict) -> str:
    r = cfg["recording"]
    return f"{r['solution'].replace('+', '-')}_{r['dp_mbar']:g}mbar/pos{r['position_mm']:g}mm"


def synth_one(cfg: dict, folder: str, condition: dict | None = None) -> dict:
    """Render one virtual recording (a dask task); ``condition``: Condition.to_dict()."""
    from rbcvision.synth.config import SynthConfig
    from rbcvision.synth.experiment import run_experiment, write_experiment
    from rbcvision.synth.library import Condition

    cond = Condition.from_dict(condition) if condition is not None else None
    exp = run_experiment(SynthConfig.from_dict(cfg), condition=cond)
    write_experiment(exp, folder)
    return {"folder": folder, "frames": int(exp.frames.shape[0])}


def condition_request(cfg: dict) -> tuple[str, float, int] | None:
    """(solution, v_mean_um_s, sim_points) of a config with simulator cells, else None."""
    from rbcvision.synth.config import SynthConfig

    c = SynthConfig.from_dict(cfg)
    if c.train.shapes != "simulator":
        return None
    return c.recording.solution, c.recording.v_mean_mm_s * 1000.0, c.train.sim_points


def measure_condition(request: tuple[str, float, int]) -> dict:
    """One simulator-derived condition (a dask task): its dict and whether it was cached."""
    from rbcvision.synth.library import cache_path, from_simulator

    solution, v, points = request
    cached = cache_path(solution, v, points=points).is_file()
    cond = from_simulator(solution, v, points=points)
    return {"condition": cond.to_dict(), "cached": cached}


def cell_conditions(configs: list[dict], out: Path, *, client) -> tuple[dict, list[str]]:
    """Measure every distinct simulator condition of ``configs`` once, before rendering.

    One task per (solution, velocity) instead of one per recording, so that two
    workers never simulate the same condition. A condition whose simulator runs
    fail gets parametric cells: the report names it and says why (not silent).

    Returns
    -------
    conditions : dict
        ``(solution, v_um_s, points) -> Condition.to_dict()``.
    notes : list of str
        Report lines: the cells of every condition and their one-off cost.
    """
    from rbcvision.batch import SYNC, map_tasks
    from rbcvision.outputs import write_json
    from rbcvision.synth.library import parametric

    requests = sorted({r for r in map(condition_request, configs) if r is not None},
                      key=lambda r: -r[1])  # the fast (costly) conditions first
    if not requests:
        return {}, []
    outcomes = map_tasks(measure_condition, requests, client=client, retries=0,
                         scheduler=None if client else SYNC, description="cell conditions")
    conditions, lines = {}, []
    for req, o in zip(requests, outcomes, strict=True):
        solution, v, points = req
        label = f"{solution} {v / 1000:g} mm/s"
        if o.ok:
            d = o.value["condition"]
            law = d["law"]
            how = ("from the cache" if o.value["cached"]
                   else f"simulated here in {o.seconds:.0f} s wall")
            lines.append(
                f"{label}: simulator (N = {points}), {d['shape']}, offset "
                f"{d['offset_um']:.2f} um, pair law up to {max(law['gap_um']):.1f} um"
                f"{', adhesive' if law['adhesive'] else ''}; one-off cost "
                f"{d.get('cost_cpu_s') or float('nan'):.0f} s CPU ({how})")
        else:
            d = parametric(solution, v).to_dict()
            lines.append(f"{label}: PARAMETRIC cells, because the simulator failed: {o.error}")
            print(f"warning: {label}: simulator cells failed, parametric used: {o.error}",
                  file=sys.stderr)
        conditions[req] = d
        write_json(d, out / "conditions" / f"{solution.replace('+', '-')}_{v:g}um_s.json")
    return conditions, lines


def build_recordings(out: Path, configs: list[dict], *, client,
                     conditions: dict | None = None) -> Path:
    """Write every recording and the manifest; returns the manifest's path.

    ``conditions``: from :func:`cell_conditions`, for configs with simulator cells.
    """
    from rbcvision.batch import SYNC, map_tasks

    conditions = conditions or {}
    folders = [str(out / "recordings" / name_of(c)) for c in configs]
    todo = [(c, f, conditions.get(condition_request(c)))
            for c, f in zip(configs, folders, strict=True)
            if not (Path(f) / "recording.json").is_file()]
    # client None: --scheduler sync, everything in this process
    outcomes = map_tasks(lambda item: synth_one(*item), todo, client=client,
                         scheduler=None if client else SYNC)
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


#: --quick without shipped simulator output: the cheap part of the sweep (low
#: velocities; the cost per case grows steeply with velocity), enough for the
#: "simulations" figure but not the paper's break-up velocities.
QUICK_SIM_VELOCITIES = (0.5, 1.0)


def simulations(out: Path, *, quick: bool, client=None, reuse=None) -> tuple[Path, str]:
    """The simulator's paper sweep and where it came from.

    ``reuse`` (``--sim-from``) is copied when given; ``--quick`` copies
    ``sample_data/sim_paper`` when shipped, else runs the reduced sweep
    (:data:`QUICK_SIM_VELOCITIES`, short runs) on ``client``.
    """
    sim = out / "sim"
    shipped = REPO / "sample_data" / "sim_paper"
    if reuse is not None:
        if not (Path(reuse) / "paper_pairs.csv").is_file():
            raise SystemExit(f"--sim-from {reuse}: no paper_pairs.csv there; give the folder "
                             "'rbcvision simulate --paper' wrote")
        shutil.copytree(reuse, sim, dirs_exist_ok=True)
        return sim, f"copied from {reuse}"
    if quick and (shipped / "paper_pairs.csv").is_file():
        shutil.copytree(shipped, sim, dirs_exist_ok=True)
        return sim, f"shipped ({shipped.relative_to(REPO)})"
    if (sim / "paper_pairs.csv").is_file():
        return sim, "reused from an earlier run in this folder"
    from rbcvision.batch import SYNC, as_mapper
    from rbcvision.sim.paper import run_paper

    mapper = (as_mapper(client=client, description="simulations") if client
              else as_mapper(scheduler=SYNC))
    if quick:
        run_paper(sim, quick=True, velocities=QUICK_SIM_VELOCITIES, mapper=mapper)
        return sim, (f"reduced sweep run here (quick: {', '.join(map(str, QUICK_SIM_VELOCITIES))}"
                     " mm/s, short runs; not the paper's result)")
    run_paper(sim, mapper=mapper)
    return sim, "full sweep run here"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--quick", action="store_true", help="the reduced run (about 5 minutes)")
    ap.add_argument("--scheduler", default=None, help="dask scheduler address (default: local)")
    ap.add_argument("--no-sim", action="store_true", help="skip the simulator sweep")
    ap.add_argument("--sim-from", default=None,
                    help="reuse this 'rbcvision simulate --paper' output instead of running it")
    ap.add_argument("--frames", type=int, default=None,
                    help=f"frames per recording of the full run (default {FULL_FRAMES})")
    ap.add_argument("--shapes", choices=("simulator", "parametric"), default=None,
                    help="cells of the virtual experiments (default: simulator; --quick: "
                         "parametric)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    from rbcvision.batch import SYNC, open_client, run_batch
    from rbcvision.figures import make_figures
    from rbcvision.stats.report import write_report

    if args.frames is not None and (args.quick or args.frames < 1):
        raise SystemExit("--frames N (N >= 1) sets the full run's size; not with --quick")
    plan = recording_configs(quick=args.quick, frames=args.frames, shapes=args.shapes)
    timings = {}
    t0 = time.perf_counter()
    c0 = _cpu_s()
    load = _LoadSampler()
    sim, sim_source = None, "skipped (--no-sim)"
    with open_client(scheduler=args.scheduler) as client:
        timings["cluster start"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        conditions, cell_notes = cell_conditions(plan, out, client=client)
        if conditions:
            timings["cell conditions (simulator)"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        manifest = build_recordings(out, plan, client=client, conditions=conditions)
        timings["virtual recordings"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        report = run_batch(manifest, out / "results", client=client, progress=True,
                           scheduler=None if client else SYNC)
        timings["pipeline (batch)"] = time.perf_counter() - t1
        if not args.no_sim:  # on the same workers: no second process pool to start
            t1 = time.perf_counter()
            sim, sim_source = simulations(out, quick=args.quick, client=client,
                                          reuse=args.sim_from)
            timings["simulator sweep"] = time.perf_counter() - t1
    if len(report.failures):
        print(f"warning: {len(report.failures)} recordings failed; see results/failures.csv")
    t1 = time.perf_counter()
    figs = make_figures(manifest, out / "results", out / "figures", sim_dir=sim,
                        dpi=150 if args.quick else 300)
    timings["figures and statistics"] = time.perf_counter() - t1
    timings["total"] = time.perf_counter() - t0
    notes = [f"{k}: {v:.0f} s" for k, v in timings.items()]
    notes.append(f"CPU time: {_cpu_s() - c0:.0f} s (this process and its finished "
                 "workers; a wall time far above CPU time / cores means a busy machine); "
                 f"load (1 min average) {load.summary()} on {os.cpu_count()} cores")
    notes.append(f"simulator output: {sim_source}")
    shapes = plan[0]["train"]["shapes"]
    notes.append(f"virtual experiments: {'quick' if args.quick else 'full'} run, "
                 f"{len(plan)} recordings, {sum(c['recording']['frames'] for c in plan)} "
                 f"frames, {shapes} cells"
                 + (" (parametric: the renderer's shapes and an assumed pair law, "
                    "library.parametric)" if shapes == "parametric" else ""))
    notes += [f"cells, {line}" for line in cell_notes]
    notes.append("inputs, not results: the virtual experiments are rendered at Table 1's mean "
                 "velocities and with slippers 1.45 um off the axis at 1000 mbar, so our "
                 "Table 1 and span-wise peak agree with the paper by construction (they check "
                 "the measurement, not the model)")
    notes += figs.notes
    path = write_report(figs.stats, out / "report.md", figures_dir=out / "figures",
                        notes=notes)
    print(f"report: {path}  ({timings['total']:.0f} s in all, {_cpu_s() - c0:.0f} s CPU)")
    return 0


def _cpu_s() -> float:
    """CPU seconds of this process and of its children that have ended (the workers)."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _load() -> float:
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


class _LoadSampler:
    """The 1-min load average sampled every ``every`` s in a daemon thread."""

    def __init__(self, every: float = 15.0):
        import threading

        self.samples = [_load()]
        self._stop = threading.Event()
        self._every = every
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self):
        while not self._stop.wait(self._every):
            self.samples.append(_load())

    def summary(self) -> str:
        self._stop.set()
        self.samples.append(_load())
        s = [x for x in self.samples if x == x]
        if not s:
            return "unknown"
        return (f"{sum(s) / len(s):.1f} mean, {max(s):.1f} max over the run, "
                f"{s[-1]:.1f} at the end")


if __name__ == "__main__":
    sys.exit(main())
