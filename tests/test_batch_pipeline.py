"""run_batch with the real pipeline: equal to ``rbcvision process``, whole or in chunks."""

import json

import numpy as np
import pandas as pd
import pytest
import tifffile

from rbcvision.batch import SYNC, BatchParams, run_batch
from rbcvision.cli import main


@pytest.fixture
def client(batch_client):
    return batch_client

UM, FPS = 0.4, 300.0


def write_clip(path, n_frames, *, seed, shape=(96, 320), speed=6.0):
    """A single-file channel along x with dark elliptic cells moving downstream."""
    rng = np.random.default_rng(seed)
    h, w = shape
    cy = h / 2
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    base = np.where(np.abs(yy - cy) > 16, 150, 190).astype(np.float32)
    base[np.abs(np.abs(yy - cy) - 16) < 1.5] = 70
    span = speed * n_frames + w
    x0 = np.cumsum(np.maximum(24.0, rng.exponential(45.0, int(span / 24) + 2))) - span
    offsets = rng.normal(0, 1.5, x0.size)
    frames = np.empty((n_frames, h, w), np.uint8)
    for f in range(n_frames):
        img = base.copy()
        x = x0 + speed * f + w
        for xc, oc in zip(x, offsets, strict=True):
            if -15 < xc < w + 15:
                img -= 90.0 * ((((xx - xc) / 10.0) ** 2 + ((yy - cy - oc) / 8.5) ** 2) < 1)
        frames[f] = np.clip(img + rng.normal(0, 4, img.shape), 0, 255)
    tifffile.imwrite(path, frames, photometric="minisblack")
    return path


def _tables(folder):
    return {n: pd.read_parquet(folder / f"{n}.parquet")
            for n in ("cells", "pairs", "clusters", "tracks")}


def test_batch_equals_sequential_process(tmp_path, client):
    data = tmp_path / "data"
    (data / "a").mkdir(parents=True)
    (data / "b").mkdir()
    clips = [write_clip(data / "a" / "rec.tif", 40, seed=1),
             write_clip(data / "b" / "rec.tif", 30, seed=2),
             write_clip(data / "b" / "other.tif", 35, seed=3)]
    manifest = data / "manifest.csv"
    manifest.write_text("path,um_per_px,fps,viscosity_mPas\n" + "".join(
        f"{c.relative_to(data)},{UM},{FPS},1.2\n" for c in clips))
    report = run_batch(manifest, tmp_path / "batch", client=client)
    assert report.done == ["a/rec", "b/rec", "b/other"] and report.failures.empty
    for clip, key in zip(clips, report.done, strict=True):
        seq = tmp_path / "seq" / key
        assert main(["process", str(clip), "--out", str(seq), "--um-per-px", str(UM),
                     "--fps", str(FPS), "--viscosity-mpas", "1.2", "-q"]) == 0
        got, want = _tables(tmp_path / "batch" / key), _tables(seq)
        assert len(want["cells"]) > 100 and len(want["tracks"]) >= 5
        for name in want:
            pd.testing.assert_frame_equal(got[name], want[name], check_exact=True)
        a = json.loads((tmp_path / "batch" / key / "summary.json").read_text())
        b = json.loads((seq / "summary.json").read_text())
        for k in ("timings_s", "chunk_work_s", "parallel", "frames_per_s", "versions"):
            a.pop(k), b.pop(k)
        assert a == b
        assert sorted(p.name for p in (tmp_path / "batch" / key).iterdir()) == \
            sorted(p.name for p in seq.iterdir())


def test_chunked_recording_matches_whole_recording(tmp_path, client):
    (tmp_path / "data").mkdir()
    write_clip(tmp_path / "data" / "long.tif", 210, seed=5)
    manifest = tmp_path / "data" / "manifest.csv"
    manifest.write_text(f"path,um_per_px,fps\nlong.tif,{UM},{FPS}\n")
    whole = run_batch(manifest, tmp_path / "whole", scheduler=SYNC)
    chunked = run_batch(manifest, tmp_path / "chunked", client=client,
                        params=BatchParams(split_frames=70, chunk_overlap=12))
    assert whole.done == chunked.done == ["long"]
    assert chunked.record["recordings"][0]["chunks"] == 3
    a, b = _tables(tmp_path / "whole" / "long"), _tables(tmp_path / "chunked" / "long")
    # Tracks are not cut at the borders: one chunked track per whole track, same span.
    assert len(a["tracks"]) == len(b["tracks"]) >= 12
    ct = pd.crosstab(a["cells"]["particle"], b["cells"]["particle"]) > 0
    assert (ct.sum(axis=1) == 1).all() and (ct.sum(axis=0) == 1).all()
    for col in ("first_frame", "last_frame", "n_frames", "channel"):
        assert (a["tracks"][col].to_numpy() == b["tracks"][col].to_numpy()).all()
    # Each chunk has its own background, noise and optics-kernel estimates (the outline
    # fit goes through the kernel): measurements agree to a small tolerance. (Velocity:
    # 99th percentile 0.00089 px/frame while the 8-bit noise estimate sat on a grey
    # level, identical in every chunk; 0.00100 since it follows each chunk's frames,
    # x and length unchanged. 0.0015 is 0.025 % of the 6 px/frame, 1/40 of the target.)
    cells_a, cells_b = a["cells"], b["cells"]
    assert (cells_a["frame"].to_numpy() == cells_b["frame"].to_numpy()).all()
    for col, tol in (("x_px", 0.05), ("s_px", 0.05), ("length_px", 0.2)):
        assert np.nanpercentile(np.abs(cells_a[col] - cells_b[col]), 99) < tol, col
        assert np.nanmax(np.abs(cells_a[col] - cells_b[col])) < tol, col
    # A track's velocity is its slope over the whole track, as each cell's was before
    # cells had their own (99th percentile 0.00100 px/frame; 0.0015 is 0.025 % of the
    # 6 px/frame, 1/40 of the target; a short track's slope moves most).
    tracks_a, tracks_b = a["tracks"], b["tracks"]
    dv = np.abs(tracks_a["velocity_px_frame"].to_numpy() - tracks_b["velocity_px_frame"].to_numpy())
    assert np.nanpercentile(dv, 99) < 0.0015 and np.nanmax(dv) < 0.01
    # Each cell's own velocity is a fit over 5 of its detections (one-sided at a track's
    # ends, a parabola where the window curves): the chunks' slightly different
    # positions (above) move it by about its stated uncertainty (measured: median
    # 0.0023, 99th percentile 0.038 px/frame; 98 % within 3 stated errors, which rest
    # on 2-3 degrees of freedom). Chunking keeps every cell
    # well inside the velocity target (1 % = 0.06 px/frame here).
    dv = np.abs(cells_a["velocity_px_frame"] - cells_b["velocity_px_frame"]).to_numpy()
    err = np.hypot(cells_a["velocity_err_px_frame"], cells_b["velocity_err_px_frame"]).to_numpy()
    ok = np.isfinite(dv) & np.isfinite(err)
    assert ok.mean() > 0.9
    assert np.median(dv[ok]) < 0.004 and np.percentile(dv[ok], 99) < 0.05
    assert np.mean(dv[ok] <= 3 * err[ok] + 1e-6) >= 0.95
    # Threshold decisions (1.5 lengths, shape labels) may flip for a borderline cell.
    per_frame = [c.groupby("frame")["n"].apply(tuple) for c in (a["clusters"], b["clusters"])]
    assert (per_frame[0] == per_frame[1]).mean() >= 0.98
    followed_a, followed_b = (c["cluster_track"].nunique() for c in (a["clusters"],
                                                                     b["clusters"]))
    assert abs(followed_a - followed_b) <= max(2, 0.02 * followed_a)
    assert (cells_a["shape"] == cells_b["shape"]).mean() >= 0.98
    s = json.loads((tmp_path / "chunked" / "long" / "summary.json").read_text())
    assert s["frames_read"] == 210 and s["n_tracks"] == len(b["tracks"])
    assert [c["own"] for c in s["chunks"]] == [[0, 70], [70, 140], [140, 210]]
