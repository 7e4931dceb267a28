"""sample_data/ is what pipelines/make_sample_data.py writes, and it is a sound clip."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data"
CLIP = SAMPLE / "rbc_30fps_1p39mm_s.tif"


def _load_script():
    spec = importlib.util.spec_from_file_location("make_sample_data",
                                                  ROOT / "pipelines" / "make_sample_data.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _json(path: Path):
    return json.loads(path.read_text())


def _close(new, old, rel=1e-9) -> bool:
    """Same JSON values, floats to ``rel`` (their last bits follow the maths library)."""
    if isinstance(old, dict):
        return isinstance(new, dict) and new.keys() == old.keys() and all(
            _close(new[k], old[k], rel) for k in old)
    if isinstance(old, list):
        return isinstance(new, list) and len(new) == len(old) and all(
            _close(a, b, rel) for a, b in zip(new, old, strict=True))
    if isinstance(old, float):
        return isinstance(new, int | float) and new == pytest.approx(old, rel=rel)
    return new == old


def test_sample_data_is_regenerated_exactly(tmp_path):
    import tifffile

    mod = _load_script()
    assert mod.main(["--out", str(tmp_path)]) == 0
    # the decoded frames, not the file's bytes (those depend on the compressor's version);
    # rounding to grey levels may flip a level where the rendered value sits on a half
    new, old = tifffile.imread(tmp_path / CLIP.name), tifffile.imread(CLIP)
    assert new.shape == old.shape and new.dtype == old.dtype
    diff = np.abs(new.astype(np.int16) - old.astype(np.int16))
    assert diff.max() <= 1 and (diff > 0).mean() < 1e-4, f"{CLIP.name} is stale: rerun the script"
    for name in (CLIP.with_suffix(".json").name, "truth/truth.json"):
        assert _close(_json(tmp_path / name), _json(SAMPLE / name)), \
            f"{name} is stale: rerun the script"
    for name in ("cells", "pairs", "clusters", "tracks"):
        new = pd.read_csv(tmp_path / "truth" / f"{name}.csv")
        old = pd.read_csv(SAMPLE / "truth" / f"{name}.csv")
        # numbers may differ in the last bits with the summation order, not more
        pd.testing.assert_frame_equal(new, old, rtol=1e-9, obj=f"truth/{name}.csv")


def test_sample_clip_is_small_calibrated_and_varied():
    import tifffile

    assert CLIP.stat().st_size < 5e6
    side = json.loads(CLIP.with_suffix(".json").read_text())
    assert (side["um_per_px"], side["fps"]) == (0.25, 30.0)
    frames = tifffile.imread(CLIP)
    assert frames.shape == (side["n_frames"], 88, 960) and frames.dtype == np.uint8
    cells = pd.read_csv(SAMPLE / "truth" / "cells.csv")
    pairs = pd.read_csv(SAMPLE / "truth" / "pairs.csv")
    clusters = pd.read_csv(SAMPLE / "truth" / "clusters.csv")
    # 1.39 mm/s at 30 fps and 0.25 um/px: 185.3 px per frame
    assert cells.velocity_px_frame.to_numpy() == pytest.approx(1390 / 30 / 0.25)
    assert {"parachute", "slipper"} <= set(cells["shape"])
    assert pairs.adhering.any() and (~pairs.adhering).any()
    assert (clusters.n >= 3).any()
    assert set(clusters.kind) >= {"single", "hydrodynamic", "adhering"}
    # gaps placed as the smallest axial clearance: 0.025-0.3 um (adhering), 1-3 um
    # (hydrodynamic); on the line through the pair's mean offset they can only be wider
    adh = pairs[pairs.adhering].gap_um
    assert adh.min() > 0.0 and adh.max() < 0.35
    hydro = pairs[~pairs.adhering].gap_um
    assert hydro.min() > 1.0 - 1e-3 and 1.0 < hydro.median() < 3.0
