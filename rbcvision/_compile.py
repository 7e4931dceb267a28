"""Whether this run will compile the numerical kernels (numba's caches are cold).

A fresh install, an upgrade or a new ``NUMBA_CACHE_DIR`` has no compiled kernels
on disk: the first run compiles those it calls (``cache=True`` then saves them,
so later runs load them in milliseconds). :func:`note_if_cold` says so in one
line before the long wait, instead of leaving the user to wonder.
"""

from __future__ import annotations

import logging

log = logging.getLogger("rbcvision")

#: Kernels every ``rbcvision process`` run calls, from different modules (a module
#: edited or upgraded since its kernels were saved has lost its cache entries).
_PROBES = (("rbcvision.background", "_contrast"),
           ("rbcvision.segment.trace", "_core_median"),
           ("rbcvision.edges", "_march"),
           ("rbcvision.clusters", "_pair_kernel"))


def kernels_cached() -> bool | None:
    """Whether numba's disk cache holds the probe kernels, compiled from their source
    as it is now (reads one small index file per kernel).

    Returns
    -------
    bool or None
        False if any probe kernel has no cache entry; None if that cannot be told
        (numba's cache layout is not the one this reads).
    """
    import importlib

    try:
        for module, name in _PROBES:
            kernel = getattr(importlib.import_module(module), name)
            # {} when the index is missing or was written from other source
            if not kernel._cache._cache_file._load_index():
                return False
    except Exception:   # a numba without this (private) layout: say nothing
        return None
    return True


def note_if_cold(command: str) -> None:
    """Log one line (INFO) if ``command`` is about to compile the kernels."""
    if command == "process" and kernels_cached() is False:
        log.info("first run: compiling numerical kernels (once; later runs load them "
                 "from numba's cache)...")
