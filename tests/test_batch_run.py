"""run_batch on a 2-worker LocalCluster: equal to sequential, nothing lost, nothing twice.

The recordings here are small TIFF stacks and the task body is a small real
function (it reads every frame and writes per-frame statistics), so the
machinery is tested apart from the image pipeline; test_batch_pipeline.py runs
the real pipeline.
"""

import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import cloudpickle
import numpy as np
import pandas as pd
import pytest
import tifffile

from rbcvision.batch import SYNC, BatchParams, run_batch
from rbcvision.batch import fingerprint as fpr
from rbcvision.config import PipelineConfig
from rbcvision.errors import RbcVisionError
from rbcvision.outputs import AtomicDir, write_json, write_table


@pytest.fixture
def client(batch_client):
    return batch_client

cloudpickle.register_pickle_by_value(sys.modules[__name__])


def frame_stats(path, out_dir, *, um_per_px, fps, viscosity_mPas, config, fmt,
                log=None, delay=0.0, started=None):
    """A small real task body: per-frame mean and dark-pixel count of a TIFF stack."""
    if started is not None:  # tell the test which process runs which recording
        Path(started, _name(path)).write_text(str(os.getpid()))
    try:
        with tifffile.TiffFile(path) as tif:
            rows = [(i, float(p.asarray().mean()), int((p.asarray() < 60).sum()))
                    for i, p in enumerate(tif.pages)]
    except (tifffile.TiffFileError, ValueError) as exc:
        raise RbcVisionError(f"{path}: not a readable TIFF ({exc})") from None
    if not rows:
        raise RbcVisionError(f"{path}: no frames")
    time.sleep(delay)
    table = pd.DataFrame(rows, columns=["frame", "mean", "dark"])
    with AtomicDir(out_dir) as stage:
        write_table(table, stage / f"frames.{fmt}", fmt=fmt)
        write_json({"input": path, "frames_read": len(rows), "um_per_px": um_per_px,
                    "fps": fps}, stage / "summary.json")
    if log is not None:  # one line per completed recording, appended atomically
        with open(log, "a") as fh:
            fh.write(f"{_name(path)}\n")
    return {"frames": len(rows)}


def _name(path) -> str:
    """day1/rec0.tif -> day1_rec0 (file names repeat across folders)."""
    p = Path(path)
    return f"{p.parent.name}_{p.stem}"


def make_study(root: Path, n: int, *, seed: int = 0, frames: int = 12) -> Path:
    """n small TIFF stacks in two folders (both with the same file names) + manifest."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        folder = root / ("day1" if i % 2 == 0 else "day2")
        folder.mkdir(parents=True, exist_ok=True)
        name = f"rec{i // 2}" if i < 4 else f"extra{i}"
        stack = rng.integers(0, 256, (frames + i, 24, 40), dtype=np.uint8)
        tifffile.imwrite(folder / f"{name}.tif", stack, photometric="minisblack")
        rows.append(f"{folder.name}/{name}.tif,0.5,{100 + i}")
    manifest = root / "manifest.csv"
    manifest.write_text("path,um_per_px,fps\n" + "\n".join(rows) + "\n")
    return manifest


def stem_keys(manifest: Path) -> list[str]:
    return [line.split(",")[0].rsplit(".", 1)[0]
            for line in manifest.read_text().splitlines()[1:]]


def read_out(folder: Path):
    return (pd.read_parquet(folder / "frames.parquet"),
            json.loads((folder / "summary.json").read_text()))


def test_batch_equals_sequential(tmp_path, client):
    manifest = make_study(tmp_path / "data", 5)
    report = run_batch(manifest, tmp_path / "out", client=client, process_one=frame_stats)
    keys = stem_keys(manifest)
    assert report.done == keys and report.skipped == [] and report.failures.empty
    assert {"day1/rec0", "day2/rec0"} <= set(keys)  # same file name in two folders
    config = PipelineConfig()
    for key in keys:
        src = tmp_path / "data" / f"{key}.tif"
        seq = tmp_path / "seq" / key
        frame_stats(str(src), str(seq), um_per_px=0.5, fps=None, viscosity_mPas=None,
                    config=config, fmt="parquet")
        got, want = read_out(tmp_path / "out" / key), read_out(seq)
        pd.testing.assert_frame_equal(got[0], want[0])
        assert got[1]["frames_read"] == want[1]["frames_read"] == len(got[0])
        # Only what the task writes is in the recording's folder.
        assert sorted(p.name for p in (tmp_path / "out" / key).iterdir()) == \
            ["frames.parquet", "summary.json"]
    record = json.loads((tmp_path / "out" / "batch.json").read_text())
    assert record["counts"] == {"recordings": 5, "done": 5, "skipped": 0, "failed": 0,
                                "not_run": 0}
    assert record["scheduler"]["workers"] == 2
    assert record["interrupted"] is False
    per = {r["key"]: r for r in record["recordings"]}
    for i, key in enumerate(keys):
        assert per[key]["frames"] == 12 + i
        assert per[key]["frames_per_s"] > 0 and per[key]["attempts"] == 1
        assert per[key]["peak_rss_mb"] > 10
    assert pd.read_csv(tmp_path / "out" / "failures.csv").empty


def test_worker_killed_mid_recording_is_retried_and_done_once(tmp_path):
    manifest = make_study(tmp_path / "data", 5)
    log, started = tmp_path / "completed.log", tmp_path / "started"
    started.mkdir()
    victim = stem_keys(manifest)[2]
    killed = []

    def killer():  # SIGKILL the worker process while it runs the victim recording
        pid_file = started / victim.replace("/", "_")
        deadline = time.time() + 30
        while not pid_file.exists() and time.time() < deadline:
            time.sleep(0.02)
        time.sleep(0.2)
        pid = int(pid_file.read_text())
        pid_file.unlink()
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)

    body = _partial(frame_stats, log=str(log), delay=0.6, started=str(started))

    def body_or_crash(path, out_dir, **kwargs):
        if "extra" in path:  # kills whichever worker runs it, every time
            os.kill(os.getpid(), signal.SIGKILL)
        return body(path, out_dir, **kwargs)
    body_or_crash.__qualname__ = "frame_stats"

    thread = threading.Thread(target=killer, daemon=True)
    thread.start()
    report = run_batch(manifest, tmp_path / "out", workers=2, process_one=body_or_crash,
                       params=BatchParams(allowed_failures=1))
    thread.join(5)
    assert killed, "the test never killed a worker"
    keys = stem_keys(manifest)
    crasher = [k for k in keys if "extra" in k]
    assert report.done == [k for k in keys if k not in crasher], report.record["recordings"]
    completed = log.read_text().split()
    assert sorted(completed) == sorted(k.replace("/", "_") for k in report.done)  # once each
    attempts = {r["key"]: r["attempts"] for r in report.record["recordings"]}
    assert attempts[victim] == 2  # killed once, done on the second attempt
    assert all(a == 1 for k, a in attempts.items() if k not in [victim, *crasher])
    failure = report.failures.set_index("key").loc[crasher[0]]
    assert failure["reason"].startswith("KilledWorker: every worker that ran it died")
    assert failure["attempts"] == 2  # allowed_failures=1: one retry elsewhere
    for key in report.done:
        assert len(read_out(tmp_path / "out" / key)[0]) > 0
    assert not list((tmp_path / "out").rglob(".*.partial-*"))


class Interrupt(Exception):
    pass


def test_rerun_after_interruption_redoes_nothing_finished(tmp_path):
    manifest = make_study(tmp_path / "data", 6)
    out, log = tmp_path / "out", tmp_path / "completed.log"
    body = _partial(frame_stats, log=str(log), delay=0.3)
    finished = []

    def stop_after_two(rec):
        finished.append(rec["key"])
        if len(finished) == 2:
            raise Interrupt

    with pytest.raises(Interrupt):
        run_batch(manifest, out, workers=2, process_one=body, on_result=stop_after_two)
    record = json.loads((out / "batch.json").read_text())
    assert record["interrupted"] is True and record["counts"]["done"] == 2
    first_run = log.read_text().split()
    assert len(first_run) >= 2
    # What the killed cluster left half-done is not done: rerun finishes the rest only.
    done_before = {k for k in stem_keys(manifest)
                   if fpr.read_marker(out, k) is not None}
    assert set(finished) <= done_before
    log.unlink()
    report = run_batch(manifest, out, scheduler=SYNC, process_one=body)
    second_run = log.read_text().split()
    assert set(report.skipped) == done_before
    assert sorted(report.done) == sorted(set(stem_keys(manifest)) - done_before)
    assert sorted(second_run) == sorted(k.replace("/", "_") for k in report.done)
    assert report.failures.empty
    # A third run has nothing left to do.
    log.unlink()
    again = run_batch(manifest, out, scheduler=SYNC, process_one=body)
    assert again.done == [] and len(again.skipped) == 6 and not log.exists()


def test_changed_input_or_settings_are_redone(tmp_path):
    manifest = make_study(tmp_path / "data", 3)
    out, log = tmp_path / "out", tmp_path / "completed.log"
    body = _partial(frame_stats, log=str(log))
    keys = stem_keys(manifest)
    assert run_batch(manifest, out, scheduler=SYNC, process_one=body).done == keys
    tifffile.imwrite(tmp_path / "data" / f"{keys[1]}.tif", np.zeros((5, 8, 8), np.uint8),
                     photometric="minisblack")
    report = run_batch(manifest, out, scheduler=SYNC, process_one=body)
    assert report.done == [keys[1]] and report.skipped == [keys[0], keys[2]]
    assert len(read_out(out / keys[1])[0]) == 5
    # Another resolved config (any stage) or table format: everything is stale.
    config = PipelineConfig.from_dict({"link": {"memory": 3}})
    assert run_batch(manifest, out, scheduler=SYNC, process_one=body,
                     config=config).done == keys
    assert run_batch(manifest, out, scheduler=SYNC, process_one=body,
                     config=config).done == []
    report = run_batch(manifest, out, scheduler=SYNC, process_one=body, config=config,
                       params=BatchParams(fmt="csv"))
    assert report.done == keys and (out / keys[0] / "frames.csv").is_file()


def test_corrupt_and_missing_recordings_go_to_failures(tmp_path, client):
    manifest = make_study(tmp_path / "data", 4)
    keys = stem_keys(manifest)
    (tmp_path / "data" / f"{keys[1]}.tif").write_bytes(b"II*\0" + bytes(200))  # corrupt
    with manifest.open("a") as fh:
        fh.write("day1/gone.tif,0.5,100\n")
    report = run_batch(manifest, tmp_path / "out", client=client, process_one=frame_stats)
    assert report.done == [keys[0], keys[2], keys[3]]
    failures = pd.read_csv(tmp_path / "out" / "failures.csv")
    assert list(failures.columns) == ["key", "path", "reason", "attempts"]
    by_key = failures.set_index("key")
    assert by_key.loc[keys[1], "reason"].startswith("RbcVisionError:")
    assert by_key.loc[keys[1], "attempts"] == 1  # its own fault: not retried
    assert by_key.loc[keys[1], "path"] == str(tmp_path / "data" / f"{keys[1]}.tif")
    assert "FileNotFoundError" in by_key.loc["day1/gone", "reason"]
    assert by_key.loc["day1/gone", "attempts"] == 0
    assert not (tmp_path / "out" / keys[1]).exists()
    record = json.loads((tmp_path / "out" / "batch.json").read_text())
    assert record["counts"]["failed"] == 2 and record["counts"]["done"] == 3


def memory_hog(path, out_dir, **kwargs):
    if "rec1" in path:
        raise MemoryError("cannot allocate 40 GiB")
    return frame_stats(path, out_dir, **kwargs)


def test_unexpected_errors_are_retried_then_recorded(tmp_path, client):
    manifest = make_study(tmp_path / "data", 4)
    keys = stem_keys(manifest)
    report = run_batch(manifest, tmp_path / "out", client=client, process_one=memory_hog,
                       params=BatchParams(retries=2))
    hogs = [k for k in keys if "rec1" in k]
    assert sorted(report.done) == sorted(set(keys) - set(hogs))
    failures = report.failures.set_index("key")
    assert sorted(failures.index) == sorted(hogs)
    for k in hogs:
        assert failures.loc[k, "reason"] == "MemoryError: cannot allocate 40 GiB"
        assert failures.loc[k, "attempts"] == 3  # 1 + retries, on whichever worker


def _partial(fn, **fixed):
    def body(path, out_dir, **kwargs):
        return fn(path, out_dir, **kwargs, **fixed)
    body.__qualname__ = fn.__qualname__
    return body
