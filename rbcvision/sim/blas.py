"""Run the simulator's small dense solves on one BLAS thread, then restore.

The systems are 100-800 unknowns; OpenBLAS's threads make them 5-10x slower
on a loaded 2-core machine (measured: 2.4 ms vs 0.3 ms for a 192x192 solve).
threadpoolctl is not a dependency, so this finds the OpenBLAS libraries that
numpy and scipy loaded and calls their set/get functions; the previous count is
restored on exit, so no global state outlives the block. Without them it does
nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os

_LIBS: list | None = None


def _libraries():
    global _LIBS
    if _LIBS is not None:
        return _LIBS
    _LIBS = []
    import numpy
    import scipy

    for pkg in (numpy, scipy):
        folder = os.path.join(os.path.dirname(os.path.dirname(pkg.__file__)),
                              f"{pkg.__name__}.libs")
        for path in glob.glob(os.path.join(folder, "*openblas*.so*")):
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for get, set_ in (("scipy_openblas_get_num_threads64_",
                               "scipy_openblas_set_num_threads64_"),
                              ("scipy_openblas_get_num_threads",
                               "scipy_openblas_set_num_threads"),
                              ("openblas_get_num_threads", "openblas_set_num_threads")):
                if hasattr(lib, get) and hasattr(lib, set_):
                    _LIBS.append((getattr(lib, get), getattr(lib, set_)))
                    break
    return _LIBS


@contextlib.contextmanager
def single_thread():
    """Context manager: one BLAS thread inside, the previous count restored after."""
    saved = []
    for get, set_ in _libraries():
        try:
            saved.append((set_, int(get())))
            set_(1)
        except (OSError, ValueError):  # pragma: no cover - odd builds
            continue
    try:
        yield
    finally:
        for set_, n in saved:
            set_(n)
