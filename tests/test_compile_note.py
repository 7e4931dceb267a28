"""The one line a run prints before it compiles the kernels (numba's caches cold)."""

import logging
import os
import subprocess
import sys

from rbcvision import _compile


def test_an_empty_cache_dir_is_cold(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", "from rbcvision._compile import "
                          "kernels_cached; print(kernels_cached())"],
                         env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    assert list(tmp_path.rglob("*.nb[ic]")) == []   # only looked: nothing compiled


def test_the_note_is_one_line_for_process_only(monkeypatch, caplog):
    caplog.set_level(logging.INFO, logger="rbcvision")
    monkeypatch.setattr(_compile, "kernels_cached", lambda: False)
    _compile.note_if_cold("simulate")
    assert caplog.records == []
    _compile.note_if_cold("process")
    assert [r.getMessage() for r in caplog.records] == [
        "first run: compiling numerical kernels (once; later runs load them from numba's "
        "cache)..."]
    caplog.clear()
    for state in (True, None):   # warm, or a numba whose cache this cannot read
        monkeypatch.setattr(_compile, "kernels_cached", lambda s=state: s)
        _compile.note_if_cold("process")
    assert caplog.records == []
