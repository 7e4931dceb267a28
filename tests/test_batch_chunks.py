"""Long recordings in chunks: planning, and stitching tracks across chunk borders.

The truth is a set of cells moving down one channel; each chunk sees the rows
of the frames it processes, with its own track ids and its own small position
noise (a chunk estimates its own background), as a chunked pipeline run would.
"""

import sys
from pathlib import Path

import cloudpickle
import numpy as np
import pandas as pd
import pytest
import tifffile

from rbcvision import contracts
from rbcvision.batch import SYNC, BatchParams, run_batch
from rbcvision.batch.chunks import (
    Chunk,
    ChunkTables,
    check_channels,
    match_border,
    plan_chunks,
    stitch,
)
from rbcvision.errors import RbcVisionError
from rbcvision.reading import ReadParams


@pytest.fixture
def client(batch_client):
    return batch_client

UM, FPS = 0.5, 100.0
CHANNEL = {"id": 0, "origin_x_px": 0.0, "origin_y_px": 40.0, "direction_x": 1.0,
           "direction_y": 0.0, "half_width_px": 12.0, "length_px": 400.0, "angle_deg": 0.0}


def truth_cells(seed=0, n_frames=600, view=400.0):
    """Cells entering every ~12 frames at ~5 px/frame; some pairs travel 18 px apart."""
    rng = np.random.default_rng(seed)
    rows, pid, f0 = [], 0, -80
    while f0 < n_frames:
        speed = rng.normal(5.0, 0.3)
        offset = rng.normal(0, 1.0)
        partners = 2 if rng.random() < 0.3 else 1  # a two-cell cluster
        for j in range(partners):
            frames = np.arange(max(0, f0), n_frames)
            s = speed * (frames - f0) - 18.0 * j
            keep = (s >= 0) & (s < view)
            for f, si in zip(frames[keep], s[keep], strict=True):
                rows.append((int(f), si, offset, pid, speed))
            pid += 1
        f0 += int(rng.integers(10, 16))
    df = pd.DataFrame(rows, columns=["frame", "s_px", "offset_px", "true", "speed"])
    df = df.sort_values(["frame", "s_px"], kind="stable").reset_index(drop=True)
    df["x_px"], df["y_px"] = df["s_px"], 40.0 - df["offset_px"]
    df["channel"] = 0
    df["length_px"], df["width_px"] = 20.0, 16.0
    return df


def clusters_of(cells):
    """1.5-length rule per frame: consecutive cells closer than 30 px share a cluster."""
    cells = cells.sort_values(["frame", "s_px"], kind="stable").reset_index(drop=True)
    gap = cells.groupby("frame")["s_px"].diff()
    new = ~(gap <= 1.5 * 20.0)
    cells["cluster"] = new.astype(int).groupby(cells["frame"]).cumsum() - 1
    cells["cluster_n"] = cells.groupby(["frame", "cluster"])["s_px"].transform("size")
    cl = cells.groupby(["frame", "channel", "cluster"]).agg(
        n=("s_px", "size"), hi=("s_px", "max"), lo=("s_px", "min")).reset_index()
    cl["length_px"] = cl.pop("hi") - cl.pop("lo")
    cl["kind"] = np.where(cl["n"] > 1, "hydrodynamic", "single")
    pr = cells[cells["cluster_n"] > 1].groupby(["frame", "cluster"]).agg(
        front=("particle", "last"), back=("particle", "first")).reset_index()
    pairs = pd.DataFrame({"frame": pr["frame"], "channel": 0, "cluster": pr["cluster"],
                          "front_particle": pr["front"], "back_particle": pr["back"],
                          "center_distance_px": 18.0, "gap_px": -2.0, "adhering": False})
    return cells, contracts.conform(cl, "clusters", strict=False), \
        contracts.conform(pairs, "pairs", strict=False)


def chunk_tables(truth, chunks, *, seed=1, noise=0.2, drop_one=True):
    """What each chunk's run would write: its frames, its own ids and noise."""
    rng = np.random.default_rng(seed)
    parts = []
    for c in chunks:
        sub = truth[(truth["frame"] >= c.first_frame) & (truth["frame"] < c.last_frame)].copy()
        ids = sub["true"].unique()
        local = dict(zip(ids, rng.permutation(len(ids)), strict=True))
        sub["particle"] = sub["true"].map(local).astype(np.int64)
        jitter = rng.normal(0, noise, len(sub))
        sub["s_px"] += jitter
        sub["x_px"] += jitter
        if drop_one and c.index > 0:  # a cell missed in one shared frame
            shared = sub.index[sub["frame"] == c.first_frame + 2]
            sub = sub.drop(shared[:1])
        cells, clusters, pairs = clusters_of(sub)
        cells = cells.assign(shape="parachute", s_um=cells["s_px"] * UM)
        summary = {"calibration": {"um_per_px": UM, "fps": FPS, "source": "cli"},
                   "frames_read": c.last_frame - c.first_frame, "frames_skipped": 4,
                   "config": {"read": {"step": 1}}, "channels": [dict(CHANNEL)],
                   "timings_s": {"detect": 1.0, "total": 2.0}, "notes": []}
        parts.append(ChunkTables(c, contracts.conform(cells, "cells", strict=False)
                                 .assign(true=cells["true"].to_numpy()),
                                 pairs, clusters, summary))
    return parts


def test_plan_chunks_covers_the_range_on_the_step_grid():
    chunks = plan_chunks(1000, read=ReadParams(), split_frames=300, overlap=10)
    assert [(c.own_start, c.own_stop) for c in chunks] == [(0, 334), (334, 668), (668, 1000)]
    assert [(c.first_frame, c.last_frame) for c in chunks] == [(0, 344), (324, 678),
                                                                (658, 1000)]
    assert len(plan_chunks(400, read=ReadParams(), split_frames=300, overlap=10)) == 1
    read = ReadParams(first_frame=7, last_frame=907, step=3)
    chunks = plan_chunks(1000, read=read, split_frames=200, overlap=10)
    assert chunks[0].own_start == 7 and chunks[-1].own_stop == 907
    for a, b in zip(chunks[:-1], chunks[1:], strict=True):
        assert a.own_stop == b.own_start and (b.own_start - 7) % 3 == 0
        assert (b.first_frame - 7) % 3 == 0 and b.first_frame <= a.own_stop - 10
    read_whole = set(range(7, 907, 3))
    own = set()
    for c in chunks:
        own |= set(range(c.own_start, c.own_stop, 3))
    assert own == read_whole
    with pytest.raises(RbcVisionError):
        plan_chunks(100, read=ReadParams(), split_frames=0, overlap=1)


def test_stitch_recovers_every_track_across_borders():
    truth = truth_cells()
    chunks = plan_chunks(600, read=ReadParams(), split_frames=200, overlap=8)
    assert len(chunks) == 3
    parts = chunk_tables(truth, chunks)
    result = stitch(parts, viscosity_mPas=1.0)
    cells = result.cells
    # Every frame comes from exactly one chunk: one row per true row (but the one dropped
    # in a shared frame, which lies outside the owning chunk's own range or not).
    kept = pd.concat([p.cells[(p.cells["frame"] >= p.chunk.own_start)
                              & (p.cells["frame"] < p.chunk.own_stop)] for p in parts])
    assert len(cells) == len(kept)
    true_of = kept.sort_values(["frame", "channel", "s_px"], kind="stable")["true"].to_numpy()
    got = cells.sort_values(["frame", "channel", "s_px"], kind="stable")["particle"].to_numpy()
    # One stitched id per true cell and vice versa (tracks neither cut nor merged).
    pairs = pd.DataFrame({"true": true_of, "got": got}).drop_duplicates()
    assert pairs["true"].is_unique and pairs["got"].is_unique
    assert len(result.tracks) == truth["true"].nunique()
    tracks = result.tracks.set_index("particle")
    spans = truth.groupby("true")["frame"].agg(["min", "max", "size"])
    for t, g in pairs.itertuples(index=False):
        assert tracks.loc[g, "first_frame"] == spans.loc[t, "min"]
        assert tracks.loc[g, "last_frame"] == spans.loc[t, "max"]
    speed = truth.groupby("true")["speed"].first()
    v = tracks["velocity_px_frame"].to_numpy()
    truth_v = speed.reindex(pairs.set_index("got").loc[tracks.index, "true"]).to_numpy()
    long_enough = tracks["n_frames"].to_numpy() >= 10
    assert np.allclose(v[long_enough], truth_v[long_enough], atol=0.02)
    assert np.allclose(tracks["velocity_um_s"], tracks["velocity_px_frame"] * UM * FPS)
    # Pairs refer to stitched ids; a two-cell cluster keeps one cluster_track through borders.
    assert set(result.pairs["front_particle"]) <= set(tracks.index)
    multi = result.clusters[result.clusters["n"] == 2]
    members = cells[cells["cluster_n"] == 2].groupby(["frame", "cluster"])["particle"].min()
    by_lead = multi.set_index(["frame", "cluster"])["cluster_track"].groupby(
        members.reindex(multi.set_index(["frame", "cluster"]).index).to_numpy()).nunique()
    assert (by_lead == 1).all()
    s = result.summary
    assert s["n_tracks"] == len(result.tracks) and s["n_cells"] == len(cells)
    assert s["frames_read"] == 600 and len(s["chunks"]) == 3
    assert all(c["joined_to_next"] > 0 for c in s["chunks"][:-1])
    assert s["capillary_number"] > 0 and "processed as 3 chunks" in s["notes"][-1]


def test_stitch_without_noise_equals_the_whole_run_up_to_labels():
    truth = truth_cells(seed=3)
    whole = chunk_tables(truth, [Chunk(0, 0, 600, 0, 600)], noise=0.0, drop_one=False)
    chunked = chunk_tables(truth, plan_chunks(600, read=ReadParams(), split_frames=150,
                                              overlap=6), noise=0.0, drop_one=False)
    a, b = stitch(whole), stitch(chunked)
    cols = [c for c in contracts.CELLS if c != "particle"]
    pd.testing.assert_frame_equal(a.cells[cols], b.cells[cols])
    pd.testing.assert_frame_equal(a.tracks.drop(columns="particle"),
                                  b.tracks.drop(columns="particle"))
    pd.testing.assert_frame_equal(a.clusters, b.clusters)
    pd.testing.assert_frame_equal(a.pairs, b.pairs)


def test_match_border_is_mutual_and_tolerant():
    a = pd.DataFrame({"frame": [10, 10, 11, 11], "channel": 0, "x_px": [0.0, 30, 5, 35],
                      "y_px": 40.0, "particle": [1, 2, 1, 2], "length_px": 20.0})
    b = a.assign(particle=[7, 8, 7, 8], x_px=a["x_px"] + 1.0)
    m = match_border(a, b, (10, 12))
    assert sorted(zip(m["a"], m["b"], strict=True)) == [(1, 7), (2, 8)]
    assert (m["votes"] == 2).all()
    far = b.assign(x_px=b["x_px"] + 10.0)  # beyond 0.3 cell lengths
    assert len(match_border(a, far, (10, 12))) == 0
    assert len(match_border(a, b, (12, 20))) == 0  # no shared frames


def test_check_channels_flags_disagreeing_chunks():
    truth = truth_cells()
    parts = chunk_tables(truth, plan_chunks(600, read=ReadParams(), split_frames=200,
                                            overlap=8))
    assert check_channels(parts) is None
    parts[2].summary["channels"] = [dict(CHANNEL, origin_y_px=48.0)]
    assert "differs" in check_channels(parts)
    parts[1].summary["channels"] = []
    assert "found 0 channel(s)" in check_channels(parts)


# --- through run_batch: chunk tasks, then stitching --------------------------------------

cloudpickle.register_pickle_by_value(sys.modules[__name__])


def fake_pipeline(path, out_dir, *, um_per_px, fps, viscosity_mPas, config, fmt, log=None):
    """Stands in for process_video on its frame range: the truth, seen as one run."""
    n = 600
    first, last = config.read.first_frame, config.read.last_frame or n
    truth = truth_cells(seed=int(Path(path).stem[3:]), n_frames=n)
    part = chunk_tables(truth, [Chunk(0, first, last, first, last)], noise=0.0,
                        drop_one=False)
    result = stitch(part, config=config)
    result.write(out_dir, fmt=fmt)
    if log is not None:
        with open(log, "a") as fh:
            fh.write(f"{Path(path).stem}:{first}-{last}\n")
    return {"frames": result.summary["frames_read"]}


def logged(log):
    def body(path, out_dir, **kwargs):
        return fake_pipeline(path, out_dir, **kwargs, log=log)
    body.__qualname__ = "fake_pipeline"
    return body


def long_study(root: Path, n: int) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    for i in range(n):  # 600 real (tiny) frames: the batch plans chunks from the frame count
        tifffile.imwrite(root / f"rec{i}.tif", np.zeros((600, 4, 4), np.uint8),
                         photometric="minisblack")
    manifest = root / "manifest.csv"
    manifest.write_text("path,um_per_px,fps\n" + "".join(f"rec{i}.tif,{UM},{FPS}\n"
                                                         for i in range(n)))
    return manifest


def test_chunked_batch_equals_whole_batch(tmp_path, client):
    manifest = long_study(tmp_path / "data", 2)
    log = tmp_path / "calls.log"
    whole = run_batch(manifest, tmp_path / "whole", scheduler=SYNC, process_one=fake_pipeline)
    split = BatchParams(split_frames=200, chunk_overlap=8)
    chunked = run_batch(manifest, tmp_path / "chunked", client=client, params=split,
                        process_one=logged(str(log)))
    assert whole.done == chunked.done == ["rec0", "rec1"] and chunked.failures.empty
    assert sorted(log.read_text().split()) == sorted(
        f"rec{i}:{a}-{b}" for i in range(2) for a, b in [(0, 208), (192, 408), (392, 600)])
    for key in whole.done:
        a, b = (pd.read_parquet(tmp_path / d / key / "tracks.parquet") for d in
                ("whole", "chunked"))
        pd.testing.assert_frame_equal(a.drop(columns="particle"), b.drop(columns="particle"))
        a, b = (pd.read_parquet(tmp_path / d / key / "cells.parquet") for d in
                ("whole", "chunked"))
        pd.testing.assert_frame_equal(a.drop(columns="particle"), b.drop(columns="particle"))
        assert (pd.crosstab(a["particle"], b["particle"]).gt(0).sum(axis=1) == 1).all()
        files = sorted(p.name for p in (tmp_path / "chunked" / key).iterdir())
        assert files == sorted(p.name for p in (tmp_path / "whole" / key).iterdir())
    rec = {r["key"]: r for r in chunked.record["recordings"]}
    assert rec["rec0"]["chunks"] == 3 and rec["rec0"]["frames"] == 600
    assert not list((tmp_path / "chunked" / ".batch" / "chunks").rglob("*.parquet"))
    log.unlink()
    again = run_batch(manifest, tmp_path / "chunked", scheduler=SYNC, params=split,
                      process_one=logged(str(log)))
    assert again.skipped == ["rec0", "rec1"] and not log.exists()


def test_interrupted_chunked_batch_reuses_finished_chunks(tmp_path):
    manifest = long_study(tmp_path / "data", 1)
    out, log = tmp_path / "out", tmp_path / "calls.log"
    split = BatchParams(split_frames=200, chunk_overlap=8)
    calls = []

    def crash_on_third(path, out_dir, **kwargs):
        calls.append(kwargs["config"].read.first_frame)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return fake_pipeline(path, out_dir, **kwargs, log=str(log))
    crash_on_third.__qualname__ = "fake_pipeline"

    with pytest.raises(KeyboardInterrupt):
        run_batch(manifest, out, scheduler=SYNC, params=split, process_one=crash_on_third)
    assert log.read_text().split() == ["rec0:0-208", "rec0:192-408"]
    log.unlink()
    report = run_batch(manifest, out, scheduler=SYNC, params=split,
                       process_one=logged(str(log)))
    assert report.done == ["rec0"]
    assert log.read_text().split() == ["rec0:392-600"]  # only the chunk not finished


def test_a_failed_chunk_fails_its_recording_only(tmp_path):
    manifest = long_study(tmp_path / "data", 2)

    def corrupt_middle(path, out_dir, **kwargs):
        if "rec1" in path and kwargs["config"].read.first_frame == 192:
            raise RbcVisionError(f"{path}: frame 250 is corrupt")
        return fake_pipeline(path, out_dir, **kwargs)

    report = run_batch(manifest, tmp_path / "out", scheduler=SYNC, process_one=corrupt_middle,
                       params=BatchParams(split_frames=200, chunk_overlap=8))
    assert report.done == ["rec0"]
    f = report.failures.set_index("key").loc["rec1"]
    assert f["reason"] == (f"chunk 1 (frames 200-400): RbcVisionError: "
                           f"{tmp_path / 'data' / 'rec1.tif'}: frame 250 is corrupt")
    assert f["attempts"] == 1
