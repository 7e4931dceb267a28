"""Exceptions that mark a user's mistake rather than a bug.

The CLI turns :class:`RbcVisionError` (and missing files) into one line on
stderr and a non-zero exit; anything else is a bug and keeps its traceback
under ``--debug``.
"""


class RbcVisionError(ValueError):
    """Bad input or configuration: the message says what was expected and the fix."""


class NotBuiltError(RbcVisionError):
    """A stage that this release does not provide yet."""
