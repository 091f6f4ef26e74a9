"""What a saved model zip holds, read and checked before SB3 opens it: each way it can be wrong gets one message that
names the file and what was expected, instead of a ``BadZipFile``, ``KeyError`` or ``IsADirectoryError``."""

from __future__ import annotations

import io
import json
import os
import zipfile
from typing import Any

#: what a model zip is, for the messages that refuse something else
_EXPECTED_ZIP = "a model zip written by save() (e.g. OUTPUT/model.zip of sb3-psgail train)"


def read_model_data(path: str | os.PathLike | io.BufferedIOBase) -> tuple[dict[str, Any], set[str]]:
    """The ``data`` record and the member names of a model zip, checked before SB3 reads it.

    :param path: the zip (".zip" is tried too, as SB3 does), or a binary file object positioned at its start (left
        there again)
    :return: ``(data, member names)``
    :raises FileNotFoundError: there is no such file
    :raises ValueError: a folder, a damaged zip, or a zip without the ``data`` record; the message names the file
    """
    if not isinstance(path, str | os.PathLike):  # a file object
        name = str(getattr(path, "name", "the file object"))
        start = path.tell()
        try:
            return _read_zip(path, name)
        finally:
            path.seek(start)
    target = os.fspath(path)
    if os.path.isdir(target):
        raise ValueError(f"{target}: is a folder; expected {_EXPECTED_ZIP}")
    if not os.path.isfile(target):
        if not os.path.isfile(target + ".zip"):  # SB3 tries the name with ".zip" added too
            raise FileNotFoundError(f"{target}: no such model file; expected {_EXPECTED_ZIP}")
        target += ".zip"
    return _read_zip(target, target)


def _read_zip(source: Any, name: str) -> tuple[dict[str, Any], set[str]]:
    try:
        with zipfile.ZipFile(source) as z:
            names = set(z.namelist())
            damaged = z.testzip()
            if damaged is not None:
                raise zipfile.BadZipFile(f"member {damaged} is damaged")
            if "data" not in names:
                # also what a cut model zip reads as: the end record found is that of the policy.pth inside it
                raise ValueError(
                    f"{name}: not a readable model zip (no 'data' record); expected {_EXPECTED_ZIP}; was the save interrupted?"
                )
            data = json.loads(z.read("data"))
    except (zipfile.BadZipFile, OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{name}: not a readable model zip ({exc}); was the save interrupted?") from None
    if not isinstance(data, dict):
        raise ValueError(f"{name}: its 'data' record is not a model's; expected {_EXPECTED_ZIP}")
    return data, names


def saved_class_name(data: dict[str, Any], names: set[str]) -> str:
    """The class that saved a model zip: the one it records, or (zips that predate the record) the one its content
    shows.

    :param data: the ``data`` record of :func:`read_model_data`
    :param names: its member names
    :return: a class name (``"PSGAIL"``, ``"RecurrentTRPO"``, ...), or ``"?"`` when nothing tells
    """
    saved = data.get("_saved_class")
    if isinstance(saved, str):
        return saved
    if "discriminator.pth" in names or "critic.pth" in names:  # "critic": the discriminator's name before its rename
        return "PSGAIL" if "curriculum" in data else "GAIL"
    return "RecurrentTRPO" if "cg_max_steps" in data else "?"
