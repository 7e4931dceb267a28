"""``jobs`` (and the config's ``[run] jobs``): how many cores a run may use; the
tables are those of a serial run whatever the value."""

import numpy as np
import pandas as pd
import pytest

import rbcvision.pipeline as pipeline
from rbcvision.config import PipelineConfig, RunParams
from rbcvision.errors import RbcVisionError
from rbcvision.pipeline import executor
from rbcvision.reading import ReadParams
from rbcvision.render import SceneSpec, render_recording, write_recording
from rbcvision.render.scene import random_train


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    rng = np.random.default_rng(5)
    groups = random_train(rng, view_length_um=120.0, duration_s=24 / 30.0,
                          velocity_um_s=450.0, mix={"single": 0.6, "hydrodynamic": 0.4})
    spec = SceneSpec(width_px=480, height_px=88, n_frames=24, groups=groups)
    frames, _, _ = render_recording(spec, seed=5)
    return write_recording(frames, tmp_path_factory.mktemp("jobs") / "clip.tif",
                           um_per_px=0.25, fps=30.0)


def _config(jobs=0):
    return PipelineConfig(read=ReadParams(chunk_frames=6), run=RunParams(jobs=jobs))


def _same_tables(a, b):
    for name in ("cells", "pairs", "clusters", "tracks"):
        pd.testing.assert_frame_equal(getattr(a, name), getattr(b, name), check_exact=True)


@pytest.mark.fork
def test_two_jobs_fork_a_worker_even_on_a_busy_machine(clip, monkeypatch):
    if executor._CORES < 2:
        pytest.skip("needs two cores")
    serial = pipeline.process_video(clip, config=_config(), threads=False)
    # busy: automatic mode would compute serially; 24 frames: it would not fork either
    monkeypatch.setattr(executor.CpuProbe, "idle_cores", lambda self: 0.1)
    assert pipeline.process_video(clip, config=_config()).summary["parallel"]["mode"] \
        == "serial"
    two = pipeline.process_video(clip, config=_config(), jobs=2)
    assert two.summary["parallel"]["mode"] == "process"
    assert two.summary["chunk_work_s"]["chunks_in_process"] > 0
    _same_tables(two, serial)
    # the config's key does the same, and the argument wins over it
    assert pipeline.process_video(clip, config=_config(2)).summary["parallel"]["mode"] \
        == "process"
    assert pipeline.process_video(clip, config=_config(2), jobs=1).summary["parallel"][
        "mode"] == "serial"


def test_two_jobs_without_a_process_use_two_threads(clip, monkeypatch):
    if executor._CORES < 2:
        pytest.skip("needs two cores")
    serial = pipeline.process_video(clip, config=_config(), threads=False)
    monkeypatch.setattr(executor.CpuProbe, "idle_cores", lambda self: 0.1)
    pools = []
    real = executor.ThreadPoolExecutor

    def pool(n, **kw):
        pools.append(n)
        return real(n, **kw)

    monkeypatch.setattr(executor, "ThreadPoolExecutor", pool)
    res = pipeline.process_video(clip, config=_config(), jobs=2, processes=False)
    assert res.summary["parallel"]["mode"] == "threads"
    assert pools == [2]
    _same_tables(res, serial)


def test_one_job_is_serial(clip):
    serial = pipeline.process_video(clip, config=_config(), threads=False)
    one = pipeline.process_video(clip, config=_config(), jobs=1)
    assert one.summary["parallel"]["mode"] == "serial"
    _same_tables(one, serial)
    assert pipeline.process_video(clip, config=_config(1)).summary["parallel"]["mode"] \
        == "serial"


def test_jobs_are_capped_at_the_cores_there_are(clip, monkeypatch):
    monkeypatch.setattr(executor, "_CORES", 1)
    res = pipeline.process_video(clip, config=_config(), jobs=4)
    assert res.summary["parallel"]["mode"] == "serial"


def test_bad_jobs_are_refused(clip):
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(RbcVisionError, match="jobs must be a whole number"):
            pipeline.process_video(clip, jobs=bad)
    with pytest.raises(RbcVisionError, match="processes=True needs a second core"):
        pipeline.process_video(clip, jobs=1, processes=True)
    with pytest.raises(RbcVisionError, match="run.jobs must be a whole number"):
        RunParams(jobs=-2)
    with pytest.raises(RbcVisionError, match="unknown key"):
        PipelineConfig.from_dict({"run": {"cores": 2}})


def test_run_table_round_trips_and_defaults_to_automatic(tmp_path):
    assert PipelineConfig().run.jobs == 0
    path = tmp_path / "c.toml"
    path.write_text("[run]\njobs = 3\n")
    config = PipelineConfig.from_toml(path)
    assert config.run == RunParams(jobs=3)
    assert "[run]\njobs = 3" in config.to_toml()
    path.write_text(config.to_toml())
    assert PipelineConfig.from_toml(path) == config
