"""Reading an NGSIM file's rows: its layout, the used columns as float64 arrays, and the checks of their values.

Part of :func:`sb3_psgail.data.ngsim.load_ngsim` (the decisions are listed in :mod:`sb3_psgail.data.ngsim.reader`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import pandas as pd

from sb3_psgail.data.ngsim.constants import CLASS_CAR, CLASS_MOTORCYCLE, CLASS_TRUCK, CSV_REQUIRED, FEET, TXT_COLUMNS
from sb3_psgail.datatypes.errors import ColumnError, DataError, describe_not_utf8

#: Layout names returned by :func:`sniff_ngsim_layout`.
Layout = Literal["txt", "csv"]
#: ``units`` of :func:`~sb3_psgail.data.ngsim.load_ngsim`: NGSIM's feet, metres, or decided from the vehicle sizes.
Units = Literal["auto", "ft", "m"]
#: Plausible vehicle sizes by NGSIM ``v_Class``, as ((lowest length, lowest width), (highest length, highest width)):
#: motorcycles from 1.2 m, semi-trailers up to 26 m. Each class's range of widths (and of lengths for motorcycles)
#: spans less than the factor 3.28 between a foot and a metre, so a vehicle of a known class is plausible in at most
#: one of the two readings. Units: m
PLAUSIBLE_SIZE_M: dict[int, tuple[tuple[float, float], tuple[float, float]]] = {
    CLASS_MOTORCYCLE: ((1.2, 0.4), (3.5, 1.5)),
    CLASS_CAR: ((1.8, 1.0), (12.0, 3.0)),
    CLASS_TRUCK: ((3.5, 1.5), (26.0, 3.2)),
}
#: Plausible sizes of a vehicle without a known class (no v_Class column, or another code): any road vehicle.
#: Units: m
PLAUSIBLE_ANY_SIZE_M = ((1.2, 0.4), (26.0, 3.2))
_CLASS_NAMES = {CLASS_MOTORCYCLE: "a motorcycle", CLASS_CAR: "an auto", CLASS_TRUCK: "a truck"}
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
    class_col: str | None = None  # the csv layout's optional v_Class (the txt layout always has it)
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
        class_col = lower.get("v_class")  # it tells motorcycles and trucks from cars (units check)
        usecols = [*wanted, *([class_col] if class_col else []), *([loc_col] if loc_col else [])]
        kwargs = {"usecols": usecols, "skipinitialspace": True, "dtype": {loc_col: "category"} if loc_col else None}
        first = 2
    try:
        df = pd.read_csv(path, engine="c", **kwargs)
    except pd.errors.EmptyDataError:
        raise DataError("file is empty (expected NGSIM rows)", path) from None
    except UnicodeDecodeError:
        raise DataError(describe_not_utf8(path), path) from None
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
    if class_col:  # after the checks above: an empty v_Class is a vehicle of unknown class
        columns["v_Class"] = _as_float(df[class_col], "v_Class", first, path)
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


def _size_ranges(v_class: np.ndarray | None, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per row: the plausible (lowest length, highest length, lowest width, highest width) of its class. Units: m"""
    (l0, w0), (l1, w1) = PLAUSIBLE_ANY_SIZE_M
    ranges = [np.full(n, v) for v in (l0, l1, w0, w1)]
    if v_class is not None:
        for code, ((cl0, cw0), (cl1, cw1)) in PLAUSIBLE_SIZE_M.items():
            m = v_class == code
            for r, v in zip(ranges, (cl0, cl1, cw0, cw1), strict=True):
                r[m] = v
    return ranges[0], ranges[1], ranges[2], ranges[3]


def _class_name(code: float | None) -> str:
    if code is None:
        return "a vehicle of unknown class (no v_Class column)"
    if not np.isfinite(code):
        return "a vehicle of unknown class (no v_Class)"
    if code in _CLASS_NAMES:
        return f"{_CLASS_NAMES[int(code)]} (v_Class {int(code)})"
    return f"a vehicle of unknown class (v_Class {code:g})"


def _check_units(rows: _Rows, units: str, path: str) -> tuple[str, float]:
    """The file's unit and its factor to metres, after checking every row's vehicle size in that unit.

    Each row's v_Length and v_Width must be plausible for its ``v_Class`` (:data:`PLAUSIBLE_SIZE_M`) in the unit, or,
    where its size fits its class in neither unit (a wrong v_Class), for any road vehicle (:data:`PLAUSIBLE_ANY_SIZE_M`):
    ``"auto"`` takes the one unit in which every row is plausible; with ``"ft"`` or ``"m"`` every row must be
    plausible in the unit given. A vehicle that fits only the other unit, inside a file that does not, is named with
    its line: the file mixes units, and no setting would load it right.

    :param units: ``"auto"``, ``"ft"`` or ``"m"``
    :return: ``(unit used, metres per file unit)``
    :raises ColumnError: naming the first implausible row (its line and vehicle), or the units that would fit
    """
    c = rows.columns
    length, width = c["v_Length"], c["v_Width"]
    v_class = c.get("v_Class")
    l0, l1, w0, w1 = _size_ranges(v_class, len(length))
    scales = {"ft": FEET, "m": 1.0}
    fit_class = {u: (l0 <= length * k) & (length * k <= l1) & (w0 <= width * k) & (width * k <= w1) for u, k in scales.items()}
    (a0, b0), (a1, b1) = PLAUSIBLE_ANY_SIZE_M
    fit_any = {u: (a0 <= length * k) & (length * k <= a1) & (b0 <= width * k) & (width * k <= b1) for u, k in scales.items()}
    # NGSIM's v_Class is sometimes wrong (a 1.8 m x 1.55 m "motorcycle" in the real I-80 recording): a row whose size
    # fits its class in neither unit is judged as a vehicle of unknown class instead
    mislabelled = ~(fit_class["ft"] | fit_class["m"])
    ok = {u: fit_class[u] | (mislabelled & fit_any[u]) for u in scales}
    fits = {u: bool(ok[u].all()) for u in scales}
    if units == "auto":
        if fits["ft"] and fits["m"]:
            # only possible without a known class: a metric car read in feet is motorcycle-sized
            raise ColumnError(
                "the vehicle sizes are plausible both in feet and in metres, and the file has no v_Class to tell "
                "motorcycles from cars: pass units='ft' or units='m' (--units ft or --units m) for the unit it is in",
                path,
            )
        if fits["ft"] or fits["m"]:
            used = "ft" if fits["ft"] else "m"
            return used, scales[used]
        # neither fits: the reading that fits more rows is the file's, and its first misfit is named
        base = "ft" if ok["ft"].sum() >= ok["m"].sum() else "m"
    else:
        base = units
        if fits[base]:
            return base, scales[base]
        other = "m" if base == "ft" else "ft"
        if fits[other]:
            k = scales[base]
            raise ColumnError(
                f"median v_Length {float(np.median(length)):.3g} {base} and v_Width {float(np.median(width)):.3g} {base} "
                f"are {float(np.median(length)) * k:.2g} m by {float(np.median(width)) * k:.2g} m, and "
                f"{int((~ok[base]).sum())} of {len(length)} rows are not the size of their vehicle class in {base}, "
                f"while all are in {other}: is the file in {'metres' if base == 'ft' else 'feet'}? pass units={other!r} "
                f"(--units {other}) or units='auto' to load it so",
                path,
            )
    bad = ~ok[base]
    i = int(np.flatnonzero(bad)[0])
    k, other = scales[base], "m" if base == "ft" else "ft"
    (cl0, cw0), (cl1, cw1) = (l0[i], w0[i]), (l1[i], w1[i])
    n_bad = len(np.unique(c["Vehicle_ID"][bad]))
    code = None if v_class is None else float(v_class[i])
    message = (
        f"line {rows.line[i]}: vehicle {int(c['Vehicle_ID'][i])}: v_Length {length[i]:g} {base} and v_Width "
        f"{width[i]:g} {base} are {length[i] * k:.3g} m by {width[i] * k:.3g} m, not the size of {_class_name(code)} "
        f"({cl0:g}-{cl1:g} m by {cw0:g}-{cw1:g} m)"
    )
    if ok[other][i]:
        message += (
            f"; in {'metres' if other == 'm' else 'feet'} it would be {length[i] * scales[other]:.3g} m by "
            f"{width[i] * scales[other]:.3g} m: is this vehicle in {'metres' if other == 'm' else 'feet'} while the "
            f"file is in {'feet' if base == 'ft' else 'metres'}? (no units setting loads a file that mixes them)"
        )
    if n_bad > 1:
        message += f" ({n_bad} vehicles in all)"
    raise ColumnError(message, path)
