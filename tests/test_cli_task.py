"""CLI contract of ``artmuscle task``: JSON keys, files, not-converged path, bad input."""

import json

import pytest
from typer.testing import CliRunner

from artmuscle.cli import app

runner = CliRunner()

KEYS = {"task", "case", "cost", "iterations", "converged", "compile_time_s", "solve_time_s",
        "ms_per_iteration", "q_final_rad", "dq_final_rad_s", "ee_speed_final_m_s",
        "max_pressure_bar", "min_pressure_bar", "state_limit_violation_rad"}


@pytest.mark.slow
def test_task_json_files_and_unconverged_run_still_writes(tmp_path):
    r = runner.invoke(app, ["task", "max-joint-speed", "--horizon-s", "0.3", "--dt-s", "0.01",
                            "--max-iter", "2", "--out", str(tmp_path), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert set(doc) >= KEYS
    assert doc["task"] == "max-joint-speed" and doc["case"] == "independent"
    assert doc["substeps"] == 1 and doc["braid_step_ratio"] is None  # no braid on this arm
    assert len(doc["q_final_rad"]) == 2 and len(doc["dq_final_rad_s"]) == 2
    assert doc["converged"] is False  # two iterations are not enough
    assert 0.0 <= doc["min_pressure_bar"] <= doc["max_pressure_bar"] <= 5.0
    for name in ("summary.json", "trajectory.csv", "task.png"):
        assert (tmp_path / name).exists()
    assert json.loads((tmp_path / "summary.json").read_text())["cost"] == pytest.approx(
        doc["cost"])


@pytest.mark.parametrize(("args", "needle"), [
    (["task", "juggle"], "task must be one of"),
    (["task", "reach", "--horizon-s", "0"], "--horizon-s"),
    (["task", "max-ee-speed", "--case", "co-contraction", "--pressure-sum-bar", "11,4"],
     "--pressure-sum-bar"),
    (["task", "reach", "--case", "sideways"], "--case"),
    (["task", "throw", "--compare-pi"], "--compare-pi"),
    (["task", "max-joint-speed", "--substeps", "0"], "--substeps must lie in [1, 100]"),
])
def test_task_bad_input_exits_2(args, needle, tmp_path):
    r = runner.invoke(app, [*args, "--out", str(tmp_path)])
    assert r.exit_code == 2, r.output
    assert needle in r.output
