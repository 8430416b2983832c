"""The fixed-rate host control loop: sense, estimate, control, guard, send, log.

Every tick ``k`` starts at ``t0 + k P`` (``P`` = the module's period):

1. read every queued frame (:class:`~artmuscle.hardware.feedback.FeedbackTracker`:
   duplicates, out-of-order and implausible labels are counted and ignored, labels compare
   modulo 2^32 and a rebooted module is followed); angles from the volts through the
   per-joint :class:`~artmuscle.hardware.driver.Calibration`, velocities by differencing
   over the label time and a first-order low-pass;
2. call the controller (jitted once, warmed up before the module is initialised) at
   ``t = k P`` with ``x = [q, dq, P_est, 0]``, ``P_est`` being the last pressures sent
   (the module does not measure pressure);
3. safety, :func:`~artmuscle.hardware.safety.safety_step` (a pure function): clamp, slew
   limit, joint-limit guard, watchdog, module fault bits (a fault vents at once and ends
   the run unless its bit is ridden through);
4. send the ``11`` words and log the tick: the pressure the words encode (after rounding
   and saturation), streamed to disk (:class:`~artmuscle.hardware.recorder.TickRecorder`).

Deadline accounting: the period statistics are those of the tick start times; a tick whose
command leaves after ``t0 + (k+1) P`` is a missed deadline, and a tick skipped because the loop
fell a whole period behind counts as one too. Ctrl-C, SIGTERM, SIGHUP, SIGQUIT and any error
leave the loop through a ``finally`` that sends the safe command and finishes the log.
Lockstep (``LoopConfig.lockstep``, ``run --lockstep``) [a test mode]: a tick starts when a
fresh frame has arrived instead of at ``t0 + k P`` (the first on the initialisation reply),
never skips, and always sends the controller's command (a tick over budget is only counted);
with a lockstep module (:mod:`~artmuscle.hardware.module_sim`) the run is the simulation's
closed loop whatever the load. ``missed_deadlines`` then counts ticks whose own work took
longer than a period; no fresh frame within ``init_timeout_s`` ends the run (``no_feedback``).
Real-time scheduling (``SCHED_FIFO``) and CPU pinning are tried when asked and reported,
never required. A run that never received a frame after the initialisation reply, or that
a module fault stopped, reports ``ok: false``.

The log is the shared CSV format (:func:`~artmuscle.io.trajectory.log_columns` with
``label`` and ``late``) that :mod:`artmuscle.identify` reads; ``pdes`` is what was sent,
``late`` = 1 when no new frame had arrived since the previous tick.
"""

from __future__ import annotations

import contextlib
import gc
import os
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import jax
import numpy as np

from artmuscle.control.reference import Reference
from artmuscle.controller import Controller, compile_controller
from artmuscle.errors import InputError, check_range
from artmuscle.hardware.driver import Calibration, ModuleDriver
from artmuscle.hardware.feedback import FeedbackTracker
from artmuscle.hardware.recorder import LOG_EXTRA_COLUMNS, TickRecorder
from artmuscle.hardware.safety import (
    LIMIT_ACTIONS,
    LimitAction,
    SafetyLimits,
    SafetyState,
    ride_through_mask,
    safety_step,
)
from artmuscle.hardware.signals import SignalGuard, fatal_signals_as_interrupt
from artmuscle.io.codec import WORD_MAX, pressure_from_word
from artmuscle.io.trajectory import LogStream, is_complete_log, log_columns
from artmuscle.model.arm import Arm
from artmuscle.units import PA_PER_BAR

#: The largest pressure a command word encodes (65535 = 5 bar), Pa.
WORD_MAX_PA = float(pressure_from_word(WORD_MAX))
__all__ = ["LIMIT_ACTIONS", "LimitAction", "LoopConfig", "LoopLog", "LoopReport",
           "compile_controller", "run_loop", "safety_limits"]


@dataclass(frozen=True)
class LoopConfig:
    """Settings of :func:`run_loop`.

    Attributes:
        period_ms: loop and module period, ms (1..65535).
        duration_s: how long to run, s.
        slew_rate_bar_s: largest change of a desired pressure, bar/s.
        limit_action: ``"zero-all"`` or ``"vent-agonist"`` (see the module docstring).
        limit_margin_rad: the guard trips this far inside the joint limits, rad.
        watchdog_periods: periods without a frame before the safe command.
        velocity_cutoff_hz: low-pass cutoff of the velocity estimate, Hz.
        safe_repeats: how many times the final safe command is sent (UDP may drop one).
        realtime: try ``SCHED_FIFO`` at ``realtime_priority``.
        cpu: pin the process (every thread, JAX's workers included) to this CPU, if given.
        init_timeout_s: how long to wait for a fresh initialisation reply, s.
        spin_us: the last this many microseconds before a tick are spent polling the socket
            in a busy loop instead of sleeping in ``select`` (whose wake-up is late by up to
            a few hundred microseconds on a loaded or virtual machine); 0 = always sleep.
        calibration: volts -> angle per joint (default 2.5 V at 0, 1 rad/V).
        ride_through: names of the module status bits that do not stop the run
            (:data:`~artmuscle.hardware.safety.FAULT_BITS`: fault, no-supply, open-loop).
        log_flush_s: the streamed log is flushed at least this often, s (0..1].
        tick_budget_ms: with a fallback controller, a tick whose command is not ready this
            long after the tick started sends the fallback's command instead (and is
            counted, ``ticks_over_budget``), ms (default 0.8 periods).
        lockstep: tick on each fresh frame, never skip, never fall back (module docstring).
    """

    period_ms: int = 1
    duration_s: float = 10.0
    slew_rate_bar_s: float = 100.0
    limit_action: LimitAction = "zero-all"
    limit_margin_rad: float = 0.0
    watchdog_periods: float = 3.0
    velocity_cutoff_hz: float = 25.0
    safe_repeats: int = 3
    realtime: bool = False
    realtime_priority: int = 10
    cpu: int | None = None
    init_timeout_s: float = 2.0
    spin_us: float = 300.0
    calibration: Calibration | None = None
    ride_through: tuple[str, ...] = ()
    log_flush_s: float = 1.0
    tick_budget_ms: float | None = None
    lockstep: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.period_ms, bool) or not isinstance(self.period_ms, int):
            raise InputError(f"--period-ms must be an integer in [1, 65535]; "
                             f"got {self.period_ms!r}")
        check_range("--period-ms", self.period_ms, 1, 65535, unit="ms")
        check_range("--duration-s", self.duration_s, 0.0, 1e6, low_open=True, unit="s")
        check_range("--slew-bar-s", self.slew_rate_bar_s, 0.0, None, low_open=True,
                    unit="bar/s")
        if self.limit_action not in LIMIT_ACTIONS:
            raise InputError(f"--limit-action must be one of {', '.join(LIMIT_ACTIONS)}; "
                             f"got {self.limit_action!r}")
        check_range("limit_margin_rad", self.limit_margin_rad, 0.0, 1.0, unit="rad")
        check_range("watchdog_periods", self.watchdog_periods, 1.0, 1000.0)
        check_range("velocity_cutoff_hz", self.velocity_cutoff_hz, 0.0, None, low_open=True)
        check_range("init_timeout_s", self.init_timeout_s, 0.0, 600.0, low_open=True)
        check_range("--spin-us", self.spin_us, 0.0, 1e6, unit="us")
        check_range("log_flush_s", self.log_flush_s, 0.0, 1.0, low_open=True, unit="s")
        ride_through_mask(self.ride_through)  # names checked here
        if self.tick_budget_ms is not None:
            check_range("--tick-budget-ms", self.tick_budget_ms, 0.0, float(self.period_ms),
                        low_open=True, unit="ms")

    @property
    def budget_s(self) -> float:
        """The tick budget of a controller with a fallback, s."""
        ms = 0.8 * self.period_ms if self.tick_budget_ms is None else self.tick_budget_ms
        return 1e-3 * ms


@dataclass
class LoopReport:
    """What a run of the loop did (the ``artmuscle run --json`` document).

    Periods in ms; ``safety_events`` counts every trip (rising edge) of the watchdog, of
    the joint-limit guard (per joint) and of the module-fault guard, ``safety_events_by_kind``
    splits them. ``ok`` is False (``artmuscle run`` exits 1) when ``stop_reason`` is
    ``"module_fault"`` or ``"no_feedback"``; ``max_pressure_bar`` and the log hold the
    pressure the words sent encode.
    """

    ticks: int
    missed_deadlines: int
    period_p50_ms: float
    period_p99_ms: float
    period_max_ms: float
    late_frames: int
    safety_events: int
    max_pressure_bar: float
    safety_events_by_kind: dict[str, int] = field(default_factory=dict)
    frames_received: int = 0
    duplicate_frames: int = 0
    out_of_order_frames: int = 0
    dropped_frames: int = 0
    protocol_errors: int = 0
    socket_errors: int = 0
    module_fault_frames: int = 0
    interrupted: bool = False
    period_ms: int = 1
    duration_s: float = 0.0
    realtime: str = "off"
    cpu: str = "not pinned"
    tracking_rms_error_deg: list[float] | None = None
    log: str | None = None
    ok: bool = True
    stop_reason: str = "completed"
    label_jumps: int = 0
    module_resyncs: int = 0
    log_complete: bool | None = None
    ticks_over_budget: int = 0
    mean_tick_ms: float = 0.0
    p99_tick_ms: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class LoopLog:
    """Per-tick arrays of a run.

    Times ``(K,)`` s, ``q``/``dq`` ``(K, n)`` rad and rad/s, ``pdes`` ``(K, 2n)`` Pa (sent),
    frame labels ``(K,)`` ms, late flags ``(K,)`` and the age of the newest frame when the
    tick decided ``(K,)`` s (what the watchdog compares; not written to the CSV).
    """

    t_s: np.ndarray
    q_rad: np.ndarray
    dq_rad_s: np.ndarray
    pdes_pa: np.ndarray
    label: np.ndarray
    late: np.ndarray
    frame_age_s: np.ndarray

    def write_csv(self, path: str | Path) -> Path:
        """Write the shared log format (one header row, comma-separated, no index)."""
        floats = np.column_stack([self.t_s, self.q_rad, self.dq_rad_s,
                                  self.pdes_pa / PA_PER_BAR])
        with LogStream(path, log_columns(self.q_rad.shape[1], extra=LOG_EXTRA_COLUMNS),
                       max_rows=4096) as stream:
            for row, lab, late in zip(floats, self.label, self.late, strict=True):
                stream.append(row, (lab, late))
        return Path(path)


def _thread_ids() -> list[int]:
    """Every thread of this process (JAX runs computations on its own worker threads, and
    the loop waits for them): ``[0]`` (the caller) where ``/proc`` is not there."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def apply_realtime(realtime: bool, priority: int, cpu: int | None) -> tuple[dict, str, str]:
    """Try real-time scheduling / CPU pinning for every thread of the process.

    Pinning all threads, not only the caller, keeps JAX's worker threads (which run each
    tick's computation while the loop waits) off the CPUs where other processes run.
    Returns ``(restore, realtime_text, cpu_text)``; pass ``restore`` to
    :func:`restore_scheduling`. Failures are reported in the texts, never raised.
    """
    restore: dict = {}
    rt_text, cpu_text = "off", "not pinned"
    tids = _thread_ids()
    if cpu is not None:
        affinities = {}
        try:
            for tid in tids:
                affinities[tid] = os.sched_getaffinity(tid)
                os.sched_setaffinity(tid, {int(cpu)})
            cpu_text = f"pinned to CPU {int(cpu)} ({len(tids)} threads)"
        except (OSError, AttributeError, ValueError) as e:
            cpu_text = f"unavailable ({type(e).__name__}: {e})"
        restore["affinities"] = affinities
    if realtime:
        policies = {}
        try:
            for tid in tids:
                policies[tid] = (os.sched_getscheduler(tid), os.sched_getparam(tid))
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
            rt_text = f"SCHED_FIFO priority {int(priority)} ({len(tids)} threads)"
        except (OSError, AttributeError, ValueError) as e:
            rt_text = f"unavailable ({type(e).__name__}: {e})"
        restore["policies"] = policies
    return restore, rt_text, cpu_text


def restore_scheduling(restore: dict) -> None:
    """Undo :func:`apply_realtime` (best effort)."""
    for tid, (policy, param) in restore.get("policies", {}).items():
        with contextlib.suppress(OSError, AttributeError):
            os.sched_setscheduler(tid, policy, param)
    for tid, cpus in restore.get("affinities", {}).items():
        with contextlib.suppress(OSError, AttributeError):
            os.sched_setaffinity(tid, cpus)


def safety_limits(arm: Arm, cfg: LoopConfig) -> SafetyLimits:
    """The :class:`SafetyLimits` of a run: the arm's pressure bounds (within what a command
    word can encode), the joint limits less the margin, the slew per period, the watchdog."""
    period_s = cfg.period_ms * 1e-3
    lo, hi = (np.asarray(b, dtype=float) for b in arm.pressure_bounds_pa)
    lim = np.asarray(arm.joint_limits_rad, dtype=float)
    return SafetyLimits(
        p_lo_pa=np.minimum(lo, WORD_MAX_PA), p_hi_pa=np.minimum(hi, WORD_MAX_PA),
        du_max_pa=cfg.slew_rate_bar_s * PA_PER_BAR * period_s,
        q_lo_rad=lim[:, 0] + cfg.limit_margin_rad, q_hi_rad=lim[:, 1] - cfg.limit_margin_rad,
        watchdog_s=cfg.watchdog_periods * period_s, limit_action=cfg.limit_action,
        ride_through=ride_through_mask(cfg.ride_through))


@dataclass
class _Run:
    """The mutable state of one run (what the tick function reads and writes)."""

    driver: ModuleDriver
    cfg: LoopConfig
    limits: SafetyLimits
    rec: TickRecorder
    events: Counter = field(default_factory=Counter)
    missed: int = 0
    stop_reason: str = "completed"
    interrupted: bool = False
    fb: FeedbackTracker | None = None
    log_written: str | None = None
    fallback: Any = None  # (step, state) of the fallback controller, or None
    over_budget: int = 0
    tick_s: list[float] = field(default_factory=list)


def _decide(run: _Run, step_fn, cs, t_s: float, x: np.ndarray, start: float):
    """The controller's command and next state at ``t_s``; with a fallback, a command not
    ready within the budget after ``start`` is replaced by the fallback's (counted). The
    controller's time (call to result) is recorded for ``mean_tick_ms``/``p99_tick_ms``."""
    t_call = time.perf_counter()
    u, cs = step_fn(np.float64(t_s), x, cs)
    if run.fallback is not None and run.cfg.lockstep:
        jax.block_until_ready(u)
        run.tick_s.append(time.perf_counter() - t_call)
        run.over_budget += int(time.perf_counter() > start + run.cfg.budget_s)
        return u, cs
    if run.fallback is not None:
        deadline = start + run.cfg.budget_s
        while not u.is_ready() and time.perf_counter() < deadline:
            time.sleep(0)
        if not u.is_ready() or time.perf_counter() > deadline:
            fb_step, fb_cs = run.fallback
            run.over_budget += 1
            jax.block_until_ready(u)
            run.tick_s.append(time.perf_counter() - t_call)
            return fb_step(np.float64(t_s), x, fb_cs)[0], cs
    jax.block_until_ready(u)
    run.tick_s.append(time.perf_counter() - t_call)
    return u, cs


def _tick_loop(run: _Run, step_fn, cs, n_ticks: int, m: int, signals: SignalGuard) -> None:
    """The fixed-rate ticks (timing, I/O and logging; the decisions are :func:`safety_step`);
    ``signals`` defers a fatal signal over each tick's record."""
    cfg, driver, fb, rec = run.cfg, run.driver, run.fb, run.rec
    assert fb is not None
    period_s = cfg.period_ms * 1e-3
    spin_s = min(cfg.spin_us * 1e-6, period_s)
    zeros_m = np.zeros(m)
    p_est = np.zeros(m)
    state = SafetyState.initial(len(fb.q), m)
    t0 = time.perf_counter()
    k = 0
    fresh_since_tick = True  # the initialisation reply
    while k < n_ticks:
        if cfg.lockstep:
            if not (fresh_since_tick or _await_frame(driver, fb, cfg.init_timeout_s)):
                run.stop_reason = "no_feedback"
                return
            fresh_since_tick, t0 = True, time.perf_counter() - k * period_s
        target = t0 + k * period_s
        while (left := target - time.perf_counter()) > 0:
            # sleep until spin_s before the tick, then busy-poll (no late wake-up)
            if left <= spin_s or driver.wait(left - spin_s):
                fresh_since_tick |= fb.ingest(driver.poll())
        start = time.perf_counter()
        behind = int((start - target) // period_s)
        if behind >= 1:  # a whole period late: skip the ticks we cannot make
            run.missed += behind
            k += behind
            if k >= n_ticks:
                break
            target = t0 + k * period_s
        fresh_since_tick |= fb.ingest(driver.poll())
        frame_age_s = time.perf_counter() - fb.last_frame_s
        x = np.concatenate([fb.q, fb.dq, p_est, zeros_m])
        u, cs = _decide(run, step_fn, cs, k * period_s, x, start)
        out = safety_step(run.limits, state, np.asarray(u, dtype=float), fb.q, frame_age_s,
                          driver.last_status)
        state = out.state
        run.events.update(out.events)
        with signals.deferred():  # an interrupt never splits a sent command from its row
            p_est = driver.pressures_of(driver.send_pressures(out.u_pa))
            if time.perf_counter() > target + period_s:
                run.missed += 1
            rec.add(start, k * period_s, fb.q, fb.dq, p_est, fb.last_label,
                    not fresh_since_tick, frame_age_s)
        fresh_since_tick = False
        k += 1
        if out.stop:
            run.stop_reason = "module_fault"
            return


def _await_frame(driver: ModuleDriver, fb: FeedbackTracker, timeout_s: float) -> bool:
    """Lockstep: poll until a fresh frame is accepted (True) or ``timeout_s`` passes."""
    t_end = time.perf_counter() + timeout_s
    while (left := t_end - time.perf_counter()) > 0:
        if driver.wait(left) and fb.ingest(driver.poll()):
            return True
    return False


def run_loop(driver: ModuleDriver, arm: Arm, controller: Controller,
             config: LoopConfig | None = None, *, log_path: str | Path | None = None,
             reference: Reference | None = None, keep_log: bool = True,
             fallback: Controller | None = None) -> tuple[LoopReport, LoopLog]:
    """Run the fixed-rate loop on an (uninitialised) driver; see the module docstring.

    Args:
        driver: a :class:`ModuleDriver` whose request matches ``config.period_ms``.
        arm: the arm (pressure bounds, joint limits, sizes).
        controller: any :class:`~artmuscle.controller.Controller` of this arm.
        config: loop settings.
        log_path: stream the CSV log here (flushed at least every ``log_flush_s``; marked
            complete by its sidecar when the run ends, however it ends).
        reference: if given, the RMS tracking error per joint is reported.
        keep_log: keep every tick in memory for the returned :class:`LoopLog` (off: the
            log is empty and memory stays bounded whatever the duration).
        fallback: a controller whose command a tick over its budget sends instead
            (``config.budget_s``; e.g. the plan an MPC re-plans around), or None.

    Returns:
        ``(report, log)``.

    Raises:
        ProtocolError: no fresh initialisation reply (the loop does not start).
        InputError: the driver's period differs from ``config.period_ms``.
    """
    cfg = config or LoopConfig()
    if driver.request.period_ms != cfg.period_ms:
        raise InputError(f"driver period {driver.request.period_ms} ms differs from "
                         f"--period-ms {cfg.period_ms}")
    n, m = arm.n_joints, arm.n_muscles
    n_ticks = max(1, round(cfg.duration_s / (cfg.period_ms * 1e-3)))
    run = _Run(driver, cfg, safety_limits(arm, cfg), TickRecorder(
        n, m, log_path=log_path, keep=keep_log, reference=reference, flush_s=cfg.log_flush_s))
    restore: dict = {}
    rt_text, cpu_text = "off", "not pinned"
    gc_was_enabled = gc.isenabled()
    gc.collect()
    with fatal_signals_as_interrupt() as signals:
        try:
            init_fn, step_fn = compile_controller(controller, arm.nx)
            if fallback is not None:
                fb_init, fb_step = compile_controller(fallback, arm.nx)
                run.fallback = (fb_step, fb_init(np.zeros(arm.nx)))
            first = driver.initialise(cfg.init_timeout_s)  # raises: refuse to start
            run.fb = FeedbackTracker(first, cfg.calibration or Calibration.default(n),
                                     np.asarray(driver.map.joint_adc), cfg.period_ms,
                                     cfg.velocity_cutoff_hz)
            cs = init_fn(np.concatenate([run.fb.q, run.fb.dq, np.zeros(2 * m)]))
            gc.disable()
            # after compiling: a real-time compile would only starve the rest of the machine
            restore, rt_text, cpu_text = apply_realtime(cfg.realtime, cfg.realtime_priority,
                                                        cfg.cpu)
            _tick_loop(run, step_fn, cs, n_ticks, m, signals)
        except KeyboardInterrupt:
            run.interrupted = True
            run.stop_reason = "interrupted"
        except Exception:
            run.stop_reason = "error"
            raise
        finally:
            signals.hold()  # a signal now must not cut the vent or the log
            driver.send_safe(cfg.safe_repeats)
            if gc_was_enabled:
                gc.enable()
            restore_scheduling(restore)
            _finish(run)
    return _report(run, rt_text, cpu_text), LoopLog(**run.rec.arrays())


def _finish(run: _Run) -> None:
    """Judge the run (no feedback ever: a failure) and close its log with a summary."""
    frames = run.fb.counts["frames"] if run.fb is not None else 0
    if (run.fb is not None and frames == 0
            and run.rec.ticks > run.cfg.watchdog_periods + 1 and not run.interrupted):
        run.stop_reason = "no_feedback"
    run.log_written = run.rec.close({"ticks": run.rec.ticks, "stop_reason": run.stop_reason,
                                     "frames_received": frames})


def _report(run: _Run, rt_text: str, cpu_text: str) -> LoopReport:
    rec, counts = run.rec, (run.fb.counts if run.fb is not None else Counter())
    by_kind = {k: int(v) for k, v in run.events.items() if v}
    path = run.log_written
    return LoopReport(
        ticks=rec.ticks, missed_deadlines=run.missed,
        period_p50_ms=rec.periods.percentile_ms(50), period_p99_ms=rec.periods.percentile_ms(99),
        period_max_ms=rec.periods.max_s * 1e3, late_frames=rec.late,
        safety_events=int(sum(by_kind.values())), max_pressure_bar=rec.max_pressure_pa / PA_PER_BAR,
        safety_events_by_kind=by_kind, frames_received=counts["frames"],
        duplicate_frames=counts["duplicate"], out_of_order_frames=counts["out_of_order"],
        dropped_frames=counts["dropped"], protocol_errors=run.driver.stats.protocol_errors,
        socket_errors=run.driver.stats.socket_errors, module_fault_frames=counts["fault_frames"],
        interrupted=run.interrupted, period_ms=run.cfg.period_ms,
        duration_s=rec.ticks * run.cfg.period_ms * 1e-3, realtime=rt_text, cpu=cpu_text,
        tracking_rms_error_deg=rec.tracking_rms_deg(), log=path,
        ok=run.stop_reason not in ("module_fault", "no_feedback"), stop_reason=run.stop_reason,
        label_jumps=counts["label_jumps"], module_resyncs=counts["resyncs"],
        log_complete=None if path is None else is_complete_log(path),
        ticks_over_budget=run.over_budget,
        mean_tick_ms=float(np.mean(run.tick_s) * 1e3) if run.tick_s else 0.0,
        p99_tick_ms=float(np.percentile(run.tick_s, 99) * 1e3) if run.tick_s else 0.0)
