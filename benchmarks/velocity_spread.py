"""Tracks and each cell's own velocity when cells move at different paces (issue 24).

    nice -n 10 python benchmarks/velocity_spread.py [--spreads 0.05,0.12,0.2]
        [--fps 30,300] [--frames 90,300] [--fluctuation 0.03] [--seed 3[,4,...]] [--link-only]

Scenes like the issue's Dex70 recording (0.3 um/px, 800 px view, ~920 um/s,
parachutes and bullets, a fifth of the groups adhering pairs, a tenth clusters
of three): the groups' velocities are spread between groups by ``--spreads``
(relative SD), with the Poiseuille lag of off-axis cells, a smooth +-3 %
fluctuation along each track (``--fluctuation``) and followers held at a 1 um
minimum gap from their leaders (:class:`rbcvision.render.motion.MotionSpec`).
At 30 fps a cell moves ~100 px (3-4 cell spacings) per frame.

Default: every scene rendered and processed by ``process_video``, scored with
``rbcvision validate``'s ``score_tables``, and the gap rates of the pairs
checked against the truth (the mean measured rate over the frames a pair's gap
closes, where it closes by more than 0.5 um: share of pairs within 10 % of the
true mean rate, and the median relative error), with
the linker's cost per frame from ``summary.json``. ``--link-only``: the linker
alone on the true detections with 0.1 px of noise on ``s`` (fast; no images).
"""

from __future__ import annotations

import argparse
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

UM, V, WIDTH = 0.3, 920.0, 800
MIX = {"single": 0.5, "hydrodynamic": 0.2, "adhering": 0.2, "cluster3": 0.1}


def scene(spread: float, fps: float, n: int, fluctuation: float, seed: int):
    from rbcvision.render.motion import MotionSpec
    from rbcvision.render.scene import ChannelSpec, SceneSpec, random_train

    rng = np.random.default_rng(seed)
    groups = random_train(rng, view_length_um=WIDTH * UM, duration_s=n / fps, velocity_um_s=V,
                          mix=MIX, kinds=("parachute",), adhering_kinds=("parachute", "bullet"),
                          velocity_sd=spread)
    return SceneSpec(width_px=WIDTH, height_px=int(round(22 / UM)), um_per_px=UM, fps=fps,
                     n_frames=n, channels=(ChannelSpec(),), groups=groups,
                     motion=MotionSpec(poiseuille=True, fluctuation=fluctuation,
                                       min_gap_um=1.0, seed=seed))


def gap_rate_scores(truth: dict, cells: pd.DataFrame, pairs: pd.DataFrame) -> dict:
    """Measured gap rates against the truth's, per pair of tracks whose true gap
    changes by more than 0.5 um over the frames it is measured."""
    from rbcvision.validate import match_detections

    m = match_detections(truth["cells"], cells)
    tp = truth["cells"]["particle"].to_numpy()[m["truth_row"]]
    rp = cells["particle"].to_numpy()[m["result_row"]]
    ids = pd.DataFrame({"frame": m["frame"], "rp": rp, "tp": tp}).query("rp >= 0")
    ids = ids.drop_duplicates(["frame", "rp"], keep=False)
    p = pairs[(pairs["front_particle"] >= 0) & (pairs["back_particle"] >= 0)]
    for end in ("front", "back"):
        p = p.merge(ids.rename(columns={"rp": f"{end}_particle", "tp": f"{end}_true"}),
                    on=["frame", f"{end}_particle"])
    j = p.merge(truth["pairs"], left_on=["frame", "front_true", "back_true"],
                right_on=["frame", "front_particle", "back_particle"], suffixes=("", "_t"))
    rows, resolved = [], []
    for _, g in j.groupby(["front_particle", "back_particle", "front_true", "back_true"]):
        g = g.sort_values("frame")
        moving = (g["gap_rate_um_s_t"] != 0).to_numpy()
        closing = g[moving]                             # before the follower is held
        if len(closing) < 2 or np.ptp(closing["gap_um_t"]) <= 0.5:
            continue
        truth_rate = float(closing["gap_rate_um_s_t"].mean())
        rows.append(abs(float(closing["gap_rate_um_s"].mean()) / truth_rate - 1))
        # the last closing frame holds the stop within its next interval (its true
        # rate is the one just before the stop, which no sampled series resolves):
        # also scored without it
        still = g[moving & np.r_[moving[1:], False]]
        if len(still):
            resolved.append(abs(float(still["gap_rate_um_s"].mean())
                                / float(still["gap_rate_um_s_t"].mean()) - 1))
    rel = np.array(rows)
    return {"gap_rate_pairs": len(rel),
            "gap_rate_within_10pct": float((rel <= 0.1).mean()) if len(rel) else np.nan,
            "gap_rate_rel_err": float(np.median(rel)) if len(rel) else np.nan,
            "gap_rate_errors": rel, "gap_rate_errors_resolved": np.array(resolved)}


def run_pipeline(spec, seed: int, tmp: Path) -> dict:
    from rbcvision.pipeline import process_video
    from rbcvision.render import render_recording, write_recording
    from rbcvision.validate import score_tables

    frames, truth, _ = render_recording(spec, seed=seed + 1)
    path = write_recording(frames, tmp / "scene.tif", um_per_px=spec.um_per_px, fps=spec.fps)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = process_video(path)
    s = score_tables(truth["cells"], res.cells, truth_pairs=truth["pairs"],
                     result_pairs=res.pairs)
    s.update(gap_rate_scores(truth, res.cells, res.pairs))
    s["tracks"] = len(res.tracks)
    s["true_tracks"] = len(truth["tracks"])
    s["link_ms_frame"] = 1e3 * res.summary["timings_s"].get("link", np.nan) / spec.n_frames
    return s


def run_link_only(spec, seed: int) -> dict:
    import time

    from rbcvision.flow import ChannelFlow
    from rbcvision.link import link_tracks
    from rbcvision.render import render_recording

    _, truth, channels = render_recording(spec, seed=seed + 1)
    det = truth["detections"].copy()
    det["s"] += np.random.default_rng(seed).normal(0, 0.1, len(det))
    v = V / UM / spec.fps
    flow = {0: ChannelFlow(0, v, 0.05 * v, 50, 0.8)}
    t0 = time.perf_counter()
    out = link_tracks(det.drop(columns=["particle", "velocity"]), channels, flow)
    cost = time.perf_counter() - t0
    d = pd.DataFrame({"tp": det["particle"], "f": det["frame"], "rp": out["particle"]})
    d = d.sort_values(["tp", "f"])
    step = d["tp"].diff().eq(0)
    kept = (d["rp"].diff().eq(0) & (d["rp"] >= 0))[step].mean()
    rel = np.abs(out["velocity"] / det["velocity"] - 1).to_numpy()
    return {"link_acc": kept, "velocity_rel_err": float(np.nanmedian(rel)),
            "velocity_rel_err_p90": float(np.nanpercentile(rel, 90)),
            "tracks": int(out["particle"].nunique()), "true_tracks": int(det["particle"].nunique()),
            "link_ms_frame": 1e3 * cost / spec.n_frames}


COLUMNS = ("link_acc", "velocity_rel_err", "velocity_rel_err_p90", "cluster_n_acc", "gap_err_um",
           "gap_rate_within_10pct", "gap_rate_rel_err", "gap_rate_pairs", "tracks", "true_tracks",
           "link_ms_frame")


def print_pooled_gap_rates(pooled: dict) -> None:
    """Per spread, over all its scenes: pairs whose mean gap rate is within 10 % of
    the truth's, on all closing frames and on those whose next interval still closes."""
    for spread in sorted({k[0] for k in pooled}):
        err = np.asarray(pooled[(spread, "gap_rate_errors")], float)
        res = np.asarray(pooled[(spread, "gap_rate_errors_resolved")], float)
        if not len(err):
            continue
        print(f"  spread {spread:.2f}, all scenes: {len(err)} pairs, gap rate within 10 %: "
              f"{(err <= 0.1).mean():.2f} (median error {np.median(err):.3f}); frames still "
              f"closing to the next: {(res <= 0.1).mean() if len(res) else np.nan:.2f} "
              f"of {len(res)}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--spreads", default="0.05,0.12,0.2")
    ap.add_argument("--fps", default="30,300")
    ap.add_argument("--frames", default="90,300", help="frames per scene, one per --fps")
    ap.add_argument("--fluctuation", type=float, default=0.03)
    ap.add_argument("--seed", default="3", help="scene seed, or several: 3,4,5")
    ap.add_argument("--link-only", action="store_true")
    args = ap.parse_args()
    fpss = [float(f) for f in args.fps.split(",")]
    frames = [int(n) for n in args.frames.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        for fps, n in zip(fpss, frames, strict=True):
            print(f"\n{fps:g} fps, {n} frames, +-{100 * args.fluctuation:g} % along a track "
                  f"({V / UM / fps:.0f} px per frame){' (linker only)' if args.link_only else ''}")
            cols = [c for c in COLUMNS if not args.link_only or not c.startswith(("gap", "cl"))]
            print(f"{'spread':>7s} {'seed':>4s} " + " ".join(f"{c[:14]:>14s}" for c in cols))
            pooled = {}
            for spread in (float(x) for x in args.spreads.split(",")):
                for seed in (int(x) for x in args.seed.split(",")):
                    spec = scene(spread, fps, n, args.fluctuation, seed)
                    s = (run_link_only(spec, seed) if args.link_only
                         else run_pipeline(spec, seed, Path(tmp)))
                    print(f"{spread:7.2f} {seed:4d} "
                          + " ".join(f"{s.get(c, np.nan):14.4g}" for c in cols), flush=True)
                    for key in ("gap_rate_errors", "gap_rate_errors_resolved"):
                        pooled.setdefault((spread, key), []).extend(s.get(key, []))
            print_pooled_gap_rates(pooled)


if __name__ == "__main__":
    main()
