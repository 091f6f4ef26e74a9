"""Writing rows in the raw NGSIM ``trajectories-*.txt`` layout, the one :func:`sb3_psgail.data.ngsim.load_ngsim` reads."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from sb3_psgail.data.ngsim.constants import INT_COLUMNS, TXT_COLUMNS

#: One printf format per column: 1 mm-ish for positions (ft, 3 decimals), 0.01 for sizes, speeds and headways.
_ROW_FORMAT = "%d %d %d %d %.3f %.3f %.3f %.3f %.2f %.2f %d %.2f %.2f %d %d %d %.2f %.2f\n"


def write_ngsim_txt(df: pd.DataFrame, path: str | os.PathLike[str]) -> Path:
    """Write a frame in the raw NGSIM ``trajectories-*.txt`` layout: 18 space-separated columns, no header.

    The file appears atomically (written to a temporary file beside it, then renamed).

    :param df: rows with at least the columns :data:`~sb3_psgail.data.ngsim.constants.TXT_COLUMNS` (others are not
        written)
    :param path: the file to write
    :return: the path written
    :raises ValueError: if a column is missing, or an integer column holds non-integral or non-finite values
    """
    path = Path(path)
    missing = [c for c in TXT_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: cannot write NGSIM rows, missing columns {missing}")
    arrays = []
    for name in TXT_COLUMNS:
        a = df[name].to_numpy()
        if name in INT_COLUMNS:
            f = a.astype(np.float64)
            if not (np.isfinite(f).all() and (f == np.round(f)).all()):
                bad = int(np.flatnonzero(~(np.isfinite(f) & (f == np.round(f))))[0])
                raise ValueError(f"{path}: column {name} must hold integers, row {bad} has {a[bad]!r}")
            arrays.append(a.astype(np.int64).tolist())
        else:
            f = a.astype(np.float64)
            if not np.isfinite(f).all():
                bad = int(np.flatnonzero(~np.isfinite(f))[0])
                raise ValueError(f"{path}: column {name} must be finite, row {bad} has {a[bad]!r}")
            arrays.append((f + 0.0).tolist())  # + 0.0 turns -0.0 into 0.0
    text = "".join(_ROW_FORMAT % row for row in zip(*arrays, strict=True))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="ascii", newline="\n") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
