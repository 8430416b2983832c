"""Stress the simulated module and the host loop with hostile datagrams (issue 20; loopback).

Two parts, each bounded in time, each with ``--datagrams`` datagrams (default 1e5):

- **module**: a simulated module (``SimulatedModule``, in a thread) served by one host that
  initialised it and is then fed random bytes, truncated and over-long messages, valid
  headers with wrong lengths, out-of-range fields, extreme command words, re-initialisations
  and floods (bursts of 2000 without a pause), plus a second socket that tries the same;
- **loop**: ``run_loop`` (the ``hold`` controller) against a fake module that answers the
  initialisation, then streams good frames mixed with random bytes, wrong sizes, NaN / inf /
  1e30 volts, absurd labels (0, 2^32 - 1, random), reserved status bits and floods.

It prints one JSON document: per part the datagrams sent, crashes (an exception, a dead
serving thread), hangs (no reply to a clean initialisation within 2 s, or a loop that
overruns its duration by 5 s), RSS growth (MB, after a warm-up) and bound violations (a
pressure outside ``[0, 5] bar`` or non-finite, a command step beyond the slew limit that is
not a vent, a non-finite state). Exit 1 if any is non-zero.

    python benchmarks/stress_module.py [--datagrams 100000] [--seconds 60] [--seed 0]

``tests/test_hardware_stress.py`` runs a small share of it (2000 datagrams) under hypothesis.
"""

from __future__ import annotations

import _thread
import argparse
import contextlib
import json
import math
import socket
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

WORD_PER_BAR = 13107
SLEW_BAR_S = 100.0  # the loop's default slew limit
PERIOD_MS = 1


def rss_mb() -> float:
    """Resident memory of this process, MB (0 where /proc is not there)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


# ---------------------------------------------------------------------------- generators
def hostile_host_datagram(rng: np.random.Generator) -> bytes:
    """One host -> module datagram of a random hostile kind."""
    kind = rng.integers(8)
    if kind == 0:  # random bytes
        return rng.bytes(int(rng.integers(0, 120)))
    if kind == 1:  # a valid header, a wrong length
        head = [b"00", b"11", b"22", b"33"][rng.integers(4)]
        return head + rng.bytes(int(rng.choice([0, 1, 7, 9, 31, 33, 35, 200])))
    if kind == 2:  # truncated valid words
        return (b"11" + struct.pack("<16H", *rng.integers(0, 65536, 16)))[:rng.integers(1, 34)]
    if kind == 3:  # out-of-range init fields
        return b"00" + struct.pack("<4H", *rng.integers(0, 65536, 4))
    if kind == 4:  # counter reset / digital output with bad values
        return [b"22", b"33"][rng.integers(2)] + struct.pack("<H", int(rng.integers(0, 65536)))
    if kind == 5:  # extreme (but well-formed) command words
        return b"11" + struct.pack("<16H", *rng.choice([0, 1, 65534, 65535], 16))
    if kind == 6:  # random well-formed words
        return b"11" + struct.pack("<16H", *rng.integers(0, 65536, 16))
    return b"11" + rng.bytes(32) + rng.bytes(int(rng.integers(1, 4)))  # one byte too many


def hostile_module_datagrams(rng: np.random.Generator, label: int, n_adc: int = 2) -> list[bytes]:
    """What a hostile module sends for one frame: good frames mixed with garbage."""
    good = b"aaaa" + struct.pack(f"<I{n_adc}f", label, *(2.5 + 0.1 * rng.standard_normal(n_adc)))
    kind = rng.integers(10)
    if kind <= 3:
        return [good]
    if kind == 4:  # NaN / inf / huge volts
        bad = float(rng.choice([math.nan, math.inf, -math.inf, 1e30, -11.0]))
        return [good, b"aaaa" + struct.pack(f"<I{n_adc}f", label + 1, *([bad] * n_adc))]
    if kind == 5:  # absurd labels
        lab = int(rng.choice([0, 2**32 - 1, int(rng.integers(0, 2**32))]))
        return [b"aaaa" + struct.pack(f"<I{n_adc}f", lab, *([2.5] * n_adc)), good]
    if kind == 6:  # wrong sizes and random bytes
        return [good[:rng.integers(0, len(good))], rng.bytes(int(rng.integers(0, 200))), good]
    if kind == 7:  # reserved status bits, counters of the wrong size
        return [good, b"cccc" + struct.pack("<I4B", label, 0xC0, 0, 0, 0xFF),
                b"bbbb" + rng.bytes(int(rng.integers(0, 60)))]
    if kind == 8:  # a flood of duplicates
        return [good] * int(rng.integers(2, 50))
    return []  # a dropped frame


# ---------------------------------------------------------------------------- module part
def _violations_module(module) -> int:
    p = module.desired_pressures_pa()
    x = module.state()
    bad = (not np.all(np.isfinite(p)) or p.min() < 0 or p.max() > 5e5 + 1
           or not np.all(np.isfinite(x)))
    return int(bad)


def _clean_reply(address, timeout_s: float = 2.0) -> bool:
    """A fresh socket initialises the (released) module and gets a frame in time."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as c:
        c.bind(("127.0.0.1", 0))
        c.settimeout(0.05)
        t_end = time.perf_counter() + timeout_s
        while time.perf_counter() < t_end:
            c.sendto(b"00" + struct.pack("<4H", 2, 0, 0, 5), address)
            try:
                if c.recv(2048)[:4] == b"aaaa":
                    c.sendto(b"11" + bytes(32), address)
                    return True
            except (TimeoutError, OSError):
                continue
    return False


def fuzz_module(n: int, seed: int = 0, seconds: float = 60.0) -> dict:
    """Send ``n`` hostile datagrams to a simulated module; see the module docstring."""
    from artmuscle.config import load_robot
    from artmuscle.hardware.module_sim import SimulatedModule

    rng = np.random.default_rng(seed)
    res = {"datagrams": 0, "crashes": 0, "hangs": 0, "bound_violations": 0}
    module = SimulatedModule(load_robot("thesis_arm_2dof"), "127.0.0.1", 0,
                             host_timeout_s=0.5).start()
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for s in (peer, other):
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
        peer.sendto(b"00" + struct.pack("<4H", 2, 2, 1, 5), module.address)
        rss0 = None
        t_end = time.perf_counter() + seconds
        while res["datagrams"] < n and time.perf_counter() < t_end:
            burst = 2000 if rng.random() < 0.05 else int(rng.integers(1, 50))
            for _ in range(min(burst, n - res["datagrams"])):
                sock = other if rng.random() < 0.1 else peer
                # a full send buffer under a flood loses the datagram: fine
                with contextlib.suppress(OSError):
                    sock.sendto(hostile_host_datagram(rng), module.address)
                res["datagrams"] += 1
            _drain(peer)
            _drain(other)
            time.sleep(0.001)
            if rss0 is None and res["datagrams"] >= n // 10:
                rss0 = rss_mb()
            res["bound_violations"] += _violations_module(module)
            if not (module._thread is not None and module._thread.is_alive()):
                res["crashes"] += 1
                break
        time.sleep(0.2)
        module.release_host()
        res["hangs"] += int(not _clean_reply(module.address))
        res["crashes"] += int(not module._thread.is_alive())
        res["rss_growth_mb"] = round(rss_mb() - (rss0 or rss_mb()), 1)
        st = module.stats
        res.update(received=st.datagrams_received, malformed=st.protocol_errors,
                   foreign=st.foreign_datagrams)
    except Exception as e:  # a crash of the test harness's side is reported, not raised
        res["crashes"] += 1
        res["error"] = f"{type(e).__name__}: {e}"
    finally:
        peer.close()
        other.close()
        module.stop()
    return res


def _drain(sock: socket.socket) -> None:
    while True:
        try:
            sock.recv(4096)
        except (BlockingIOError, OSError):
            return


# ---------------------------------------------------------------------------- loop part
class HostileModule:
    """A fake module on loopback: answers ``00``, then sends hostile frames every period
    until ``n`` datagrams (then interrupts the loop); records every ``11`` command's words."""

    def __init__(self, n: int, seed: int) -> None:
        self.n, self.rng = n, np.random.default_rng(seed)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.0005)
        self.address = self.sock.getsockname()
        self.sent = 0
        self.rss_warm: float | None = None
        self.armed = True  # interrupt the loop once n datagrams are out
        self.commands = 0
        self.violations = 0
        self._prev: np.ndarray | None = None
        self._quit = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        host, t0, k = None, 0.0, 0
        while not self._quit.is_set():
            try:
                d, addr = self.sock.recvfrom(2048)
                if d[:2] == b"00":
                    host, t0, k = addr, time.perf_counter(), 0
                    self.sock.sendto(b"aaaa" + struct.pack("<I2f", 0, 2.5, 2.5), host)
                elif d[:2] == b"11" and len(d) == 34:
                    self._check(struct.unpack("<16H", d[2:]))
            except (TimeoutError, BlockingIOError):
                pass
            except OSError:
                return
            if host is None or time.perf_counter() < t0 + (k + 1) * PERIOD_MS * 1e-3:
                continue
            k += 1
            if self.sent < self.n:
                for data in hostile_module_datagrams(self.rng, k * PERIOD_MS):
                    with contextlib.suppress(OSError):
                        self.sock.sendto(data, host)
                    self.sent += 1
                if self.rss_warm is None and self.sent >= self.n // 10:
                    self.rss_warm = rss_mb()  # after the compile and the first allocations
                if self.sent >= self.n and self.armed:
                    self.armed = False
                    _thread.interrupt_main()  # done: end the loop as Ctrl-C would
            else:
                self.sock.sendto(b"aaaa" + struct.pack("<I2f", k * PERIOD_MS, 2.5, 2.5), host)

    def _check(self, words: tuple[int, ...]) -> None:
        """Bound violations of one command (kept as counts: the harness must not grow)."""
        w = np.asarray(words[:4], dtype=np.int64)
        self.commands += 1
        self.violations += _violations_words(self._prev, w)
        self._prev = w

    def close(self) -> None:
        self.armed = False
        self._quit.set()
        self._thread.join(2.0)
        self.sock.close()


def _violations_words(prev: np.ndarray | None, w: np.ndarray) -> int:
    """A command word beyond 5 bar (impossible in 16 bits: checked anyway) or rising faster
    than the slew limit since the previous command (one word of rounding allowed)."""
    step = SLEW_BAR_S * PERIOD_MS * 1e-3 * WORD_PER_BAR + 1
    rises = 0 if prev is None else int(np.sum(w - prev > step))
    return int(np.sum(w > 65535)) + rises


def fuzz_loop(n: int, seed: int = 0, seconds: float = 60.0) -> dict:
    """Run the host loop against a module sending ``n`` hostile datagrams."""
    from artmuscle.config import load_robot
    from artmuscle.hardware.controllers import build_controller
    from artmuscle.hardware.driver import ModuleDriver
    from artmuscle.hardware.loop import LoopConfig, run_loop

    arm = load_robot("thesis_arm_2dof")
    lc = build_controller("hold", arm)
    duration = seconds  # the fake interrupts the loop once it has sent n datagrams
    res = {"datagrams": 0, "crashes": 0, "hangs": 0, "bound_violations": 0}
    fake = HostileModule(n, seed)
    t0 = time.perf_counter()
    try:
        cfg = LoopConfig(period_ms=PERIOD_MS, duration_s=duration,
                         ride_through=("fault", "no-supply", "open-loop"))
        with tempfile.TemporaryDirectory() as tmp, \
                ModuleDriver(fake.address, adc_channels=2, error_words=1,
                             period_ms=PERIOD_MS, n_muscles=arm.n_muscles) as drv:
            try:
                report, _ = run_loop(drv, arm, lc.controller, cfg, keep_log=False,
                                     log_path=Path(tmp) / "stress.csv")
                fake.armed = False
            except KeyboardInterrupt:  # the fake's interrupt came just after the loop's end
                raise RuntimeError("interrupt outside the loop") from None
        res["hangs"] += int(time.perf_counter() - t0 > duration + 5.0 + 30.0)  # + compile
        res["hangs"] += int(fake.sent < n)  # the loop stopped consuming before the end
        res["bound_violations"] += int(not 0.0 <= report.max_pressure_bar <= 5.0)
        res.update(ticks=report.ticks, frames_received=report.frames_received,
                   protocol_errors=report.protocol_errors, label_jumps=report.label_jumps,
                   watchdog_trips=report.safety_events_by_kind.get("watchdog", 0),
                   log_complete=report.log_complete)
    except Exception as e:
        res["crashes"] += 1
        res["error"] = f"{type(e).__name__}: {e}"
    finally:
        fake.close()
    res["datagrams"] = fake.sent
    res["bound_violations"] += fake.violations
    res["commands_checked"] = fake.commands
    res["rss_growth_mb"] = round(rss_mb() - (fake.rss_warm or rss_mb()), 1)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datagrams", type=int, default=100_000, help="per part")
    ap.add_argument("--seconds", type=float, default=60.0, help="time bound per part, s")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    import artmuscle

    artmuscle.setup()
    t0 = time.perf_counter()
    doc = {"module": fuzz_module(args.datagrams, args.seed, args.seconds),
           "loop": fuzz_loop(args.datagrams, args.seed, args.seconds)}
    doc["seconds"] = round(time.perf_counter() - t0, 1)
    bad = sum(doc[p][k] for p in ("module", "loop")
              for k in ("crashes", "hangs", "bound_violations"))
    doc["ok"] = bad == 0
    print(json.dumps(doc, indent=2))
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
