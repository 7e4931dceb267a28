"""The readable formats, as plain text: what ``--help`` names without importing a reader.

The reader classes (one per module of :mod:`rbcvision.reading`) are the truth; this
table repeats each one's module, ``label`` and ``suffixes`` so that the command
line can list the formats while importing nothing but this module (no numpy, no
FFmpeg). :mod:`rbcvision.reading.registry` loads the modules named here and
refuses to run when a class disagrees with its row, so the two cannot drift apart.
Adding a format is adding its class and one row here.
"""

from __future__ import annotations

#: Suffixes of single images, in a folder of frames.
IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp")

#: (module under rbcvision.reading, label, suffixes) of each built-in reader, in the
#: order messages name them.
BUILTIN_FORMATS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("video", "a video", (".avi", ".mp4", ".mov", ".mkv", ".m4v", ".wmv", ".mpg", ".mpeg")),
    ("tiff", "a multi-page TIFF", (".tif", ".tiff")),
    ("cine", "a Phantom Cine file", (".cine",)),
    ("mraw", "a Photron MRAW recording", (".cih", ".cihx", ".mraw")),
    ("folder", "a folder of images", IMAGE_SUFFIXES),
)


def format_phrase(formats=None) -> str:
    """The formats as one phrase, e.g. ``"a video (.avi, ...), ... or a folder of images (...)"``.

    Parameters
    ----------
    formats : sequence of (label, suffixes), optional
        Default: the built-in readers of :data:`BUILTIN_FORMATS`.
    """
    if formats is None:
        formats = [(label, suffixes) for _, label, suffixes in BUILTIN_FORMATS]
    parts = [f"{label} ({', '.join(suffixes)})" if suffixes else label
             for label, suffixes in formats]
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " or " + parts[-1]
