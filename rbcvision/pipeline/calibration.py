"""Where a recording's calibration comes from: the command line, a sidecar, the file.

Each of the pixel size and the frame rate is taken from the first source that
has it: the command line (or the caller), then a sidecar ``<stem>.json`` beside
the recording, then the file's own metadata. The conversion itself is
:class:`rbcvision.calibration.Calibration`.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..calibration import Calibration
from ..errors import RbcVisionError


def resolve_calibration(path, *, um_per_px=None, fps=None, metadata=None) -> Calibration:
    """Calibration of a recording: flags > sidecar ``<stem>.json`` > file metadata > none.

    Each of ``um_per_px`` and ``fps`` is taken from the first source that has it.

    Parameters
    ----------
    path : str or Path
        The recording.
    um_per_px : float, optional
        Pixel size (um) from the command line; zero or negative values are refused.
    fps : float, optional
        Frame rate (frames/s) from the command line; zero or negative values are refused.
    metadata : Calibration, optional
        The file's own calibration if already read (else the file is opened).

    Returns
    -------
    Calibration
        ``source`` names where the numbers came from, e.g. ``"cli+sidecar"``.
    """
    path = Path(path)
    flags = Calibration(um_per_px=um_per_px, fps=fps, source="cli")  # validates
    sources = [("cli", flags.um_per_px, flags.fps)]
    side = _sidecar(path)
    if side is not None:
        sources.append(("sidecar", side.um_per_px, side.fps))
    if metadata is None and (flags.um_per_px is None or flags.fps is None):
        metadata = _metadata_calibration(path)
    if metadata is not None:
        sources.append(("metadata", metadata.um_per_px, metadata.fps))
    um = next(((n, u) for n, u, _ in sources if u is not None), (None, None))
    fr = next(((n, f) for n, _, f in sources if f is not None), (None, None))
    names = [n for n in dict.fromkeys([um[0], fr[0]]) if n is not None]
    return Calibration(um_per_px=um[1], fps=fr[1], source="+".join(names) or "none")


def _sidecar(path: Path) -> Calibration | None:
    """The calibration in ``<stem>.json`` beside ``path`` (None: no sidecar)."""
    side = path.with_suffix(".json") if path.suffix else path.parent / f"{path.name}.json"
    if not side.is_file():
        return None
    try:
        data = json.loads(side.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RbcVisionError(f"{side}: sidecar is not valid JSON ({exc}); fix or remove it") \
            from None
    if not isinstance(data, dict):
        raise RbcVisionError(f"{side}: sidecar must be a JSON object with um_per_px and fps")
    try:
        return Calibration(um_per_px=data.get("um_per_px"), fps=data.get("fps"),
                           source="sidecar")
    except RbcVisionError as exc:
        raise RbcVisionError(f"{side}: {exc}") from None


def _metadata_calibration(path: Path) -> Calibration | None:
    """The file's own calibration (None: none, or the file cannot be opened)."""
    from ..reading import open_recording

    try:
        with open_recording(path) as rec:
            return rec.metadata_calibration
    except RbcVisionError:
        return None    # process_video reports the unreadable file itself
