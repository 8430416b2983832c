"""Columnar reading of numeric CSV columns, with the line numbers of bad cells.

Only the columns asked for are kept, each as one float64 array, so memory grows with
``rows x columns asked`` (8 bytes a cell), not with the file. A fast path parses the file with
numpy's C reader (``np.loadtxt``, numpy >= 1.23); if any cell asked for is empty, non-numeric
or non-finite, or the file has blank or ragged lines, a streaming ``csv`` pass reads it again
and reports those cells exactly, by line (the header is line 1). A file whose name ends in
``.gz`` is read through gzip.
"""

from __future__ import annotations

import csv
import gzip
import math
import warnings
from array import array
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np

from artmuscle.errors import InputError

#: Bytes read at a time when counting the lines of a file.
_CHUNK = 1 << 22


@dataclass(frozen=True)
class Column:
    """One column read: ``values`` ``(R,)`` (NaN where a cell is bad), the 0-based data-row
    indices of its ``empty`` and of its ``bad`` (non-numeric or non-finite) cells."""

    values: np.ndarray
    empty: list[int]
    bad: list[int]


def _open(path: Path, binary: bool = False) -> IO:
    """The file opened for reading (text: UTF-8 with BOM, universal newlines off); a name
    ending in ``.gz`` is decompressed on the fly (gzip)."""
    if path.suffix == ".gz":
        return gzip.open(path, "rb") if binary else gzip.open(
            path, "rt", newline="", encoding="utf-8-sig")
    return path.open("rb") if binary else path.open(newline="", encoding="utf-8-sig")


def read_header(path: Path, label: str) -> list[str]:
    """The stripped header cells of a CSV file; InputError if unreadable."""
    try:
        with _open(path) as fh:
            first = next(csv.reader(fh), None)
    except FileNotFoundError:
        raise InputError(f"log {label!r}: file not found") from None
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise InputError(f"log {label!r}: cannot read it as a CSV text file ({e})") from None
    if not first:
        raise InputError(f"log {label!r}: the first line must be a header row of column names")
    return [h.strip() for h in first]


def _count_data_lines(path: Path) -> int:
    """Lines after the header (a last line without a newline counts)."""
    n = 0
    last = b"\n"
    with _open(path, binary=True) as fh:
        while chunk := fh.read(_CHUNK):
            n += chunk.count(b"\n")
            last = chunk[-1:]
    return n + (last != b"\n") - 1


def _fast(path: Path, indices: list[int]) -> np.ndarray | None:
    """``(R, k)`` values of the columns, or None when the file needs the exact slow pass."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": counted below
            with _open(path) as fh:
                data = np.loadtxt(fh, delimiter=",", skiprows=1, usecols=indices, ndmin=2,
                                  comments=None, quotechar='"', dtype=float)
    except (ValueError, UnicodeDecodeError, OSError, EOFError):
        return None
    if data.shape[0] != _count_data_lines(path) or not np.all(np.isfinite(data)):
        return None
    return data


def _slow(path: Path, label: str, indices: list[int]) -> list[Column]:
    """Stream the file with ``csv``, keeping only the columns asked for."""
    vals = [array("d") for _ in indices]
    empty: list[list[int]] = [[] for _ in indices]
    bad: list[list[int]] = [[] for _ in indices]
    nan = math.nan
    try:
        with _open(path) as fh:
            reader = csv.reader(fh)
            next(reader, None)
            for i, row in enumerate(reader):
                for c, j in enumerate(indices):
                    cell = row[j].strip() if j < len(row) else ""
                    if cell == "":
                        empty[c].append(i)
                        vals[c].append(nan)
                        continue
                    try:
                        v = float(cell)
                    except ValueError:
                        v = nan
                    if not math.isfinite(v):
                        bad[c].append(i)
                        v = nan
                    vals[c].append(v)
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise InputError(f"log {label!r}: cannot read it as a CSV text file ({e})") from None
    return [Column(np.frombuffer(v, dtype=float).copy(), e, b)
            for v, e, b in zip(vals, empty, bad, strict=True)]


def read_columns(path: Path, label: str, header: list[str], names: list[str]
                 ) -> dict[str, Column]:
    """Read the columns ``names`` (all in ``header``) of a CSV file.

    Raises:
        InputError: the file cannot be read, or has fewer than 2 data rows.
    """
    names = list(dict.fromkeys(names))
    indices = [header.index(n) for n in names]
    data = _fast(path, indices)
    if data is not None:
        cols = [Column(data[:, c], [], []) for c in range(len(names))]
    else:
        cols = _slow(path, label, indices)
    n_rows = len(cols[0].values) if cols else 0
    if n_rows < 2:
        raise InputError(f"log {label!r}: needs a header row and at least 2 data rows, "
                         f"found {n_rows} data rows")
    return dict(zip(names, cols, strict=True))
