"""The text-table machinery of every reader: two tokenizers, one cell parser, one :class:`Table`.

Every text file reports problems the same way: ``FILE line L, column C: what is
wrong`` (lines are 1-based, a CSV header is line 1).

- :func:`parse_csv`: a header line, comma separated, no quoting; required
  columns in any order, extra columns ignored.
- :func:`_parse_whitespace`: whitespace-separated numeric rows with ``#``
  comment lines (the ARKit Data Logger's and KITTI's logs).

Convention:
    ``Table.columns`` maps a column name to a (N,) float64 or int64 array, or to a
    list of N stripped strings; ``Table.lines[i]`` is the 1-based file line of row i.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Literal, Mapping, Sequence, Union

import numpy as np

from gsvloc.io import InputError

QUAT_NORM_TOLERANCE = 1e-3  # |norm - 1| accepted in a file, as by PoseSeries

_INTEGER = re.compile(r"[+-]?[0-9]+")


def _parse_float(cell: str) -> float:
    try:
        value = float(cell)
    except ValueError:
        value = None
    if value is None or "_" in cell:  # float() also takes "1_000"
        raise ValueError(f"{cell!r} is not a number")
    if not math.isfinite(value):
        raise ValueError(f"{cell!r} is not finite")
    return value


def _parse_int(cell: str) -> int:
    if not _INTEGER.fullmatch(cell):
        raise ValueError(f"{cell!r} is not an integer")
    value = int(cell)
    if abs(value) >= 2 ** 63:
        raise ValueError(f"{cell!r} is out of the range of a 64-bit integer")
    return value


def _parse_optional_float(cell: str) -> float:
    return math.nan if cell == "" else _parse_float(cell)


# A column's cell type: float, int or str, or "optional" (a float column whose empty cells are NaN).
ColumnKind = Union[type, Literal["optional"]]

_CELL_PARSERS: dict[ColumnKind, Callable[[str], Any]] = {float: _parse_float, int: _parse_int, str: str,
                                                         "optional": _parse_optional_float}


def _first_bad(ok) -> int | None:
    """Index of the first False in ``ok``, or None."""
    bad = np.flatnonzero(~np.asarray(ok, dtype=bool))
    return int(bad[0]) if bad.size else None


@dataclass(frozen=True, eq=False)
class Table:
    """The parsed columns of one text file, with the file line of every row.

    Convention:
        ``columns`` maps a column name to a (N,) float64 or int64 array, or to
        a list of N stripped strings. ``lines[i]`` is the 1-based line of row i.
    """

    name: str
    lines: np.ndarray
    columns: dict

    def __len__(self) -> int:
        return len(self.lines)

    def __getitem__(self, column: str):
        return self.columns[column]

    def stack(self, *columns: str) -> np.ndarray:
        """(N, len(columns)) float64 array of the named columns."""
        return np.column_stack([self.columns[c] for c in columns])

    def error(self, row: int, column: str, message: str) -> InputError:
        """An InputError naming this file, the line of ``row`` and ``column``."""
        return InputError(f"{self.name} line {self.lines[row]}, column {column}: {message}")

    def require(self, column: str, ok, problem: str) -> None:
        """Raise at the first row where ``ok`` is False, quoting the cell: ``'<cell>' <problem>``."""
        row = _first_bad(ok)
        if row is not None:
            value = self.columns[column][row]
            raise self.error(row, column, f"{value if isinstance(value, str) else value.item()!r} {problem}")

    def require_increasing(self, column: str = "t_s") -> None:
        """Raise at the first row whose value is not greater than the row before's."""
        self.require(column, np.r_[True, np.diff(self.columns[column]) > 0],
                     "is not greater than the value on the row before")

    def require_lat_lon(self) -> None:
        """Raise at the first latitude outside [-90, 90] or longitude outside [-180, 180]."""
        for column, limit in (("lat_deg", 90.0), ("lon_deg", 180.0)):
            self.require(column, np.abs(self.columns[column]) <= limit, f"is outside [-{limit:g}, {limit:g}]")


def _table(name: str, header: Sequence[str], rows: Sequence[tuple[int, Sequence[str]]],
           columns: Mapping[str, ColumnKind]) -> Table:
    """Parse the required ``columns`` out of tokenized ``rows`` of (line, cells), in file order."""
    for column in columns:
        if column not in header:
            raise InputError(f"{name} line 1, column {column}: missing (the header has {', '.join(header)})")
    parsers = [(column, header.index(column), _CELL_PARSERS[kind]) for column, kind in columns.items()]
    values: dict[str, list] = {column: [] for column in columns}
    for line, cells in rows:
        for column, j, parse in parsers:
            try:
                values[column].append(parse(cells[j]))
            except ValueError as exc:
                raise InputError(f"{name} line {line}, column {column}: {exc}") from None
    arrays = {column: values[column] if kind is str else
              np.array(values[column], dtype=np.float64 if kind == "optional" else np.dtype(kind))
              for column, kind in columns.items()}
    return Table(name, np.array([line for line, _ in rows], dtype=np.int64), arrays)


def parse_csv(text: str, name: str, columns: Mapping[str, ColumnKind]) -> Table:
    """Parse a dataset CSV table: one header line, comma separated, no quoting.

    Args:
        text: the file's text.
        name: the file's name in error messages (e.g. ``imu.csv``).
        columns: required column names and their cell type (float, int or str, or
            "optional": a float whose empty cells are NaN).
            Other columns of the file are ignored.

    Raises:
        InputError: naming the file, the line and the column of the first problem:
            an empty file, a duplicate or missing column, a row with the wrong
            number of fields (blank lines included), a cell that is not a
            number, not finite or not an integer.
    """
    lines = text.split("\n")
    if lines[-1] == "":
        lines.pop()
    lines = [line[:-1] if line.endswith("\r") else line for line in lines]
    if not lines:
        raise InputError(f"{name} line 1: the file is empty (expected a header with {', '.join(columns)})")
    header = [cell.strip() for cell in lines[0].split(",")]
    for j, column in enumerate(header):
        if column in header[:j]:
            raise InputError(f"{name} line 1, column {column}: the column appears twice")
    rows = []
    for line, row_text in enumerate(lines[1:], start=2):
        cells = [cell.strip() for cell in row_text.split(",")]
        if len(cells) != len(header):
            raise InputError(f"{name} line {line}: {len(cells)} fields, but the header has {len(header)}")
        rows.append((line, cells))
    return _table(name, header, rows, columns)


def _parse_whitespace(text: str, name: str, fields: Sequence[str]) -> Table:
    """Parse numeric rows separated by whitespace; blank lines and ``#`` lines are skipped."""
    rows = []
    for line, row_text in enumerate(text.split("\n"), start=1):
        cells = row_text.split()
        if not cells or cells[0].startswith("#"):
            continue
        if len(cells) != len(fields):
            raise InputError(f"{name} line {line}: {len(cells)} values, expected {len(fields)} "
                             f"({' '.join(fields)})")
        rows.append((line, cells))
    return _table(name, list(fields), rows, dict.fromkeys(fields, float))


def read_text(path: str | os.PathLike[str], name: str | None = None) -> str:
    """The UTF-8 text of ``path`` (a leading BOM is dropped).

    Raises:
        InputError: naming ``name`` (default: the path) when the file cannot be
            read or is not UTF-8 (with the line of the first bad byte).
    """
    name = str(path) if name is None else name
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise InputError(f"{name}: cannot read {path} ({exc.strerror})") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise InputError(f"{name} line {line}: not UTF-8 text ({exc.reason})") from None
