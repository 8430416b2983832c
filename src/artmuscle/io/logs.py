"""Motion logs for identification: reading, column mapping, units, windows and resampling.

A log is a CSV file with one header row. The project's own format (written by the hardware
loop) names its columns ``t_s``, ``q<i>_rad``, ``dq<i>_rad_s`` (``i = 1..n``, joint 1 = the
shoulder), ``pdes<j>_bar`` and optionally ``p<j>_bar`` (``j = 1..2n``, per joint agonist
first: ``pdes1`` = shoulder agonist); extra columns (``label``, ``late``) are ignored.

ROS logs (``.bag``, ``.mcap``, ``.db3``, rosbag2 folders; optional package ``rosbags``) are
read from one ``sensor_msgs/JointState`` topic, mapped the same way (see
:mod:`artmuscle.io.rosbag` for their column names: ``EF``, ``effort[6]``, ...); a log in
artmuscle's own ROS layout (``run --log x.mcap``) needs no mapping.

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
only the samples with ``T0 <= t <= T1`` in the log's own time (seconds); only rows in the
window are checked. Units inside are SI (rad, rad/s, Pa, s).

Time columns are in seconds unless ``time_unit`` (CLI ``--time-unit``) says ms, us or ns. Before
any grid is built the sampling is checked (:func:`check_sampling`): a median interval outside
[10 us, 1 s] (a column in another unit) or a span needing more than 4 grid samples per logged
one (one absurd timestamp) is an error naming the column. Only the columns used are read, with
numpy's C parser (:mod:`artmuscle.io.columns`), and a grid longer than ``max_samples``
(default 100 000) is decimated by an integer factor, recorded in ``MotionLog.decimation``.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from artmuscle.errors import InputError
from artmuscle.io.columns import Column, read_columns, read_header
from artmuscle.io.rosbag import TIME_COLUMN as ROS_TIME_COLUMN
from artmuscle.io.rosbag import is_ros_log, native_mapping, read_joint_states, time_column_of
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
#: Seconds per unit of a time column (``--time-unit``).
TIME_UNITS = {"s": 1.0, "ms": 1.0e-3, "us": 1.0e-6, "ns": 1.0e-9}
#: Accepted median sample interval of a log, s (100 kHz .. 1 Hz): outside it the time column
#: is almost surely in another unit, and the fit's RK4 substeps (~10 ms each) would explode.
MIN_SAMPLE_INTERVAL_S = 1.0e-5
MAX_SAMPLE_INTERVAL_S = 1.0
#: Most uniform-grid samples per logged sample of the reference angle (gaps, absurd stamps).
MAX_GAP_RATIO = 4
#: Default bound on the samples of one resampled log (``--max-samples``); longer logs are
#: decimated (100 000 samples: 1000 s at 100 Hz, ~10 MB of arrays for a 7-DoF arm).
DEFAULT_MAX_SAMPLES = 100_000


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
        decimation: the grid keeps every ``decimation``-th sample of the full-rate grid
            (1: all; more when the log exceeds ``max_samples``).
        full_samples: samples of the full-rate grid, before decimation.
    """

    label: str
    t_s: np.ndarray
    dt_s: float
    q_rad: np.ndarray
    dq_rad_s: np.ndarray
    pdes_pa: np.ndarray
    p_pa: np.ndarray
    decimation: int = 1
    full_samples: int = 0

    @property
    def n_samples(self) -> int:
        return int(self.t_s.shape[0])


def _lines(rows: list[int]) -> str:
    shown = ", ".join(str(r) for r in rows[:_MAX_LISTED])
    return shown + (f", ... ({len(rows)} in all)" if len(rows) > _MAX_LISTED else "")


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


def _signals(header: list[str], mapping: dict[str, str] | None, label: str,
             n_joints: int) -> dict[str, tuple[Signal, str]]:
    """``{kind+index: (signal, column)}`` of the native columns and the ``--map`` entries."""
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
    if not any(sig.kind == "q" for sig, _ in signals.values()):
        raise InputError(f"log {label!r}: no joint angle signal; native logs name it "
                         f"q<i>_rad, foreign logs map one with --map q<i>_rad=COLUMN "
                         f"(or q<i>_deg for degrees)")
    return signals


def _time_columns(signals: dict[str, tuple[Signal, str]], header: list[str], label: str,
                  time_col: str | None, time_col_of: dict[str, str] | None) -> dict[str, str]:
    """``{kind+index: time column}``, every column checked to exist."""
    per_signal: dict[str, str] = {}
    for sig_name, col in (time_col_of or {}).items():
        sig = parse_signal(sig_name, flag="--time-col-of")
        per_signal[f"{sig.kind}{sig.index}"] = col
    for key in per_signal:
        if key not in signals:
            raise InputError(f"--time-col-of: signal {key!r} is not mapped or present in log "
                             f"{label!r}; map it with --map first")
    shared = time_col if time_col is not None else ("t_s" if "t_s" in header else None)
    out = {}
    for key, (sig, _) in signals.items():
        tcol = per_signal.get(key, shared)
        if tcol is None:
            raise InputError(f"log {label!r}: no time for signal {sig.name!r}; give "
                             f"--time-col COLUMN or --time-col-of {sig.name}=COLUMN")
        if tcol not in header:
            cols = ", ".join(repr(h) for h in header[:20])
            raise InputError(f"log {label!r}: time of {sig.name}: column {tcol!r} not found "
                             f"(columns: {cols})")
        out[key] = tcol
    return out


def time_factor(time_unit: str) -> float:
    """Seconds per unit of ``--time-unit`` (s, ms, us, ns); InputError naming the flag."""
    if time_unit not in TIME_UNITS:
        raise InputError(f"--time-unit {time_unit!r}: allowed {', '.join(TIME_UNITS)}")
    return TIME_UNITS[time_unit]


def check_sampling(t_s: np.ndarray, first_row: int, label: str, col: str,
                   time_unit: str = "s") -> float:
    """Median sample interval (s) of a time signal, checked before any grid is built.

    Args:
        t_s: ``(K,)`` increasing times, s, of the samples used.
        first_row: 0-based data row of ``t_s[0]`` (for the line numbers of messages).
        label, col: the log and its time column (named in messages).
        time_unit: the unit the column was read in (``--time-unit``).

    Raises:
        InputError: an interval outside [MIN_SAMPLE_INTERVAL_S, MAX_SAMPLE_INTERVAL_S] (a
            column in ms, us or ns read as s, or the reverse), or a span that would need more
            than MAX_GAP_RATIO grid samples per logged one (one absurd timestamp).
    """
    dt = float(np.median(np.diff(t_s)))
    if not MIN_SAMPLE_INTERVAL_S <= dt <= MAX_SAMPLE_INTERVAL_S:
        raise InputError(
            f"log {label!r}: time column {col!r}: the median sample interval is {dt:g} s "
            f"(read with --time-unit {time_unit}), outside [{MIN_SAMPLE_INTERVAL_S:g}, "
            f"{MAX_SAMPLE_INTERVAL_S:g}] s; if the column is not in {time_unit}, give "
            f"--time-unit {'|'.join(TIME_UNITS)}")
    n_grid = (t_s[-1] - t_s[0]) / dt + 1.0
    if n_grid > MAX_GAP_RATIO * len(t_s):
        k = int(np.argmax(np.diff(t_s)))
        raise InputError(
            f"log {label!r}: time column {col!r} jumps from {t_s[k]:g} s to {t_s[k + 1]:g} s "
            f"on line {first_row + k + 3} ({(t_s[k + 1] - t_s[k]) / dt:.3g} sample "
            f"intervals of {dt:g} s): a uniform grid would need {n_grid:.3g} samples for "
            f"the {len(t_s)} logged (at most {MAX_GAP_RATIO}x); fix or delete that row, or "
            f"choose a window LOG.csv@T0:T1 that excludes it")
    return dt


def _series(src: LogSource, cols: dict[str, Column], signals: dict[str, tuple[Signal, str]],
            times: dict[str, str], factor: float
            ) -> dict[str, tuple[np.ndarray, np.ndarray, int]]:
    """``{key: (t_s, value_si, first row)}`` of every signal inside the window.

    Times are strictly increasing, so a window is one slice: ``t_s`` is a view of the time
    column (converted once per column), the row of sample ``k`` is ``first row + k``.
    """
    label = src.label
    lo = -np.inf if src.t0_s is None else src.t0_s - 1e-12
    hi = np.inf if src.t1_s is None else src.t1_s + 1e-12
    clean: dict[str, np.ndarray] = {}
    series = {}
    for key, (sig, col) in signals.items():
        tcol = times[key]
        if tcol not in clean:
            tc = cols[tcol]
            values = tc.values if factor == 1.0 else tc.values * factor
            clean[tcol] = _clean_time(values, tc.empty, tc.bad, label, tcol)
        t = clean[tcol]
        i0, i1 = int(np.searchsorted(t, lo, side="left")), int(np.searchsorted(t, hi, "right"))
        vc = cols[col]
        holes = sorted(i for i in vc.empty + vc.bad if i0 <= i < i1)
        if holes:
            lines = [i + 2 for i in holes]
            empty, bad = set(vc.empty), set(vc.bad)
            kinds = "non-numeric" if not empty.intersection(holes) else \
                "empty" if not bad.intersection(holes) else "empty or non-numeric"
            raise InputError(f"log {label!r}: column {col!r} ({sig.name}) has {kinds} cells "
                             f"on lines {_lines(lines)}; fix or delete those rows, or choose a "
                             f"window LOG.csv@T0:T1 that excludes them")
        if i1 - i0 < 2:
            raise InputError(f"log {label!r}: fewer than 2 samples of {sig.name} inside the "
                             f"window [{src.t0_s}, {src.t1_s}] s (its time spans "
                             f"{t[0]:g} .. {t[-1]:g} s)")
        v = vc.values[i0:i1]
        series[key] = (t[i0:i1], v if sig.factor == 1.0 else v * sig.factor, i0)
    return series


def read_log(source: LogSource | str, n_joints: int, *, mapping: dict[str, str] | None = None,
             time_col: str | None = None, time_col_of: dict[str, str] | None = None,
             time_unit: str = "s", max_samples: int | None = DEFAULT_MAX_SAMPLES,
             topic: str | None = None) -> MotionLog:
    """Read a native or mapped CSV log, or a ROS log, and resample it onto one uniform grid.

    Args:
        source: a :class:`LogSource` or a log argument (``LOG.csv`` or ``LOG.csv@T0:T1``; the
            window in seconds whatever ``time_unit``).
        n_joints: joints of the arm (signal indices are checked against it).
        mapping: ``{SIGNAL: COLUMN}`` for foreign logs (``--map``); columns already named
            like native signals are picked up too, the mapping wins on conflicts.
        time_col: the shared time column (``--time-col``, default ``t_s``).
        time_col_of: ``{SIGNAL: COLUMN}``, a time column per signal (``--time-col-of``).
        time_unit: unit of every time column: s, ms, us or ns (``--time-unit``).
        max_samples: the grid keeps at most this many samples (``--max-samples``): a longer
            log is decimated by the smallest integer factor that fits (``decimation``);
            None keeps every sample.
        topic: of a ROS log (``.bag``, ``.mcap``, ``.db3`` or a rosbag2 folder), the
            ``sensor_msgs/JointState`` topic read (``--topic``, default ``/joint_states``);
            its columns are named as in :mod:`artmuscle.io.rosbag`. CSV logs ignore it.

    Returns:
        The :class:`MotionLog` (SI units).

    Raises:
        InputError: missing file or column, unknown signal, empty or non-numeric cells,
            non-increasing time, a sample interval or a time span out of range (see
            :func:`check_sampling`), a window with no samples.
    """
    factor = time_factor(time_unit)
    if max_samples is not None and max_samples < 2:
        raise InputError(f"--max-samples must be at least 2, got {max_samples}")
    src = parse_log_argument(source) if isinstance(source, str) else source
    label = src.label
    if is_ros_log(src.path):
        if time_col is not None or time_col_of or time_unit != "s":
            raise InputError(f"log {label!r}: --time-col, --time-col-of and --time-unit apply "
                             f"to CSV logs; a ROS log's time is its header stamps (ns)")
        if not mapping:
            mapping = native_mapping(src.path, label, n_joints)
        header, cols = read_joint_states(src.path, label, topic, list((mapping or {}).values()))
        signals = _signals(header, mapping, label, n_joints)
        times = _time_columns(signals, header, label, ROS_TIME_COLUMN,
                              {s: time_column_of(c) for s, c in (mapping or {}).items()})
    else:
        header = read_header(src.path, label)
        signals = _signals(header, mapping, label, n_joints)
        times = _time_columns(signals, header, label, time_col, time_col_of)
        cols = read_columns(src.path, label, header,
                            [c for _, c in signals.values()] + list(times.values()))
    series = _series(src, cols, signals, times, factor)
    q_keys = sorted((k for k in series if signals[k][0].kind == "q"),
                    key=lambda k: signals[k][0].index)
    t_ref, _, first_row = series[q_keys[0]]
    dt = check_sampling(t_ref, first_row, label, times[q_keys[0]], time_unit)
    t_start = max(s[0][0] for s in series.values())
    t_end = min(s[0][-1] for s in series.values())
    if not t_end - t_start >= dt:
        raise InputError(f"log {label!r}: the signals share no common time span "
                         f"(latest start {t_start:g} s, earliest end {t_end:g} s)")
    n_full = math.floor((t_end - t_start) / dt + 1e-6) + 1
    decimation = 1 if max_samples is None or n_full <= max_samples else \
        math.ceil(n_full / max_samples)
    dt *= decimation
    n = math.floor((t_end - t_start) / dt + 1e-6) + 1
    grid = t_start + dt * np.arange(n)

    def blank(m: int) -> np.ndarray:
        return np.full((n, m), np.nan)

    out = {"q": blank(n_joints), "dq": blank(n_joints), "pdes": blank(2 * n_joints),
           "p": blank(2 * n_joints)}
    for key, (t, v, _) in series.items():
        sig = signals[key][0]
        if sig.kind == "pdes":
            idx = np.searchsorted(t, grid + 1e-9 * dt, side="right") - 1
            col = v[np.clip(idx, 0, len(v) - 1)]
        else:
            col = np.interp(grid, t, v)
        out[sig.kind][:, sig.index - 1] = col
    return MotionLog(label=label, t_s=grid, dt_s=dt, q_rad=out["q"], dq_rad_s=out["dq"],
                     pdes_pa=out["pdes"], p_pa=out["p"], decimation=decimation,
                     full_samples=n_full)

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
