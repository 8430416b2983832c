"""What a run of the host loop records, in bounded memory: the log, periods, tracking error.

:class:`TickRecorder` takes one row per tick. It streams the rows to the CSV log
(:class:`~artmuscle.io.trajectory.LogStream`: bounded buffer, flushed at least every
second, a sidecar that marks the log complete), keeps the tick-start periods in a histogram
of 1 us bins (p50 / p99 to 1 us, the max exactly), accumulates the tracking error against a
reference in chunks, and keeps the per-tick arrays in memory only when asked
(``keep=True``, for tests and short runs). ``artmuscle run --duration-s 1e6`` therefore
holds a few MB whatever the duration.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from artmuscle.control.reference import Reference
from artmuscle.io.trajectory import LogStream, log_columns
from artmuscle.units import PA_PER_BAR

#: Period histogram: 1 us bins up to this many, longer periods in the last bin.
PERIOD_BIN_S = 1e-6
PERIOD_BINS = 200_000
#: Ticks per chunk of the tracking-error accumulation (one compiled shape).
CHUNK = 256
LOG_EXTRA_COLUMNS = ("label", "late")


class PeriodHistogram:
    """Tick-to-tick periods in bounded memory (1 us resolution up to 0.2 s)."""

    def __init__(self) -> None:
        # np.full touches every page now: the run's memory does not grow as bins fill
        self.counts = np.full(PERIOD_BINS, 0, dtype=np.int64)
        self.max_s = math.nan
        self._last: float | None = None

    def add(self, start_s: float) -> None:
        """Record a tick that started at ``start_s`` (``perf_counter``), s."""
        if self._last is not None:
            dt = start_s - self._last
            self.counts[min(PERIOD_BINS - 1, max(0, int(dt / PERIOD_BIN_S)))] += 1
            self.max_s = dt if math.isnan(self.max_s) else max(self.max_s, dt)
        self._last = start_s

    def percentile_ms(self, q: float) -> float:
        """The ``q``-th percentile period (bin centre), ms; NaN with fewer than 2 ticks."""
        total = int(self.counts.sum())
        if total == 0:
            return math.nan
        k = int(np.searchsorted(np.cumsum(self.counts), math.ceil(q / 100.0 * total)))
        return (min(k, PERIOD_BINS - 1) + 0.5) * PERIOD_BIN_S * 1e3


class TickRecorder:
    """Per-tick records of a run (see the module docstring).

    Args:
        n_joints, n_muscles: sizes.
        log_path: stream the CSV log here, if given.
        keep: also keep every tick in memory (:meth:`arrays`).
        reference: if given, the RMS tracking error per joint is accumulated.
        flush_s: the log is flushed at least this often, s.
    """

    def __init__(self, n_joints: int, n_muscles: int, *, log_path: str | Path | None = None,
                 keep: bool = True, reference: Reference | None = None,
                 flush_s: float = 1.0) -> None:
        self.n, self.m = n_joints, n_muscles
        self.ticks = 0
        self.late = 0
        self.max_pressure_pa = 0.0
        self.periods = PeriodHistogram()
        self.keep = keep
        self._rows: list[tuple] = []
        self.stream = None if log_path is None else LogStream(
            log_path, log_columns(n_joints, extra=LOG_EXTRA_COLUMNS), flush_s=flush_s)
        self._ref = None if reference is None else jax.jit(jax.vmap(reference))
        self._chunk_t = np.zeros(CHUNK)
        self._chunk_q = np.zeros((CHUNK, n_joints))
        self._chunk_k = 0
        self._sq_err = np.zeros(n_joints)
        if self._ref is not None:  # compile before the loop starts
            jax.block_until_ready(self._ref(jnp.asarray(self._chunk_t)))

    def add(self, start_s: float, t_s: float, q_rad: np.ndarray, dq_rad_s: np.ndarray,
            sent_pa: np.ndarray, label: int, late: bool, frame_age_s: float) -> None:
        """One tick: its start (``perf_counter``) and its row of the log (SI units)."""
        self.ticks += 1
        self.late += int(late)
        self.max_pressure_pa = max(self.max_pressure_pa, float(np.max(sent_pa)))
        self.periods.add(start_s)
        if self.stream is not None:
            self.stream.append([t_s, *q_rad.tolist(), *dq_rad_s.tolist(),
                                *(sent_pa / PA_PER_BAR).tolist()], (label, int(late)))
        if self.keep:
            self._rows.append((t_s, q_rad.copy(), dq_rad_s.copy(), sent_pa.copy(), label,
                               int(late), frame_age_s))
        if self._ref is not None:
            self._chunk_t[self._chunk_k] = t_s
            self._chunk_q[self._chunk_k] = q_rad
            self._chunk_k += 1
            if self._chunk_k == CHUNK:
                self._accumulate()

    def _accumulate(self) -> None:
        k = self._chunk_k
        if k and self._ref is not None:
            q_ref = np.asarray(self._ref(jnp.asarray(self._chunk_t)))[:k]
            self._sq_err += np.sum((q_ref - self._chunk_q[:k]) ** 2, axis=0)
        self._chunk_k = 0

    def tracking_rms_deg(self) -> list[float] | None:
        """RMS tracking error per joint, deg (None without a reference or a tick)."""
        if self._ref is None or self.ticks == 0:
            return None
        self._accumulate()
        return np.degrees(np.sqrt(self._sq_err / self.ticks)).tolist()

    def close(self, summary: dict[str, Any] | None = None) -> str | None:
        """Finish the log (marked complete, with ``summary``); returns its path or None."""
        if self.stream is None:
            return None
        return str(self.stream.close(summary))

    def arrays(self) -> dict[str, np.ndarray]:
        """The kept ticks as arrays (the fields of :class:`~artmuscle.hardware.loop.LoopLog`)."""
        k, n, m = len(self._rows), self.n, self.m
        cols = list(zip(*self._rows, strict=True)) if k else [[]] * 7
        return {"t_s": np.asarray(cols[0], dtype=float).reshape(k),
                "q_rad": np.asarray(cols[1], dtype=float).reshape(k, n),
                "dq_rad_s": np.asarray(cols[2], dtype=float).reshape(k, n),
                "pdes_pa": np.asarray(cols[3], dtype=float).reshape(k, m),
                "label": np.asarray(cols[4], dtype=np.int64).reshape(k),
                "late": np.asarray(cols[5], dtype=np.int8).reshape(k),
                "frame_age_s": np.asarray(cols[6], dtype=float).reshape(k)}
