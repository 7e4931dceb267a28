"""Regenerate sample_data/: a short synthetic clip like the paper's, with its truth.

    python pipelines/make_sample_data.py [--out sample_data]

0.25 um/px, 30 fps, cells at 1.39 mm/s (the paper's base solution at 100 mbar)
in one 11.9 um channel tilted by 0.3 deg across a 960x88 view (0.24 mm, about
the paper's 0.25 mm field): parachutes and a few slippers, hydrodynamic pairs,
adhering pairs and 3-cell clusters with one adhering contact, bright-field
optics with halo, blur, walls, dust, drift and noise. Deterministic: the same
seed writes the same files.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np

from rbcvision.outputs import write_json
from rbcvision.render import ChannelSpec, Optics, SceneSpec, render_recording, write_recording
from rbcvision.render.scene import random_train, spec_to_dict
from rbcvision.render.truth import write_truth

SEED = 2016
N_FRAMES = 72
STEM = "rbc_30fps_1p39mm_s"


def build_spec(seed: int = SEED) -> SceneSpec:
    """The sample scene; groups drawn from ``np.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    um_per_px, fps, width = 0.25, 30.0, 960
    groups = random_train(
        rng, view_length_um=width * um_per_px, duration_s=N_FRAMES / fps,
        velocity_um_s=1390.0, kinds=("parachute", "parachute", "parachute", "slipper"),
        adhering_kinds=("parachute", "bullet"),
        mix={"single": 0.5, "hydrodynamic": 0.25, "adhering": 0.17, "cluster3": 0.08},
        spacing_um=(25.0, 70.0))
    optics = Optics(exposure_s=0.0002, blur_px=1.0, noise=0.008, photons=5000.0, dust=10,
                    drift=0.02, drift_period_s=8.0, bit_depth=8)
    return SceneSpec(width_px=width, height_px=88, um_per_px=um_per_px, fps=fps,
                     n_frames=N_FRAMES, channels=(ChannelSpec(tilt_deg=0.3),),
                     groups=groups, optics=optics)


def group_kinds(spec: SceneSpec) -> Counter:
    """How many singles, hydrodynamic pairs, adhering pairs and 3-clusters the scene holds."""
    out = Counter()
    for g in spec.groups:
        n = len(g.shapes)
        out["single" if n == 1 else "adhering" if n == 2 and g.nest_um else
            "hydrodynamic" if n == 2 else f"cluster{n}"] += 1
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "sample_data"))
    ap.add_argument("--seed", type=int, default=SEED)
    args = ap.parse_args(argv)
    out = Path(args.out)
    spec = build_spec(args.seed)
    kinds = group_kinds(spec)
    if min(kinds.get(k, 0) for k in ("single", "hydrodynamic", "adhering", "cluster3")) < 1:
        raise SystemExit(f"seed {args.seed} lacks a kind of group: {dict(kinds)}")
    frames, truth, channels = render_recording(spec, seed=args.seed)
    clip = write_recording(frames, out / f"{STEM}.tif", um_per_px=spec.um_per_px, fps=spec.fps,
                           extra={"source": "pipelines/make_sample_data.py",
                                  "seed": args.seed, "velocity_um_s": 1390.0})
    tables = {k: v for k, v in truth.items() if k != "detections"}
    write_truth(tables, out / "truth", fmt="csv",
                meta={"um_per_px": spec.um_per_px, "fps": spec.fps, "seed": args.seed,
                      "recording": clip.name, "groups": dict(kinds),
                      "channels": [c.to_dict() for c in channels]})
    write_json(spec_to_dict(spec), out / "truth" / "scene.json")
    for f in out.rglob("*"):
        if f.is_file():
            f.chmod(0o644)  # the atomic writes create private files
    cells = tables["cells"]
    print(f"{clip}: {clip.stat().st_size / 1e6:.2f} MB, {len(frames)} frames, "
          f"{cells.particle.nunique()} cells, {len(cells)} cell rows, groups {dict(kinds)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
