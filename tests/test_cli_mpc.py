"""``artmuscle mpc``: the JSON contract, exit codes for bad input."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from artmuscle.cli import app

KEYS = ("controller", "samples", "task_metric_mean", "task_metric_p5", "task_metric_p95",
        "nominal_metric", "mean_tick_ms", "p99_tick_ms", "max_pressure_bar")


def _stdout(result) -> str:
    try:
        return result.stdout
    except (ValueError, AttributeError):
        return result.output


def _last_json(text: str) -> dict:
    start = text.index("{")
    return json.loads(text[start:])


@pytest.mark.parametrize("args, flag", [
    (["reach", "--samples", "0"], "--samples"),
    (["throw", "--controller", "pid"], "--controller"),
    (["max-ee-speed", "--mismatch", "gentle"], "--mismatch"),
    (["reach", "--rate-hz", "0"], "--rate-hz"),
    (["throw", "--horizon-s", "-1"], "--horizon-s"),
    (["reach", "--delay-ms", "-5"], "--delay-ms"),
    (["throw", "--control-weight", "-1"], "--control-weight"),
    (["reach", "--rate-hz", "1000", "--window-rate-hz", "300"], "--window-rate-hz"),
])
def test_bad_input_exits_2_naming_the_flag(args, flag):
    result = CliRunner().invoke(app, ["mpc", *args, "--json"])
    assert result.exit_code == 2, result.output
    assert flag in result.output
    assert "{" not in _stdout(result)


def test_bad_mismatch_file_names_the_field(tmp_path):
    bad = tmp_path / "plant.toml"
    bad.write_text("valve_flow_scale = 0.0\n")
    result = CliRunner().invoke(app, ["mpc", "reach", "--mismatch", str(bad), "--json"])
    assert result.exit_code == 2
    assert "valve_flow_scale" in result.output


def test_help_lists_the_three_tasks():
    result = CliRunner().invoke(app, ["mpc", "--help"])
    assert result.exit_code == 0
    for name in ("reach", "throw", "max-ee-speed"):
        assert name in result.output


@pytest.mark.slow
def test_json_contract_without_mismatch(tmp_path):
    result = CliRunner().invoke(app, [
        "mpc", "max-ee-speed", "--controller", "feedback", "--mismatch", "none",
        "--samples", "2", "--seed", "3", "--out", str(tmp_path), "--json"])
    assert result.exit_code == 0, result.output
    doc = _last_json(_stdout(result))
    for key in KEYS:
        assert key in doc, key
    assert doc["controller"] == "feedback" and doc["samples"] == 2
    assert doc["task_metric_mean"] == pytest.approx(doc["nominal_metric"], rel=2e-3)
    assert 0.0 <= doc["max_pressure_bar"] <= 5.0
    assert doc["p99_tick_ms"] >= doc["mean_tick_ms"] * 0.5 > 0
    assert (tmp_path / "summary.json").exists()
    assert (tmp_path / "mpc_max-ee-speed_feedback.png").exists()


@pytest.mark.slow
def test_adapt_valves_reports_the_estimate():
    """MPC with --adapt-valves on the model itself: the estimate stays at 1 and is reported."""
    result = CliRunner().invoke(app, [
        "mpc", "max-ee-speed", "--controller", "mpc", "--mismatch", "none", "--samples", "1",
        "--rate-hz", "100", "--horizon-s", "0.2", "--adapt-valves", "--control-weight", "0.01",
        "--json"])
    assert result.exit_code == 0, result.output
    doc = _last_json(_stdout(result))
    assert doc["adapt_valves"] is True and doc["control_track_weight"] == 0.01
    assert doc["valve_scale_estimate_mean"] == pytest.approx([1.0] * 4, abs=0.01)
    assert doc["task_metric_mean"] == pytest.approx(doc["nominal_metric"], rel=0.02)


@pytest.mark.slow
def test_offset_free_gains_report_the_estimates():
    """--offset-free on the gains, plant = the model: the filter finds no torque bias and
    valves at 1, the task as nominal; the JSON says so."""
    result = CliRunner().invoke(app, [
        "mpc", "max-ee-speed", "--controller", "feedback", "--mismatch", "none",
        "--samples", "1", "--offset-free", "--json"])
    assert result.exit_code == 0, result.output
    doc = _last_json(_stdout(result))
    assert doc["offset_free"] is True
    assert doc["torque_bias_estimate_mean_nm"] == pytest.approx([0.0, 0.0], abs=0.02)
    assert doc["valve_scale_estimate_mean"] == pytest.approx([1.0] * 4, abs=0.02)
    assert doc["task_metric_mean"] == pytest.approx(doc["nominal_metric"], rel=0.02)
