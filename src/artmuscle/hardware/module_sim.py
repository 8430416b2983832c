"""A simulated I/O module: the CompactRIO's UDP protocol in front of the arm model.

The module waits for an initialisation (``00``), then every sampling period sends ``aaaa``
(N potentiometer volts), ``bbbb`` (M encoder counts, if M > 0) and ``cccc`` (status, if error
words were asked for) to the address that initialised it; the label counts milliseconds since
that initialisation (frame ``k`` carries ``k * period_ms``). ``11`` command words are applied
through the valve model, ``Pdes = pressure_from_word(word)`` (held until the next ``11``).

Physics runs in real time: the arm is advanced by fixed RK4 steps of ``internal_dt_s``
(default 1 ms) up to the wall clock whenever a frame is due or a command arrives, so the
command is a true zero-order hold. The stepping function is jitted once per module.

Lockstep (``lockstep=True``, ``device serve --lockstep``) [a test mode, not the lab's module]:
the physics follows the host's commands instead of the wall clock. The initialisation reply
is frame 0 (the state at ``t = 0``); each ``11`` command is held for exactly one period of the
host's request and the frame of the state at the end of it is sent at once (label ``k
period_ms``). A loaded machine then changes no sample: the closed loop is the simulation's
(measure at the tick, zero-order hold for one period), whatever the scheduling.

Sensors [choice, configurable]: potentiometer ``V = volts_at_zero + volts_per_rad q``
(default ``2.5 + q``, saturated at +-10 V), encoder ``counts = round(counts_per_rad (q - q_ref))``
with ``q_ref`` the angle at the last counter enable (0 initially); ``22`` with 1 resets and
holds the counters at 0, ``22`` with 0 re-enables them.

Host silence [the simulated module's watchdog]: with no datagram from the host it serves for
``host_timeout_s`` (default :data:`HOST_TIMEOUT_PERIODS` periods, at least
:data:`HOST_TIMEOUT_MIN_S`), the module vents every muscle (``Pdes = 0``), stops streaming and
forgets the host, as a real module's watchdog must (a host killed by SIGKILL can send
nothing). One peer at a time: the address that initialised the module is served until it is
silent past that timeout; datagrams from any other address are ignored and counted
(``stats.foreign_datagrams``), and so is a command from an address that never initialised.

Fault injection (:class:`Faults`): each outgoing datagram can be dropped, delayed, duplicated
or held back past the next period's frames (reorder), and the ``cccc`` status bytes can carry
error bits. Malformed incoming datagrams are counted and ignored, never fatal.
"""

from __future__ import annotations

import heapq
import math
import select
import socket
import threading
import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from artmuscle.errors import InputError, ProtocolError, check_range
from artmuscle.hardware import protocol as proto
from artmuscle.hardware.module_plant import make_advance, make_measure, true_state
from artmuscle.hardware.signals import fatal_signals_as_interrupt
from artmuscle.io.codec import pressure_from_word
from artmuscle.model.arm import Arm
from artmuscle.simulate import Plant

#: Default host-silence timeout, in periods of the host's request ...
HOST_TIMEOUT_PERIODS = 5.0
#: ... and never shorter than this, s (the host loop may stall for tens of ms on a VM).
HOST_TIMEOUT_MIN_S = 0.05


@dataclass(frozen=True)
class Faults:
    """Faults injected on the module -> host datagrams.

    Attributes:
        drop_rate: probability that a datagram is not sent, 0..1.
        delay_ms: extra latency of a delayed datagram, ms (>= 0).
        delay_rate: probability that a datagram is delayed by ``delay_ms`` (default all).
        duplicate_rate: probability that a datagram is sent twice, 0..1.
        reorder_rate: probability that a datagram is held back until after the next
            period's datagrams, 0..1.
        error_status: the four ``cccc`` status bytes to report (bits 0-5 only).
        seed: seed of the fault random generator.
    """

    drop_rate: float = 0.0
    delay_ms: float = 0.0
    delay_rate: float = 1.0
    duplicate_rate: float = 0.0
    reorder_rate: float = 0.0
    error_status: tuple[int, int, int, int] = (0, 0, 0, 0)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("drop_rate", "delay_rate", "duplicate_rate", "reorder_rate"):
            check_range(f"--{name.replace('_', '-')}", getattr(self, name), 0.0, 1.0)
        check_range("--delay-ms", self.delay_ms, 0.0, 10_000.0, unit="ms")
        if len(self.error_status) != 4 or any(
                not 0 <= int(s) <= 0x3F for s in self.error_status):
            raise InputError(f"error_status must be 4 bytes with only bits 0-5 set "
                             f"(0..63 each); got {self.error_status!r}")


@dataclass(frozen=True)
class Sensors:
    """Sensor model of the simulated module [choice, configurable].

    Attributes:
        volts_at_zero: potentiometer volts at ``q = 0`` (scalar or per joint), V.
        volts_per_rad: potentiometer gain (scalar or per joint), V/rad.
        counts_per_rad: encoder resolution, counts/rad.
    """

    volts_at_zero: float | tuple[float, ...] = 2.5
    volts_per_rad: float | tuple[float, ...] = 1.0
    counts_per_rad: float = 1000.0


@dataclass
class ModuleStats:
    """Counters of a running simulated module (read them from any thread)."""

    datagrams_received: int = 0
    protocol_errors: int = 0
    inits: int = 0
    commands: int = 0
    frames_sent: int = 0
    datagrams_sent: int = 0
    datagrams_dropped: int = 0
    last_error: str = ""
    foreign_datagrams: int = 0
    host_timeouts: int = 0
    last_words: tuple[int, ...] = field(default_factory=lambda: (0,) * proto.N_WORDS)


class SimulatedModule:
    """The arm's I/O module on UDP, backed by the arm model in real time.

    Args:
        arm: the simulated arm.
        host, port: address to bind (port 0 picks a free port; see :attr:`address`).
        channel_map: joint/muscle to channel wiring (default :meth:`ChannelMap.default`).
        sensors: sensor model.
        faults: fault injection.
        byte_order: ``"little"`` (lab) or ``"big"``.
        internal_dt_s: RK4 step of the physics, s.
        x0: initial arm state ``(nx,)`` (default: at rest, ``q = 0``, no pressure).
        plant: the :class:`~artmuscle.simulate.Plant` served (default the arm model itself,
            exact sensors; see :func:`parse_plant`), started at ``plant.initial_state(x0)``;
            its :meth:`~artmuscle.simulate.Plant.measure` gives the angles the sensors read,
            with a fresh key per frame from ``sensor_seed``. ``internal_dt_s`` must be its step.
        sensor_seed: seed of the served plant's sensor noise.
        max_catch_up_s: at most this much simulated time is integrated per wake-up (if the
            process was suspended longer, the arm skips ahead in time), s.
        host_timeout_s: vent and forget the host after this long without a datagram from
            it, s (default: :data:`HOST_TIMEOUT_PERIODS` periods of the host's request, at
            least :data:`HOST_TIMEOUT_MIN_S`).
        lockstep: one period of physics and one frame per command (module docstring).

    Use :meth:`start` / :meth:`stop` (a background thread) or :meth:`serve_forever`.
    """

    def __init__(self, arm: Arm, host: str = "127.0.0.1", port: int = 5005, *,
                 channel_map: proto.ChannelMap | None = None, sensors: Sensors | None = None,
                 faults: Faults | None = None, byte_order: proto.ByteOrder = "little",
                 internal_dt_s: float = 1e-3, x0: np.ndarray | None = None,
                 max_catch_up_s: float = 0.5, host_timeout_s: float | None = None,
                 plant: Plant | None = None, sensor_seed: int = 0,
                 lockstep: bool = False) -> None:
        check_range("--port", port, 0, 65535)
        if host_timeout_s is not None:
            check_range("--host-timeout-s", host_timeout_s, 0.0, 3600.0, low_open=True,
                        unit="s")
        self.host_timeout_s = host_timeout_s
        check_range("internal_dt_s", internal_dt_s, 0.0, 0.01, low_open=True, unit="s")
        proto.encode(proto.CounterReset(0), byte_order)  # validates byte_order
        self.arm = arm
        self.map = channel_map or proto.ChannelMap.default(arm.n_joints)
        if self.map.n_joints != arm.n_joints:
            raise InputError(f"channel_map describes {self.map.n_joints} joints; the arm has "
                             f"{arm.n_joints}")
        self.sensors = sensors or Sensors()
        self.faults = faults or Faults()
        self.byte_order = byte_order
        self.dt_s = float(internal_dt_s)
        self.lockstep = bool(lockstep)
        self.max_catch_up_steps = max(1, int(max_catch_up_s / self.dt_s))
        n = arm.n_joints
        self._v0 = np.broadcast_to(np.asarray(self.sensors.volts_at_zero, float), (n,)).copy()
        self._vg = np.broadcast_to(np.asarray(self.sensors.volts_per_rad, float), (n,)).copy()
        self._advance = make_advance(arm, self.dt_s, plant)
        self._measure = None if plant is None else make_measure(arm, plant)
        self._sensor_key = jax.random.PRNGKey(int(sensor_seed))
        x_init = arm.make_state(jnp.zeros(n)) if x0 is None else jnp.asarray(x0, float)
        if x_init.shape != (arm.nx,):
            raise InputError(f"x0 must have shape ({arm.nx},); got {tuple(x_init.shape)}")
        self._x = x_init if plant is None else plant.initial_state(x_init)
        self._pdes = jnp.zeros(arm.n_muscles)
        self._rng = np.random.default_rng(self.faults.seed)
        self._lock = threading.Lock()
        self.stats = ModuleStats()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, int(port)))
        except OSError as e:
            self._sock.close()
            raise InputError(f"--host/--port {host}:{port}: cannot bind ({e.strerror})") from None
        self._sock.setblocking(False)
        self._stop = threading.Event()
        self._release = threading.Event()
        self._thread: threading.Thread | None = None
        # streaming state
        self._dest: tuple[str, int] | None = None
        self._init: proto.InitRequest | None = None
        self._t_init = 0.0
        self._t_heard = 0.0
        self._frame_k = 0
        self._queue: list[tuple[float, int, bytes]] = []
        self._seq = 0
        self._t_clock0 = time.perf_counter()
        self._steps_done = 0
        self._counters_held = False
        self._q_ref = np.zeros(n)
        self.digital_output = 0

    # ------------------------------------------------------------------ public
    @property
    def address(self) -> tuple[str, int]:
        """The bound ``(host, port)``."""
        return self._sock.getsockname()[:2]

    def joint_angles_rad(self) -> np.ndarray:
        """Current simulated joint angles ``(n,)``, rad."""
        with self._lock:
            return true_state(self.arm, self._x)[: self.arm.n_joints].copy()

    def state(self) -> np.ndarray:
        """Current simulated state ``(nx,)`` (the nominal layout ``[q, dq, P, dP]``)."""
        with self._lock:
            return true_state(self.arm, self._x).copy()

    def desired_pressures_pa(self) -> np.ndarray:
        """The command being applied ``(2n,)``, Pa."""
        with self._lock:
            return np.asarray(self._pdes).copy()

    def set_error_status(self, status: tuple[int, int, int, int]) -> None:
        """Raise (or clear) error bits in the ``cccc`` frames from now on."""
        f = self.faults
        self.faults = Faults(f.drop_rate, f.delay_ms, f.delay_rate, f.duplicate_rate,
                             f.reorder_rate, tuple(int(s) for s in status), f.seed)

    def start(self) -> SimulatedModule:
        """Serve in a background (daemon) thread; returns ``self``."""
        self._thread = threading.Thread(target=self._run, name="artmuscle-module-sim",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop serving and close the socket."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self._sock.close()

    def serve_forever(self, duration_s: float | None = None) -> None:
        """Serve in this thread until ``duration_s`` elapses, :meth:`stop` or Ctrl-C."""
        t_end = None if duration_s is None else time.perf_counter() + duration_s
        try:
            self._run(t_end)
        except KeyboardInterrupt:
            pass
        finally:
            self._sock.close()

    def __enter__(self) -> SimulatedModule:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ loop
    def _run(self, t_end: float | None = None) -> None:
        while not self._stop.is_set():
            now = time.perf_counter()
            if t_end is not None and now >= t_end:
                return
            wake = now + 0.05
            if self._init is not None and not self.lockstep:
                wake = min(wake, self._next_frame_time())
            if self._queue:
                wake = min(wake, self._queue[0][0])
            if self._release.is_set():
                wake = now
            if t_end is not None:
                wake = min(wake, t_end)
            timeout = max(0.0, wake - time.perf_counter())
            try:
                readable, _, _ = select.select([self._sock], [], [], timeout)
            except (OSError, ValueError):
                return  # socket closed under us
            if readable:
                self._receive_all()
            now = time.perf_counter()
            self._check_host_silence(now)
            if self._init is not None and not self.lockstep and now >= self._next_frame_time():
                self._emit_frames(now)
            self._flush_queue(time.perf_counter())

    def _next_frame_time(self) -> float:
        assert self._init is not None
        return self._t_init + self._frame_k * self._init.period_ms * 1e-3

    def _receive_all(self) -> None:
        while True:
            try:
                data, addr = self._sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self.stats.datagrams_received += 1
            try:
                msg = proto.decode_host_message(data, self.byte_order)
            except ProtocolError as e:
                self.stats.protocol_errors += 1
                self.stats.last_error = str(e)
                continue
            if not self._accepts(msg, addr):
                self.stats.foreign_datagrams += 1
                continue
            self._t_heard = time.perf_counter()
            self._handle(msg, addr)

    # ------------------------------------------------------------------ the served host
    @property
    def peer(self) -> tuple[str, int] | None:
        """The address being served (the one that initialised the module), or None."""
        return self._dest

    def _accepts(self, msg: proto.HostMessage, addr: tuple[str, int]) -> bool:
        """Only the served peer is obeyed; with none, only an initialisation."""
        if self._dest is None:
            return isinstance(msg, proto.InitRequest)
        return tuple(addr[:2]) == tuple(self._dest[:2])

    def host_timeout_for(self, period_ms: int) -> float:
        """The host-silence timeout for a host that asked for ``period_ms``, s."""
        if self.host_timeout_s is not None:
            return self.host_timeout_s
        return max(HOST_TIMEOUT_PERIODS * period_ms * 1e-3, HOST_TIMEOUT_MIN_S)

    def release_host(self, timeout_s: float = 1.0) -> bool:
        """Vent and forget the served host now, as its silence would (from any thread);
        True once done (within ``timeout_s`` when the module serves in its thread)."""
        self._release.set()
        t_end = time.perf_counter() + timeout_s
        while self._release.is_set() and self._thread is not None and \
                self._thread.is_alive() and time.perf_counter() < t_end:
            time.sleep(0.001)
        return not self._release.is_set()

    def _check_host_silence(self, now: float) -> None:
        """Vent, stop streaming and forget the host once it is silent past the timeout."""
        if self._release.is_set():
            self._release.clear()
            if self._init is not None:
                self._forget_host(now)
            return
        if self._init is not None and now - self._t_heard > self.host_timeout_for(
                self._init.period_ms):
            self._forget_host(now)

    def _forget_host(self, now: float) -> None:
        self._catch_up(now)
        with self._lock:
            self._pdes = jnp.zeros(self.arm.n_muscles)
        self.stats.last_words = (0,) * proto.N_WORDS
        self.stats.host_timeouts += 1
        self._init = None
        self._dest = None
        self._queue.clear()

    def _handle(self, msg: proto.HostMessage, addr: tuple[str, int]) -> None:
        if isinstance(msg, proto.InitRequest):
            self._catch_up(time.perf_counter())
            self._init = msg
            self._dest = addr
            self._t_init = time.perf_counter()
            self._frame_k = 0
            self._queue.clear()
            self.stats.inits += 1
            if self.lockstep:
                self._emit_frames(self._t_init)  # frame 0: the reply
        elif isinstance(msg, proto.PressureWords):
            self._catch_up(time.perf_counter())
            words = np.asarray(msg.words, dtype=float)
            pdes = pressure_from_word(words[list(self.map.muscle_word)])
            with self._lock:
                self._pdes = pdes
            self.stats.commands += 1
            self.stats.last_words = msg.words
            if self.lockstep and self._init is not None:
                self._step_period()
                self._emit_frames(time.perf_counter())
        elif isinstance(msg, proto.CounterReset):
            if msg.value == 1:
                self._counters_held = True
            else:
                self._counters_held = False
                self._q_ref = self.joint_angles_rad()
        elif isinstance(msg, proto.DigitalOutput):
            self.digital_output = msg.value

    def _step_period(self) -> None:
        """Lockstep: advance the physics one period of the host's request (held command)."""
        assert self._init is not None
        n = max(1, round(self._init.period_ms * 1e-3 / self.dt_s))
        x = self._advance(self._x, self._pdes, np.int32(n))
        with self._lock:
            self._x = x

    def _catch_up(self, now: float) -> None:
        """Advance the physics to wall-clock time ``now`` with the held command (real time
        only: in lockstep the commands advance it)."""
        if self.lockstep:
            return
        target = int((now - self._t_clock0) / self.dt_s)
        n = target - self._steps_done
        if n <= 0:
            return
        n_run = min(n, self.max_catch_up_steps)
        x = self._advance(self._x, self._pdes, np.int32(n_run))
        with self._lock:
            self._x = x
        self._steps_done = target

    def _sensed_angles(self) -> np.ndarray:
        """The joint angles ``(n,)`` the sensors read now (exact for the nominal plant), rad."""
        if self._measure is None:
            return np.asarray(self._x)[: self.arm.n_joints]
        return np.asarray(self._measure(self._x, self._sensor_key,
                                        np.int32(self.stats.frames_sent % 2**31)))

    def _emit_frames(self, now: float) -> None:
        assert self._init is not None and self._dest is not None
        init = self._init
        period_s = init.period_ms * 1e-3
        # frame index due now (skip frames if the process fell behind; lockstep: the next)
        if not self.lockstep:
            self._frame_k = max(self._frame_k, int((now - self._t_init) / period_s))
        label = (self._frame_k * init.period_ms) % (proto.LABEL_MAX + 1)
        self._frame_k += 1
        self._catch_up(now)
        q = self._sensed_angles()
        datagrams = []
        if init.adc_channels > 0:
            volts = np.zeros(init.adc_channels)
            v = np.clip(self._v0 + self._vg * q, -10.0, 10.0)
            for j, ch in enumerate(self.map.joint_adc):
                if ch < init.adc_channels:
                    volts[ch] = v[j]
            datagrams.append(proto.encode(proto.AdcFrame(label, tuple(map(float, volts))),
                                          self.byte_order))
        if init.counters > 0:
            counts = np.zeros(init.counters, dtype=np.int64)
            if not self._counters_held:
                c = np.rint(self.sensors.counts_per_rad * (q - self._q_ref))
                c = np.clip(c, -(2**31), 2**31 - 1).astype(np.int64)
                for j, ch in enumerate(self.map.joint_counter):
                    if ch < init.counters:
                        counts[ch] = c[j]
            datagrams.append(proto.encode(proto.CounterFrame(label, tuple(map(int, counts))),
                                          self.byte_order))
        if init.error_words > 0:
            status = tuple(int(s) for s in self.faults.error_status)
            datagrams.append(proto.encode(proto.ErrorFrame(label, status),  # type: ignore[arg-type]
                                          self.byte_order))
        self.stats.frames_sent += 1
        f = self.faults
        for d in datagrams:
            if f.drop_rate > 0 and self._rng.random() < f.drop_rate:
                self.stats.datagrams_dropped += 1
                continue
            due = now
            if f.delay_ms > 0 and self._rng.random() < f.delay_rate:
                due += f.delay_ms * 1e-3
            if f.reorder_rate > 0 and self._rng.random() < f.reorder_rate:
                due += 1.5 * period_s
            copies = 2 if f.duplicate_rate > 0 and self._rng.random() < f.duplicate_rate else 1
            for _ in range(copies):
                self._seq += 1
                heapq.heappush(self._queue, (due, self._seq, d))

    def _flush_queue(self, now: float) -> None:
        while self._queue and self._queue[0][0] <= now:
            _, _, d = heapq.heappop(self._queue)
            if self._dest is None:
                continue
            try:
                self._sock.sendto(d, self._dest)
                self.stats.datagrams_sent += 1
            except OSError as e:  # host gone: keep serving
                self.stats.last_error = f"send: {e}"


def serve(arm: Arm, host: str = "127.0.0.1", port: int = 5005, *,
          duration_s: float | None = None, on_ready=None, **kwargs) -> ModuleStats:
    """Run a :class:`SimulatedModule` in this thread until interrupted (or ``duration_s``).

    ``on_ready(address)`` is called once the socket is bound. Returns the final statistics.
    """
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise InputError(f"--duration-s must be > 0; got {duration_s!r}")
    module = SimulatedModule(arm, host, port, **kwargs)
    if on_ready is not None:
        on_ready(module.address)
    with fatal_signals_as_interrupt():
        module.serve_forever(duration_s)
    return module.stats
