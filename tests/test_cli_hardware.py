"""``artmuscle run`` and ``artmuscle device serve`` through typer's CliRunner (loopback only)."""

from __future__ import annotations

import csv
import json
import socket
import struct
import threading
import time

import pytest
from typer.testing import CliRunner

from artmuscle.cli import app
from artmuscle.config import load_robot
from artmuscle.hardware.module_sim import SimulatedModule

pytestmark = pytest.mark.socket
runner = CliRunner()

RUN_KEYS = {"ticks", "missed_deadlines", "period_p50_ms", "period_p99_ms", "period_max_ms",
            "late_frames", "safety_events", "max_pressure_bar"}


def last_json(text: str) -> dict:
    """The one JSON document of a --json run (robust to stderr mixed into the output)."""
    start = text.index("{\n")
    return json.loads(text[start:])


@pytest.fixture(scope="module")
def module():
    m = SimulatedModule(load_robot("thesis_arm_2dof"), "127.0.0.1", 0).start()
    yield m
    m.stop()


def device_of(module) -> str:
    host, port = module.address
    return f"{host}:{port}"


def test_run_pi_track_json_and_log(module, tmp_path) -> None:
    log = tmp_path / "run.csv"
    r = runner.invoke(app, ["run", "--device", device_of(module), "--controller", "pi-track",
                            "--period-ms", "10", "--duration-s", "1.5", "--log", str(log),
                            "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc.keys() >= RUN_KEYS
    assert doc["ticks"] + doc["missed_deadlines"] >= 149
    assert 9.0 < doc["period_p50_ms"] < 11.0
    assert 0.5 < doc["max_pressure_bar"] <= 5.0
    assert doc["controller"] == "pi-track" and len(doc["tracking_rms_error_deg"]) == 2
    with log.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == doc["ticks"]
    assert max(float(r[f"pdes{j}_bar"]) for r in rows for j in range(1, 5)) == \
        pytest.approx(doc["max_pressure_bar"], abs=1e-6)


@pytest.fixture
def fresh_module():
    """A module of its own, from rest: a swing left by an earlier test on the shared module
    can carry the elbow past its safety limit under this replay's strong swing (seen once in
    CI under load)."""
    m = SimulatedModule(load_robot("thesis_arm_2dof"), "127.0.0.1", 0).start()
    yield m
    m.stop()


def test_run_replay(fresh_module, tmp_path) -> None:
    module = fresh_module
    table = tmp_path / "trajectory.csv"
    table.write_text("t_s,q1_rad,pdes1_bar,pdes2_bar,pdes3_bar,pdes4_bar\n"
                     "0,0,1,1,2.5,0.5\n0.2,0,1,1,0.5,2.5\n0.4,0,,,,\n")
    r = runner.invoke(app, ["run", "--device", device_of(module), "--controller",
                            f"replay:{table}", "--period-ms", "10", "--duration-s", "0.5",
                            "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["max_pressure_bar"] == pytest.approx(2.5, abs=1e-3)
    assert doc["safety_events"] == 0, doc["safety_events_by_kind"]


def test_run_with_a_module_fault_exits_1_unless_ridden_through(module, tmp_path) -> None:
    """Issue 20.2: the cccc fault bit vents, is a safety event and fails the run."""
    module.set_error_status((0x01, 0, 0, 0))
    try:
        log = tmp_path / "run.csv"
        r = runner.invoke(app, ["run", "--device", device_of(module), "--period-ms", "10",
                                "--duration-s", "1.0", "--log", str(log), "--json"])
        assert r.exit_code == 1, r.output
        doc = json.loads(r.stdout)  # still exactly one JSON document
        assert doc["ok"] is False and doc["stop_reason"] == "module_fault"
        assert doc["safety_events_by_kind"] == {"module_fault": 1} and doc["ticks"] < 20
        assert doc["log_complete"] is True
        r = runner.invoke(app, ["run", "--device", device_of(module), "--period-ms", "10",
                                "--duration-s", "0.3", "--ride-through", "fault", "--json"])
        assert r.exit_code == 0, r.output
        doc = json.loads(r.stdout)
        assert doc["ok"] and doc["module_fault_frames"] > 0
        # the fault is ridden through: no module_fault event (a loaded CI machine once
        # starved the in-process module for a watchdog period: 1 watchdog event, not this)
        assert "module_fault" not in doc["safety_events_by_kind"], doc["safety_events_by_kind"]
    finally:
        module.set_error_status((0, 0, 0, 0))


def test_only_loopback_hosts_pass_without_a_warning() -> None:
    from artmuscle.cli.device import _is_loopback

    assert _is_loopback("127.0.0.1") and _is_loopback("localhost")
    assert not _is_loopback("0.0.0.0")


@pytest.mark.parametrize("args, flag", [
    (["--device", "127.0.0.1"], "--device"),
    (["--device", "127.0.0.1:99999"], "--device"),
    (["--device", "127.0.0.1:5005", "--period-ms", "0"], "--period-ms"),
    (["--device", "127.0.0.1:5005", "--duration-s", "-2"], "--duration-s"),
    (["--device", "127.0.0.1:5005", "--controller", "dance"], "--controller"),
    (["--device", "127.0.0.1:5005", "--controller", "replay:/no/such.csv"], "replay"),
    (["--device", "127.0.0.1:5005", "--limit-action", "panic"], "--limit-action"),
    (["--device", "127.0.0.1:5005", "--controller", "replay:pyproject.toml"], "t_s"),
    (["--device", "127.0.0.1:5005", "--log", "/no/such/dir/log.csv"], "--log"),
    (["--device", "127.0.0.1:5005", "--spin-us", "-1"], "--spin-us"),
    (["--device", "127.0.0.1:5005", "--ride-through", "smoke"], "--ride-through"),
    (["--device", "127.0.0.1:5005", "--controller", "mpc:throw", "--settle-s", "-1"],
     "--settle-s"),
])
def test_run_bad_input_exits_2(args: list[str], flag: str) -> None:
    r = runner.invoke(app, ["run", *args, "--json"])
    assert r.exit_code == 2, r.output
    assert flag in r.output
    assert "{" not in r.stdout


def test_run_without_a_module_exits_1() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", 0))
        port = silent.getsockname()[1]
        t0 = time.perf_counter()
        r = runner.invoke(app, ["run", "--device", f"127.0.0.1:{port}", "--period-ms", "5",
                                "--init-timeout-s", "0.3", "--json"])
    assert r.exit_code == 1
    assert "refusing to start" in r.output
    assert time.perf_counter() - t0 < 30


def test_device_serve_answers_an_initialisation() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    got: list[bytes] = []

    def client() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as c:
            c.settimeout(0.5)
            t_end = time.perf_counter() + 20.0
            while not got and time.perf_counter() < t_end:  # until the server is up
                c.sendto(b"00" + struct.pack("<4H", 2, 0, 0, 10), ("127.0.0.1", port))
                try:
                    got.append(c.recv(2048))
                except (TimeoutError, ConnectionRefusedError):
                    continue

    t = threading.Thread(target=client, daemon=True)
    t.start()
    r = runner.invoke(app, ["device", "serve", "--port", str(port), "--duration-s", "1.5",
                            "--drop-rate", "0.2", "--delay-ms", "1", "--json"])
    t.join(2.0)
    assert r.exit_code == 0, r.output
    doc = last_json(r.stdout)
    assert doc["inits"] >= 1 and doc["frames_sent"] >= 1
    assert got and got[0][:4] == b"aaaa" and len(got[0]) == 16


@pytest.mark.parametrize("args, flag", [
    (["--drop-rate", "1.5"], "--drop-rate"), (["--delay-ms", "-1"], "--delay-ms"),
    (["--port", "70000"], "--port"), (["--error-bits", "1,2"], "--error-bits"),
    (["--byte-order", "middle"], "--byte-order"),
    (["--host-timeout-s", "0"], "--host-timeout-s"),
])
def test_device_serve_bad_input_exits_2(args: list[str], flag: str) -> None:
    r = runner.invoke(app, ["device", "serve", *args, "--duration-s", "0.1"])
    assert r.exit_code == 2, r.output
    assert flag in r.output


@pytest.mark.slow(minutes=0.5)
def test_device_serve_an_identified_robot_file(tmp_path) -> None:
    """``device serve --robot FILE`` serves a robot TOML (what ``identify`` writes); a
    missing file exits 2 naming the flag."""
    from importlib.resources import files

    toml = tmp_path / "robot.toml"
    text = (files("artmuscle.config") / "thesis_arm_2dof.toml").read_text()
    toml.write_text(text.replace('name = "thesis_arm_2dof"', 'name = "fitted_arm"', 1))
    r = runner.invoke(app, ["device", "serve", "--robot", str(toml), "--plant",
                            "mismatch:nominal", "--port", "0", "--duration-s", "0.2", "--json"])
    assert r.exit_code == 0, r.output
    doc = last_json(r.stdout)
    assert doc["robot"] == "fitted_arm" and doc["plant"] == "mismatch:nominal"
    r = runner.invoke(app, ["device", "serve", "--robot", str(tmp_path / "none.toml"),
                            "--port", "0", "--duration-s", "0.2"])
    assert r.exit_code == 2 and "--robot" in r.output


def test_run_lockstep_against_a_lockstep_module() -> None:
    """``run --lockstep`` on a lockstep module: every tick answered by one period of physics
    and one frame, none skipped, none late; the module stepped once per command."""
    arm = load_robot("thesis_arm_2dof")
    with SimulatedModule(arm, "127.0.0.1", 0, lockstep=True) as mod:
        r = runner.invoke(app, ["run", "--device", device_of(mod), "--controller", "hold",
                                "--period-ms", "5", "--duration-s", "0.2", "--lockstep",
                                "--json"])
        time.sleep(0.05)
        commands, frames = mod.stats.commands, mod.stats.frames_sent
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["ticks"] == 40 and doc["late_frames"] == 0 and doc["ok"]
    # tick 0 decides on the initialisation reply, each later tick on the answer to the
    # command before it (the answer to the last arrives after the loop)
    assert doc["frames_received"] == 39
    assert commands == 40 + 3 and frames == commands + 1  # + the safe command, sent 3 times
