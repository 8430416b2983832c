"""The fixed-rate loop: safety (watchdog, joint limits, Ctrl-C, slew), faults, logging, tracking.

Fake modules are written from the byte tables (``struct``) and record every command the
loop sends; the end-to-end tests use the simulated module. Loopback only, every run bounded.
"""

from __future__ import annotations

import _thread
import csv
import signal
import socket
import struct
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.config import load_robot
from artmuscle.errors import InputError, ProtocolError
from artmuscle.hardware.controllers import build_controller
from artmuscle.hardware.driver import ModuleDriver
from artmuscle.hardware.loop import LoopConfig, compile_controller, run_loop
from artmuscle.hardware.module_sim import Faults, SimulatedModule
from artmuscle.simulate import closed_loop

pytestmark = pytest.mark.socket
WORD_PER_BAR = 13107


class StreamingFake:
    """Waits for ``00``, then sends ``aaaa`` every period with ``volts_fn(t)``, until
    ``stop_after_s``; records every ``11`` datagram as ``(time, words)``."""

    def __init__(self, volts_fn, stop_after_s: float | None = None,
                 interrupt_after_commands: int | None = None) -> None:
        self.interrupt_after_commands = interrupt_after_commands
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.0005)
        self.address = self.sock.getsockname()
        self.volts_fn = volts_fn
        self.stop_after_s = stop_after_s
        self.commands: list[tuple[float, tuple[int, ...]]] = []
        self.t_stream0: float | None = None
        self.t_last_frame: float | None = None
        self._quit = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        host = None
        period = None
        k = 0
        t_hard_end = time.perf_counter() + 20.0  # never outlive a test
        while not self._quit.is_set() and time.perf_counter() < t_hard_end:
            try:
                d, addr = self.sock.recvfrom(2048)
                if d[:2] == b"00":
                    host, period = addr, struct.unpack("<4H", d[2:])[3] * 1e-3
                    self.t_stream0, k = time.perf_counter(), 0
                elif d[:2] == b"11":
                    self.commands.append((time.perf_counter(), struct.unpack("<16H", d[2:])))
                    if len(self.commands) == self.interrupt_after_commands:
                        _thread.interrupt_main()  # what Ctrl-C does
            except (TimeoutError, BlockingIOError):
                pass
            except OSError:
                return
            if host is None or period is None or self.t_stream0 is None:
                continue
            now = time.perf_counter()
            t = now - self.t_stream0
            if self.stop_after_s is not None and t > self.stop_after_s:
                continue
            if now >= self.t_stream0 + k * period:
                label = round(k * period * 1e3)
                v = self.volts_fn(t)
                self.sock.sendto(b"aaaa" + struct.pack("<I2f", label, *v), host)
                self.t_last_frame = now
                k += 1

    def close(self) -> None:
        self._quit.set()
        self._thread.join(2.0)
        # what the host sent last (its safe command on the way out) may still wait in the
        # socket when the thread stops, on a loaded machine: read it before closing
        self.sock.setblocking(False)
        try:
            while True:
                d, _ = self.sock.recvfrom(2048)
                if d[:2] == b"11":
                    self.commands.append((time.perf_counter(), struct.unpack("<16H", d[2:])))
        except (BlockingIOError, OSError):
            pass
        self.sock.close()


@pytest.fixture(scope="module")
def arm():
    return load_robot("thesis_arm_2dof")


@pytest.fixture(scope="module")
def hold(arm):
    return build_controller("hold", arm)


def drive(fake_or_module, arm, lc, cfg: LoopConfig, **kw):
    addr = fake_or_module.address
    with ModuleDriver(addr, adc_channels=2, period_ms=cfg.period_ms,
                      n_muscles=arm.n_muscles) as drv:
        return run_loop(drv, arm, lc.controller, cfg, reference=lc.reference, **kw)


def is_safe(words) -> bool:
    return all(w == 0 for w in words)


def test_watchdog_sends_the_safe_command(arm, hold) -> None:
    period_ms = 10
    fake = StreamingFake(lambda t: (2.6, 2.9), stop_after_s=0.4)
    try:
        report, log = drive(fake, arm, hold, LoopConfig(period_ms=period_ms, duration_s=0.8))
    finally:
        fake.close()
    assert report.safety_events_by_kind.get("watchdog", 0) >= 1
    # in the loop's own record: vented exactly on the ticks whose newest frame was older
    # than 3 periods (the hold command is never all zero otherwise)
    safe_ticks = np.all(log.pdes_pa == 0.0, axis=1)
    starved = log.frame_age_s > 3 * period_ms * 1e-3
    assert np.array_equal(safe_ticks[5:], starved[5:]) and starved[-10:].all()
    # on the wire: holding before the stop, then the safe command until the end
    t_stop = fake.t_last_frame
    before = [w for t, w in fake.commands if t < t_stop]
    after = [(t, w) for t, w in fake.commands if t > t_stop]
    assert any(not is_safe(w) for w in before)
    first_safe = next(i for i, (_, w) in enumerate(after) if is_safe(w))
    assert all(is_safe(w) for _, w in after[first_safe:])
    assert len(after) - first_safe >= 10
    # within 3 periods, plus a tick of phase, plus scheduling slack on a loaded machine
    assert after[first_safe][0] - t_stop < 4 * period_ms * 1e-3 + 0.15


@pytest.mark.parametrize("action", ["zero-all", "vent-agonist"])
def test_joint_limit_guard(arm, hold, action: str) -> None:
    hi = float(arm.joint_limits_rad[1, 1])
    # elbow beyond its upper limit after 0.3 s, back inside after 0.6 s
    fake = StreamingFake(lambda t: (2.5, 2.5 + (hi + 0.2 if 0.3 < t < 0.6 else 0.5)))
    try:
        report, _ = drive(fake, arm, hold, LoopConfig(period_ms=10, duration_s=0.9,
                                                      limit_action=action))
    finally:
        fake.close()
    t0 = fake.t_stream0
    inside = [w for t, w in fake.commands if 0.36 < t - t0 < 0.58]
    assert len(inside) > 10
    if action == "zero-all":
        assert all(is_safe(w) for w in inside)
    else:  # only the elbow agonist (word 2) is vented, the rest keep holding
        assert all(w[2] == 0 for w in inside)
        holding = [w[0] > 0 and w[1] > 0 and w[3] > 0 for w in inside]
        # (a watchdog trip on a stalled machine may vent all words for a few ticks)
        assert np.mean(holding) > 0.8
    after = [w for t, w in fake.commands if 0.75 < t - t0 < 0.85]
    assert after and np.mean([not is_safe(w) for w in after]) > 0.8  # control resumed
    assert report.safety_events_by_kind["joint_limit"] == 1


def test_ctrl_c_sends_the_safe_command(arm, hold, tmp_path) -> None:
    # Python's own SIGINT handler, whatever an earlier test (Ray) installed: under any other
    # handler interrupt_main() does not raise KeyboardInterrupt
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    fake = StreamingFake(lambda t: (2.6, 2.9), interrupt_after_commands=30)
    t0 = time.perf_counter()
    try:
        report, _ = drive(fake, arm, hold, LoopConfig(period_ms=10, duration_s=10.0),
                          log_path=tmp_path / "log.csv")
    finally:
        fake.close()
        signal.signal(signal.SIGINT, previous)
    assert report.interrupted and time.perf_counter() - t0 < 8.0
    assert 25 <= report.ticks < 300
    assert any(not is_safe(w) for _, w in fake.commands)
    assert is_safe(fake.commands[-1][1])
    with (tmp_path / "log.csv").open() as f:
        assert len(list(csv.DictReader(f))) == report.ticks  # the log survives Ctrl-C


def test_a_signal_right_after_a_command_still_logs_that_command(arm, hold, tmp_path,
                                                                 monkeypatch) -> None:
    """A fatal signal that lands just after a command left (the race a loaded CI machine hit:
    149 rows for 150 commands) is deferred over the tick's record: every pressure command
    sent has its row in the log."""
    sent = []
    send = ModuleDriver.send_pressures

    def send_then_signal(self, pressures_pa):
        words = send(self, pressures_pa)
        sent.append(words)
        if len(sent) == 20:
            signal.raise_signal(signal.SIGTERM)  # its handler runs before this returns
        return words

    monkeypatch.setattr(ModuleDriver, "send_pressures", send_then_signal)
    fake = StreamingFake(lambda t: (2.6, 2.9))
    try:
        report, _ = drive(fake, arm, hold, LoopConfig(period_ms=10, duration_s=10.0),
                          log_path=tmp_path / "log.csv")
    finally:
        fake.close()
    assert report.interrupted
    with (tmp_path / "log.csv").open() as f:
        rows = len(list(csv.DictReader(f)))
    assert rows == report.ticks == len(sent) == 20


def test_refuses_to_start_without_an_initialisation_reply(arm, hold) -> None:
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    silent.settimeout(0.5)
    try:
        with ModuleDriver(silent.getsockname(), adc_channels=2, period_ms=5) as drv, \
                pytest.raises(ProtocolError, match="refusing to start"):
            run_loop(drv, arm, hold.controller, LoopConfig(period_ms=5, init_timeout_s=0.3))
        got = []
        while True:
            try:
                got.append(silent.recv(2048))
            except TimeoutError:
                break
        heads = [d[:2] for d in got]
        assert heads.count(b"00") == 3
        # no pressure but the safe command ever went out
        assert all(d == b"11" + bytes(32) for d in got if d[:2] == b"11")
    finally:
        silent.close()


def test_slew_rate_limit(arm, tmp_path) -> None:
    table = tmp_path / "step.csv"
    table.write_text("t_s,pdes1_bar,pdes2_bar,pdes3_bar,pdes4_bar\n"
                     "0,0,0,0,0\n0.1,4,4,4,4\n0.3,1,1,1,1\n")
    lc = build_controller(f"replay:{table}", arm)
    fake = StreamingFake(lambda t: (2.5, 2.5))
    slew = 20.0
    try:
        _, log = drive(fake, arm, lc, LoopConfig(period_ms=10, duration_s=0.6,
                                                 slew_rate_bar_s=slew))
    finally:
        fake.close()
    p = log.pdes_pa / 1e5  # what the words sent encode: rounded to 1 / 13107 bar
    q_bar = 1.0 / WORD_PER_BAR
    steps = np.abs(np.diff(p, axis=0))
    assert steps.max() <= slew * 0.01 + q_bar
    assert np.isclose(steps.max(), slew * 0.01, atol=q_bar)  # the limit was active
    assert np.isclose(p.max(), 4.0, atol=q_bar)               # and the target still reached
    words = np.array([w[:4] for _, w in fake.commands[:-3]])
    assert np.abs(np.diff(words.astype(int), axis=0)).max() <= slew * 0.01 * WORD_PER_BAR + 1


def test_config_validation(arm) -> None:
    with pytest.raises(InputError, match="--period-ms"):
        LoopConfig(period_ms=0)
    with pytest.raises(InputError, match="--period-ms"):
        LoopConfig(period_ms=2.5)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="--limit-action"):
        LoopConfig(limit_action="explode")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="--duration-s"):
        LoopConfig(duration_s=-1.0)


# ------------------------------------------------------------------ the loop's controllers
def test_replay_is_a_zero_order_hold_of_the_table(arm, tmp_path) -> None:
    table = tmp_path / "t.csv"
    table.write_text("t_s,pdes1_bar,pdes2_bar,pdes3_bar,pdes4_bar,extra\n"
                     "1.0,1,2,3,4,x\n1.5,0.5,0.5,0.5,0.5,y\n2.0,,,,,z\n")
    rp = build_controller(f"replay:{table}", arm).controller
    cs = rp.init(jnp.zeros(arm.nx))
    at = [np.asarray(rp(jnp.asarray(t), jnp.zeros(arm.nx), cs)[0]) / 1e5
          for t in (0.0, 0.49, 0.5, 7.0)]  # times from the first row
    assert np.allclose(at[0], [1, 2, 3, 4]) and np.allclose(at[1], [1, 2, 3, 4])
    assert np.allclose(at[2], 0.5) and np.allclose(at[3], 0.5)


@pytest.mark.parametrize("text, match", [
    ("t_s,pdes1_bar\n0,1\n", "missing pdes2_bar"),
    ("t_s,pdes1_bar,pdes2_bar,pdes3_bar,pdes4_bar\n0,1,1,1,1\n0,2,2,2,2\n", "increasing"),
    ("t_s,pdes1_bar,pdes2_bar,pdes3_bar,pdes4_bar\n0,1,1,1,abc\n", "line 2"),
    ("t_s,pdes1_bar,pdes2_bar,pdes3_bar,pdes4_bar\n0,1,1,1,12\n", "bar"),
])
def test_replay_rejects_bad_tables(arm, tmp_path, text: str, match: str) -> None:
    table = tmp_path / "bad.csv"
    table.write_text(text)
    with pytest.raises(InputError, match=match):
        build_controller(f"replay:{table}", arm)


def test_pi_track_is_the_thesis_elbow_sine(arm) -> None:
    lc = build_controller("pi-track", arm)
    deg = [np.degrees(np.asarray(lc.reference(t))) for t in (0.0, 2.5, 7.5)]
    assert np.allclose(deg, [[0, 30], [0, 50], [0, 10]])
    assert np.allclose(np.asarray(lc.controller.pressure_sum_pa) / 1e5, [3.0, 4.0])


@pytest.mark.slow  # compiles a closed loop (~15 s on a loaded 2-core machine)
def test_hold_holds_the_start_pose_on_the_model(arm, hold) -> None:
    q0 = jnp.asarray([0.3, 0.8])
    # starts vented, sags, and the PI brings it back to where it started
    tr = closed_loop(arm, hold.controller, arm.make_state(q0), 0.005, 2400)
    err = np.abs(np.asarray(tr.xs[:, :2]) - np.asarray(q0))
    assert err[:400].max() > 0.02 and err[-200:].max() < 0.01


def test_the_controller_compiles_once(arm, hold) -> None:
    lc = hold
    _, step = compile_controller(lc.controller, arm.nx)
    # the warm-up covers the controller state as init makes it and as a step returns it
    warm = step._cache_size()
    assert warm <= 2
    fake = StreamingFake(lambda t: (2.6, 2.9))
    try:
        for _ in range(2):
            drive(fake, arm, lc, LoopConfig(period_ms=10, duration_s=0.2))
    finally:
        fake.close()
    assert step._cache_size() == warm  # no tick ever compiled


# ------------------------------------------------------------------ with the simulated module
@pytest.fixture(scope="module")
def sim_module(arm):
    m = SimulatedModule(arm, "127.0.0.1", 0).start()
    yield m
    m.stop()


def test_faults_leave_the_loop_running_and_the_safety_logic_right(arm, hold, sim_module):
    sim_module.faults = Faults(drop_rate=0.1, delay_ms=5.0, duplicate_rate=0.1, seed=7)
    period_ms = 5
    try:
        report, log = drive(sim_module, arm, hold,
                            LoopConfig(period_ms=period_ms, duration_s=2.0))
    finally:
        sim_module.faults = Faults()
    n_expected = round(2.0 / (period_ms * 1e-3))
    assert report.ticks + report.missed_deadlines >= n_expected - 1
    assert report.duplicate_frames > 0 and report.dropped_frames > 0
    assert report.protocol_errors == 0
    safe = np.all(log.pdes_pa == 0.0, axis=1)
    starved = log.frame_age_s > 3 * period_ms * 1e-3
    # the watchdog vents exactly when the newest frame is older than 3 periods (after the
    # start ramp: the hold command is never all zero otherwise)
    ramp = 5
    assert np.array_equal(safe[ramp:], starved[ramp:])
    # the simulated module's physics is one ahead-of-time executable: it cannot recompile,
    # whatever the catch-up step counts
    assert isinstance(sim_module._advance, jax.stages.Compiled)
    # the arm is still held: the last second stays near the start pose
    assert np.ptp(log.q_rad[len(log.q_rad) // 2:], axis=0).max() < 0.1


@pytest.mark.slow  # 5 s of real time plus a closed-loop compile
def test_end_to_end_tracking_matches_the_pure_simulation(arm, sim_module, tmp_path):
    """pi-track through UDP and the simulated module vs. the same loop as one lax.scan."""
    period_ms, duration_s = 10, 5.0
    lc = build_controller("pi-track", arm)
    report, log = drive(sim_module, arm, lc, LoopConfig(period_ms=period_ms,
                                                        duration_s=duration_s),
                        log_path=tmp_path / "run.csv")
    x0 = arm.make_state(jnp.asarray(log.q_rad[0]))
    tr = closed_loop(arm, lc.controller, x0, period_ms * 1e-3, round(duration_s / 0.01))
    q_ref = np.asarray(jax.vmap(lc.reference)(tr.ts))
    keep = np.asarray(tr.ts) > 2.0  # after the start transient
    pure = np.degrees(np.sqrt(np.mean((q_ref[keep] - np.asarray(tr.xs)[keep, :2]) ** 2, 0)))
    t = log.t_s
    q_ref_loop = np.asarray(jax.vmap(lc.reference)(jnp.asarray(t)))
    keep_l = t > 2.0
    loop = np.degrees(np.sqrt(np.mean((q_ref_loop[keep_l] - log.q_rad[keep_l]) ** 2, 0)))
    # "about the same": a broken loop (sign, channel, units) is off by tens of degrees;
    # the margin covers watchdog vents when a loaded machine stalls the module
    assert loop[1] < 2.0 * pure[1] + 1.5, (loop, pure)
    assert report.tracking_rms_error_deg is not None
    # the log is in the shared format and reads back through identification's reader
    with (tmp_path / "run.csv").open() as f:
        header = next(csv.reader(f))
    assert header == ["t_s", "q1_rad", "q2_rad", "dq1_rad_s", "dq2_rad_s", "pdes1_bar",
                      "pdes2_bar", "pdes3_bar", "pdes4_bar", "label", "late"]
    ticks = np.diff(log.t_s) / (period_ms * 1e-3)  # skipped ticks (a stalled host) leave gaps
    assert np.allclose(ticks, np.round(ticks)) and np.median(ticks) == pytest.approx(1.0)
    logs = pytest.importorskip("artmuscle.io.logs")
    ml = logs.read_log(str(tmp_path / "run.csv"), 2)
    assert np.isclose(ml.dt_s, period_ms * 1e-3)
    idx = np.round((log.t_s - ml.t_s[0]) / ml.dt_s).astype(int)
    assert np.allclose(ml.q_rad[idx], log.q_rad, atol=1e-6)
    assert np.allclose(ml.pdes_pa[idx], log.pdes_pa, atol=1.0)
