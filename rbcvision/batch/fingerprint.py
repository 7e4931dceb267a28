"""What makes a recording's result "done": a checksum of its input and of its settings.

A rerun skips a recording whose done-marker holds the same fingerprint; any
change of the input file, its calibration sidecar, the resolved configuration,
the calibration or viscosity given in the manifest, the table format or the
rbcvision version makes it stale, and it is processed again.

The input checksum is the *fast* kind, not a full sha256: size, modification
time (ns) and the sha256 of the first and last :data:`BLOCK` bytes. Reading
whole multi-gigabyte videos on every rerun would cost more than processing
some of them; the modification time catches edits in the middle of a file.
Copying the data elsewhere (new mtimes) therefore makes every recording stale.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from pathlib import Path

from ..outputs import dumps_json, write_json

BLOCK = 1 << 16
"""Bytes hashed at the head and at the tail of each input file."""

MARKER_VERSION = 1


def file_checksum(path) -> str:
    """Fast checksum of one file: size, mtime and the hash of its head and tail blocks.

    Parameters
    ----------
    path : str or Path
        A regular file.

    Returns
    -------
    str
        Hex sha256 digest.
    """
    path = Path(path)
    st = path.stat()
    h = hashlib.sha256(f"{st.st_size}:{st.st_mtime_ns}".encode())
    with path.open("rb") as fh:
        h.update(fh.read(BLOCK))
        if st.st_size > BLOCK:
            fh.seek(max(BLOCK, st.st_size - BLOCK))
            h.update(fh.read(BLOCK))
    return h.hexdigest()


def input_checksum(path) -> str:
    """Fast checksum of a recording: a video/TIFF file or a folder of frame images.

    A folder is hashed by the names, sizes and mtimes of all its files plus the
    head/tail checksum of its first and last file. The ``<stem>.json``
    calibration sidecar, when present, is included because it changes results.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    """
    path = Path(path)
    h = hashlib.sha256()
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file() and not p.name.startswith("."))
        for p in files:
            st = p.stat()
            h.update(f"{p.name}:{st.st_size}:{st.st_mtime_ns};".encode())
        for p in files[:1] + files[-1:]:
            h.update(file_checksum(p).encode())
    else:
        h.update(file_checksum(path).encode())
    sidecar = path.with_suffix(".json") if path.suffix else path.parent / f"{path.name}.json"
    if sidecar.is_file():
        h.update(b"sidecar:" + sidecar.read_bytes())
    return h.hexdigest()


def settings_hash(settings: dict) -> str:
    """sha256 of the canonical JSON of everything besides the input that shapes a result."""
    text = json.dumps(json.loads(dumps_json(settings)), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def fingerprint(input_sum: str, settings_sum: str) -> str:
    """Combine the input checksum and the settings hash into the done-key."""
    return hashlib.sha256(f"{input_sum}:{settings_sum}".encode()).hexdigest()


def marker_path(out_dir, key: str) -> Path:
    """Done-marker of recording ``key``: ``<out>/.batch/done/<key>.json``.

    Kept outside ``<out>/<key>/`` so that folder holds exactly what
    ``rbcvision process`` writes.
    """
    return Path(out_dir) / ".batch" / "done" / f"{key}.json"


def read_marker(out_dir, key: str) -> dict | None:
    """The done-marker of ``key``, or None if absent or unreadable."""
    p = marker_path(out_dir, key)
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def is_done(out_dir, key: str, fp: str, *, folder=None) -> bool:
    """True when ``key`` was finished with fingerprint ``fp`` and its folder is in place.

    ``folder`` defaults to ``<out>/<key>``.
    """
    marker = read_marker(out_dir, key)
    folder = Path(out_dir) / key if folder is None else Path(folder)
    return marker is not None and marker.get("fingerprint") == fp and folder.is_dir()


def write_marker(out_dir, key: str, fp: str, info: dict) -> Path:
    """Record ``key`` as finished (atomic write, after its outputs are in place)."""
    data = {"marker_version": MARKER_VERSION, "key": key, "fingerprint": fp, **info}
    return write_json(data, marker_path(out_dir, key))


def clear_marker(out_dir, key: str) -> None:
    """Forget that ``key`` was finished (before it is redone)."""
    with contextlib.suppress(FileNotFoundError):
        os.unlink(marker_path(out_dir, key))

