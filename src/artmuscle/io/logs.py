"""Motion logs for identification: reading, column mapping, units, windows and resampling.

A log is a CSV file with one header row. The project's own format (written by the hardware
loop) names its columns ``t_s``, ``q<i>_rad``, ``dq<i>_rad_s`` (``i = 1..n``, joint 1 = the
shoulder), ``pdes<j>_bar`` and optionally ``p<j>_bar`` (``j = 1..2n``, per joint agonist
first: ``pdes1`` = shoulder agonist); extra columns (``label``, ``late``) are ignored.

Foreign logs are read through a mapping ``SIGNAL=COLUMN`` (CLI ``--map``), where ``SIGNAL`` is
a signal name whose suffix gives the unit of that column:

==========  =================================  ============================
signal      meaning                            accepted units (suffix)
==========  =================================  ============================
``q<i>``    joint angle                        ``_rad``, ``_deg``
``dq<i>``   joint rate                         ``_rad_s``, ``_deg_s``
``pdes<j>`` commanded (desired) pressure       ``_bar``, ``_kpa``, ``_pa``
``p<j>``    measured pressure                  ``_bar``, ``_kpa``, ``_pa``
==========  =================================  ============================

Time comes either from one shared column (``time_col``, default ``t_s``) or, as in exports
where every signal carries its own time base, from a column per signal (``time_col_of``).
Every signal is then resampled onto one uniform grid (step: the median sampling period of
the first angle signal; span: the time covered by all signals): angles, rates and measured
pressures by linear interpolation, commands by zero-order hold (they are piecewise constant).
Cells that are empty or not numbers, and times that do not increase, are reported with their
line numbers (the header is line 1) rather than dropped. A window ``LOG.csv@T0:T1`` keeps
only the samples with ``T0 <= t <= T1`` in the log's own time; only rows in the window are
checked. Units inside are SI (rad, rad/s, Pa, s).
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from artmuscle.errors import InputError
from artmuscle.io.trajectory import log_columns
from artmuscle.units import PA_PER_BAR

_SIGNAL_RE = re.compile(r"^(q|dq|pdes|p)(\d+)_(rad_s|deg_s|rad|deg|bar|kpa|pa)$")
_UNITS = {
    "q": {"rad": 1.0, "deg": math.pi / 180.0},
    "dq": {"rad_s": 1.0, "deg_s": math.pi / 180.0},
    "pdes": {"bar": PA_PER_BAR, "kpa": 1.0e3, "pa": 1.0},
    "p": {"bar": PA_PER_BAR, "kpa": 1.0e3, "pa": 1.0},
}
#: How many offending line numbers a message lists before "...".
_MAX_LISTED = 8


@dataclass(frozen=True)
class Signal:
    """A parsed signal name: ``kind`` (q, dq, pdes, p), 1-based ``index``, unit ``factor`` to SI."""

    name: str
    kind: str
    index: int
    factor: float


def parse_signal(name: str, flag: str = "--map") -> Signal:
    """Parse ``q2_deg``, ``pdes3_kpa``, ... into a :class:`Signal`; InputError if unknown."""
    m = _SIGNAL_RE.match(name.strip().lower())
    if m is None:
        raise InputError(
            f"{flag}: unknown signal {name!r}; expected q<i>_rad|_deg, dq<i>_rad_s|_deg_s, "
            f"pdes<j>_bar|_kpa|_pa or p<j>_bar|_kpa|_pa (i a joint, j a muscle, from 1)")
    kind, idx, unit = m.group(1), int(m.group(2)), m.group(3)
    if unit not in _UNITS[kind]:
        raise InputError(f"{flag}: signal {name!r}: unit _{unit} does not fit a {kind} signal "
                         f"(allowed: {', '.join('_' + u for u in _UNITS[kind])})")
    if idx < 1:
        raise InputError(f"{flag}: signal {name!r}: indices start at 1")
    return Signal(name=name, kind=kind, index=idx, factor=_UNITS[kind][unit])


def parse_assignments(flag: str, items: list[str] | None) -> dict[str, str]:
    """Parse ``["A=B", ...]`` into ``{A: B}``; InputError naming ``flag`` if malformed."""
    out: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise InputError(f"{flag} expects NAME=VALUE, got {item!r}")
        out[key.strip()] = value.strip()
    return out


@dataclass(frozen=True)
class LogSource:
    """A log argument: the text as given, the file and an optional time window (s)."""

    label: str
    path: Path
    t0_s: float | None = None
    t1_s: float | None = None


def parse_log_argument(text: str) -> LogSource:
    """Split ``LOG.csv`` or ``LOG.csv@T0:T1`` (either bound may be empty) into a LogSource."""
    path_txt, at, window = text.rpartition("@") if "@" in text else (text, "", "")
    if not at:
        return LogSource(label=text, path=Path(text))
    t0_txt, sep, t1_txt = window.partition(":")
    if not sep:
        raise InputError(f"log {text!r}: a window is written LOG.csv@T0:T1 (seconds), "
                         f"got '@{window}'")
    try:
        t0 = float(t0_txt) if t0_txt.strip() else None
        t1 = float(t1_txt) if t1_txt.strip() else None
    except ValueError:
        raise InputError(f"log {text!r}: window bounds must be numbers in seconds, "
                         f"got '@{window}'") from None
    if t0 is not None and t1 is not None and not t1 > t0:
        raise InputError(f"log {text!r}: window end {t1:g} s must be after its start {t0:g} s")
    return LogSource(label=text, path=Path(path_txt), t0_s=t0, t1_s=t1)


@dataclass(frozen=True)
class MotionLog:
    """One log resampled onto a uniform grid, SI units.

    Attributes:
        label: the log argument as given (key of the per-file results).
        t_s: ``(N,)`` grid times in the log's own time, s (uniform step ``dt_s``).
        dt_s: grid step, s.
        q_rad: ``(N, n)`` joint angles; NaN columns where the log has none.
        dq_rad_s: ``(N, n)`` joint rates or NaN.
        pdes_pa: ``(N, 2n)`` commanded pressures or NaN.
        p_pa: ``(N, 2n)`` measured pressures or NaN.
    """

    label: str
    t_s: np.ndarray
    dt_s: float
    q_rad: np.ndarray
    dq_rad_s: np.ndarray
    pdes_pa: np.ndarray
    p_pa: np.ndarray

    @property
    def n_samples(self) -> int:
        return int(self.t_s.shape[0])


def _lines(rows: list[int]) -> str:
    shown = ", ".join(str(r) for r in rows[:_MAX_LISTED])
    return shown + (f", ... ({len(rows)} in all)" if len(rows) > _MAX_LISTED else "")


def _read_table(path: Path, label: str) -> tuple[list[str], list[list[str]]]:
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except FileNotFoundError:
        raise InputError(f"log {label!r}: file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"log {label!r}: cannot read it as a CSV text file ({e})") from None
    if len(rows) < 3:
        raise InputError(f"log {label!r}: needs a header row and at least 2 data rows, "
                         f"found {max(len(rows) - 1, 0)} data rows")
    header = [h.strip() for h in rows[0]]
    return header, rows[1:]


def _column(header: list[str], rows: list[list[str]], col: str, label: str,
            what: str) -> tuple[np.ndarray, list[int], list[int]]:
    """Values of one column, with the line numbers of empty and of non-numeric cells."""
    if col not in header:
        cols = ", ".join(repr(h) for h in header[:20])
        raise InputError(f"log {label!r}: {what}: column {col!r} not found (columns: {cols})")
    j = header.index(col)
    vals = np.full(len(rows), np.nan)
    empty: list[int] = []
    bad: list[int] = []
    for i, row in enumerate(rows):
        cell = row[j].strip() if j < len(row) else ""
        if cell == "":
            empty.append(i)
            continue
        try:
            v = float(cell)
        except ValueError:
            bad.append(i)
            continue
        if not math.isfinite(v):
            bad.append(i)
        else:
            vals[i] = v
    return vals, empty, bad


def _clean_time(t: np.ndarray, empty: list[int], bad: list[int], label: str,
                col: str) -> np.ndarray:
    """Valid prefix of a time column: trailing empty cells end the signal; others are errors."""
    n = len(t)
    trailing = n
    empty_set = set(empty)
    while trailing > 0 and (trailing - 1) in empty_set:
        trailing -= 1
    inner_empty = [i for i in empty if i < trailing]
    if bad or inner_empty:
        lines = sorted(i + 2 for i in bad + inner_empty)
        raise InputError(f"log {label!r}: time column {col!r} has empty or non-numeric cells "
                         f"on lines {_lines(lines)}; fix or delete those rows")
    t = t[:trailing]
    if len(t) < 2:
        raise InputError(f"log {label!r}: time column {col!r} has fewer than 2 values")
    back = np.nonzero(np.diff(t) <= 0.0)[0]
    if back.size:
        lines = [int(i) + 3 for i in back]
        raise InputError(f"log {label!r}: time column {col!r} is not strictly increasing "
                         f"(on lines {_lines(lines)} the time does not exceed the line "
                         f"before); sort the log or split it into monotonic pieces")
    return t


def read_log(source: LogSource | str, n_joints: int, *, mapping: dict[str, str] | None = None,
             time_col: str | None = None,
             time_col_of: dict[str, str] | None = None) -> MotionLog:
    """Read a native or mapped CSV log and resample it onto one uniform grid.

    Args:
        source: a :class:`LogSource` or a log argument (``LOG.csv`` or ``LOG.csv@T0:T1``).
        n_joints: joints of the arm (signal indices are checked against it).
        mapping: ``{SIGNAL: COLUMN}`` for foreign logs (``--map``); columns already named
            like native signals are picked up too, the mapping wins on conflicts.
        time_col: the shared time column, s (``--time-col``, default ``t_s``).
        time_col_of: ``{SIGNAL: COLUMN}``, a time column per signal (``--time-col-of``).

    Returns:
        The :class:`MotionLog` (SI units).

    Raises:
        InputError: missing file or column, unknown signal, empty or non-numeric cells,
            non-increasing time, a window with no samples.
    """
    src = parse_log_argument(source) if isinstance(source, str) else source
    label = src.label
    header, rows = _read_table(src.path, label)
    signals: dict[str, tuple[Signal, str]] = {}
    for col in header:
        if _SIGNAL_RE.match(col.lower()):
            sig = parse_signal(col, flag=f"log {label!r} header")
            signals[f"{sig.kind}{sig.index}"] = (sig, col)
    for sig_name, col in (mapping or {}).items():
        sig = parse_signal(sig_name)
        if col not in header:
            cols = ", ".join(repr(h) for h in header[:20])
            raise InputError(f"--map {sig_name}={col}: column {col!r} not found in log "
                             f"{label!r} (columns: {cols})")
        signals[f"{sig.kind}{sig.index}"] = (sig, col)
    for key, (sig, _) in signals.items():
        limit = n_joints if sig.kind in ("q", "dq") else 2 * n_joints
        if sig.index > limit:
            raise InputError(f"log {label!r}: signal {sig.name!r} refers to {sig.kind} index "
                             f"{sig.index}, but the robot has {n_joints} joints ({key[0]} "
                             f"indices 1..{limit})")
    per_signal_time = {}
    for sig_name, col in (time_col_of or {}).items():
        sig = parse_signal(sig_name, flag="--time-col-of")
        per_signal_time[f"{sig.kind}{sig.index}"] = col
    for key in per_signal_time:
        if key not in signals:
            raise InputError(f"--time-col-of: signal {key!r} is not mapped or present in log "
                             f"{label!r}; map it with --map first")
    shared_time = time_col if time_col is not None else ("t_s" if "t_s" in header else None)

    series: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for key, (sig, col) in signals.items():
        tcol = per_signal_time.get(key, shared_time)
        if tcol is None:
            raise InputError(f"log {label!r}: no time for signal {sig.name!r}; give "
                             f"--time-col COLUMN or --time-col-of {sig.name}=COLUMN")
        t, t_empty, t_bad = _column(header, rows, tcol, label, f"time of {sig.name}")
        t = _clean_time(t, t_empty, t_bad, label, tcol)
        v, empty, bad = _column(header, rows, col, label, f"signal {sig.name}")
        v = v[:len(t)]
        lo = -np.inf if src.t0_s is None else src.t0_s
        hi = np.inf if src.t1_s is None else src.t1_s
        inside = (t >= lo - 1e-12) & (t <= hi + 1e-12)
        holes = [i for i in empty + bad if i < len(t) and inside[i]]
        if holes:
            lines = sorted(i + 2 for i in holes)
            kinds = "non-numeric" if not [i for i in holes if i in set(empty)] else \
                "empty" if not [i for i in holes if i in set(bad)] else "empty or non-numeric"
            raise InputError(f"log {label!r}: column {col!r} ({sig.name}) has {kinds} cells "
                             f"on lines {_lines(lines)}; fix or delete those rows, or choose a "
                             f"window LOG.csv@T0:T1 that excludes them")
        if inside.sum() < 2:
            raise InputError(f"log {label!r}: fewer than 2 samples of {sig.name} inside the "
                             f"window [{src.t0_s}, {src.t1_s}] s (its time spans "
                             f"{t[0]:g} .. {t[-1]:g} s)")
        series[key] = (t[inside], v[inside] * sig.factor)

    q_keys = sorted((k for k in series if signals[k][0].kind == "q"),
                    key=lambda k: signals[k][0].index)
    if not q_keys:
        raise InputError(f"log {label!r}: no joint angle signal; native logs name it "
                         f"q<i>_rad, foreign logs map one with --map q<i>_rad=COLUMN "
                         f"(or q<i>_deg for degrees)")
    t_ref = series[q_keys[0]][0]
    dt = float(np.median(np.diff(t_ref)))
    t_start = max(s[0][0] for s in series.values())
    t_end = min(s[0][-1] for s in series.values())
    if not t_end - t_start >= dt:
        raise InputError(f"log {label!r}: the signals share no common time span "
                         f"(latest start {t_start:g} s, earliest end {t_end:g} s)")
    n = math.floor((t_end - t_start) / dt + 1e-6) + 1
    grid = t_start + dt * np.arange(n)

    def blank(m: int) -> np.ndarray:
        return np.full((n, m), np.nan)

    out = {"q": blank(n_joints), "dq": blank(n_joints), "pdes": blank(2 * n_joints),
           "p": blank(2 * n_joints)}
    for key, (t, v) in series.items():
        sig = signals[key][0]
        if sig.kind == "pdes":
            idx = np.searchsorted(t, grid + 1e-9 * dt, side="right") - 1
            col = v[np.clip(idx, 0, len(v) - 1)]
        else:
            col = np.interp(grid, t, v)
        out[sig.kind][:, sig.index - 1] = col
    return MotionLog(label=label, t_s=grid, dt_s=dt, q_rad=out["q"], dq_rad_s=out["dq"],
                     pdes_pa=out["pdes"], p_pa=out["p"])


def write_native_log(path: Path | str, t_s: np.ndarray, q_rad: np.ndarray,
                     pdes_pa: np.ndarray, dq_rad_s: np.ndarray | None = None,
                     p_pa: np.ndarray | None = None) -> None:
    """Write a log in the project's own CSV format (the header of
    :func:`~artmuscle.io.trajectory.log_columns`: ``t_s, q<i>_rad, dq<i>_rad_s, p<j>_bar,
    pdes<j>_bar``); shapes ``(N,)``, ``(N, n)``, ``(N, 2n)``, SI inputs."""
    q_rad = np.asarray(q_rad)
    n = q_rad.shape[1]
    blocks = [np.asarray(t_s)[:, None], q_rad]
    if dq_rad_s is not None:
        blocks.append(np.asarray(dq_rad_s))
    if p_pa is not None:
        blocks.append(np.asarray(p_pa) / PA_PER_BAR)
    blocks.append(np.asarray(pdes_pa) / PA_PER_BAR)
    header = log_columns(n, dq=dq_rad_s is not None, p=p_pa is not None)
    with Path(path).open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in np.column_stack(blocks):
            w.writerow([repr(float(v)) for v in row])
