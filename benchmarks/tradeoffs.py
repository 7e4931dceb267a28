"""Run time against error: the pipeline's settings and the recording conditions.

    nice -n 10 python benchmarks/tradeoffs.py [--frames 400] [--repeat 3] [--seeds 4] \
        [--scheduler local] [--out benchmarks/out] [--png docs/images/tradeoffs.png]

Conditions run one after another, or as dask tasks with ``--scheduler`` for the
errors only: timings of two workers at once are useless (the default against its
second timing 27 % apart), so the fronts take their speeds from serial runs of
some of the same scenes (``--from-scenes A.csv --speeds-from B.csv C.csv``). For each
recording condition (pixel size 0.15-0.5 um, noise, 30 vs 300 fps, crowding, the view's
height, cells' velocities spread by 12 % at 30 and 300 fps, the renderer's optics presets) a
virtual experiment with known truth is rendered (``rbcvision.synth``,
parametric cells so that the benchmark does not wait for the simulator); each
pipeline setting that trades speed for accuracy (background frames sampled,
sub-pixel refinement, the outline fit, splitting of touching cells (off, or by the
watershed instead of the notches), frame skipping, the crop to the channels) processes
it. Prints a table of frames/s against every error and accuracy of ``rbcvision
validate`` and, per condition, which settings lie on the Pareto front of
(frames/s, centroid, length and gap errors, recall, precision, cluster size,
adhering, linking and shape-label accuracies), counting differences only beyond the
measurement's noise (:func:`pareto`); draws the fronts to ``OUT/tradeoffs.png``.
The defaults must sit on the front.

Frames/s is per CPU second of a serial run (one thread, ``process_time``): the
machine is shared, and wall time on it moves with other jobs by more than the
settings differ, CPU time much less; the best of ``--repeat`` rounds in which
every setting runs once, interleaved and each round starting further down the
list, so that a change of load hits all settings alike (interference only adds
time: the fastest round is the least disturbed; the medians of 8 rounds of one
setting timed twice came out 6 % apart, their minima 2 %). The timing's resolution
is measured in the same run (:func:`speed_resolution`): ``default, timed again``
repeats the default's timing half a round after it, and speed differences count
only beyond the largest gap over all scenes between the default and the timings
of the same work (at least ``MIN_SPEED_RESOLUTION``). Fixed costs per recording
(background, channels, the optics' kernel per chunk) weigh more on a short clip
than on a user's recording, and per-frame costs less: on 200 frames the lone-cell
fit came out 6 % slower, on the speed benchmark's 2,000 frames 21-29 %. Use
``--frames`` >= 400 for the fronts (the defaults: errors with ``--scheduler local``
~50 min on two cores, speeds from ``--seeds 1`` serial runs ~17 min each;
docs/virtual_experiment.md).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from scenes import make_scene, measure

from rbcvision.render.presets import OPTICS_PRESETS

#: the default timed a second time in every round: the timing's own resolution
CONTROL = "default, timed again"
#: settings that find exactly the default's cells with other work (the whole frame
#: instead of the channels): equal scores, and yet not a timing of the same work
OTHER_WORK = ("no cropping to the channels",)

SETTINGS = {
    "default": {},
    CONTROL: {},
    "background 8 frames": {"background": {"n_samples": 8}},
    "background 32 frames": {"background": {"n_samples": 32}},
    "background 64 frames": {"background": {"n_samples": 64}},
    "background 256 frames": {"background": {"n_samples": 256}},
    "no sub-pixel edges": {"segment": {"subpixel": False}},
    "no outline fit": {"segment": {"fit_outlines": False}},
    "lone cells fitted too": {"segment": {"fit_alone": True}},
    "3 re-tracings of close cells": {"segment": {"deblend_iterations": 3}},
    "no splitting": {"segment": {"split": False}},
    "watershed split": {"segment": {"split_method": "watershed"}},
    "every 2nd frame": {"read": {"step": 2}},
    "no cropping to the channels": {"segment": {"crop_to_channels": False}},
    "no shape labels": {"measure": {"classify_shapes": False}},
}

CONDITIONS = {
    "0.25 um/px, 30 fps": {},
    "0.15 um/px": {"um_per_px": 0.15, "width_px": 1600, "height_px": 140},
    "0.35 um/px": {"um_per_px": 0.35, "width_px": 720, "height_px": 64},
    "0.5 um/px": {"um_per_px": 0.5, "width_px": 500, "height_px": 48},
    "noise x3": {"optics": {"noise": 0.024}},
    "300 fps, 15.75 mm/s": {"dp_mbar": 1000, "fps": 300.0},
    # crowded: long adhering rouleaux fill much of the view (cells cover a pixel in
    # many of the background's samples)
    "crowded: Dex150, 10 mm": {"solution": "BS+Dex150", "position_mm": 10.0},
    # a view 88 um high around the 12 um channel (the others: 22 um): what the crop to
    # the channels saves, and the fixed costs that grow with the frame
    "wide view: 88 um high": {"height_px": 352},
    # slipper rouleaux: adhering cells at both walls, true gaps just under the
    # adhesion threshold (where the outline fit and the pooled call matter most)
    "slipper rouleaux: Dex150, 1000 mbar, 0.3 um/px": {
        "solution": "BS+Dex150", "dp_mbar": 1000, "fps": 300.0, "um_per_px": 0.3,
        "width_px": 800, "height_px": 73},
    # cells at their own paces (issue 24): free velocities spread between cells by 12 %
    # (the paper's Table 1 spreads), followers held up behind slower leaders; at 30 fps
    # 3-4 cell spacings per frame, at 300 fps a fraction of one
    "velocity spread 12 %, 30 fps": {"train": {"v_spread_rel": 0.12}},
    "velocity spread 12 %, 300 fps": {"dp_mbar": 1000, "fps": 300.0,
                                      "train": {"v_spread_rel": 0.12}},
    # the renderer's named optics (rbcvision.render.presets): bright relief, cells
    # defocused above and below the focal plane, and in focus (the others: the
    # empirical dark kernel)
    **{f"optics: {name}": {"optics": dict(OPTICS_PRESETS[name])}
       for name in ("relief", "defocus_above", "defocus_below", "in_focus")},
}

ERRORS = ("centroid_err_um", "length_err_um", "gap_err_um", "offset_err_um",
          "velocity_rel_err", "velocity_rel_err_p90")


#: errors (um) that two settings must differ by to count as different: the spread of the
#: errors between scenes of one condition (seeds) is 0.001-0.003 um
ERROR_RESOLUTION_UM = 0.002
#: accuracies (fractions of cells or pairs) likewise: one cell in 500
ACCURACY_RESOLUTION = 0.002
#: smallest relative speed difference counted, whatever the control says
MIN_SPEED_RESOLUTION = 0.02
#: the resolution assumed for tables without the control (median timings, before it)
LEGACY_SPEED_RESOLUTION = 0.08
#: errors of the front (lower is better) ...
FRONT_ERRORS = ("centroid_err_um", "length_err_um", "gap_err_um")
#: ... and accuracies (higher is better): a fast setting that loses cells, joins
#: clusters, calls adhering pairs hydrodynamic or labels no shapes is not "better",
#: nor one that looks at fewer of the recording's frames (``frame_coverage``: 1 / the
#: read step; its errors per detection are those of every frame, its observations
#: half of them)
FRONT_ACCURACIES = ("recall", "precision", "cluster_n_acc", "adhering_acc", "link_acc",
                    "shape_acc", "frame_coverage")


def losses(df: pd.DataFrame) -> np.ndarray:
    """Per row, the front's errors then ``1 - accuracy`` (missing: worst)."""
    err = df[list(FRONT_ERRORS)].to_numpy(float)
    acc = 1 - df[list(FRONT_ACCURACIES)].to_numpy(float)
    return np.nan_to_num(np.c_[err, acc], nan=np.inf)


def pareto(df: pd.DataFrame, *, resolution=None,
           speed_resolution: float = MIN_SPEED_RESOLUTION) -> np.ndarray:
    """Boolean mask of rows that no other row beats, beyond the measurement's noise.

    Row ``j`` beats row ``i`` when it is no slower and no worse on any of the
    front's errors and accuracies (:func:`losses`), and better on one: faster by
    more than ``speed_resolution`` (relative; :func:`speed_resolution`) or more
    accurate by more than ``resolution`` (one value per loss:
    :func:`loss_resolution`). Within the noise two settings tie: the default is
    not "better" than its second timing (``CONTROL``) because its rounds happened
    to run faster.
    """
    speed = df["frames_per_s"].to_numpy()
    loss = losses(df)
    res = loss_resolution(None) if resolution is None else np.asarray(resolution, float)
    front = np.ones(len(df), bool)
    tol = max(speed_resolution, MIN_SPEED_RESOLUTION)
    for i in range(len(df)):
        faster = speed > speed[i] * (1 + tol)
        no_slower = speed >= speed[i] * (1 - tol)
        no_worse = np.all(loss <= loss[i] + res, axis=1)
        more_accurate = np.any(loss < loss[i] - res, axis=1)
        front[i] = not np.any(no_slower & no_worse & (faster | more_accurate))
    return front


def speed_resolution(per_scene: pd.DataFrame) -> float:
    """The largest relative speed gap over the scenes between the default and the
    timings of the same work: its second timing (``CONTROL``) and any setting whose
    scores equal the default's to the last digit (``lone cells fitted too`` where the
    automatic fit is on anyway; not those of ``OTHER_WORK``); at least ``MIN_SPEED_RESOLUTION``
    (``LEGACY_SPEED_RESOLUTION`` for a table without the control)."""
    if CONTROL not in set(per_scene["setting"]):
        return LEGACY_SPEED_RESOLUTION
    scores = [c for c in (*ERRORS, *FRONT_ACCURACIES, "n_result", "n_matched")
              if c in per_scene]
    gaps = [0.0]
    for _, scene in per_scene.groupby(["condition", "seed"]):
        base = scene[scene["setting"] == "default"].iloc[0]
        same = scene[(scene[scores].eq(base[scores]).all(axis=1)
                      & ~scene["setting"].isin(OTHER_WORK))
                     | (scene["setting"] == CONTROL)]
        gaps += list((same["frames_per_s"] / base["frames_per_s"] - 1).abs().dropna())
    return max(max(gaps), MIN_SPEED_RESOLUTION)


def loss_resolution(per_scene: pd.DataFrame | None) -> np.ndarray:
    """Per loss of :func:`losses`: how much a setting's value moves between the scenes
    (seeds) of one condition — the median over settings of the seeds' spread (std) —
    at least ``ERROR_RESOLUTION_UM`` (errors) or ``ACCURACY_RESOLUTION``
    (accuracies); the floors alone with one seed or none."""
    cols = (*FRONT_ERRORS, *FRONT_ACCURACIES)
    out = np.array([ERROR_RESOLUTION_UM] * len(FRONT_ERRORS)
                   + [ACCURACY_RESOLUTION] * len(FRONT_ACCURACIES))
    if per_scene is None or per_scene["seed"].nunique() < 2:
        return out
    for j, c in enumerate(cols):
        sd = per_scene.groupby("setting")[c].std()
        if sd.notna().any():
            out[j] = max(out[j], float(sd.median()))
    return out


def joint_front(df: pd.DataFrame, per_scene: pd.DataFrame,
                speed_tol: float = MIN_SPEED_RESOLUTION) -> list[str]:
    """Settings that no other beats over all conditions at once (one default serves
    every recording): ``j`` beats ``i`` when it is no worse in any condition (each
    loss within that condition's :func:`loss_resolution`) and faster, by the
    geometric mean of its speed ratios beyond ``speed_tol`` (the timing's
    resolution), or more accurate somewhere."""
    settings = list(dict.fromkeys(df["setting"]))
    conds = list(dict.fromkeys(df["condition"]))
    res = {c: loss_resolution(per_scene[per_scene["condition"] == c]) for c in conds}
    loss = {c: dict(zip(df[df["condition"] == c]["setting"], losses(df[df["condition"] == c]),
                        strict=True)) for c in conds}
    speed = {(r["condition"], r["setting"]): r["frames_per_s"] for _, r in df.iterrows()}

    def beats(j, i):
        no_worse = all(np.all(loss[c][j] <= loss[c][i] + res[c]) for c in conds)
        better = any(np.any(loss[c][j] < loss[c][i] - res[c]) for c in conds)
        ratio = math.exp(float(np.mean([math.log(speed[(c, j)] / speed[(c, i)])
                                        for c in conds])))
        return no_worse and ratio >= 1 - speed_tol and (better or ratio > 1 + speed_tol)

    return [i for i in settings if not any(beats(j, i) for j in settings if j != i)]


def plot(df: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FixedLocator, NullFormatter, ScalarFormatter

    conds = list(dict.fromkeys(df["condition"]))
    # (15 conditions: a colour and a marker each, so no two look alike)
    colours = plt.cm.tab20(np.linspace(0, 1, 20))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), constrained_layout=True)
    for ax, err in zip(axes, ("centroid_err_um", "length_err_um", "gap_err_um"), strict=True):
        for i, c in enumerate(conds):
            d = df[df["condition"] == c].sort_values("frames_per_s")
            style = {"color": colours[i % 20], "marker": "osD^v<>p"[i % 8]}
            ax.plot(d["frames_per_s"], d[err], ls="none", alpha=0.5, ms=5, label=c, **style)
            f = d[d["pareto"]].sort_values("frames_per_s")
            ax.plot(f["frames_per_s"], f[err], "-", lw=1, color=style["color"])
            dflt = d[d["setting"] == "default"]
            ax.plot(dflt["frames_per_s"], dflt[err], ls="none", ms=11, mec="k",
                    **dict(style, marker="*"))
        ax.set_xscale("log")
        ax.set_yscale("log")  # (settings that lose cells are off by 10-100x)
        ax.xaxis.set_major_locator(FixedLocator([10, 20, 50, 100, 200, 500]))
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("frames per CPU second (serial, median)")
        ax.set_ylabel(err.replace("_err_um", " error (µm, median)"))
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right center", fontsize=8)
    fig.suptitle("rbcvision: run time against error per recording condition "
                 "(lines: Pareto fronts over all errors, stars: defaults)")
    fig.savefig(path, dpi=130)


def run_condition(job) -> list[dict]:
    """Render one condition's scene and measure every setting on it (one task).

    Errors come from one run per setting; frames/s from ``repeat`` rounds that
    run every setting once each, interleaved, so that a change of the machine's
    load hits all settings alike (the machine is shared).
    """
    seed, name, frames, repeat, settings = job
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = make_scene(Path(tmp) / "scene", CONDITIONS[name], frames=frames, seed=seed)
        for setting in settings:
            overrides = SETTINGS[setting]
            if setting == CONTROL:  # (the default's scores: only its timing is new)
                rows.append(dict(rows[0], setting=CONTROL))
                continue
            rows.append({"condition": name, "setting": setting,
                         **measure(folder, overrides, repeat=0),
                         "frame_coverage": 1.0 / overrides.get("read", {}).get("step", 1)})
        speed = (interleaved_speed(folder, repeat, settings) if repeat
                 else dict.fromkeys(settings, math.nan))  # --repeat 0: errors only
        for row in rows:
            row["seed"] = seed
            row["frames_per_s"] = speed[row["setting"]]
            print(f"{name:22s} {row['setting']:24s} {row['frames_per_s']:8.0f} frames/s  "
                  f"recall {row['recall']:.3f}  centroid {row['centroid_err_um']:.3f}  "
                  f"length {row['length_err_um']:.3f}  gap {row['gap_err_um']:.3f} um",
                  flush=True)
    return rows


def interleaved_speed(folder: Path, repeat: int, settings) -> dict[str, float]:
    """Frames per CPU second (serial runs) of every setting, the best of ``repeat``
    interleaved rounds (their noise: :func:`speed_resolution`)."""
    import time
    import warnings

    from rbcvision.config import PipelineConfig
    from rbcvision.pipeline import process_video

    configs = {k: PipelineConfig.from_dict(SETTINGS[k]) for k in settings}
    times = {k: [] for k in settings}
    frames = {}
    order = list(configs)
    for r in range(repeat):
        # each round starts further down the list: a setting's place in the round (the
        # first one after the previous round's last, ...) must not bias its timing
        start = r * len(order) // repeat
        for k in order[start:] + order[:start]:
            cfg = configs[k]
            t0 = time.process_time()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                result = process_video(folder / "recording.tif", config=cfg, threads=False)
            times[k].append(time.process_time() - t0)
            # frames of the recording covered (``every 2nd frame`` reads half of them)
            frames[k] = result.summary["frames_in_input"]
    return {k: frames[k] / float(np.min(t)) for k, t in times.items()}


def with_speeds(per_scene: pd.DataFrame, timed: list[pd.DataFrame]) -> pd.DataFrame:
    """``per_scene`` with the best frames/s of the ``timed`` runs (matched on
    condition, setting and seed; NaN where none has the scene): each is a best of
    rounds, and their best is the best of all their rounds.

    Errors do not depend on the machine's load, timings do: a sweep over many scenes
    may run in parallel (``--scheduler``) for its errors and take its speeds from a
    serial run of the first scene of each condition.
    """
    key = ["condition", "setting", "seed"]
    out = per_scene.copy()
    at = pd.MultiIndex.from_frame(out[key])
    speeds = pd.concat([t.set_index(key)["frames_per_s"] for t in timed], axis=1)
    out["frames_per_s"] = speeds.max(axis=1).reindex(at).to_numpy()
    if out["frames_per_s"].isna().all():
        raise SystemExit("--speeds-from: no scene in common with --from-scenes")
    return out


def background_ratios(df: pd.DataFrame) -> pd.DataFrame:
    """Per condition: each background setting's speed and errors against the default."""
    rows = []
    for c, d in df.groupby("condition", sort=False):
        base = d[d["setting"] == "default"].iloc[0]
        for _, r in d[d["setting"].str.startswith("background")].iterrows():
            rows.append({"condition": c, "setting": r["setting"],
                         "speed_ratio": r["frames_per_s"] / base["frames_per_s"],
                         **{f"d_{e}": r[e] - base[e] for e in ERRORS[:3]},
                         "d_recall": r["recall"] - base["recall"]})
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--repeat", type=int, default=3,
                    help="timing rounds per scene (0: errors only, frames/s left empty, "
                         "for --scheduler runs whose timings would be discarded)")
    ap.add_argument("--out", default="benchmarks/out")
    ap.add_argument("--settings", nargs="*", default=list(SETTINGS),
                    help="settings to compare (the default is always included)")
    ap.add_argument("--seeds", type=int, default=4,
                    help="scenes per condition; the table gives medians over them")
    ap.add_argument("--png", default=None,
                    help="also write the plot here (e.g. docs/images/tradeoffs.png)")
    ap.add_argument("--conditions", nargs="*", default=list(CONDITIONS))
    ap.add_argument("--scheduler", default=None,
                    help="run the conditions on dask: an address, or 'local' (a LocalCluster)")
    ap.add_argument("--replot", default=None,
                    help="only redraw the plot (--png, else OUT/tradeoffs.png) from this table")
    ap.add_argument("--from-scenes", default=None,
                    help="recompute the tables and fronts from a tradeoffs_per_scene.csv "
                         "instead of measuring")
    ap.add_argument("--speeds-from", nargs="+", default=None,
                    help="with --from-scenes: frames/s from these per-scene tables instead "
                         "(serial runs of some of the same scenes, the best of them; the "
                         "others get none)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.replot:
        plot(pd.read_csv(args.replot), Path(args.png or out / "tradeoffs.png"))
        return 0
    if args.from_scenes:
        per_seed = pd.read_csv(args.from_scenes)
        if "frame_coverage" not in per_seed:  # (tables written before the column)
            step = per_seed["setting"].map(
                lambda k: SETTINGS[k].get("read", {}).get("step", 1))
            per_seed["frame_coverage"] = 1.0 / step
        if args.speeds_from:
            per_seed = with_speeds(per_seed, [pd.read_csv(f) for f in args.speeds_from])
        per_seed.to_csv(out / "tradeoffs_per_scene.csv", index=False)
        return report(per_seed, out, args.png)
    rest = [k for k in args.settings if k not in ("default", CONTROL)]
    # the control half a round away from the default: their gap then includes what
    # drifts within a round, not only between neighbours
    settings = ["default", *rest[:len(rest) // 2], CONTROL, *rest[len(rest) // 2:]]
    jobs = [(ci + 100 * k, name, args.frames, args.repeat, settings)
            for k in range(args.seeds) for ci, name in enumerate(args.conditions)]
    if args.scheduler is None:
        parts = [run_condition(job) for job in jobs]
    else:  # one task per condition; each times its settings against each other in-process
        from rbcvision.batch import as_mapper

        address = None if args.scheduler == "local" else args.scheduler
        parts = as_mapper(scheduler=address, progress=True, description="conditions")(
            run_condition, jobs)
        failed = [p for p in parts if isinstance(p, str)]
        if failed:
            print(f"{len(failed)} conditions failed: {failed[0]}", file=sys.stderr)
        parts = [p for p in parts if not isinstance(p, str)]
    rows = [row for part in parts for row in part]
    per_seed = pd.DataFrame(rows)
    per_seed.to_csv(out / "tradeoffs_per_scene.csv", index=False)
    return report(per_seed, out, args.png)


def report(per_seed: pd.DataFrame, out: Path, png=None) -> int:
    """Medians over the scenes, fronts per condition and jointly, tables and plots."""
    speed_tol = speed_resolution(per_seed)
    print(f"timing resolution: {speed_tol:.1%} (the default against its second timing "
          "and settings with identical scores, largest gap over the scenes; floor "
          f"{MIN_SPEED_RESOLUTION:.0%})")
    per_seed = per_seed[per_seed["setting"] != CONTROL]
    numeric = per_seed.select_dtypes("number").columns.drop("seed")
    df = per_seed.groupby(["condition", "setting"], sort=False)[list(numeric)].median()
    df = df.reset_index()
    df["pareto"] = False
    for c in df["condition"].unique():
        sel = df["condition"] == c
        res = loss_resolution(per_seed[per_seed["condition"] == c])
        df.loc[sel, "pareto"] = pareto(df[sel], resolution=res, speed_resolution=speed_tol)
        print(f"{c}: errors resolved to " + ", ".join(f"{r:.4f}" for r in res[:3])
              + " um, accuracies to " + ", ".join(f"{r:.4f}" for r in res[3:]))
    cols = ["condition", "setting", "frames_per_s", "precision", "recall", *ERRORS,
            "cluster_n_acc", "link_acc", "adhering_acc", "shape_acc", "frame_coverage",
            "pareto"]
    table = df[[c for c in cols if c in df]]
    print()
    print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    table.to_csv(out / "tradeoffs.csv", index=False)
    if not np.isfinite(df["frames_per_s"].to_numpy(float)).any():
        # an errors-only run (--repeat 0): no speeds, so no fronts or plot yet
        print(f"\ntable: {out / 'tradeoffs.csv'} (errors only; fronts and plot from "
              "--from-scenes with --speeds-from a serial run's tradeoffs_per_scene.csv)")
        return 0
    plot(df, out / "tradeoffs.png")
    if png:
        Path(png).parent.mkdir(parents=True, exist_ok=True)
        plot(df, Path(png))
    print("\nbackground frames against the default (16): speed ratio, error differences (um)")
    print(background_ratios(df).to_string(index=False, float_format=lambda v: f"{v:+.3g}"))
    off = df[(df["setting"] == "default") & ~df["pareto"]]["condition"].tolist()
    print(f"\ndefaults on the Pareto front in {len(df['condition'].unique()) - len(off)} of "
          f"{len(df['condition'].unique())} conditions" + (f"; off: {off}" if off else ""))
    joint = joint_front(df, per_seed, speed_tol)
    print(f"settings on the front over all conditions at once: {joint}"
          + ("" if "default" in joint else "  (the default is NOT)"))
    print(f"table: {out / 'tradeoffs.csv'}, plot: {out / 'tradeoffs.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
