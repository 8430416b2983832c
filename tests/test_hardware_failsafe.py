"""Issue 20's fail-safe defects, each reproduced against a scripted fake module on loopback:
module fault bits (2), label wrap and reboot, no feedback, word saturation (8), the
streamed log (3). Every run is bounded (under a second of loop time)."""

from __future__ import annotations

import dataclasses
import socket
import struct
import threading
import time

import numpy as np
import pytest

from artmuscle.config import load_robot
from artmuscle.hardware.controllers import build_controller
from artmuscle.hardware.driver import ModuleDriver
from artmuscle.hardware.loop import LoopConfig, run_loop
from artmuscle.io.trajectory import is_complete_log, sidecar_path

pytestmark = pytest.mark.socket
PERIOD_MS = 10


class ScriptedFake:
    """After a ``00``, sends ``frames(k)`` (a list of datagrams; ``None``: stop streaming)
    every period; records every ``11`` as ``(time, words)``."""

    def __init__(self, frames) -> None:
        self.frames = frames
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.0005)
        self.address = self.sock.getsockname()
        self.commands: list[tuple[float, tuple[int, ...]]] = []
        self.sent: list[tuple[float, int]] = []  # (time, k) of each frame sent
        self._quit = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        host, t0, k = None, 0.0, 0
        t_hard_end = time.perf_counter() + 20.0
        while not self._quit.is_set() and time.perf_counter() < t_hard_end:
            try:
                d, addr = self.sock.recvfrom(2048)
                if d[:2] == b"00":
                    host, t0, k = addr, time.perf_counter(), 0
                else:
                    self._record(d)
            except (TimeoutError, BlockingIOError):
                pass
            except OSError:
                return
            now = time.perf_counter()
            if host is not None and now >= t0 + k * PERIOD_MS * 1e-3:
                datagrams = self.frames(k)
                if datagrams is not None:
                    for data in datagrams:
                        self.sock.sendto(data, host)
                    self.sent.append((now, k))
                k += 1

    def _record(self, d: bytes) -> None:
        if d[:2] == b"11":
            self.commands.append((time.perf_counter(), struct.unpack("<16H", d[2:])))

    def close(self) -> None:
        """Stop, then record what the host sent that the thread had not read yet (the vent
        the driver sends on closing can still be queued when a loaded machine ends the
        thread: seen in CI)."""
        self._quit.set()
        self._thread.join(2.0)
        self.sock.setblocking(False)
        while True:
            try:
                self._record(self.sock.recvfrom(2048)[0])
            except OSError:  # BlockingIOError: nothing left
                break
        self.sock.close()


def aaaa(label: int, volts=(2.5, 2.6)) -> bytes:
    return b"aaaa" + struct.pack("<I2f", label % 2**32, *volts)


def cccc(label: int, status=(0, 0, 0, 0)) -> bytes:
    return b"cccc" + struct.pack("<I4B", label % 2**32, *status)


@pytest.fixture(scope="module")
def arm():
    return load_robot("thesis_arm_2dof")


@pytest.fixture(scope="module")
def hold(arm):
    return build_controller("hold", arm)


def drive(fake, arm, lc, duration_s: float, **kw):
    cfg = LoopConfig(period_ms=PERIOD_MS, duration_s=duration_s,
                     ride_through=kw.pop("ride_through", ()))
    with ModuleDriver(fake.address, adc_channels=2, error_words=1, period_ms=PERIOD_MS,
                      n_muscles=arm.n_muscles) as drv:
        return run_loop(drv, arm, lc.controller, cfg, **kw)


def faulty_from(k_fault: int):
    def frames(k: int):
        status = (0x01, 0, 0, 0) if k >= k_fault else (0, 0, 0, 0)
        return [aaaa(k * PERIOD_MS), cccc(k * PERIOD_MS, status)]
    return frames


def test_a_fault_bit_vents_within_a_tick_and_fails_the_run(arm, hold, tmp_path) -> None:
    fake = ScriptedFake(faulty_from(30))
    try:
        report, log = drive(fake, arm, hold, 2.0, log_path=tmp_path / "run.csv")
    finally:
        fake.close()
    assert not report.ok and report.stop_reason == "module_fault"
    assert report.safety_events_by_kind == {"module_fault": 1}
    # the run stopped right after the fault: ~30 ticks, not 200
    assert 20 <= report.ticks <= 45
    t_fault = next(t for t, k in fake.sent if k == 30)
    zero = (0,) * 16
    i_safe = next(i for i, (t, w) in enumerate(fake.commands) if t > t_fault and w == zero)
    # vented within a tick (plus a loaded machine's slack), and for good
    assert fake.commands[i_safe][0] - t_fault < 2 * PERIOD_MS * 1e-3 + 0.1
    assert all(w == zero for _, w in fake.commands[i_safe:])
    assert np.all(log.pdes_pa[-1] == 0.0) and np.any(log.pdes_pa[:-1] > 0.0)
    assert is_complete_log(tmp_path / "run.csv")  # the log is finished all the same


def test_a_ridden_through_bit_does_not_stop_the_run(arm, hold) -> None:
    fake = ScriptedFake(faulty_from(10))
    try:
        report, log = drive(fake, arm, hold, 0.5, ride_through=("fault",))
    finally:
        fake.close()
    assert report.ok and report.stop_reason == "completed"
    assert report.module_fault_frames > 10 and "module_fault" not in report.safety_events_by_kind
    assert np.any(log.pdes_pa[-5:] > 0.0)


def test_one_label_of_2_to_the_32_minus_1_and_a_reboot_do_not_blind_the_loop(arm, hold):
    def frames(k: int):
        if k == 10:
            return [aaaa(2**32 - 1)]
        if k >= 30:  # the module reboots: its label restarts at 0
            return [aaaa((k - 30) * PERIOD_MS)]
        return [aaaa(k * PERIOD_MS)]

    fake = ScriptedFake(frames)
    try:
        report, log = drive(fake, arm, hold, 0.8)
    finally:
        fake.close()
    assert report.ok
    assert report.dropped_frames < 20  # was 429 496 629
    assert report.module_resyncs == 1
    assert report.frames_received >= 0.7 * len(fake.sent)
    # the watchdog never starved for the rest of the run (a tick or two of resync at most)
    assert report.safety_events_by_kind.get("watchdog", 0) <= 1
    assert log.label[-1] < 1000  # following the rebooted module's labels


def test_no_frame_after_the_initialisation_reply_fails_the_run(arm, hold) -> None:
    fake = ScriptedFake(lambda k: [aaaa(0)] if k == 0 else None)
    try:
        report, log = drive(fake, arm, hold, 0.3)
    finally:
        fake.close()
    assert not report.ok and report.stop_reason == "no_feedback"
    assert report.frames_received == 0 and report.safety_events_by_kind.get("watchdog") == 1
    assert np.all(log.pdes_pa[5:] == 0.0)


def test_the_log_holds_the_pressure_the_words_encode(arm, tmp_path) -> None:
    arm20 = dataclasses.replace(arm, pressure_max_pa=20e5)  # max_bar = 20
    table = tmp_path / "eight.csv"
    table.write_text("t_s,pdes1_bar,pdes2_bar,pdes3_bar,pdes4_bar\n0,8,8,8,8\n")
    lc = build_controller(f"replay:{table}", arm20)
    fake = ScriptedFake(lambda k: [aaaa(k * PERIOD_MS)])
    try:
        report, log = drive(fake, arm20, lc, 0.8, log_path=tmp_path / "run.csv")
    finally:
        fake.close()
    assert report.max_pressure_bar == pytest.approx(5.0)  # the words saturate at 5 bar
    assert log.pdes_pa.max() == pytest.approx(5e5)
    assert max(w[0] for _, w in fake.commands) == 65535
    text = (tmp_path / "run.csv").read_text().splitlines()
    assert max(float(r.split(",")[5]) for r in text[1:]) == pytest.approx(5.0)
    assert '"complete": true' in sidecar_path(tmp_path / "run.csv").read_text()


def test_identify_warns_on_a_cut_run_log(tmp_path) -> None:
    """Issue 20.3: a log whose run was killed reads as cut, and identify says so."""
    from typer.testing import CliRunner

    from artmuscle.cli import app
    from artmuscle.io.trajectory import LogStream, log_columns

    path = tmp_path / "cut.csv"
    stream = LogStream(path, log_columns(2, extra=("label", "late")))
    stream.append(np.zeros(9), (0, 0))
    stream.flush()  # on disk, but never closed: what a SIGKILL leaves
    assert not is_complete_log(path)
    r = CliRunner().invoke(app, ["identify", str(path), "--joint", "elbow", "--json"])
    warning = [line for line in r.output.splitlines() if line.startswith("warning: log ")]
    assert len(warning) == 1 and "cut (its summary does not mark it complete)" in warning[0]
    assert r.exit_code == 2  # one row is too few to fit: the reader's own error follows


def test_a_million_second_run_allocates_no_per_tick_arrays(arm, hold, tmp_path) -> None:
    """Issue 20.3: ``run --duration-s 1e6`` used to allocate ~1e9-row arrays up front."""
    import _thread
    import signal
    import tracemalloc

    fake = ScriptedFake(lambda k: [aaaa(k * PERIOD_MS)])

    def interrupt_after_50_commands() -> None:
        t_end = time.perf_counter() + 60.0
        while len(fake.commands) < 50 and time.perf_counter() < t_end:
            time.sleep(0.01)
        _thread.interrupt_main()

    timer = threading.Thread(target=interrupt_after_50_commands, daemon=True)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    tracemalloc.start()
    try:
        timer.start()
        report, log = drive(fake, arm, hold, 1e6, log_path=tmp_path / "run.csv",
                            keep_log=False)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
        timer.join(60.0)
        signal.signal(signal.SIGINT, previous)
        fake.close()
    assert report.interrupted and report.ticks > 20 and len(log.t_s) == 0
    assert peak < 20e6, peak  # bytes: a histogram and a bounded buffer, whatever the duration
    assert is_complete_log(tmp_path / "run.csv")
    assert len((tmp_path / "run.csv").read_text().splitlines()) == report.ticks + 1
