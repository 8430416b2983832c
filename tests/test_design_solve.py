"""Design exploration with real solves: one small throw shape (0.6 s, dt 0.04 s, N = 15),
compiled once and shared by every test here (and cached on disk for the next run)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import artmuscle
from artmuscle.cli import app
from artmuscle.config.schema import to_arm
from artmuscle.design import (
    apply_design,
    design_gradient,
    envelope_gradient,
    evaluate_point,
    finite_difference_gradient,
    optimize_design,
    parse_spec,
    solve_design,
)
from artmuscle.model.muscle import tondu_force

artmuscle.setup()  # x64 and the persistent compilation cache (shared with spawned workers)

SPEC_TOML = """
robot = "thesis_arm_2dof"
# dt 0.04 s keeps the tests quick but is coarse: the 10x finer re-simulation moves the throw
# by up to ~40 % here, so the accuracy gate is opened (the default is 5 %).
max_resim_error_pct = 60.0
[task]
name = "throw"
max_iter = 300
[task.options]
horizon_s = 0.6
dt_s = 0.04
[[parameters]]
name = "elbow.pulley_radius_m"
low = 0.012
high = 0.018
levels = 2
[[parameters]]
name = "elbow.muscle.braid_angle_deg"
low = 18.0
high = 22.0
levels = 2
"""
THESIS = {"elbow.pulley_radius_m": 0.015, "elbow.muscle.braid_angle_deg": 20.0}


@pytest.fixture(scope="module")
def spec():
    import tomllib

    return parse_spec(tomllib.loads(SPEC_TOML))


@pytest.fixture(scope="module")
def thesis_solution(spec):
    cfg = spec.robot_config()
    return solve_design(to_arm(apply_design(cfg, THESIS)), spec.task)


def _timeless(row):
    return {k: v for k, v in row.items() if k not in ("solve_time_s", "compile_time_s")}


def test_point_rows_are_reproducible_and_physical(spec):
    doc = spec.model_dump(mode="json")
    a = evaluate_point(doc, 0, "h", THESIS)
    b = evaluate_point(doc, 0, "h", THESIS)
    assert a.row["status"] == "ok", a.row["error"]
    assert _timeless(a.row) == _timeless(b.row)
    np.testing.assert_array_equal(a.xs, b.xs)
    r = a.row
    assert r["throw_distance_m"] > 0.3 and r["air_g"] > 0.0 and r["limit_violation_deg"] < 2
    assert 0.0 < r["resim_error_pct"] < 60.0
    for j in ("shoulder", "elbow"):
        assert r[f"peak_stiffness_nm_rad_{j}"] >= r[f"mean_stiffness_nm_rad_{j}"] > 0.0
    # the elbow torque cannot exceed R times the agonist's strongest pull at 5 bar
    arm = to_arm(apply_design(spec.robot_config(), THESIS))
    jp = arm.joints
    eps_min = jp.eps0_agonist[1] - jp.pulley_radius_m[1] * np.radians(28.5) \
        / jp.agonist.rest_length_m[1]
    from artmuscle.model.muscle import MuscleParams

    m = MuscleParams(jp.agonist.rest_length_m[1], jp.agonist.braid_angle_rad[1],
                     jp.agonist.k[1], jp.agonist.rest_radius_m[1])
    bound = float(jp.pulley_radius_m[1] * tondu_force(eps_min, 5e5, m))
    assert 0.0 < r["peak_torque_nm_elbow"] <= bound


def test_a_design_outside_the_schema_is_a_failed_row_not_an_exception(spec):
    row = evaluate_point(spec.model_dump(mode="json"), 3, "h",
                         {"elbow.pulley_radius_m": -0.01,
                          "elbow.muscle.braid_angle_deg": 20.0}).row
    assert row["status"] == "failed" and "pulley_radius_m" in row["error"]


def test_the_solution_is_a_kkt_point_of_the_control_box(thesis_solution):
    """What the envelope theorem needs: dJ/du ~ 0 on free controls, pushing outwards on the
    clamped ones (the solver may stop on its regularisation schedule, not on this)."""
    import jax

    task, sol, _ = thesis_solution
    ocp = task.ocp
    g = np.asarray(jax.grad(ocp.total_cost)(sol.us))
    us, lo, hi = np.asarray(sol.us), np.asarray(ocp.u_lower), np.asarray(ocp.u_upper)
    at_lo, at_hi = np.isclose(us, lo, atol=1e-9), np.isclose(us, hi, atol=1e-9)
    free = ~(at_lo | at_hi)
    scale = np.abs(g).max()
    assert free.sum() > 5 and (~free).sum() > 5
    assert np.abs(g[free]).max() < 1e-2 * scale
    assert np.all(g[at_lo] > -1e-2 * scale) and np.all(g[at_hi] < 1e-2 * scale)


def test_envelope_gradient_matches_finite_differences_of_resolved_optima(spec,
                                                                        thesis_solution):
    _, sol, _ = thesis_solution
    cfg = spec.robot_config()
    cost, g = envelope_gradient(cfg, spec.task, THESIS, sol.us)
    np.testing.assert_allclose(cost, float(sol.cost), rtol=1e-10)
    fd = finite_difference_gradient(cfg, spec.task, THESIS, sol.us, rel_step=1e-3)
    np.testing.assert_allclose(g, fd, rtol=0.02)
    assert np.all(np.abs(g) > 1e-3)  # both parameters matter


def test_static_parameters_fall_back_to_finite_differences(spec, thesis_solution):
    _, sol, _ = thesis_solution
    values = {**THESIS, "pressure.max_bar": 5.0}
    g, methods = design_gradient(spec.robot_config(), spec.task, values, sol.us)
    assert methods == ["envelope", "envelope", "finite-difference"]
    assert g[2] < 0.0  # a higher supply pressure throws further: the optimal cost drops


def test_optimize_improves_the_throw_within_bounds(spec):
    cfg = spec.robot_config()
    start = {"elbow.pulley_radius_m": 0.013}
    res = optimize_design(apply_design(cfg, {"elbow.muscle.braid_angle_deg": 20.0}),
                          spec.task, start, {"elbow.pulley_radius_m": (0.012, 0.018)},
                          iterations=2, max_resim_error_pct=spec.max_resim_error_pct)
    assert res.cost < res.cost_start
    assert res.metric > res.metric_start and res.improvement_pct > 0
    assert 0.012 <= res.parameters["elbow.pulley_radius_m"] <= 0.018


def _json(result):
    out = getattr(result, "stdout", result.output)
    return json.loads(out[out.index("{"):])


def test_cli_sweep_and_optimize(tmp_path, spec):
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(SPEC_TOML)
    out = tmp_path / "sweep"
    runner = CliRunner()
    r = runner.invoke(app, ["design", "sweep", str(spec_file), "--workers", "0", "--out",
                            str(out), "--json"])
    assert r.exit_code == 0, r.output
    doc = _json(r)
    assert doc["points"] == 4 and doc["failed"] == 0 and doc["computed"] == 4
    assert set(doc["best"]["parameters"]) == {"elbow.pulley_radius_m",
                                              "elbow.muscle.braid_angle_deg"}
    assert Path(doc["results_path"]).is_file() and doc["seconds"] > 0
    for key in ("pairs_png", "pareto_png", "best_motion_png"):
        assert Path(doc["files"][key]).stat().st_size > 10_000
    r = runner.invoke(app, ["design", "sweep", str(spec_file), "--workers", "0", "--out",
                            str(out), "--json", "--no-plots"])
    assert r.exit_code == 0 and _json(r)["computed"] == 0 and _json(r)["skipped"] == 4
    r = runner.invoke(app, ["design", "optimize", "--task", "throw", "--free",
                            "elbow.pulley_radius_m", "--from", str(out), "--iterations", "1",
                            "--out", str(tmp_path / "opt"), "--json"])
    assert r.exit_code == 0, r.output
    opt = _json(r)
    assert {"parameters", "metric", "improvement_pct", "iterations"} <= set(opt)
    assert opt["metric"] >= doc["best"]["metric"] - 1e-9
    assert opt["metric_start"] == pytest.approx(doc["best"]["metric"], rel=1e-9)


@pytest.mark.parametrize("args, fragment", [
    (["design", "sweep", "missing.toml", "--json"], "not found"),
    (["design", "sweep", "SPEC", "--backend", "dask"], "--backend"),
    (["design", "sweep", "SPEC", "--ray-address", "x:1"], "--ray-address"),
    (["design", "optimize", "--task", "throw", "--free", "elbow.pully"], "pully"),
    (["design", "optimize", "--task", "throw", "--free", "elbow.pulley_radius_m",
      "--bounds", "0.01"], "--bounds"),
])
def test_cli_bad_input_exits_2(tmp_path, args, fragment):
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(SPEC_TOML)
    args = [str(spec_file) if a == "SPEC" else a for a in args]
    args += ["--out", str(tmp_path / "o")]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2, r.output
    assert fragment in r.output
