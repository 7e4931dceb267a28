"""Virtual experiments with truth, and scoring the pipeline on them (for benchmarks)."""

from __future__ import annotations

import json
import math
import statistics
import time
import warnings
from pathlib import Path


def make_scene(folder: Path, condition: dict, *, frames: int, seed: int,
               solution: str = "BS+Dex70") -> Path:
    """Render a virtual experiment (parametric cells) with truth into ``folder``.

    ``condition``: keys of the synth config's ``[recording]``, and optionally an
    ``optics`` and a ``train`` table (e.g. ``{"train": {"v_spread_rel": 0.12}}``).
    """
    from rbcvision.synth.config import SynthConfig
    from rbcvision.synth.experiment import run_experiment, write_experiment

    cond = dict(condition)
    optics = cond.pop("optics", {})
    train = {"shapes": "parametric", **cond.pop("train", {})}
    rec = {"solution": solution, "dp_mbar": 100, "position_mm": 2.0, "frames": frames,
           "hematocrit_pct": 0.8, "seed": seed, **cond}
    if rec["dp_mbar"] == 1000 and "solution" not in cond:
        rec["solution"] = "BS"  # the 300 fps scene: slippers in buffer
    cfg = SynthConfig.from_dict({"recording": rec, "optics": optics, "train": train})
    write_experiment(run_experiment(cfg), folder)
    return folder


def measure(folder: Path, overrides: dict, *, repeat: int) -> dict:
    """Process ``folder``'s recording ``repeat`` times; scores and median frames/s.

    ``repeat = 0``: only the warm-up run, scored (its frames/s NaN: the caller times
    the setting itself, as ``tradeoffs.py`` does in interleaved rounds).
    """
    from rbcvision.config import PipelineConfig
    from rbcvision.outputs import find_table, read_table
    from rbcvision.pipeline import process_video
    from rbcvision.validate import score_tables

    config = PipelineConfig.from_dict(overrides)
    with warnings.catch_warnings():  # warm-up: numba compilation and file cache
        warnings.simplefilter("ignore")
        result = process_video(folder / "recording.tif", config=config)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = process_video(folder / "recording.tif", config=config)
        times.append(time.perf_counter() - t0)
    truth = read_table(find_table(folder / "truth", "cells"), "cells")
    pairs = read_table(find_table(folder / "truth", "pairs"), "pairs")
    seen = set(result.cells["frame"]) if len(result.cells) else set()
    step = config.read.step
    frames = set(range(0, int(truth["frame"].max()) + 1, step))
    truth = truth[truth["frame"].isin(frames)]
    pairs = pairs[pairs["frame"].isin(frames)]
    scores = score_tables(truth, result.cells, truth_pairs=pairs, result_pairs=result.pairs,
                          um_per_px=json.loads((folder / "recording.json").read_text())
                          ["um_per_px"])
    n_frames = result.summary["frames_read"]
    scores["frames_per_s"] = n_frames / statistics.median(times) if times else math.nan
    scores["frames_with_cells"] = len(seen)
    scores["notes"] = "; ".join(map(str, result.summary.get("notes", [])))
    quality = result.summary.get("image_quality", {})
    for key in ("contrast_to_noise", "edge_width_um", "lone_cells_fitted_share"):
        scores[key] = quality.get(key, math.nan)
    return scores
