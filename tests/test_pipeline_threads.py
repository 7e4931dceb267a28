"""Speed machinery of process_video: reader/worker threads, uncompressed AVI and
keyframe sampling change nothing but the time."""

import os
import threading
import time
import warnings
from dataclasses import replace

import cv2
import numpy as np
import pandas as pd
import pytest

import rbcvision.pipeline as pipeline
from rbcvision.background import estimate_background
from rbcvision.calibration import Calibration
from rbcvision.config import PipelineConfig
from rbcvision.errors import RbcVisionError
from rbcvision.pipeline import executor, run
from rbcvision.reading import ReadParams, open_recording
from rbcvision.render import SceneSpec, render_recording, write_recording
from rbcvision.render.scene import random_train


def _scene(seed=7, n_frames=48, width=480):
    rng = np.random.default_rng(seed)
    groups = random_train(rng, view_length_um=width * 0.25, duration_s=n_frames / 30.0,
                          velocity_um_s=450.0, mix={"single": 0.6, "hydrodynamic": 0.4})
    spec = SceneSpec(width_px=width, height_px=88, n_frames=n_frames, groups=groups)
    frames, truth, _ = render_recording(spec, seed=seed)
    return frames, truth


def test_threads_give_the_same_tables_as_serial(tmp_path, monkeypatch):
    frames, _ = _scene()
    path = write_recording(frames, tmp_path / "clip.tif", um_per_px=0.25, fps=30.0)
    # small chunks: several in flight, the flow finalised mid-stream
    config = PipelineConfig(read=ReadParams(chunk_frames=6))
    serial = pipeline.process_video(path, config=config, threads=False)
    monkeypatch.setattr(executor, "_PREFETCH_CHUNKS", 2)  # two chunks decoded ahead
    threaded = pipeline.process_video(path, config=config, threads=True)
    assert len(serial.cells) > 50
    for name in ("cells", "pairs", "clusters", "tracks"):
        pd.testing.assert_frame_equal(getattr(threaded, name), getattr(serial, name))
    for key in ("n_cells", "n_tracks", "frames_read", "frames_skipped", "skipped", "flow"):
        assert threaded.summary[key] == serial.summary[key]


def test_video_background_sampled_at_keyframes_finds_the_same_cells(tmp_path):
    import av

    frames, _ = _scene(seed=8)
    tif = write_recording(frames, tmp_path / "clip.tif", um_per_px=0.25, fps=30.0)
    avi = tmp_path / "clip.avi"
    with av.open(str(avi), "w", format="avi") as c:
        st = c.add_stream("ffv1", rate=30)
        st.width, st.height, st.pix_fmt = frames.shape[2], frames.shape[1], "gray"
        st.codec_context.gop_size = 5
        for f in frames:
            for p in st.encode(av.VideoFrame.from_ndarray(f, format="gray")):
                c.mux(p)
        for p in st.encode():
            c.mux(p)
    cal = Calibration(um_per_px=0.25, fps=30.0)
    every = PipelineConfig(background=replace(PipelineConfig().background, n_samples=64))
    a = pipeline.process_video(tif, calibration=cal, config=every)
    b = pipeline.process_video(avi, calibration=cal, config=every)
    # 48 frames < 64 samples: every frame is sampled, the backgrounds are the same
    assert b.summary["n_cells"] == a.summary["n_cells"] > 50
    np.testing.assert_allclose(b.cells["x_px"], a.cells["x_px"], atol=1e-6)
    # with fewer samples than frames, they sit on keyframes, still spread out
    few = replace(PipelineConfig().background, n_samples=8)
    with open_recording(avi) as rec:
        bg = estimate_background(rec, params=few)
        keys = set(rec._keys.tolist())
    assert len(bg.sample_indices) == 8
    assert set(bg.sample_indices.tolist()) <= keys | {len(frames) - 1}
    assert np.diff(bg.sample_indices).min() >= 4
    fewer = PipelineConfig(background=few)
    c = pipeline.process_video(avi, calibration=cal, config=fewer)
    d = pipeline.process_video(tif, calibration=cal, config=fewer)  # TIFF: no keyframes
    assert abs(c.summary["n_cells"] - d.summary["n_cells"]) <= 0.02 * d.summary["n_cells"]


def test_detect_cells_on_two_threads_gives_the_serial_tables(tmp_path):
    """The pipeline runs detect_cells on two chunks at once: it must share no state."""
    from concurrent.futures import ThreadPoolExecutor

    from rbcvision.channel import find_channels
    from rbcvision.segment import detect_cells

    frames, _ = _scene(seed=9, n_frames=40)
    path = write_recording(frames, tmp_path / "clip.tif", um_per_px=0.25, fps=30.0)
    config = PipelineConfig()
    with open_recording(path) as rec:
        bg = estimate_background(rec, params=config.background)
    channels = find_channels(bg, params=config.channel)
    chunks = [(a, bg.foreground(frames[a:a + 10], a)) for a in range(0, len(frames), 10)]

    def detect(chunk):
        start, fg = chunk
        return detect_cells(fg, start, channels, segment=config.segment,
                            measure=config.measure, noise=bg.noise)

    serial = [detect(c) for c in chunks]
    with ThreadPoolExecutor(2) as pool:
        for _ in range(3):   # several rounds: chunk pairs overlap differently each time
            threaded = list(pool.map(detect, chunks))
            for a, b in zip(threaded, serial, strict=True):
                pd.testing.assert_frame_equal(a.drop(columns="outline"),
                                              b.drop(columns="outline"))
                for oa, ob in zip(a["outline"], b["outline"], strict=True):
                    np.testing.assert_array_equal(oa, ob)
    assert sum(len(d) for d in serial) > 50


def test_uncompressed_avi_gives_the_tables_of_the_tiff(tmp_path):
    """The same frames as camera-style uncompressed AVI and as TIFF: the same tables."""
    frames, _ = _scene(seed=10, n_frames=40)
    tif = write_recording(frames, tmp_path / "clip.tif", um_per_px=0.25, fps=30.0)
    avi = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(avi), 0, 30, (frames.shape[2], frames.shape[1]), isColor=False)
    for f in frames:
        w.write(f)
    w.release()
    cal = Calibration(um_per_px=0.25, fps=30.0)
    a = pipeline.process_video(tif, calibration=cal)
    b = pipeline.process_video(avi, calibration=cal)
    assert a.summary["n_cells"] > 50
    for name in ("cells", "pairs", "clusters", "tracks"):
        pd.testing.assert_frame_equal(getattr(b, name), getattr(a, name))


# --- process mode: chunks also computed in a forked worker process ------------------

def _children() -> list:
    import psutil

    return [p for p in psutil.Process().children(recursive=True) if p.is_running()
            and p.status() != psutil.STATUS_ZOMBIE]


def _clip(tmp_path, seed=7, n_frames=48):
    frames, _ = _scene(seed=seed, n_frames=n_frames)
    return write_recording(frames, tmp_path / "clip.tif", um_per_px=0.25, fps=30.0)


@pytest.mark.fork
def test_worker_process_gives_the_serial_tables_exactly(tmp_path):
    path = _clip(tmp_path)
    config = PipelineConfig(read=ReadParams(chunk_frames=6))   # 8 chunks, flow mid-stream
    serial = pipeline.process_video(path, config=config, threads=False)
    proc = pipeline.process_video(path, config=config, processes=True)
    assert len(serial.cells) > 50
    for name in ("cells", "pairs", "clusters", "tracks"):
        pd.testing.assert_frame_equal(getattr(proc, name), getattr(serial, name),
                                      check_exact=True)
    for key in ("n_cells", "n_tracks", "frames_read", "frames_skipped", "skipped", "flow"):
        assert proc.summary[key] == serial.summary[key]
    # both processes computed chunks: the worker some, this process the others
    sent = proc.summary["chunk_work_s"]["chunks_in_process"]
    assert 0 < sent < 8
    assert "process_start" in proc.summary["timings_s"]
    assert not _children()


@pytest.mark.fork
def test_worker_process_without_shared_slots_pickles_the_frames(tmp_path, monkeypatch):
    """Frames larger than a shared-memory slot go through the pipe: same tables."""
    path = _clip(tmp_path, seed=11, n_frames=30)
    config = PipelineConfig(read=ReadParams(chunk_frames=5))
    serial = pipeline.process_video(path, config=config, threads=False)
    sizes = []
    real = executor._ChunkProcess

    def tiny_slots(work, context, slot_bytes):
        sizes.append(slot_bytes)
        return real(work, context, 16)

    monkeypatch.setattr(executor, "_ChunkProcess", tiny_slots)
    proc = pipeline.process_video(path, config=config, processes=True)
    assert sizes == [5 * 88 * 480 * 8]
    assert proc.summary["chunk_work_s"]["chunks_in_process"] > 0
    for name in ("cells", "pairs", "clusters", "tracks"):
        pd.testing.assert_frame_equal(getattr(proc, name), getattr(serial, name),
                                      check_exact=True)


@pytest.mark.fork
def test_process_switch_auto_true_false(tmp_path, monkeypatch):
    path = _clip(tmp_path, n_frames=24)
    config = PipelineConfig(read=ReadParams(chunk_frames=6))

    def used(**kw):
        res = pipeline.process_video(path, config=config, **kw)
        return res.summary["chunk_work_s"].get("chunks_in_process", 0) > 0

    assert executor._WORKERS == 2          # the auto mode below needs two cores
    assert not used()                      # auto: 24 frames < _PROCESS_MIN_FRAMES
    assert not used(processes=False)
    assert not used(threads=False, processes=True)   # batch workers never fork
    assert used(processes=True)
    monkeypatch.setattr(executor, "_PROCESS_MIN_FRAMES", 20)
    monkeypatch.setattr(executor.CpuProbe, "idle_cores", lambda self: 1.0)
    assert used()                          # auto: enough frames, the other core idle
    # auto on a machine that other jobs keep busy: serial (a second process or thread
    # would only split this session's share of the CPU), same tables
    monkeypatch.setattr(executor.CpuProbe, "idle_cores", lambda self: 0.2)
    busy = pipeline.process_video(path, config=config)
    assert busy.summary["parallel"] == {"mode": "serial", "idle_cores": 0.2}
    serial = pipeline.process_video(path, config=config, threads=False)
    pd.testing.assert_frame_equal(busy.cells, serial.cells, check_exact=True)
    assert used(processes=True)            # an explicit choice is kept
    assert pipeline.process_video(path, config=config, processes=False).summary[
        "parallel"]["mode"] == "threads"
    with pytest.raises(RbcVisionError, match="processes must be"):
        pipeline.process_video(path, processes="yes")


@pytest.mark.fork
def test_process_falls_back_to_threads_with_one_warning(tmp_path, monkeypatch):
    path = _clip(tmp_path, n_frames=24)
    config = PipelineConfig(read=ReadParams(chunk_frames=6))
    want = pipeline.process_video(path, config=config, threads=False)

    def broken(work, context, slot_bytes):
        raise OSError("no more processes")

    monkeypatch.setattr(executor, "_ChunkProcess", broken)
    with pytest.warns(UserWarning, match="did not start.*on threads instead") as rec:
        got = pipeline.process_video(path, config=config, processes=True)
    assert sum("processes=True" in str(w.message) for w in rec) == 1
    pd.testing.assert_frame_equal(got.cells, want.cells, check_exact=True)
    monkeypatch.setattr(executor, "_PROCESS_MIN_FRAMES", 20)
    monkeypatch.setattr(executor.CpuProbe, "idle_cores", lambda self: 1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")     # auto mode falls back silently
        pipeline.process_video(path, config=config)
    # another thread running: forking is not safe, so threads are used
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert "other thread" in executor._fork_unsafe()
    finally:
        stop.set()
        other.join()
    assert executor._fork_unsafe() is None


@pytest.mark.fork
def test_worker_errors_and_warnings_surface_here_and_leave_no_process(tmp_path, monkeypatch):
    import rbcvision.segment as segment

    path = _clip(tmp_path, n_frames=36)
    config = PipelineConfig(read=ReadParams(chunk_frames=6))
    real = segment.detect_cells

    def flaky(fg, *args, **kw):   # the child inherits this patch through the fork
        if os.getpid() != parent:
            if failing:
                raise RbcVisionError("chunk broken in the worker")
            warnings.warn("odd chunk in the worker", RuntimeWarning, stacklevel=1)
        return real(fg, *args, **kw)

    parent = os.getpid()
    failing = False
    monkeypatch.setattr(segment, "detect_cells", flaky)
    with pytest.warns(RuntimeWarning, match="odd chunk in the worker"):
        res = pipeline.process_video(path, config=config, processes=True)
    assert res.summary["chunk_work_s"]["chunks_in_process"] > 0
    failing = True
    with pytest.raises(RbcVisionError, match="chunk broken in the worker") as err:
        pipeline.process_video(path, config=config, processes=True)
    assert not _children()
    # the traceback, still held here, must not keep the reader thread alive
    assert err.value is not None and threading.active_count() == 1


@pytest.mark.fork
def test_interrupt_ends_the_worker_process(tmp_path, monkeypatch):
    path = _clip(tmp_path, n_frames=36)
    config = PipelineConfig(read=ReadParams(chunk_frames=6))
    real = run._Collector.collect
    calls = []

    def interrupted(self, job, t, bar=None):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(self, job, t, bar)

    monkeypatch.setattr(run._Collector, "collect", interrupted)
    with warnings.catch_warnings(record=True) as caught, pytest.raises(KeyboardInterrupt):
        warnings.simplefilter("always")
        pipeline.process_video(path, config=config, processes=True)
    assert not [w for w in caught if "on threads instead" in str(w.message)]  # it forked
    assert not _children()
    assert threading.active_count() == 1


@pytest.mark.parametrize("n_frames, step", [(1000, 1), (700, 3), (64, 1), (10, 1)])
def test_tail_chunks_are_halved_and_cover_every_frame_once(n_frames, step):
    chunk = 100
    index = np.arange(n_frames) * step

    def read():
        for a in range(0, n_frames, chunk):
            yield int(index[a]), index[a:a + chunk]

    out = list(executor.split_tail(read(), n_frames, chunk, step))
    got = np.concatenate([frames for _, frames in out])
    np.testing.assert_array_equal(got, index)               # all frames, in order, once
    assert all(start == frames[0] for start, frames in out)  # starts are input indices
    sizes = [len(f) for _, f in out]
    tail = sum(sizes[-4:]) if n_frames >= 2 * chunk else n_frames
    if n_frames >= 2 * chunk:  # the last two chunks' frames come in halves
        assert sizes[-4:] == [50, 50, 50, 50] and tail == 2 * chunk
        assert set(sizes[:-4]) == {chunk}
    elif n_frames >= 32:
        assert len(sizes) == 2
    else:
        assert sizes == [n_frames]


def test_cpu_probe_counts_idle_cores():
    probe = executor.CpuProbe()
    t = time.perf_counter()
    while time.perf_counter() - t < 0.3:   # keep one core busy
        pass
    idle = probe.idle_cores()
    if idle is None:
        pytest.skip("no /proc/stat here")
    assert 0.0 <= idle <= os.cpu_count() - 0.5   # this loop held about one of them


def test_one_job_keeps_opencv_on_one_thread_until_closed():
    seen = []

    def work(context, frames, index, keep_fg):
        seen.append(cv2.getNumThreads())
        return index

    before = cv2.getNumThreads()
    try:
        cv2.setNumThreads(2)
        ex = executor.ChunkExecutor(work, None, threads=True, processes=None, n_frames=8,
                                    slot_bytes=64, idle_cores=None, jobs=1)
        assert ex.mode == "serial"
        ex.result(ex.submit(np.zeros((2, 2, 2), np.uint8), np.arange(2), False))
        ex.close()
        assert seen == [1] and cv2.getNumThreads() == 2
        # automatic: OpenCV left as it was
        ex = executor.ChunkExecutor(work, None, threads=False, processes=None, n_frames=8,
                                    slot_bytes=64, idle_cores=None, jobs=0)
        ex.result(ex.submit(np.zeros((2, 2, 2), np.uint8), np.arange(2), False))
        ex.close()
        assert seen == [1, 2]
    finally:
        cv2.setNumThreads(before)
