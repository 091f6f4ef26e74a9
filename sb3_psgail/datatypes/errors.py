"""Errors raised by the data loaders.

Every loader error is a :class:`DataError` (a ``ValueError`` subclass) whose message names the file, the
vehicle or row, and what was expected, so that a bad recording is fixed at its source instead of guessed at.
"""

from __future__ import annotations


class DataError(ValueError):
    """A recording could not be turned into scenes.

    :param message: what was wrong and what was expected
    :param path: the file the problem was found in (``None`` for in-memory data)
    """

    def __init__(self, message: str, path: str | None = None) -> None:
        self.path = path
        super().__init__(f"{path}: {message}" if path is not None else message)


class ColumnError(DataError):
    """A required column is missing or holds values of the wrong kind or unit."""


class FrameError(DataError):
    """Frames of one vehicle are duplicated, out of order or too few."""


class GeometryError(DataError):
    """Lane geometry could not be read or is degenerate."""
