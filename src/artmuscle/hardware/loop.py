"""The fixed-rate host control loop: sense, estimate, control, guard, send, log.

Every tick ``k`` starts at ``t0 + k P`` (``P`` = the module's period):

1. read every queued frame (duplicates and out-of-order labels are counted and ignored);
   angles from the volts through the per-joint :class:`~artmuscle.hardware.driver.Calibration`,
   velocities by differencing over the label time and a first-order low-pass
   (``dq += a (dq_raw - dq)``, ``a = 1 - exp(-2 pi fc dt)``);
2. call the controller (jitted once, warmed up before the module is initialised) at
   ``t = k P`` with ``x = [q, dq, P_est, 0]``, ``P_est`` being the last pressures sent
   (the module does not measure pressure);
3. safety, in this order: clamp to the arm's pressure bounds; slew-rate limit
   ``|u_k - u_{k-1}| <= rate P``; joint-limit guard (``zero-all``: every word 0, as the lab's
   host code; ``vent-agonist``: vent the muscle that drives the joint past the violated limit,
   the agonist above the upper limit and the antagonist below the lower); watchdog: no frame
   for ``watchdog_periods`` periods -> the safe command (all words 0). Safety commands bypass
   the slew limit; control resumes through it.
4. send the ``11`` words and log the tick.

Deadline accounting: the period statistics are those of the tick start times; a tick whose
command leaves after ``t0 + (k+1) P`` is a missed deadline, and a tick skipped because the loop
fell a whole period behind counts as one too. Ctrl-C (KeyboardInterrupt) and any error leave
the loop through a ``finally`` that sends the safe command. Real-time scheduling
(``SCHED_FIFO``) and CPU pinning are tried when asked and reported, never required.

The log is the shared CSV format (columns ``t_s``, ``q<i>_rad``, ``dq<i>_rad_s``,
``pdes<j>_bar``, ``label``, ``late``) that :mod:`artmuscle.identify` reads; ``pdes`` is what
was sent, ``late`` = 1 when no new frame had arrived since the previous tick.
"""

from __future__ import annotations

import contextlib
import gc
import math
import os
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from artmuscle.control.reference import Reference
from artmuscle.controller import Controller
from artmuscle.errors import InputError, check_range
from artmuscle.hardware.driver import Calibration, ModuleDriver, Sample
from artmuscle.hardware.signals import sigterm_as_interrupt
from artmuscle.model.arm import Arm
from artmuscle.units import PA_PER_BAR

LimitAction = Literal["zero-all", "vent-agonist"]
LIMIT_ACTIONS = ("zero-all", "vent-agonist")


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


@dataclass
class LoopReport:
    """What a run of the loop did (the ``artmuscle run --json`` document).

    Periods in ms; ``safety_events`` counts every trip (rising edge) of the watchdog and of
    the joint-limit guard (per joint), ``safety_events_by_kind`` splits them.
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
        path = Path(path)
        n = self.q_rad.shape[1]
        m = self.pdes_pa.shape[1]
        header = (["t_s"] + [f"q{i}_rad" for i in range(1, n + 1)]
                  + [f"dq{i}_rad_s" for i in range(1, n + 1)]
                  + [f"pdes{j}_bar" for j in range(1, m + 1)] + ["label", "late"])
        floats = np.column_stack([self.t_s, self.q_rad, self.dq_rad_s,
                                  self.pdes_pa / PA_PER_BAR])
        with path.open("w", encoding="utf-8", newline="") as f:
            f.write(",".join(header) + "\n")
            for row, lab, late in zip(floats, self.label, self.late, strict=True):
                f.write(",".join(f"{v:.9g}" for v in row) + f",{int(lab)},{int(late)}\n")
        return path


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


_COMPILED: dict[int, tuple[Controller, Any, Any]] = {}


def compile_controller(controller: Controller, arm: Arm):
    """``(init, step)`` of ``controller``, each jitted once and already compiled.

    The warm-up runs on a synthetic state of the right shape and dtype, so the first real
    tick costs one dispatch, not a compilation. The compiled pair is kept for the same
    controller object, so running it again does not recompile.
    """
    hit = _COMPILED.get(id(controller))
    if hit is not None and hit[0] is controller:
        init, step = hit[1], hit[2]
        if step._cache_size() == 0:  # jax.clear_caches() dropped the program
            _warm_up(init, step, arm)
        return init, step
    init = eqx.filter_jit(controller.init)
    # jax.jit of a closure: the controller's arrays become constants of one compiled
    # program, so a tick pays one small dispatch (eqx.filter_jit re-flattens the module
    # on every call, ~4x slower per tick here).
    step = jax.jit(lambda t, x, cs: controller(t, x, cs))
    _warm_up(init, step, arm)
    if len(_COMPILED) >= 8:
        _COMPILED.pop(next(iter(_COMPILED)))
    _COMPILED[id(controller)] = (controller, init, step)
    return init, step


def _warm_up(init, step, arm: Arm) -> None:
    """Compile ``init`` and ``step`` for the controller state as ``init`` makes it and as a
    step returns it."""
    x = np.zeros(arm.nx)
    cs = init(x)
    for _ in range(2):
        u, cs = step(np.float64(0.0), x, cs)
        jax.block_until_ready(u)


def run_loop(driver: ModuleDriver, arm: Arm, controller: Controller,
             config: LoopConfig | None = None, *, log_path: str | Path | None = None,
             reference: Reference | None = None) -> tuple[LoopReport, LoopLog]:
    """Run the fixed-rate loop on an (uninitialised) driver; see the module docstring.

    Args:
        driver: a :class:`ModuleDriver` whose request matches ``config.period_ms``.
        arm: the arm (pressure bounds, joint limits, sizes).
        controller: any :class:`~artmuscle.controller.Controller` of this arm.
        config: loop settings.
        log_path: where to write the CSV log (also written when interrupted).
        reference: if given, the RMS tracking error per joint is reported.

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
    period_s = cfg.period_ms * 1e-3
    n_ticks = max(1, round(cfg.duration_s / period_s))
    cal = cfg.calibration or Calibration.default(n)
    adc = np.asarray(driver.map.joint_adc)
    lo, hi = (np.asarray(b, dtype=float) for b in arm.pressure_bounds_pa)
    lim = np.asarray(arm.joint_limits_rad, dtype=float)
    lim_lo, lim_hi = lim[:, 0] + cfg.limit_margin_rad, lim[:, 1] - cfg.limit_margin_rad
    du_max = cfg.slew_rate_bar_s * PA_PER_BAR * period_s
    watchdog_s = cfg.watchdog_periods * period_s

    log = LoopLog(t_s=np.zeros(n_ticks), q_rad=np.zeros((n_ticks, n)),
                  dq_rad_s=np.zeros((n_ticks, n)), pdes_pa=np.zeros((n_ticks, m)),
                  label=np.zeros(n_ticks, dtype=np.int64), late=np.zeros(n_ticks, np.int8),
                  frame_age_s=np.zeros(n_ticks))
    tick_starts = np.zeros(n_ticks)
    events: Counter[str] = Counter()
    counts = Counter()
    restore: dict = {}
    rt_text, cpu_text = "off", "not pinned"
    k_done = 0
    missed = 0
    max_p = 0.0
    interrupted = False
    gc_was_enabled = gc.isenabled()
    gc.collect()
    sigterm = sigterm_as_interrupt()
    sigterm.__enter__()
    try:
        init_fn, step_fn = compile_controller(controller, arm)
        first = driver.initialise(cfg.init_timeout_s)  # raises: refuse to start
        q = cal.angles_rad(first.volts[adc])
        dq = np.zeros(n)
        last_label = first.label
        last_frame_s = first.host_time_s
        alpha_per_s = 2.0 * math.pi * cfg.velocity_cutoff_hz
        p_est = np.zeros(m)
        u_prev = np.zeros(m)
        zeros_m = np.zeros(m)
        cs = init_fn(np.concatenate([q, dq, p_est, zeros_m]))
        watchdog_on = False
        limit_on = np.zeros(n, dtype=bool)
        gc.disable()
        # after compiling: a real-time compile would only starve the rest of the machine
        restore, rt_text, cpu_text = apply_realtime(cfg.realtime, cfg.realtime_priority,
                                                    cfg.cpu)

        def ingest(samples: list[Sample]) -> bool:
            nonlocal q, dq, last_label, last_frame_s
            fresh = False
            for s in samples:
                if s.label == last_label:
                    counts["duplicate"] += 1
                    continue
                if s.label < last_label:
                    counts["out_of_order"] += 1
                    continue
                gap = s.label - last_label
                counts["dropped"] += max(0, gap // cfg.period_ms - 1)
                q_new = cal.angles_rad(s.volts[adc])
                dt = gap * 1e-3
                a = 1.0 - math.exp(-alpha_per_s * dt)
                dq = dq + a * ((q_new - q) / dt - dq)
                q = q_new
                last_label = s.label
                last_frame_s = s.host_time_s
                counts["frames"] += 1
                fresh = True
                faulty = s.status is not None and any(s.status)
                counts["fault_frames"] += int(faulty)
            return fresh

        spin_s = min(cfg.spin_us * 1e-6, period_s)
        t0 = time.perf_counter()
        k = 0
        fresh_since_tick = True  # the initialisation reply
        while k < n_ticks:
            target = t0 + k * period_s
            while (left := target - time.perf_counter()) > 0:
                # sleep until spin_s before the tick, then busy-poll (no late wake-up)
                if left <= spin_s or driver.wait(left - spin_s):
                    fresh_since_tick |= ingest(driver.poll())
            start = time.perf_counter()
            behind = int((start - target) // period_s)
            if behind >= 1:  # a whole period late: skip the ticks we cannot make
                missed += behind
                k += behind
                if k >= n_ticks:
                    break
                target = t0 + k * period_s
            fresh_since_tick |= ingest(driver.poll())
            frame_age_s = time.perf_counter() - last_frame_s
            x = np.concatenate([q, dq, p_est, zeros_m])
            u, cs = step_fn(np.float64(k * period_s), x, cs)
            u = np.asarray(u, dtype=float)
            if not np.all(np.isfinite(u)):
                events["nonfinite_command"] += 1
                u = zeros_m.copy()
            u = np.clip(u, lo, hi)
            u = u_prev + np.clip(u - u_prev, -du_max, du_max)
            over, under = q > lim_hi, q < lim_lo
            outside = over | under
            events["joint_limit"] += int(np.sum(outside & ~limit_on))
            limit_on = outside
            wd = frame_age_s > watchdog_s
            events["watchdog"] += int(wd and not watchdog_on)
            watchdog_on = wd
            if wd or (outside.any() and cfg.limit_action == "zero-all"):
                u = zeros_m.copy()
            elif outside.any():
                u = u.copy()
                u[0::2][over] = 0.0
                u[1::2][under] = 0.0
            driver.send_pressures(u)
            u_prev = p_est = u
            if time.perf_counter() > target + period_s:
                missed += 1
            tick_starts[k_done] = start
            log.t_s[k_done] = k * period_s
            log.q_rad[k_done] = q
            log.dq_rad_s[k_done] = dq
            log.pdes_pa[k_done] = u
            log.label[k_done] = last_label
            log.late[k_done] = 0 if fresh_since_tick else 1
            log.frame_age_s[k_done] = frame_age_s
            max_p = max(max_p, float(u.max()))
            fresh_since_tick = False
            k_done += 1
            k += 1
    except KeyboardInterrupt:
        interrupted = True
    finally:
        driver.send_safe(cfg.safe_repeats)
        sigterm.__exit__(None, None, None)
        if gc_was_enabled:
            gc.enable()
        restore_scheduling(restore)

    log = LoopLog(log.t_s[:k_done], log.q_rad[:k_done], log.dq_rad_s[:k_done],
                  log.pdes_pa[:k_done], log.label[:k_done], log.late[:k_done],
                  log.frame_age_s[:k_done])
    periods_ms = np.diff(tick_starts[:k_done]) * 1e3
    pct = (np.percentile(periods_ms, [50, 99]) if periods_ms.size
           else np.array([math.nan, math.nan]))
    rms = None
    if reference is not None and k_done:
        q_ref = np.asarray(jax.vmap(reference)(jnp.asarray(log.t_s)))
        rms = np.degrees(np.sqrt(np.mean((q_ref - log.q_rad) ** 2, axis=0))).tolist()
    written = None
    if log_path is not None:
        written = str(log.write_csv(log_path))
    by_kind = {k: int(v) for k, v in events.items() if v}
    report = LoopReport(
        ticks=k_done, missed_deadlines=missed,
        period_p50_ms=float(pct[0]), period_p99_ms=float(pct[1]),
        period_max_ms=float(periods_ms.max()) if periods_ms.size else math.nan,
        late_frames=int(log.late.sum()), safety_events=int(sum(by_kind.values())),
        max_pressure_bar=max_p / PA_PER_BAR, safety_events_by_kind=by_kind,
        frames_received=counts["frames"], duplicate_frames=counts["duplicate"],
        out_of_order_frames=counts["out_of_order"], dropped_frames=counts["dropped"],
        protocol_errors=driver.stats.protocol_errors, socket_errors=driver.stats.socket_errors,
        module_fault_frames=counts["fault_frames"], interrupted=interrupted,
        period_ms=cfg.period_ms, duration_s=k_done * period_s, realtime=rt_text,
        cpu=cpu_text, tracking_rms_error_deg=rms, log=written)
    return report, log
