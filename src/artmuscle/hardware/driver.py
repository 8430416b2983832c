"""Host side of the I/O module protocol: initialise, receive frames, send command words.

:class:`ModuleDriver` owns one UDP socket connected to the module (so datagrams from any
other address are discarded by the kernel). :meth:`ModuleDriver.initialise` refuses to return
without a *fresh* initialisation reply: stale datagrams are drained first, and only an
``aaaa`` frame of the requested size received after the ``00`` was sent, with a label below
``fresh_label_ms`` (the module restarts its label at every initialisation), is accepted.

:meth:`ModuleDriver.poll` never raises on bad input: malformed datagrams (and ICMP errors
reported by the socket) are counted in :class:`DriverStats` and skipped.

:class:`Calibration` maps potentiometer volts to joint angles, ``q = (V - V0) * gain``
(per joint; the default ``V0 = 2.5 V``, ``gain = 1 rad/V`` matches the simulated module).
"""

from __future__ import annotations

import select
import socket
import time
from dataclasses import dataclass

import numpy as np

from artmuscle.errors import InputError, ProtocolError, check_range
from artmuscle.hardware import protocol as proto
from artmuscle.io.codec import pressure_from_word, word_from_pressure


def parse_address(text: str, flag: str = "--device") -> tuple[str, int]:
    """``"HOST:PORT"`` -> ``(host, port)``; raises :class:`InputError` naming ``flag``."""
    host, sep, port_s = str(text).rpartition(":")
    if not sep or not host:
        raise InputError(f"{flag} expects HOST:PORT (e.g. 127.0.0.1:5005); got {text!r}")
    try:
        port = int(port_s)
    except ValueError:
        raise InputError(f"{flag} port must be an integer in [1, 65535]; got {port_s!r}") \
            from None
    check_range(f"{flag} port", port, 1, 65535)
    try:
        socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except socket.gaierror:
        raise InputError(f"{flag} host {host!r} does not resolve to an IPv4 address") from None
    return host, port


@dataclass(frozen=True)
class Calibration:
    """Potentiometer volts -> joint angle, per joint: ``q_rad = (volts - volts_at_zero) * gain``.

    Attributes:
        volts_at_zero: ``(n,)`` volts read at ``q = 0``, V.
        rad_per_volt: ``(n,)`` gain, rad/V.
    """

    volts_at_zero: tuple[float, ...]
    rad_per_volt: tuple[float, ...]

    @classmethod
    def default(cls, n_joints: int) -> Calibration:
        """``2.5 V`` at zero and ``1 rad/V`` for every joint (the simulated module's sensors)."""
        return cls((2.5,) * n_joints, (1.0,) * n_joints)

    def angles_rad(self, joint_volts: np.ndarray) -> np.ndarray:
        """Joint angles ``(n,)`` in rad from the joints' volts ``(n,)``."""
        return (joint_volts - np.asarray(self.volts_at_zero)) * np.asarray(self.rad_per_volt)


@dataclass
class Sample:
    """One module sample: the ``aaaa`` frame (plus the matching ``bbbb`` / ``cccc`` if seen).

    Attributes:
        label: the module's label, ms.
        volts: ``(N,)`` ADC volts.
        counts: ``(M,)`` encoder counts of the same label, or ``None``.
        status: the four status bytes of the same label, or ``None``.
        host_time_s: ``time.perf_counter()`` when the ``aaaa`` frame was read.
    """

    label: int
    volts: np.ndarray
    counts: np.ndarray | None
    status: tuple[int, ...] | None
    host_time_s: float


@dataclass
class DriverStats:
    """What the driver received: good frames, rejected datagrams, socket errors."""

    datagrams: int = 0
    protocol_errors: int = 0
    socket_errors: int = 0
    adc_frames: int = 0
    counter_frames: int = 0
    error_frames: int = 0
    commands_sent: int = 0
    last_error: str = ""


class ModuleDriver:
    """UDP client of the I/O module.

    Args:
        address: the module's ``(host, port)``.
        adc_channels, counters, error_words, period_ms: the ``00`` request.
        byte_order: ``"little"`` (lab) or ``"big"``.
        channel_map: muscle -> command word wiring (default for ``n_muscles // 2`` joints).
        n_muscles: number of muscles commanded (with the default map).
    """

    def __init__(self, address: tuple[str, int], *, adc_channels: int, counters: int = 0,
                 error_words: int = 0, period_ms: int = 1,
                 byte_order: proto.ByteOrder = "little",
                 channel_map: proto.ChannelMap | None = None, n_muscles: int = 4) -> None:
        self.request = proto.InitRequest(int(adc_channels), int(counters), int(error_words),
                                         int(period_ms))
        proto.encode(self.request, byte_order)  # validates byte_order
        self.address = address
        self.byte_order = byte_order
        self.map = channel_map or proto.ChannelMap.default(n_muscles // 2)
        self.stats = DriverStats()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._sock.connect(address)
        self._sock.setblocking(False)
        self.initialised = False
        self._pending_counts: dict[int, np.ndarray] = {}
        self._pending_status: dict[int, tuple[int, ...]] = {}
        self._last: Sample | None = None
        #: the newest ``cccc`` status bytes received (``None`` before the first).
        self.last_status: tuple[int, ...] | None = None

    def fileno(self) -> int:
        return self._sock.fileno()

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> ModuleDriver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ receive
    def _drain(self) -> None:
        """Discard everything already queued on the socket (stale datagrams)."""
        while True:
            try:
                self._sock.recv(4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue

    def poll(self) -> list[Sample]:
        """All samples queued now, in arrival order (non-blocking, never raises on bad data)."""
        samples: list[Sample] = []
        r = self.request
        while True:
            try:
                data = self._sock.recv(4096)
            except (BlockingIOError, InterruptedError):
                return samples
            except OSError as e:  # e.g. ICMP port unreachable on a connected socket
                self.stats.socket_errors += 1
                self.stats.last_error = f"socket: {e}"
                continue
            now = time.perf_counter()
            self.stats.datagrams += 1
            try:
                msg = proto.decode_module_message(data, self.byte_order,
                                                  adc_channels=r.adc_channels,
                                                  counters=r.counters)
            except ProtocolError as e:
                self.stats.protocol_errors += 1
                self.stats.last_error = str(e)
                continue
            if isinstance(msg, proto.AdcFrame):
                self.stats.adc_frames += 1
                self._last = Sample(msg.label, np.asarray(msg.volts, float),
                                    self._pending_counts.pop(msg.label, None),
                                    self._pending_status.pop(msg.label, None), now)
                samples.append(self._last)
            elif isinstance(msg, proto.CounterFrame):
                self.stats.counter_frames += 1
                self._attach(samples, msg.label, "counts", np.asarray(msg.counts, np.int64),
                             self._pending_counts)
            else:
                self.stats.error_frames += 1
                self.last_status = tuple(msg.status)
                self._attach(samples, msg.label, "status", msg.status, self._pending_status)

    def _attach(self, samples: list[Sample], label: int, attr: str, value,
                pending: dict) -> None:
        candidates = [*samples[::-1], *([self._last] if self._last is not None else [])]
        for s in candidates:
            if s.label == label:
                setattr(s, attr, value)
                return
        pending[label] = value
        if len(pending) > 64:  # frames whose aaaa never came
            for k in sorted(pending)[:-32]:
                del pending[k]

    def wait(self, timeout_s: float) -> bool:
        """Block until a datagram is readable or ``timeout_s`` passes; True if readable."""
        try:
            r, _, _ = select.select([self._sock], [], [], max(0.0, timeout_s))
        except InterruptedError:
            return False
        return bool(r)

    # ------------------------------------------------------------------ send
    def send(self, msg: proto.HostMessage) -> None:
        """Send one host message (socket errors are counted, not raised)."""
        try:
            self._sock.send(proto.encode(msg, self.byte_order))
            if isinstance(msg, proto.PressureWords):
                self.stats.commands_sent += 1
        except OSError as e:
            self.stats.socket_errors += 1
            self.stats.last_error = f"socket: {e}"

    def words_for(self, pressures_pa: np.ndarray) -> tuple[int, ...]:
        """The 16 command words for muscle pressures ``(2n,)`` Pa (unmapped words 0)."""
        words = np.zeros(proto.N_WORDS, dtype=np.uint16)
        words[list(self.map.muscle_word)] = word_from_pressure(pressures_pa)
        return tuple(int(w) for w in words)

    def pressures_of(self, words: tuple[int, ...]) -> np.ndarray:
        """The muscle pressures ``(2n,)`` Pa that ``words`` encode (what the module applies:
        after rounding and saturation of the words)."""
        return pressure_from_word(np.asarray(words)[list(self.map.muscle_word)])

    def send_pressures(self, pressures_pa: np.ndarray) -> tuple[int, ...]:
        """Send the muscle pressures ``(2n,)`` Pa as one ``11`` datagram; returns the words."""
        words = self.words_for(pressures_pa)
        self.send(proto.PressureWords(words))
        return words

    def send_safe(self, repeats: int = 3) -> None:
        """Send all-zero command words (every muscle vented), ``repeats`` times (UDP)."""
        msg = proto.PressureWords((0,) * proto.N_WORDS)
        for _ in range(max(1, repeats)):
            self.send(msg)

    # ------------------------------------------------------------------ init
    def initialise(self, timeout_s: float = 2.0, attempts: int = 3,
                   fresh_label_ms: int = 1000) -> Sample:
        """Send the ``00`` request and wait for a fresh ``aaaa`` reply; returns that sample.

        Raises:
            ProtocolError: no fresh reply within ``attempts`` tries of ``timeout_s / attempts``
                seconds each (the loop must not start).
        """
        check_range("timeout_s", timeout_s, 0.0, None, low_open=True, unit="s")
        per_try = timeout_s / max(1, attempts)
        rejected = 0
        for _ in range(max(1, attempts)):
            self._drain()
            self._pending_counts.clear()
            self._pending_status.clear()
            self.last_status = None
            self.send(self.request)
            t_end = time.perf_counter() + per_try
            while (left := t_end - time.perf_counter()) > 0:
                if not self.wait(left):
                    continue
                for s in self.poll():
                    if s.label <= fresh_label_ms:
                        self.initialised = True
                        return s
                    rejected += 1
        host, port = self.address
        raise ProtocolError(
            f"refusing to start: no fresh initialisation reply from {host}:{port} within "
            f"{timeout_s:g} s ({attempts} attempts; {self.stats.datagrams} datagrams received, "
            f"{self.stats.protocol_errors} malformed, {rejected} stale; last error: "
            f"{self.stats.last_error or 'none'}). Is the module running, and are "
            f"--device and the byte order right?")
