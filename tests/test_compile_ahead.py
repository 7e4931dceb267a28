"""On a cold numba cache, a helper process compiles the kernels from the back of the
plan while the command compiles from the front; each loads what the other saved."""

import importlib
import logging
import multiprocessing
import os
import subprocess
import sys
import threading
import time

import pytest
from numba.core.registry import CPUDispatcher

from rbcvision import _compile


def _helpers():
    """The compile helpers alive (other tests' worker processes may still be ending)."""
    return [p for p in multiprocessing.active_children() if p.name == "rbcvision-compile"]


def test_every_plan_entry_is_a_cached_kernel_with_signatures_that_parse():
    assert _compile.PLAN
    for module, name, sigs in _compile.PLAN:
        kernel = getattr(importlib.import_module(module), name)
        assert isinstance(kernel, CPUDispatcher) and kernel._cache._cache_file is not None
        assert sigs
        for sig in sigs:
            assert all(hasattr(t, "key") for t in _compile._signature(sig)), sig


def test_the_plan_holds_the_kernels_probed_for_a_cold_cache():
    planned = {(module, name) for module, name, _ in _compile.PLAN}
    assert set(_compile._PROBES) <= planned


def test_a_one_argument_signature_is_a_tuple():
    (t,) = _compile._signature("float64[:, ::1]")
    assert t.ndim == 2 and t.layout == "C" and str(t.dtype) == "float64"


_CHILD = """
import sys
from rbcvision import geometry, _compile
plan = (("rbcvision.geometry", "on_border", ("float64[:, ::1], int64, int64",)),
        ("rbcvision.nowhere", "gone", ("int64",)),            # stale entries: skipped
        ("rbcvision.geometry", "on_border", ("no_such_type",)))
if sys.argv[1] == "helper":
    _compile._compile_plan(plan)
else:
    import numpy as np
    geometry.on_border(np.zeros((3, 2)), 10, 10)
    print(sum(geometry.on_border.stats.cache_hits.values()))
"""


def test_the_helper_saves_kernels_the_run_then_loads(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    subprocess.run([sys.executable, "-c", _CHILD, "helper"], env=env, check=True)
    data = [p.name for p in tmp_path.rglob("*on_border*.nbc")]
    # its own data-file names, so that a run saving at the same moment cannot clash
    assert len(data) == 1 and data[0].endswith("ahead.nbc")
    out = subprocess.run([sys.executable, "-c", _CHILD, "run"], env=env, check=True,
                         capture_output=True, text=True)
    assert out.stdout.strip() == "1"   # loaded, not compiled again


def _sleep_plan(plan):
    time.sleep(60)


def test_the_helper_ends_with_the_command(monkeypatch, caplog):
    if threading.active_count() > 1 or "fork" not in multiprocessing.get_all_start_methods():
        pytest.skip("forks only from a single-threaded process")
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("needs two cores")
    caplog.set_level(logging.INFO, logger="rbcvision")
    monkeypatch.setattr(_compile, "kernels_cached", lambda: False)
    monkeypatch.setattr(_compile, "_compile_plan", _sleep_plan)
    monkeypatch.setattr(os, "getloadavg", lambda: (0.2, 0.2, 0.2))
    with _compile.compile_ahead("process"):
        (helper,) = _helpers()
        assert helper.name == "rbcvision-compile" and helper.is_alive()
    assert not helper.is_alive() and _helpers() == []
    assert len(caplog.records) == 1 and "compiling" in caplog.records[0].getMessage()


def test_no_helper_when_warm_busy_or_another_command(monkeypatch):
    monkeypatch.setattr(_compile, "_compile_plan", _sleep_plan)
    monkeypatch.setattr(os, "getloadavg", lambda: (0.2, 0.2, 0.2))
    monkeypatch.setattr(_compile, "kernels_cached", lambda: True)
    with _compile.compile_ahead("process"):
        assert _helpers() == []
    monkeypatch.setattr(_compile, "kernels_cached", lambda: False)
    with _compile.compile_ahead("simulate"):
        assert _helpers() == []
    # the other core busy with other sessions' work: the helper would get no core
    busy = len(os.sched_getaffinity(0)) + 4.0
    monkeypatch.setattr(os, "getloadavg", lambda: (busy, busy, busy))
    with _compile.compile_ahead("process"):
        assert _helpers() == []


def test_one_job_starts_no_helper(monkeypatch, tmp_path):
    monkeypatch.setattr(_compile, "_compile_plan", _sleep_plan)
    monkeypatch.setattr(_compile, "kernels_cached", lambda: False)
    monkeypatch.setattr(os, "getloadavg", lambda: (0.2, 0.2, 0.2))
    with _compile.compile_ahead("process", jobs=1):
        assert _helpers() == []
    config = tmp_path / "one.toml"
    config.write_text("[run]\njobs = 1\n")
    with _compile.compile_ahead("process", config=config):
        assert _helpers() == []
    assert _compile._jobs(None, tmp_path / "missing.toml") is None
    assert _compile._jobs(2, config) == 2
