"""The project's log format: the one CSV header, trajectory files and the streamed run log.

Columns (:func:`log_columns`, the only place they are named): ``t_s``, ``q<i>_rad``,
``dq<i>_rad_s`` (joints ``i = 1..n``, shoulder first), ``p<j>_bar`` (measured/simulated
pressure), ``pdes<j>_bar`` (command) for muscles ``j = 1..2n`` ordered per joint, agonist
first, then any extra columns (the hardware loop adds ``label`` and ``late``).

A trajectory CSV (:func:`write_trajectory_csv`) has every column; the command of the last
row repeats the one before it (commands act on intervals, states sit at instants).

A streamed log (:class:`LogStream`, the hardware loop's) is written while the run goes on:
rows are buffered (at most ``max_rows``) and flushed at least every ``flush_s`` seconds, and
a sidecar ``<log>.summary.json`` says ``"complete": false`` until :meth:`LogStream.close`
rewrites it with ``"complete": true``, the row count and the file size.
:func:`is_complete_log` tells a complete log from a cut one.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from artmuscle.units import PA_PER_BAR

SIDECAR_SUFFIX = ".summary.json"


def log_columns(n_joints: int, *, dq: bool = True, p: bool = False, pdes: bool = True,
                extra: Sequence[str] = ()) -> list[str]:
    """The header of a log of an ``n_joints`` arm, in the project's column order.

    Args:
        n_joints: number of joints ``n`` (``2n`` muscles).
        dq, p, pdes: include the velocity, measured pressure and command columns.
        extra: further column names appended at the end (e.g. ``("label", "late")``).
    """
    m = 2 * n_joints
    cols = ["t_s"] + [f"q{i + 1}_rad" for i in range(n_joints)]
    if dq:
        cols += [f"dq{i + 1}_rad_s" for i in range(n_joints)]
    if p:
        cols += [f"p{j + 1}_bar" for j in range(m)]
    if pdes:
        cols += [f"pdes{j + 1}_bar" for j in range(m)]
    return cols + list(extra)


def trajectory_columns(n_joints: int) -> list[str]:
    """Header of a trajectory CSV for an arm with ``n_joints`` joints."""
    return log_columns(n_joints, p=True)


def trajectory_table(ts: np.ndarray, xs: np.ndarray, pdes_pa: np.ndarray) -> np.ndarray:
    """Rows ``(N+1, 1 + 2n + 4n)`` of the CSV from ``ts (N+1,)``, ``xs (N+1, 6n)``,
    ``pdes_pa (N, 2n)``."""
    ts, xs, us = np.asarray(ts), np.asarray(xs), np.asarray(pdes_pa)
    n = xs.shape[1] // 6
    us_full = np.concatenate([us, us[-1:]], axis=0) if len(us) else np.zeros((len(ts), 2 * n))
    return np.column_stack([ts, xs[:, :2 * n], xs[:, 2 * n:4 * n] / PA_PER_BAR,
                            us_full / PA_PER_BAR])


def write_trajectory_csv(path: Path, ts: np.ndarray, xs: np.ndarray,
                         pdes_pa: np.ndarray) -> Path:
    """Write a trajectory CSV (see module docstring) and return its path."""
    table = trajectory_table(ts, xs, pdes_pa)
    n = np.asarray(xs).shape[1] // 6
    with Path(path).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(trajectory_columns(n))
        for row in table:
            w.writerow([f"{v:.9g}" for v in row])
    return Path(path)


def sidecar_path(path: str | Path) -> Path:
    """The summary file beside a streamed log: ``LOG.csv`` -> ``LOG.csv.summary.json``."""
    path = Path(path)
    return path.with_name(path.name + SIDECAR_SUFFIX)


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)  # atomic: a reader never sees half a summary


class LogStream:
    """A CSV log written while it grows: bounded buffer, time-bounded flushes, a sidecar.

    Args:
        path: the CSV file (truncated).
        columns: the header (:func:`log_columns`).
        flush_s: the buffer is written out at least this often, s (checked at each row).
        max_rows: and whenever it holds this many rows.

    Rows are formatted as they come (floats ``%.9g``, then integers), so a flush is one
    ``write`` of ready text. Use as a context manager or call :meth:`close`.
    """

    def __init__(self, path: str | Path, columns: Sequence[str], *, flush_s: float = 1.0,
                 max_rows: int = 1024) -> None:
        self.path = Path(path)
        self.columns = list(columns)
        self.flush_s = float(flush_s)
        self.max_rows = max(1, int(max_rows))
        self.rows = 0
        self._buf: list[str] = []
        self._formats: dict[tuple[int, int], str] = {}
        self._last_flush = time.monotonic()
        self._sidecar = sidecar_path(self.path)
        _write_json(self._sidecar, {"complete": False, "log": self.path.name,
                                    "columns": self.columns})
        self._f = self.path.open("w", encoding="utf-8", newline="")
        self._f.write(",".join(self.columns) + "\n")
        self._f.flush()
        self.closed = False

    def append(self, floats: Sequence[float] | np.ndarray, ints: Sequence[int] = ()) -> None:
        """Add one row: ``floats`` then ``ints`` (together one value per column)."""
        key = (len(floats), len(ints))
        fmt = self._formats.get(key)
        if fmt is None:
            fmt = self._formats[key] = ",".join(["%.9g"] * key[0] + ["%d"] * key[1]) + "\n"
        values = floats.tolist() if isinstance(floats, np.ndarray) else list(floats)
        self._buf.append(fmt % (*values, *(int(i) for i in ints)))
        self.rows += 1
        if len(self._buf) >= self.max_rows or time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows to the file and hand them to the OS."""
        if self._buf and not self._f.closed:
            self._f.write("".join(self._buf))
            self._buf.clear()
        if not self._f.closed:
            self._f.flush()
        self._last_flush = time.monotonic()

    def close(self, summary: dict[str, Any] | None = None) -> Path:
        """Flush, close and mark the log complete in its sidecar (with ``summary``)."""
        if not self.closed:
            self.flush()
            self._f.close()
            self.closed = True
            doc = {"complete": True, "log": self.path.name, "rows": self.rows,
                   "bytes": self.path.stat().st_size, "columns": self.columns}
            _write_json(self._sidecar, {**doc, **(summary or {})})
        return self.path

    def __enter__(self) -> LogStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def is_complete_log(path: str | Path) -> bool:
    """False when ``path`` is a streamed log (it has a sidecar) that was cut.

    Cut means: the sidecar does not say ``"complete": true``, or cannot be read, or the file
    is not the size the sidecar recorded. A log without a sidecar (written in one piece, or
    by another program) has nothing to judge it by and counts as complete.
    """
    side = sidecar_path(path)
    if not side.exists():
        return True
    try:
        doc = json.loads(side.read_text(encoding="utf-8"))
        return bool(doc.get("complete")) and Path(path).stat().st_size == int(doc["bytes"])
    except (OSError, ValueError, KeyError, TypeError):
        return False
