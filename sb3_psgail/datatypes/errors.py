"""Errors raised by the data loaders.

Every loader error is a :class:`DataError` (a ``ValueError`` subclass) whose message names the file, the
vehicle or row, and what was expected, so that a bad recording is fixed at its source instead of guessed at.
"""

from __future__ import annotations

import os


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


def describe_not_utf8(path: str | os.PathLike) -> str:
    """Where a file stops being UTF-8 text, for the message of a loader or config reader that expects UTF-8.

    :param path: the file (read in blocks, so a large recording is not held in memory)
    :return: e.g. ``"not UTF-8 text: byte 0xe9 at line 2, byte 7 of the line (offset 130); save it as UTF-8"``
    """
    offset, line, carry = 0, 1, b""
    with open(path, "rb") as f:
        while True:
            block = f.read(1 << 20)
            data = carry + block
            if not data:
                break
            try:
                data.decode("utf-8")
                good = len(data)
            except UnicodeDecodeError as exc:
                if block and exc.end == len(data) and exc.reason == "unexpected end of data":
                    good = exc.start  # a character cut by the block's end: decoded with the next block
                else:
                    before = data[: exc.start]
                    line += before.count(b"\n")
                    column = exc.start - (before.rfind(b"\n") + 1) + 1
                    return (
                        f"not UTF-8 text: byte 0x{data[exc.start]:02x} at line {line}, byte {column} of the line "
                        f"(offset {offset + exc.start}); save it as UTF-8"
                    )
            line += data[:good].count(b"\n")
            offset += good
            carry = data[good:]
            if not block:
                break
    return "not UTF-8 text; save it as UTF-8"
