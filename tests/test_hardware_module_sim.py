"""The simulated I/O module, driven by a raw UDP client written from the byte tables only.

Nothing here uses the driver or the protocol module's decoders: datagrams are built and read
with ``struct`` from MODEL.md section 8, so these tests check the module against the spec.
All sockets are on 127.0.0.1 with timeouts.
"""

from __future__ import annotations

import socket
import struct
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from artmuscle.config import load_robot
from artmuscle.errors import InputError
from artmuscle.hardware.module_sim import Faults, SimulatedModule

pytestmark = pytest.mark.socket

WORD_PER_BAR = 13107


def init_bytes(adc: int, counters: int, errors: int, period_ms: int) -> bytes:
    return b"00" + struct.pack("<4H", adc, counters, errors, period_ms)


def words_bytes(bar: list[float]) -> bytes:
    words = [round(WORD_PER_BAR * b) for b in bar] + [0] * (16 - len(bar))
    return b"11" + struct.pack("<16H", *words)


class RawClient:
    """A UDP client that speaks the byte tables directly."""

    def __init__(self, address: tuple[str, int]) -> None:
        self.address = address
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(1.0)

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.address)

    def recv_all(self, duration_s: float) -> list[tuple[float, bytes]]:
        out = []
        t_end = time.perf_counter() + duration_s
        while (left := t_end - time.perf_counter()) > 0:
            self.sock.settimeout(left)
            try:
                data, _ = self.sock.recvfrom(2048)
            except TimeoutError:
                break
            out.append((time.perf_counter(), data))
        return out

    def recv_n(self, n: int, timeout_s: float = 3.0) -> list[tuple[float, bytes]]:
        """Up to ``n`` datagrams, waiting at most ``timeout_s`` (a loaded machine is slow)."""
        out = []
        t_end = time.perf_counter() + timeout_s
        while len(out) < n and (left := t_end - time.perf_counter()) > 0:
            out += self.recv_all(min(left, 0.05))
        return out[:n] if len(out) > n else out

    def latest(self, header: bytes, duration_s: float = 0.1) -> bytes:
        """The newest ``header`` frame seen in ``duration_s`` (waiting up to 3 s for one)."""
        frames = [d for _, d in self.recv_all(duration_s) if d[:4] == header]
        t_end = time.perf_counter() + 3.0
        while not frames and time.perf_counter() < t_end:
            frames = [d for _, d in self.recv_all(0.05) if d[:4] == header]
        assert frames, f"no {header!r} frame"
        return frames[-1]

    def close(self) -> None:
        self.sock.close()


def adc_volts(frame: bytes) -> tuple[int, np.ndarray]:
    n = (len(frame) - 8) // 4
    label, *volts = struct.unpack("<I" + "f" * n, frame[4:])
    return label, np.array(volts)


def keep_sending(client: RawClient, data: bytes, duration_s: float) -> float:
    """Repeat ``data`` every 20 ms for ``duration_s`` (a live host; silence would vent);
    returns the time of the last send."""
    t_end = time.perf_counter() + duration_s
    t_last = time.perf_counter()
    while time.perf_counter() < t_end:
        client.send(data)
        t_last = time.perf_counter()
        time.sleep(0.02)
    return t_last


@pytest.fixture(scope="module")
def arm():
    return load_robot("thesis_arm_2dof")


@pytest.fixture(scope="module")
def module(arm):
    # a long host-silence timeout: these clients listen for up to a second without sending
    m = SimulatedModule(arm, "127.0.0.1", 0, host_timeout_s=2.0).start()
    yield m
    m.stop()


@pytest.fixture
def client(module):
    module.faults = Faults()
    assert module.release_host()  # one peer at a time: forget the previous test's client
    c = RawClient(module.address)
    yield c
    c.send(words_bytes([0, 0, 0, 0]))
    module.release_host()
    c.close()


def test_silent_until_initialised(module) -> None:
    module.release_host()
    c = RawClient(module.address)
    try:
        assert c.recv_all(0.15) == []
        c.send(init_bytes(2, 2, 1, 10))
        assert c.recv_n(1), "no frame after the initialisation"
    finally:
        c.close()


def test_frame_sizes_and_labels_follow_the_request(client) -> None:
    period = 5
    t_sent = time.perf_counter()
    client.send(init_bytes(3, 2, 1, period))
    got = client.recv_n(3 * 60)
    assert len(got) == 3 * 60 and got[0][0] - t_sent < 0.5
    by_head: dict[bytes, list[int]] = {b"aaaa": [], b"bbbb": [], b"cccc": []}
    sizes = {b"aaaa": 8 + 4 * 3, b"bbbb": 8 + 4 * 2, b"cccc": 12}
    for _, d in got:
        assert len(d) == sizes[d[:4]]
        by_head[d[:4]].append(struct.unpack("<I", d[4:8])[0])
    for labels in by_head.values():
        assert labels[0] < 50  # the label restarts at the initialisation
        steps = np.diff(labels)
        assert np.all(steps > 0) and np.all(steps % period == 0)
        assert np.median(steps) == period  # one frame per period, label in ms


def test_no_counter_or_error_frames_unless_asked(client) -> None:
    client.send(init_bytes(2, 0, 0, 5))
    got = client.recv_n(20)
    assert len(got) == 20 and {d[:4] for _, d in got} == {b"aaaa"}


def test_volts_move_the_right_way_with_the_agonist(module, client) -> None:
    client.send(init_bytes(2, 2, 0, 10))
    keep_sending(client, words_bytes([1.5, 1.5, 1.5, 1.5]), 1.5)
    _, v_mid = adc_volts(client.latest(b"aaaa"))
    keep_sending(client, words_bytes([1.5, 1.5, 4.0, 0.5]), 1.5)  # elbow agonist up
    _, v_up = adc_volts(client.latest(b"aaaa"))
    keep_sending(client, words_bytes([1.5, 1.5, 0.5, 4.0]), 1.5)  # elbow antagonist up
    _, v_down = adc_volts(client.latest(b"aaaa"))
    assert v_up[1] > v_mid[1] + 0.2 > v_down[1] + 0.4
    # volts = 2.5 + angle in rad, against the simulated state
    q = module.joint_angles_rad()
    assert np.allclose(v_down, 2.5 + q, atol=0.05)
    # the valve model saw exactly the commanded words
    assert np.allclose(module.desired_pressures_pa() / 1e5,
                       np.array([1.5, 1.5, 0.5, 4.0]), atol=1e-4)
    # encoder counts follow the same angles (1000 counts/rad by default)
    frame = client.latest(b"bbbb")
    _, *counts = struct.unpack("<I2i", frame[4:])
    assert np.allclose(np.array(counts) / 1000.0, module.joint_angles_rad(), atol=0.05)


def test_counter_reset_holds_then_counts_from_the_enable(module, client) -> None:
    client.send(init_bytes(2, 2, 0, 10))
    keep_sending(client, words_bytes([2.0, 1.0, 3.0, 1.0]), 0.8)
    client.send(b"22" + struct.pack("<H", 1))
    frame = client.latest(b"bbbb", 0.15)
    assert struct.unpack("<I2i", frame[4:])[1:] == (0, 0)
    client.send(b"22" + struct.pack("<H", 0))
    q_enable = module.joint_angles_rad()
    keep_sending(client, words_bytes([1.0, 2.0, 1.0, 3.0]), 0.8)  # swing back
    frame = client.latest(b"bbbb", 0.15)
    counts = np.array(struct.unpack("<I2i", frame[4:])[1:])
    moved = module.joint_angles_rad() - q_enable
    assert np.all(np.abs(moved) > 0.05)
    assert np.allclose(counts / 1000.0, moved, atol=0.05)


def test_injected_error_bits_appear_in_cccc(module, client) -> None:
    module.set_error_status((0x01, 0x02, 0x3C, 0))
    try:
        client.send(init_bytes(1, 0, 4, 10))
        frame = client.latest(b"cccc", 0.15)
        assert struct.unpack("<I4B", frame[4:])[1:] == (0x01, 0x02, 0x3C, 0)
    finally:
        module.set_error_status((0, 0, 0, 0))


def test_drop_all(module, client) -> None:
    module.faults = Faults(drop_rate=1.0)
    before = module.stats.datagrams_dropped
    client.send(init_bytes(2, 0, 0, 5))
    assert client.recv_all(0.2) == []
    assert module.stats.datagrams_dropped > before + 3


def test_partial_drop_leaves_label_gaps(module, client) -> None:
    module.faults = Faults(drop_rate=0.3, seed=3)
    dropped0 = module.stats.datagrams_dropped
    client.send(init_bytes(2, 0, 0, 5))
    labels = [struct.unpack("<I", d[4:8])[0] for _, d in client.recv_n(100)]
    module.faults = Faults(drop_rate=1.0)  # freeze the count
    client.recv_all(0.05)
    dropped = module.stats.datagrams_dropped - dropped0
    steps = np.diff(labels)
    assert np.all(steps > 0) and np.any(steps >= 10)
    assert 0.15 < dropped / (dropped + len(labels)) < 0.45


def test_duplicates(module, client) -> None:
    module.faults = Faults(duplicate_rate=1.0)
    client.send(init_bytes(2, 0, 0, 5))
    labels = [struct.unpack("<I", d[4:8])[0] for _, d in client.recv_n(20)]
    uniq, n = np.unique(labels, return_counts=True)
    assert len(uniq) >= 5 and np.all(n[:-1] == 2)


def test_delay(module, client) -> None:
    module.faults = Faults(delay_ms=60.0)
    t_sent = time.perf_counter()
    client.send(init_bytes(2, 0, 0, 5))
    got = client.recv_n(1)
    assert got[0][0] - t_sent >= 0.055
    assert struct.unpack("<I", got[0][1][4:8])[0] == 0  # nothing lost, only late


def test_reorder(module, client) -> None:
    module.faults = Faults(reorder_rate=0.3, seed=1)
    client.send(init_bytes(2, 0, 0, 5))
    labels = [struct.unpack("<I", d[4:8])[0] for _, d in client.recv_n(80)]
    assert np.any(np.diff(labels) < 0)  # some frame came after a later one
    assert len(set(labels)) == len(labels)  # ... and none was lost or doubled


def test_reinitialisation_moves_the_stream_once_the_peer_is_released(module) -> None:
    module.release_host()
    a, b = RawClient(module.address), RawClient(module.address)
    try:
        a.send(init_bytes(2, 0, 0, 5))
        assert a.recv_n(1)
        assert module.release_host()  # what a's silence past the timeout does
        b.send(init_bytes(2, 0, 0, 5))
        got_b = b.recv_n(1)
        # the label restarts for the new client (generous: a loaded CI machine is slow)
        assert got_b and struct.unpack("<I", got_b[0][1][4:8])[0] < 250
        a.recv_all(0.1)  # what was in flight
        assert a.recv_all(0.2) == []
    finally:
        b.send(words_bytes([0, 0, 0, 0]))
        module.release_host()
        a.close()
        b.close()


def test_a_second_host_cannot_take_over_or_command(module) -> None:
    """Issue 20.6: the peer that initialised the module is served; others are ignored."""
    module.release_host()
    a, b = RawClient(module.address), RawClient(module.address)
    try:
        a.send(init_bytes(2, 0, 0, 5))
        a.send(words_bytes([1.0, 1.0, 1.0, 1.0]))
        assert a.recv_n(1)
        foreign = module.stats.foreign_datagrams
        b.send(init_bytes(2, 0, 0, 5))        # a take-over attempt ...
        b.send(words_bytes([4.0, 0.0, 4.0, 0.0]))  # ... and a command
        a.send(words_bytes([1.0, 1.0, 1.0, 1.0]))
        assert b.recv_all(0.2) == []           # b is never served
        assert len(a.recv_all(0.1)) > 5        # a still is
        assert module.stats.foreign_datagrams == foreign + 2
        assert np.allclose(module.desired_pressures_pa(), 1e5, atol=10.0)
    finally:
        a.send(words_bytes([0, 0, 0, 0]))
        module.release_host()
        a.close()
        b.close()


def test_a_command_before_any_initialisation_is_ignored(arm) -> None:
    with SimulatedModule(arm, "127.0.0.1", 0) as m:
        c = RawClient(m.address)
        try:
            c.send(words_bytes([3.0, 0.0, 3.0, 0.0]))
            t_end = time.perf_counter() + 3.0
            while m.stats.datagrams_received == 0 and time.perf_counter() < t_end:
                time.sleep(0.005)
            assert m.stats.foreign_datagrams == 1 and m.stats.commands == 0
            assert np.all(m.desired_pressures_pa() == 0.0)
        finally:
            c.close()


def test_host_silence_vents_and_frees_the_module(arm) -> None:
    """Issue 20.1: a host that dies (even by SIGKILL) leaves the muscles vented."""
    with SimulatedModule(arm, "127.0.0.1", 0) as m:  # default: 5 periods, at least 50 ms
        assert m.host_timeout_for(10) == pytest.approx(0.05)
        assert m.host_timeout_for(100) == pytest.approx(0.5)
        c = RawClient(m.address)
        try:
            c.send(init_bytes(2, 0, 0, 10))
            t_silent = keep_sending(c, words_bytes([3.0, 1.0, 3.0, 1.0]), 0.2)
            assert m.desired_pressures_pa().max() == pytest.approx(3e5, abs=10.0)
            while m.stats.host_timeouts == 0 and time.perf_counter() < t_silent + 3.0:
                time.sleep(0.001)
            vented_after = time.perf_counter() - t_silent
            assert m.stats.host_timeouts == 1 and np.all(m.desired_pressures_pa() == 0.0)
            assert 0.045 <= vented_after < 0.05 + 0.25  # the timeout, plus a loaded machine
            assert m.peer is None
            c.recv_all(0.05)  # what was in flight
            assert c.recv_all(0.15) == []  # streaming stopped
        finally:
            c.close()


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.one_of(st.binary(max_size=80),
                      st.sampled_from([b"00", b"11", b"22", b"33"]).flatmap(
                          lambda h: st.binary(max_size=40).map(lambda b: h + b))))
def test_fuzzed_datagrams_never_stop_the_module(module, data: bytes) -> None:
    c = RawClient(module.address)
    try:
        before = module.stats.datagrams_received
        c.send(data)
        deadline = time.perf_counter() + 3.0
        while module.stats.datagrams_received == before and time.perf_counter() < deadline:
            time.sleep(0.001)
        assert module.stats.datagrams_received > before
        assert module._thread is not None and module._thread.is_alive()
    finally:
        c.send(words_bytes([0, 0, 0, 0]))
        module.release_host()
        c.close()


def test_garbage_is_counted_and_the_module_still_serves(module, client) -> None:
    before = module.stats.protocol_errors
    junks = (b"", b"00", b"11" + b"\x00" * 31, b"hello", b"00" + struct.pack("<4H", 99, 0, 0, 1))
    for junk in junks:
        client.send(junk)
    client.send(init_bytes(2, 0, 0, 5))
    assert client.recv_n(1)
    assert module.stats.protocol_errors == before + 5


def test_bad_construction_arguments(arm) -> None:
    with pytest.raises(InputError, match="--drop-rate"):
        Faults(drop_rate=1.5)
    with pytest.raises(InputError, match="error_status"):
        Faults(error_status=(0x40, 0, 0, 0))
    with pytest.raises(InputError, match="--port"):
        SimulatedModule(arm, "127.0.0.1", 70000)
    with pytest.raises(InputError, match="--host-timeout-s"):
        SimulatedModule(arm, "127.0.0.1", 0, host_timeout_s=0.0)
