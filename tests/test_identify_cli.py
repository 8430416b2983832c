"""``artmuscle identify``: native vs foreign round trip, outputs, bad input exit codes."""

from __future__ import annotations

import csv
import json
import math

import jax.numpy as jnp
import numpy as np
import pytest
from typer.testing import CliRunner

from artmuscle.cli import app
from artmuscle.config import load_robot
from artmuscle.identify import write_native_log
from artmuscle.simulate import rollout


def _json(result) -> dict:
    text = getattr(result, "stdout", None) or result.output
    start = text.index("{")
    return json.loads(text[start:text.rindex("}") + 1])


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """A native elbow log and the same data as a foreign export (per-signal times, deg, kPa)."""
    import equinox as eqx

    d = tmp_path_factory.mktemp("identify_cli")
    arm = load_robot("thesis_arm_2dof")
    true = eqx.tree_at(lambda a: a.joints.damping_nms_rad, arm, arm.joints.damping_nms_rad * 1.2)
    true = eqx.tree_at(lambda a: a.chain.link_inertia_kg_m2, true,
                       true.chain.link_inertia_kg_m2.at[0].multiply(1e8))
    n = 300
    pdes = np.tile([1.5e5, 1.5e5, 2.0e5, 2.0e5], (n, 1))
    pdes[50:, 2:] = [3.0e5, 1.0e5]
    pdes[170:, 2:] = [1.0e5, 3.5e5]
    x0 = true.make_state([0.0, 0.0], pressures_pa=pdes[0])
    xs = np.asarray(rollout(true, x0, jnp.asarray(pdes), 0.01))[:n]
    rng = np.random.default_rng(0)
    q = xs[:, :2] + rng.normal(0, 0.002, size=(n, 2))
    q[:, 0] = 0.0
    t = 0.01 * np.arange(n)
    native = d / "native.csv"
    write_native_log(native, t, q, pdes)
    foreign = d / "foreign.csv"
    with foreign.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["Time_elbow", "Elbow (deg)", "Time_p3", "P3 kPa", "Time_p4", "P4 kPa"])
        for k in range(n):
            w.writerow([repr(float(t[k])), repr(math.degrees(q[k, 1])), repr(float(t[k])),
                        repr(float(pdes[k, 2] / 1e3)), repr(float(t[k])),
                        repr(float(pdes[k, 3] / 1e3))])
    return d, native, foreign


FOREIGN_ARGS = ["--map", "q2_deg=Elbow (deg)", "--map", "pdes3_kpa=P3 kPa",
                "--map", "pdes4_kpa=P4 kPa", "--time-col-of", "q2_deg=Time_elbow",
                "--time-col-of", "pdes3_kpa=Time_p3", "--time-col-of", "pdes4_kpa=Time_p4"]
COMMON = ["--joint", "elbow", "--hold", "shoulder=0", "--free",
          "damping_nms_rad,eps0_agonist", "--starts", "1", "--max-steps", "25", "--json"]


@pytest.mark.slow
def test_foreign_log_round_trips_to_the_native_result(logs):
    d, native, foreign = logs
    runner = CliRunner()
    out = d / "out"
    # trained on the first step, the second held out (a held-out window never overlaps a
    # training one)
    train, held = f"{native}@0:1.6", f"{native}@1.6:2.99"
    r1 = runner.invoke(app, ["identify", train, *COMMON, "--out", str(out),
                             "--holdout", held])
    assert r1.exit_code == 0, r1.output
    doc1 = _json(r1)
    r2 = runner.invoke(app, ["identify", f"{foreign}@0:1.6", *COMMON, *FOREIGN_ARGS])
    assert r2.exit_code == 0, r2.output
    doc2 = _json(r2)
    for key in ("parameters", "fit_percent", "holdout_fit_percent", "rms_error_rad",
                "iterations", "robot_config"):
        assert key in doc1 and key in doc2
    for name, v in doc1["parameters"].items():
        assert doc2["parameters"][name] == pytest.approx(v, rel=1e-6)
    assert doc1["parameters"]["elbow.damping_nms_rad"] == pytest.approx(0.96, rel=0.05)
    assert list(doc1["fit_percent"]) == [train]
    assert doc1["fit_percent"][train] == pytest.approx(doc2["fit_percent"][f"{foreign}@0:1.6"])
    assert doc1["holdout_fit_percent"][held] > 90.0
    # outputs: a robot TOML the CLI accepts, overlay plots
    fitted = load_robot(doc1["robot_config"])
    assert float(fitted.joints.damping_nms_rad[1]) == pytest.approx(
        doc1["parameters"]["elbow.damping_nms_rad"])
    assert (out / "fit_overlay.png").stat().st_size > 0
    assert (out / "holdout_overlay.png").stat().st_size > 0
    assert json.loads((out / "identify.json").read_text())["iterations"] == doc1["iterations"]


def test_a_fit_whose_robot_cannot_be_written_keeps_its_outputs_and_exits_1(logs, monkeypatch):
    """A fitted model that is no valid robot description (forced here: the config check
    raises) fails the run (exit 1) after the fit's JSON, identify.json and the plots are
    written, and no robot.toml: the fit is not lost."""
    from artmuscle.errors import ConfigError
    from artmuscle.identify import report

    def invalid(cfg, res, name=None):
        raise ConfigError("joints[1]: eps0_antagonist = 0.3 must be below eps_max = 0.19")

    monkeypatch.setattr(report, "fitted_config", invalid)
    d, native, _ = logs
    out = d / "invalid_out"
    r = CliRunner().invoke(app, ["identify", f"{native}@0:1.6", *COMMON, "--out", str(out)])
    assert r.exit_code == 1, r.output
    doc = _json(r)
    assert doc["robot_config"] is None and "eps_max" in doc["robot_error"]
    assert json.loads((out / "identify.json").read_text())["robot_error"] == doc["robot_error"]
    assert (out / "fit_overlay.png").stat().st_size > 0
    assert not (out / "robot.toml").exists()
    assert "no robot.toml written" in " ".join(r.output.split())  # the console wraps lines


@pytest.mark.parametrize("extra, match", [
    (["--map", "q2_deg=Nope"], "column 'Nope' not found"),
    (["--time-col", "t_s", "--time-col-of", "q2_rad=t_s"], "not both"),
    (["--free", "stiction"], "unknown parameter"),
    (["--hold", "wrist=0"], "no joint 'wrist'"),
    (["--joint", "elbow", "--hold", "elbow=0"], "also identified"),
    (["--starts", "0"], "--starts"),
])
def test_bad_input_exits_2_with_one_message(logs, extra, match):
    _, native, _ = logs
    r = CliRunner().invoke(app, ["identify", str(native), "--json", *extra])
    assert r.exit_code == 2
    assert match in r.output
    assert "Traceback" not in r.output


def test_non_monotonic_log_exits_2(logs, tmp_path):
    _, native, _ = logs
    lines = native.read_text().splitlines()
    lines[10], lines[11] = lines[11], lines[10]
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    r = CliRunner().invoke(app, ["identify", str(bad), "--joint", "elbow", "--json"])
    assert r.exit_code == 2
    assert "not strictly increasing" in r.output
