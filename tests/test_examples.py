"""Every script in ``examples/`` runs (at its quick size) and prints what it promises.

The scripts run in this process (``runpy``, as ``__main__``) so that they share its JAX
compilation cache; each writes under a temporary directory.
"""

from __future__ import annotations

import re
import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run_example(name: str, args: list[str], monkeypatch, capsys) -> str:
    monkeypatch.setattr(sys, "argv", [str(EXAMPLES / name), *args])
    runpy.run_path(str(EXAMPLES / name), run_name="__main__")
    return capsys.readouterr().out


def _numbers(pattern: str, text: str) -> list[float]:
    return [float(x) for x in re.findall(pattern, text)]


def test_every_example_is_tested():
    tested = {"simulate_step.py", "solve_task.py", "identify_lab_elbow.py",
              "hardware_loop.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_simulate_step(tmp_path, monkeypatch, capsys):
    out = run_example("simulate_step.py", ["--quick", "--out", str(tmp_path)], monkeypatch,
                      capsys)
    final = _numbers(r"elbow: final\s+(-?[\d.]+) deg", out)
    eq = _numbers(r"elbow: final\s+-?[\d.]+ deg, equilibrium\s+(-?[\d.]+) deg", out)
    # after the swap the elbow flexes towards the equilibrium of the new pressures
    assert final and eq and 0.0 < final[0] <= eq[0] + 1.0 and eq[0] > 20.0
    assert (tmp_path / "step.png").stat().st_size > 10_000


@pytest.mark.slow(minutes=1)
def test_solve_task(tmp_path, monkeypatch, capsys):
    out = run_example("solve_task.py", ["--quick", "--out", str(tmp_path)], monkeypatch,
                      capsys)
    speed = _numbers(r"hand speed at T: ([\d.]+) m/s", out)
    assert speed and speed[0] > 1.0  # from rest: the swing is real
    m = re.search(r"pressures in \[([\d.]+), ([\d.]+)\] bar", out)
    assert m is not None
    lo, hi = float(m.group(1)), float(m.group(2))
    assert 0.0 <= lo <= hi <= 5.0 + 1e-9
    assert (tmp_path / "task.png").stat().st_size > 10_000


@pytest.mark.slow(minutes=1)
def test_identify_lab_elbow(tmp_path, monkeypatch, capsys):
    out = run_example("identify_lab_elbow.py", ["--quick", "--out", str(tmp_path)],
                      monkeypatch, capsys)
    assert "elbow.damping_nms_rad" in out and "elbow.k" in out
    fit = _numbers(r"fit ([\d.]+) %", out)
    rms = _numbers(r"RMS error ([\d.]+) rad", out)
    assert fit and fit[0] > 90.0  # the real elbow's step (97 % when measured)
    assert rms and rms[0] < 0.03
    from artmuscle.config import load_robot

    text = (tmp_path / "robot.toml").read_text(encoding="utf-8")
    assert "# l1 = 351 mm" in text  # the base robot's comments survive
    assert load_robot(tmp_path / "robot.toml").n_joints == 2


@pytest.mark.socket
def test_hardware_loop(tmp_path, monkeypatch, capsys):
    import json

    out = run_example("hardware_loop.py", ["--duration-s", "0.5", "--period-ms", "10",
                                           "--out", str(tmp_path)], monkeypatch, capsys)
    report = json.loads(out.strip().splitlines()[-1])
    assert report["ticks"] + report["missed_deadlines"] >= 45
    assert 0.0 < report["max_pressure_bar"] <= 5.0
    assert len(report["tracking_rms_error_deg"]) == 2
    lines = (tmp_path / "loop_log.csv").read_text().splitlines()
    assert lines[0].startswith("t_s,q1_rad") and len(lines) > 10
