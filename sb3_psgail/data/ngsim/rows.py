"""Reading an NGSIM file's rows: its layout, the used columns as float64 arrays, and the checks of their values.

Part of :func:`sb3_psgail.data.ngsim.load_ngsim` (the decisions are listed in :mod:`sb3_psgail.data.ngsim.reader`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import pandas as pd

from sb3_psgail.data.ngsim.constants import CSV_REQUIRED, FEET, TXT_COLUMNS
from sb3_psgail.datatypes.errors import ColumnError, DataError

#: Layout names returned by :func:`sniff_ngsim_layout`.
Layout = Literal["txt", "csv"]
#: Plausible ranges of the median vehicle (length, width), as ((low length, low width), (high length, high width)):
#: NGSIM's median car is 4.6 m by 1.8 m (15 ft by 6 ft); a metric file read as feet gives about 1.4 m by 0.55 m.
#: Units: m
PLAUSIBLE_MEDIAN_SIZE_M = ((2.5, 1.2), (12.0, 3.0))
#: Ids (Vehicle_ID, Frame_ID, Lane_ID) must be below this: integers are exact in float64 up to 2^53.
MAX_ID = 2.0**53


def _first_line(path: str) -> str:
    try:
        with open(path, "rb") as f:
            head = f.read(65536)
    except OSError as e:
        raise DataError(f"cannot read file: {e}", path) from e
    text = head.decode("utf-8", errors="replace").lstrip("\ufeff")
    for line in text.splitlines():
        if line.strip():
            return line
    return ""


def sniff_ngsim_layout(path: str | os.PathLike) -> Layout | None:
    """Tell an NGSIM file's layout from its first non-blank line.

    :param path: a file
    :return: ``"txt"`` for 18 whitespace-separated numbers, ``"csv"`` for a comma-separated header naming at least
        Vehicle_ID and Frame_ID (the loader then names any other required column that is missing), None otherwise
        (empty files included)
    """
    line = _first_line(str(path))
    if "," in line:
        names = {c.strip().lower() for c in line.split(",")}
        return "csv" if {"vehicle_id", "frame_id"} <= names else None
    parts = line.split()
    if len(parts) != len(TXT_COLUMNS):
        return None
    try:
        [float(p) for p in parts]
    except ValueError:
        return None
    return "txt"


@dataclass
class _Rows:
    """The used columns of a file as float64 arrays, one entry per row, plus where each row came from."""

    line: np.ndarray  # (num_rows,) 1-based line number in the file
    columns: dict[str, np.ndarray]
    location: np.ndarray  # (num_rows,) int64 code into ``locations``
    locations: list[str]


def _as_float(col: pd.Series, name: str, first: int, path: str) -> np.ndarray:
    """A parsed column as float64; a column pandas could not parse as numbers names its first bad line."""
    if pd.api.types.is_numeric_dtype(col.dtype) and not pd.api.types.is_bool_dtype(col.dtype):
        return col.to_numpy(dtype=np.float64)
    num = pd.to_numeric(col, errors="coerce")
    bad = num.isna() & col.notna()
    i = int(np.flatnonzero(bad.to_numpy())[0]) if bad.any() else 0
    raise ColumnError(f"line {first + i}: column {name} holds {col.iloc[i]!r}, expected a number", path)


def _read_rows(path: str, layout: Layout) -> _Rows:
    """Read the used columns with pandas' C parser (all 18 txt columns, so malformed rows are caught)."""
    # dtypes are inferred (integers parse faster than floats) and checked per column afterwards
    kwargs: dict[str, Any]
    if layout == "txt":
        kwargs = {"sep": r"\s+", "header": None, "names": list(TXT_COLUMNS), "index_col": False}
        first = 1
    else:
        header = [c.strip() for c in _first_line(path).split(",")]
        lower = {c.lower(): c for c in header}
        missing = [c for c in CSV_REQUIRED if c.lower() not in lower]
        if missing:
            raise ColumnError(
                f"missing column(s) {', '.join(missing)} in the header (expected the NGSIM 25-column layout)", path
            )
        wanted = [lower[c.lower()] for c in CSV_REQUIRED]
        loc_col = lower.get("location")
        usecols = [*wanted, loc_col] if loc_col else wanted
        kwargs = {"usecols": usecols, "skipinitialspace": True, "dtype": {loc_col: "category"} if loc_col else None}
        first = 2
    try:
        df = pd.read_csv(path, engine="c", **kwargs)
    except pd.errors.EmptyDataError:
        raise DataError("file is empty (expected NGSIM rows)", path) from None
    except pd.errors.ParserError as e:
        raise ColumnError(f"malformed row: {str(e).strip()} (expected {len(TXT_COLUMNS)} fields per row)", path) from None
    if len(df) == 0:
        raise DataError("file has no data rows", path)
    if layout == "txt":
        columns = {c: _as_float(df[c], c, first, path) for c in TXT_COLUMNS}
    else:
        columns = {c: _as_float(df[lower[c.lower()]], c, first, path) for c in CSV_REQUIRED}
    for name, values in columns.items():
        bad = np.isnan(values)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ColumnError(f"line {first + i}: {name} is missing (empty or too few fields; expected a number)", path)
        bad = np.isinf(values)
        if bad.any():  # named here: further on it would look like a position jump or a short track
            i = int(np.flatnonzero(bad)[0])
            raise ColumnError(f"line {first + i}: {name} is {values[i]} (expected a finite number)", path)
    if layout == "csv" and loc_col:
        loc = df[loc_col]
        if loc.isna().any():
            i = int(np.flatnonzero(loc.isna().to_numpy())[0])
            raise ColumnError(f"line {first + i}: Location is missing", path)
        cat = loc.cat.remove_unused_categories()
        locations = [str(c) for c in cat.cat.categories]
        location = cat.cat.codes.to_numpy().astype(np.int64)
    else:
        locations, location = [""], np.zeros(len(df), dtype=np.int64)
    return _Rows(np.arange(first, first + len(df), dtype=np.int64), columns, location, locations)


def _check_values(rows: _Rows, path: str) -> None:
    """Ids must be integers and sizes positive; name the first offending line."""
    c = rows.columns
    for name in ("Vehicle_ID", "Frame_ID", "Lane_ID"):
        bad = c[name] != np.round(c[name])
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ColumnError(f"line {rows.line[i]}: {name} must be an integer, got {c[name][i]}", path)
        # ids become int64 further on; above 2^53 they are not even exact in the float64 they are read as
        bad = np.abs(c[name]) >= MAX_ID
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ColumnError(f"line {rows.line[i]}: {name} is {c[name][i]:.0f}, expected an integer below 2^53", path)
    for name in ("v_Length", "v_Width"):
        bad = ~(c[name] > 0)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ColumnError(f"line {rows.line[i]}: {name} must be > 0 ft, got {c[name][i]}", path)
    if (c["Vehicle_ID"] < 0).any():
        i = int(np.flatnonzero(c["Vehicle_ID"] < 0)[0])
        raise ColumnError(f"line {rows.line[i]}: Vehicle_ID must be >= 0, got {c['Vehicle_ID'][i]}", path)


def _check_units(rows: _Rows, units: str, path: str) -> float:
    """The factor to metres, after checking that the median vehicle size is plausible in ``units``.

    :return: metres per file unit
    """
    scale = FEET if units == "ft" else 1.0
    length = float(np.median(rows.columns["v_Length"])) * scale
    width = float(np.median(rows.columns["v_Width"])) * scale
    low, high = PLAUSIBLE_MEDIAN_SIZE_M
    if not (low[0] <= length <= high[0] and low[1] <= width <= high[1]):
        other = "m" if units == "ft" else "ft"
        raise ColumnError(
            f"median v_Length {length / scale:.3g} {units} and v_Width {width / scale:.3g} {units} are {length:.2g} m by "
            f"{width:.2g} m, not the size of road vehicles ({low[0]:g}-{high[0]:g} m by {low[1]:g}-{high[1]:g} m): "
            f"is the file in {'metres' if units == 'ft' else 'feet'}? pass units={other!r} to load it so",
            path,
        )
    return scale
