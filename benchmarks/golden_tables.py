"""Golden check: the output tables of a refactoring are those of the code before it.

Processes the bundled sample, three rendered test scenes (the measurement issue's
scenes A-C, seed 0) and, where ``../shared`` is present, the real four-slits frames,
and either saves every output table (``--save DIR``) or compares them with a saved set
(``--compare DIR``): integers, strings and booleans exactly, floats within ``--atol``
(default 1e-9: the order of a float sum may change), outlines vertex by vertex.

Run it on the commit before a change and on the change itself::

    git stash; python benchmarks/golden_tables.py --save /tmp/golden; git stash pop
    python benchmarks/golden_tables.py --compare /tmp/golden

It prints one line per input and table, and exits 1 when anything differs.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "rbc_30fps_1p39mm_s.tif"
FOURSLITS = ROOT.parent / "shared" / "real" / "rbcdataset_fourslits"
TABLES = ("cells", "pairs", "clusters", "tracks")

# The measurement issue's scenes (tests/test_pipeline_scenes.py), shorter.
#: frames of each end-to-end scene (shorter than the tests' scenes: a quick check)
GOLDEN_FRAMES = 60


def _scene(name: str, folder: Path) -> Path:
    from rbcvision.render import render_recording, write_recording
    from rbcvision.render.trains import end_to_end_scene

    spec = end_to_end_scene(name, n_frames=GOLDEN_FRAMES)
    frames, _, _ = render_recording(spec, seed=1)
    return write_recording(frames, folder / f"scene_{name}.tif", um_per_px=spec.um_per_px,
                           fps=spec.fps)


def _inputs(folder: Path) -> dict[str, tuple[Path, dict]]:
    """Input name -> (path, keyword arguments of ``process_video``)."""
    from rbcvision.calibration import Calibration
    from rbcvision.render.trains import END_TO_END_SCENES

    out = {"sample": (SAMPLE, {})}
    for name in END_TO_END_SCENES:
        out[f"scene_{name}"] = (_scene(name, folder), {})
    if FOURSLITS.is_dir():
        out["fourslits"] = (FOURSLITS, {"calibration": Calibration(um_per_px=None, fps=None)})
    return out


def _tables(path: Path, kwargs: dict) -> dict[str, pd.DataFrame]:
    import warnings

    from rbcvision import process_video

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = process_video(path, progress=False, **kwargs)
    return {name: getattr(result, name) for name in TABLES}


def _differences(a: pd.DataFrame, b: pd.DataFrame, atol: float) -> list[str]:
    if list(a.columns) != list(b.columns):
        return [f"columns {list(a.columns)} != {list(b.columns)}"]
    if len(a) != len(b):
        return [f"{len(a)} rows != {len(b)}"]
    out = []
    for col in a.columns:
        x, y = a[col].to_numpy(), b[col].to_numpy()
        if col == "outline":
            bad = sum(1 for p, q in zip(x, y, strict=True)
                      if np.shape(p) != np.shape(q) or not np.allclose(p, q, rtol=0, atol=atol))
        elif x.dtype.kind == "f" and y.dtype.kind == "f":
            bad = int((~np.isclose(x, y, rtol=0, atol=atol, equal_nan=True)).sum())
        else:
            bad = int((pd.Series(x).astype(str) != pd.Series(y).astype(str)).sum())
        if bad:
            out.append(f"{col}: {bad} of {len(x)} differ")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--save", type=Path, help="write the tables here")
    mode.add_argument("--compare", type=Path, help="compare with the tables saved here")
    ap.add_argument("--atol", type=float, default=1e-9, help="float tolerance (default 1e-9)")
    args = ap.parse_args(argv)
    failed = False
    with tempfile.TemporaryDirectory() as tmp:
        for name, (path, kwargs) in _inputs(Path(tmp)).items():
            tables = _tables(path, kwargs)
            for table, df in tables.items():
                file = (args.save or args.compare) / f"{name}_{table}.pkl"
                if args.save:
                    file.parent.mkdir(parents=True, exist_ok=True)
                    df.to_pickle(file)
                    print(f"{name:10s} {table:8s} {len(df):6d} rows saved")
                    continue
                diffs = _differences(df, pd.read_pickle(file), args.atol)
                failed |= bool(diffs)
                print(f"{name:10s} {table:8s} {len(df):6d} rows "
                      + ("identical" if not diffs else "DIFFER: " + "; ".join(diffs)))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
