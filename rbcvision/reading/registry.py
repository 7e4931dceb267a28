"""Which reader opens a path: a registry of reader classes, chosen by suffix and priority.

Each reader module decorates its :class:`~rbcvision.reading.base.Recording`
subclass with :func:`register`; :func:`open_recording` asks every registered
reader whether it claims the path and opens it with the claimant of highest
``priority`` (as PIMS chooses among its readers). Adding a format is adding one
class in one module and its row in :data:`~rbcvision.reading.formats.BUILTIN_FORMATS`
(the plain-text list ``--help`` reads); the built-in readers are loaded from that
table on first use and must agree with it. :func:`describe_formats` names the
formats in every message from the classes.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from ..errors import RbcVisionError
from .base import Recording
from .formats import BUILTIN_FORMATS, format_phrase
from .params import ReadParams

_READERS: list[type[Recording]] = []
_BUILTIN_LOADED = False


def _load_builtin():
    """Import the built-in reader modules (they register themselves) and check the table.

    Deferred to first use: at import time of this module the readers, which import
    it, could not be loaded.
    """
    global _BUILTIN_LOADED
    if _BUILTIN_LOADED:
        return
    _BUILTIN_LOADED = True   # before the imports: each reader module imports this one
    try:
        for module, _, _ in BUILTIN_FORMATS:
            importlib.import_module(f"{__package__}.{module}")
        check_builtin_table()
    except BaseException:
        _BUILTIN_LOADED = False
        raise


def check_builtin_table():
    """Raise ``TypeError`` when a built-in reader's label or suffixes differ from its row.

    The rows of :data:`~rbcvision.reading.formats.BUILTIN_FORMATS` are what
    ``rbcvision process --help`` prints; a reader changed without its row would make
    the help lie.
    """
    by_module = {c.__module__: c for c in _READERS}
    for module, label, suffixes in BUILTIN_FORMATS:
        cls = by_module.get(f"{__package__}.{module}")
        if cls is None or (cls.label, tuple(cls.suffixes)) != (label, tuple(suffixes)):
            got = None if cls is None else (cls.label, cls.suffixes)
            raise TypeError(f"rbcvision.reading.formats lists ({label!r}, {suffixes}) for "
                            f"module {module}, its reader has {got}; make them agree")


def register(cls: type[Recording]) -> type[Recording]:
    """Class decorator: make ``cls`` one of the readers :func:`open_recording` chooses from."""
    if not (isinstance(cls, type) and issubclass(cls, Recording)):
        raise TypeError(f"a reader must subclass Recording, got {cls!r}")
    if not cls.label:
        raise TypeError(f"reader {cls.__name__} needs a label naming its format in messages")
    if cls not in _READERS:
        _READERS.append(cls)
    return cls


def readers() -> tuple[type[Recording], ...]:
    """The registered reader classes, highest priority first (registration order on ties)."""
    _load_builtin()
    return tuple(sorted(_READERS, key=lambda c: -c.priority))


def reader_for(path) -> type[Recording]:
    """The reader class that opens ``path`` (an existing file or folder).

    Raises
    ------
    RbcVisionError
        If no registered reader claims it.
    """
    path = Path(path)
    for cls in readers():
        if cls.claims(path):
            return cls
    raise RbcVisionError(f"{path}: no reader for this input; expected {describe_formats()}")


def describe_formats() -> str:
    """The readable formats as one phrase for messages, e.g. ``"a video (.avi, ...) or ..."``.

    The built-in readers in the order of
    :data:`~rbcvision.reading.formats.BUILTIN_FORMATS`, then any registered later,
    each as its reader's ``label`` and ``suffixes``.
    """
    _load_builtin()
    order = {f"{__package__}.{m}": k for k, (m, _, _) in enumerate(BUILTIN_FORMATS)}
    ranked = sorted(_READERS, key=lambda c: order.get(c.__module__, len(order)))
    return format_phrase([(c.label, c.suffixes) for c in ranked])


_ATTRIBUTES = ("n_frames", "shape", "dtype", "bit_depth")


def open_recording(path, *, params: ReadParams | None = None) -> Recording:
    """Open a video, a multi-page TIFF or a folder of images for lazy reading.

    Parameters
    ----------
    path : str or Path
        A file or folder in one of the formats of :func:`describe_formats`.
    params : ReadParams, optional
        Frame range, step and chunk size.

    Returns
    -------
    Recording
        Use as a context manager, or call :meth:`Recording.close`.

    Raises
    ------
    RbcVisionError
        Missing, empty, unreadable or unsupported input.
    """
    params = params or ReadParams()
    path = Path(path)
    if not path.exists():
        raise RbcVisionError(f"no such recording: {path}; give the path of "
                             f"{describe_formats()}")
    rec = reader_for(path)(path, params)
    missing = [a for a in _ATTRIBUTES if not hasattr(rec, a)]
    if missing:  # a reader that breaks the contract is a programming error
        rec.close()
        raise TypeError(f"reader {type(rec).__name__} did not set {', '.join(missing)}")
    if rec.n_frames == 0:
        rec.close()
        raise RbcVisionError(f"{path} holds no readable frame; expected at least one")
    if params.first_frame >= rec.n_frames:
        rec.close()
        raise RbcVisionError(f"read.first_frame={params.first_frame} is past the end of "
                             f"{path} ({rec.n_frames} frames); lower it")
    return rec
