"""The first run's compiling of the numerical kernels: say so, and share it out.

A fresh install, an upgrade or a new ``NUMBA_CACHE_DIR`` has no compiled kernels
on disk: the first run compiles those it calls (``cache=True`` then saves them,
so later runs load them in milliseconds). :func:`note_if_cold` says so in one
line before the long wait, instead of leaving the user to wonder;
:func:`compile_ahead` (around the CLI's commands) also compiles half of the
kernels in a helper process where a second core is spare.
"""

from __future__ import annotations

import contextlib
import logging
import os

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


def note_if_cold(command: str) -> bool:
    """Log one line (INFO) if ``command`` is about to compile the kernels; whether it is."""
    cold = command == "process" and kernels_cached() is False
    if cold:
        log.info("first run: compiling numerical kernels (once; later runs load them "
                 "from numba's cache)...")
    return cold


# -- compiling ahead on the other core ------------------------------------------------
#
# numba compiles one kernel at a time in a process (a global compiler lock; typing and
# lowering hold the GIL too), so a thread cannot share the work out. On a cold cache
# the command therefore forks a helper process that compiles the kernels the run
# calls, in the reverse of the order the run first calls them, and saves them to the
# cache: the run compiles from the front, the helper from the back, and each loads
# from the cache what the other has saved (numba looks there before compiling). The
# two meet in the middle; the helper ends with the command.

#: Kernels a ``process`` run calls from Python, in the order it first calls them, with
#: the signatures it calls them with (on the bundled uint8 sample). Written by
#: ``benchmarks/first_run.py --plan``; a kernel renamed or a signature changed since
#: only costs the helper a useless compile (the run compiles what it needs itself).
PLAN: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ('rbcvision.background', '_mode_kernel', (
        'float32[:, ::1], float32[::1], float64, int64, int64, int64',
    )),
    ('rbcvision.background', '_contrast', (
        'uint8[:, ::1], float32[:, ::1], int64[::1], int64[::1], float32[::1], '
        'int64[::1], bool, int64, int64',
    )),
    ('rbcvision.segment.empty', '_block_means', (
        'float32[:, :, ::1], int64, int64, int64, int64, int64',
    )),
    ('rbcvision.segment.detect', '_label_boxes', (
        'int32[:, ::1], int64',
    )),
    ('rbcvision.segment.trace', '_region_crop', (
        'float32[:, ::1], int32[:, ::1], int64, int32, int32, int32, int32, int64',
    )),
    ('rbcvision.segment.trace', '_core_median', (
        'float32[:, ::1], float32[:, ::1], float32',
    )),
    ('rbcvision.segment.trace', '_open_crop', (
        'float32[:, ::1], int32[:, ::1], int64, int32, int32, int32, int32, int64',
    )),
    ('rbcvision.edges', '_march', (
        'float64[:, ::1], float64',
    )),
    ('rbcvision.edges', '_loop_stats', (
        'float64[:, ::1], int64[::1]',
    )),
    ('rbcvision.geometry', 'shift_clip', (
        'float64[:, ::1], int32, int32, int64, int64',
    )),
    ('rbcvision.geometry', 'on_border', (
        'float64[:, ::1], int64, int64',
    )),
    ('rbcvision.geometry', 'to_axis_nb', (
        'float64[:, ::1], float64, float64, float64, float64',
    )),
    ('rbcvision.segment.junction', '_find_cuts', (
        'float64[::1], float64[::1], float64, float64, float64, float64',
    )),
    ('rbcvision.measure', '_outline_stats', (
        'float64[:], float64[:], float64, float64, float64, float64, float64[::1]',
    )),
    ('rbcvision.segment.junction', '_end_profile_kernel', (
        'float64[::1], float64[::1], float64',
    )),
    ('rbcvision.segment.junction', '_side_tips', (
        'float64[::1], float64[::1], float64, float64, float64, float64',
    )),
    ('rbcvision.segment.refine', '_facing_gap', (
        'float64[:, ::1], float64[:, ::1], float64, float64, float64, float64, float64',
    )),
    ('rbcvision.edges', 'outline_box', (
        'float64[:, ::1]',
    )),
    ('rbcvision.edges', '_fixed_point', (
        'float64[:, ::1], int64, int64, int64',
    )),
    ('rbcvision.edges', 'cell_contrast', (
        'float32[:, :], float32[:, ::1]',
    )),
    ('rbcvision.segment.refine', '_pick_loop', (
        'int64[::1], float64[::1], float64[:, ::1], float64[:, ::1], float64',
    )),
    ('rbcvision.edges', 'fit_step', (
        'float64[:, ::1], float64[:, ::1], float64[:, ::1]',
    )),
    ('rbcvision.flow', '_accumulate', (
        'float32[:, ::1], int64[::1], int64[::1], float32[::1], int64',
    )),
    ('rbcvision.clusters', '_pair_kernel', (
        'float64[:, ::1], int64[::1], int64[::1], int64[::1], float64[:, ::1], '
        'float64[::1]',
    )),
    ('rbcvision.link.predict', '_line_predict', (
        'float64[:, ::1], float64[:, :, ::1], int64[::1], float64[:, ::1], '
        'float64[::1], float64, float64, bool, float64[::1]',
    )),
)


def _signature(text: str) -> tuple:
    """A signature as ``str(numba types)`` prints it, back as numba types."""
    import numba.types

    # (the text is our own PLAN, not input)
    value = eval(text, {"__builtins__": {}}, dict(vars(numba.types)))
    return value if isinstance(value, tuple) else (value,)


def _compile_plan(plan) -> None:
    """Body of the helper: compile ``plan`` from its end, saving to numba's cache."""
    import importlib
    import signal
    import sys

    from numba.core.registry import CPUDispatcher

    signal.signal(signal.SIGINT, signal.SIG_IGN)   # Ctrl-C: the command ends us
    kernels = []
    for module, name, sigs in plan:
        try:
            kernels.append((getattr(importlib.import_module(module), name), sigs))
        except (ImportError, AttributeError):
            continue
    # Own data-file names: the run and the helper may save two signatures of one
    # kernel at the same moment, both reading the index before either writes it;
    # with one naming scheme both would pick the same file and the index could
    # point a signature at the other's code. Apart, the worst is an index entry
    # lost (that signature is compiled again by a later run).
    for mod in [m for n, m in sys.modules.items() if n.startswith("rbcvision")]:
        for obj in list(vars(mod).values()):
            cache_file = getattr(getattr(obj, "_cache", None), "_cache_file", None)
            if isinstance(obj, CPUDispatcher) and cache_file is not None:
                cache_file._data_name_pattern = cache_file._data_name_pattern.replace(
                    ".{number:d}.nbc", ".{number:d}ahead.nbc")
    for kernel, sigs in reversed(kernels):
        for sig in sigs:
            try:
                kernel.compile(_signature(sig))   # loads it instead if the run saved it
            except Exception:   # a stale plan entry: the run compiles what it needs
                continue


@contextlib.contextmanager
def compile_ahead(command: str, *, jobs: int | None = None, config=None):
    """Around a command: on a cold cache, say so in one line and compile on a second core.

    For ``process`` with the kernels not cached (:func:`note_if_cold`) and a second
    core to run on, a forked helper process compiles the kernels of :data:`PLAN`
    from the back while the command runs (and compiles from the front); it is
    ended when the command ends.

    Parameters
    ----------
    command : str
        The CLI's subcommand.
    jobs : int, optional
        The command's ``--jobs``: 1 (one core) starts no helper.
    config : str or Path, optional
        The command's ``--config``: its ``[run] jobs`` counts where ``jobs`` is None.
    """
    helper = None
    if note_if_cold(command) and _jobs(jobs, config) != 1:
        helper = _start_helper()
    try:
        yield
    finally:
        if helper is not None:
            if helper.is_alive():   # what is left, the run did not need or has done
                helper.terminate()
            helper.join()


def _jobs(jobs: int | None, config) -> int | None:
    """``jobs``, else the config file's ``[run] jobs`` (None if unset or unreadable)."""
    if jobs is not None or config is None:
        return jobs
    import tomllib

    try:
        with open(config, "rb") as f:
            return tomllib.load(f).get("run", {}).get("jobs")
    except (OSError, tomllib.TOMLDecodeError, AttributeError):
        return None   # the command itself reports a bad config


# The helper starts only if about this much of a core is spare (1-min load average):
# on a machine other sessions keep busy it gets no core of its own (Linux shares the
# CPU per session) and only adds its share of the work done twice (measured: both
# processes 54 s CPU against 41-47 s for the run alone, at a load of 7 on 2 cores).
_MIN_SPARE_CORES = 0.5


def _spare_cores(cores: int) -> float:
    """Cores not used on average over the last minute (cores when that is unknown)."""
    try:
        return cores - os.getloadavg()[0]
    except OSError:
        return float(cores)


def _start_helper():
    """The helper process compiling :data:`PLAN`, started; None where it cannot be."""
    import multiprocessing
    import threading

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else \
        (os.cpu_count() or 1)
    if (not PLAN or cores < 2 or _spare_cores(cores) < _MIN_SPARE_CORES
            or threading.active_count() > 1
            or "fork" not in multiprocessing.get_all_start_methods()
            or multiprocessing.current_process().daemon):
        return None   # (a fork with other threads running could inherit a held lock)
    proc = multiprocessing.get_context("fork").Process(
        target=_compile_plan, args=(PLAN,), daemon=True, name="rbcvision-compile")
    try:
        proc.start()
    except OSError:
        return None
    return proc
