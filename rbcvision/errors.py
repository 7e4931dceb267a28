"""Exceptions that mark a user's mistake rather than a bug, and the warning about
a recording that the pipeline also records in its summary.

The CLI turns :class:`RbcVisionError` (and missing files) into one line on
stderr and a non-zero exit; anything else is a bug and keeps its traceback
under ``--debug``.
"""


class RbcVisionError(ValueError):
    """Bad input or configuration: the message says what was expected and the fix."""


class NotBuiltError(RbcVisionError):
    """A stage that this release does not provide yet."""


class RecordingNote(UserWarning):
    """Something about the recording the user should know (a damaged file, a missing
    calibration, a channel beyond the tilt search): warned where it is found, and
    every one warned during :func:`~rbcvision.pipeline.process_video` is also one of
    ``summary.json``'s notes."""
