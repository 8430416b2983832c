"""Issue 20.1 and 20.3: whatever kills the host, the arm vents and the log survives.

Real signals go to an ``artmuscle run`` subprocess that drives a simulated module (in this
process, on 127.0.0.1). For SIGINT, SIGTERM, SIGHUP and SIGQUIT the loop's ``finally`` sends
the safe command within two periods and the streamed log is complete up to the signal; for
SIGKILL the module vents by itself after its host-silence timeout and the log on disk holds
whole rows up to the last flush (and is known to be cut).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from artmuscle.config import load_robot
from artmuscle.hardware.module_sim import SimulatedModule
from artmuscle.hardware.signals import FATAL_SIGNALS, fatal_signals_as_interrupt
from artmuscle.io.trajectory import is_complete_log

pytestmark = pytest.mark.socket
PERIOD_MS = 10
ZERO = (0,) * 16


@pytest.fixture(scope="module")
def module():
    m = SimulatedModule(load_robot("thesis_arm_2dof"), "127.0.0.1", 0).start()
    yield m
    m.stop()


def start_run(module, log) -> subprocess.Popen:
    host, port = module.address
    env = {**os.environ, "ARTMUSCLE_COMPILE_CACHE": "0"}
    return subprocess.Popen(
        [sys.executable, "-c", "from artmuscle.cli import main; main()", "run", "--device",
         f"{host}:{port}", "--period-ms", str(PERIOD_MS), "--duration-s", "60",
         "--log", str(log), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def wait_running(module, proc: subprocess.Popen, commands: int = 150) -> int:
    """Until the loop has sent ``commands`` commands and holds a pressure (compiled and
    running); returns the module's command count before the run."""
    start = module.stats.commands
    t_end = time.perf_counter() + 120.0
    while module.stats.commands < start + commands or module.stats.last_words == ZERO:
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        assert time.perf_counter() < t_end, "the run did not start"
        time.sleep(0.01)
    return start


def vent_latency_s(module, t_signal: float, timeout_s: float = 5.0) -> float:
    while module.stats.last_words != ZERO:
        assert time.perf_counter() < t_signal + timeout_s, "never vented"
        time.sleep(0.0002)
    return time.perf_counter() - t_signal


@pytest.mark.parametrize("sig", FATAL_SIGNALS)
def test_each_fatal_signal_raises_once_then_is_ignored(sig) -> None:
    before = signal.getsignal(sig)
    with fatal_signals_as_interrupt() as guard:
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), sig)
            time.sleep(1.0)  # the handler runs at the next bytecode
        os.kill(os.getpid(), sig)  # a second Ctrl-C while the run cleans up: ignored
        time.sleep(0.01)
        assert guard.raised
    assert signal.getsignal(sig) == before  # the previous handler is back


def test_a_signal_inside_a_deferred_block_is_raised_at_its_end() -> None:
    """A tick's record (its log row and its count) is not cut by a signal: the interrupt
    comes when the block ends, once (the CI run where the JSON said 151 ticks and the log
    held 150 rows)."""
    done = []
    with fatal_signals_as_interrupt() as guard:
        with pytest.raises(KeyboardInterrupt), guard.deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)  # the handler has run: it only noted the signal
            done.append("row")
            with guard.deferred():  # nested: the outer block's end raises
                done.append("count")
            done.append("after the inner block")
        assert done == ["row", "count", "after the inner block"]
        assert guard.raised and not guard.pending
        os.kill(os.getpid(), signal.SIGTERM)  # a second one while cleaning up: ignored
        time.sleep(0.01)
        with guard.deferred():
            done.append("vented")
    assert done[-1] == "vented"


@pytest.mark.slow(minutes=0.5)  # each: a subprocess that imports JAX and compiles
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP,
                                 signal.SIGQUIT])
def test_a_fatal_signal_vents_and_finishes_the_log(module, tmp_path, sig) -> None:
    log = tmp_path / "run.csv"
    proc = start_run(module, log)
    try:
        wait_running(module, proc)
        t_signal = time.perf_counter()
        proc.send_signal(sig)
        latency = vent_latency_s(module, t_signal)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # two periods, plus a loaded machine's scheduling slack
    print(f"{signal.Signals(sig).name}: vented {latency * 1e3:.1f} ms after the signal")
    assert latency < 2 * PERIOD_MS * 1e-3 + 0.05, latency
    assert proc.returncode == 0, err
    doc = json.loads(out)
    assert doc["interrupted"] and doc["stop_reason"] == "interrupted"
    assert doc["log_complete"] is True and is_complete_log(log)
    rows = log.read_text().splitlines()[1:]
    assert len(rows) == doc["ticks"] >= 150


@pytest.mark.slow(minutes=0.5)
def test_sigkill_the_module_vents_by_itself_and_the_log_holds_the_last_flush(module,
                                                                             tmp_path):
    log = tmp_path / "run.csv"
    proc = start_run(module, log)
    try:
        before = wait_running(module, proc, commands=250)
        sent = module.stats.commands - before
        t_kill = time.perf_counter()
        proc.kill()
        latency = vent_latency_s(module, t_kill)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    timeout_s = module.host_timeout_for(PERIOD_MS)
    print(f"SIGKILL: vented {latency * 1e3:.1f} ms after (timeout {timeout_s * 1e3:.0f} ms); "
          f"{sent} commands sent")
    assert timeout_s - 2 * PERIOD_MS * 1e-3 <= latency < timeout_s + 0.2, latency
    assert module.stats.host_timeouts >= 1 and np.all(module.desired_pressures_pa() == 0.0)
    text = log.read_text()
    assert text.endswith("\n")  # whole rows only
    rows = text.splitlines()[1:]
    # everything up to the last flush: at most a second (100 ticks) of rows missing
    assert sent - 100 - 20 <= len(rows) <= sent + 5
    assert not is_complete_log(log)  # and a reader knows it was cut
