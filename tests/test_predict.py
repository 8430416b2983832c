"""``artmuscle predict`` and the identified robot: the written ``robot.toml`` is the fitted
model (delay and sensor offsets included), so ``predict`` reproduces the fit; ``--holdout``
never becomes a training log."""

from __future__ import annotations

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from typer.testing import CliRunner

from artmuscle.cli import app
from artmuscle.config import load_robot, robot_config
from artmuscle.config.schema import parse_robot, to_arm
from artmuscle.errors import ConfigError
from artmuscle.identify import write_native_log
from artmuscle.simulate import rollout
from lab_elbow import ELBOW, LAB_ARGS, LAB_PRES4, SHARED
from lab_elbow import cli_json as _json

REPO = Path(__file__).resolve().parents[1]
LAB_LOG = REPO / "examples" / "data" / "lab_elbow_step.csv"


@pytest.fixture(scope="module")
def native_log(tmp_path_factory) -> Path:
    """2 s of elbow steps simulated with a 30 ms command delay, 0.05 rad sensor offset."""
    arm = load_robot("thesis_arm_2dof")
    n = 200
    pdes = np.tile([1.5e5, 1.5e5, 2.0e5, 2.0e5], (n, 1))
    pdes[40:, 2:] = [3.0e5, 1.0e5]
    pdes[120:, 2:] = [1.0e5, 3.5e5]
    delayed = np.concatenate([np.repeat(pdes[:1], 3, axis=0), pdes[:-3]])
    x0 = arm.make_state([0.0, 0.0], pressures_pa=pdes[0])
    xs = np.asarray(rollout(arm, x0, jnp.asarray(delayed), 0.01))[:n]
    q = xs[:, :2] + np.random.default_rng(0).normal(0, 0.002, size=(n, 2))
    q[:, 0] = 0.0
    q[:, 1] += 0.05
    path = tmp_path_factory.mktemp("predict") / "steps.csv"
    write_native_log(path, 0.01 * np.arange(n), q, pdes)
    return path


# ----------------------------------------------------------------------------- schema
def test_delay_and_offset_are_validated_fields_of_the_description():
    data = robot_config("thesis_arm_2dof").model_dump(mode="python", exclude_none=True)
    assert load_robot("thesis_arm_2dof").imperfections is None  # embedded robots unchanged
    data["valve"]["delay_s"] = 0.02
    data["joints"][1]["angle_offset_rad"] = -0.1
    arm = to_arm(parse_robot(data))
    assert float(arm.imperfections.command_delay_s) == 0.02
    np.testing.assert_allclose(np.asarray(arm.imperfections.angle_offset_rad), [0.0, -0.1])
    assert arm.imperfections.braid is None and arm.imperfections.held_joints == ()
    data["valve"]["delay_s"] = -0.01
    with pytest.raises(ConfigError, match=r"valve\.delay_s.*allowed \[0, 10\]"):
        parse_robot(data)
    data["valve"]["delay_s"] = 0.0
    data["joints"][1]["angle_offset_rad"] = float("nan")
    with pytest.raises(ConfigError, match=r"joints\[1\]\.angle_offset_rad.*finite"):
        parse_robot(data)


# ----------------------------------------------------------------------------- --holdout
@pytest.mark.parametrize("args, match", [
    (["A.csv", "--holdout", "B.csv", "C.csv"], "--holdout B.csv --holdout C.csv"),
    (["A.csv", "--holdout=B.csv", "C.csv"], "--holdout B.csv --holdout C.csv"),
    (["A.csv", "--holdout", "A.csv"], "also a training log"),
    (["A.csv@0:2", "--holdout", "A.csv@1:3"], "also a training log"),
])
def test_a_held_out_log_is_never_trained_on(args, match):
    r = CliRunner().invoke(app, ["identify", *args, "--json"])
    assert r.exit_code == 2, r.output
    assert match in " ".join(r.output.split())  # rich wraps lines
    assert "Traceback" not in r.output


def test_disjoint_windows_of_one_log_may_train_and_hold_out(tmp_path):
    from artmuscle.cli._logs import check_disjoint, check_holdout_tokens

    check_disjoint(["A.csv@0:2"], ["A.csv@2:4", "B.csv"])
    check_holdout_tokens(["A.csv", "--holdout", "B.csv", "--holdout", "C.csv", "--json"])


def test_predict_bad_input_exits_2(native_log):
    r = CliRunner().invoke(app, ["predict", str(native_log), "--joint", "wrist", "--json"])
    assert r.exit_code == 2
    assert "--joint wrist" in r.output


# ----------------------------------------------------------------------------- round trip
def _round_trip(tmp_path: Path, fit_args: list[str], predict_args: list[str],
                free: str) -> tuple[dict, dict]:
    runner = CliRunner()
    out = tmp_path / "fit"
    r1 = runner.invoke(app, ["identify", *fit_args, "--free", free, "--starts", "1",
                             "--max-steps", "15", "--out", str(out), "--json"])
    assert r1.exit_code == 0, r1.output
    fit = _json(r1)
    r2 = runner.invoke(app, ["predict", *predict_args, "--robot", str(out / "robot.toml"),
                             "--out", str(tmp_path / "pred"), "--json"])
    assert r2.exit_code == 0, r2.output
    pred = _json(r2)
    assert set(pred) >= {"fit_percent", "rms_error_rad", "plots"}
    assert all(Path(p).is_file() for p in pred["plots"])
    # the written robot is the jointly fitted model, unidentifiable values included
    arm = load_robot(out / "robot.toml")
    for name, d in fit["identifiability"].items():
        if name == "delay_s":
            assert float(arm.imperfections.command_delay_s) == pytest.approx(d["value"])
        elif name == "elbow.angle_offset_rad":
            assert float(arm.imperfections.angle_offset_rad[1]) == pytest.approx(d["value"])
    return fit, pred


@pytest.mark.slow(minutes=1)
def test_identify_then_predict_gives_the_same_fit_on_synthetic_logs(native_log, tmp_path):
    log = str(native_log)
    fit, pred = _round_trip(tmp_path, [log, *ELBOW], [log, *ELBOW],
                            "damping_nms_rad,eps0_antagonist,angle_offset_rad,delay_s")
    assert fit["fit_percent"][log] > 80.0
    assert pred["fit_percent"][log] == pytest.approx(fit["fit_percent"][log], abs=0.01)
    assert pred["rms_error_rad"][log] == pytest.approx(fit["rms_error_rad"][log], rel=1e-4)


@pytest.mark.slow(minutes=2)
def test_identify_then_predict_gives_the_same_fit_on_the_real_elbow(tmp_path):
    """The lab's real elbow step (examples/data, 4 s of simwithinitpres4step around the
    step at 28.1 s), fitted and predicted on the same window."""
    win = f"{LAB_LOG}@27.5:31.5"
    args = [win, *ELBOW, *LAB_ARGS]
    fit, pred = _round_trip(
        tmp_path, args, args,
        "damping_nms_rad,k,eps0_agonist,eps0_antagonist,angle_offset_rad=-1.5:1.5,"
        "valve.flow_constant_m3_s,delay_s")
    assert fit["fit_percent"][win] > 90.0
    assert pred["fit_percent"][win] == pytest.approx(fit["fit_percent"][win], abs=0.01)


# ----------------------------------------------------------------------------- lab robot
#: 0-57.5 s of simwithinitpres4step (examples/data/README.md): both of its held-out windows.
#: thesis_arm_2dof_lab on windows it was not trained on (docs/identification.md), fit %.
LAB_HELD_OUT = {(SHARED / "simwithinitpres2step.csv.gz", "@183.3:187.8"): 92.39,
                (SHARED / "simwithinitpres2step.csv.gz", "@237:241.5"): 92.97,
                (LAB_PRES4, "@27.6:32.1"): 94.58,
                (LAB_PRES4, "@52.4:56.9"): 93.72,
                # the multisine log's 1.5 Hz oscillation, which the model does not capture
                (SHARED / "simwithinitpres1multisine.csv.gz", "@59:63.5"): 50.76,
                (SHARED / "simwithinitpres1multisine.csv.gz", "@80:84.5"): 58.36,
                # a co-contraction log (another pressure sum than the training steps')
                (SHARED / "compliancetestinitpres2step15.csv.gz", "@36.4:40.9"): 28.12,
                (SHARED / "compliancetestinitpres2step15.csv.gz", "@65.9:70.4"): 24.04}


def _lab_predict(path: Path) -> None:
    cases = {f"{p}{w}": want for (p, w), want in LAB_HELD_OUT.items() if p == path}
    r = CliRunner().invoke(app, ["predict", *cases, "--robot", "thesis_arm_2dof_lab",
                                 *ELBOW, *LAB_ARGS, "--json"])
    assert r.exit_code == 0, r.output
    got = _json(r)["fit_percent"]
    for w, want in cases.items():
        assert got[w] == pytest.approx(want, abs=0.05), w


def test_the_lab_robot_predicts_its_held_out_logs_as_documented():
    """An up step and its reversal of the held-out simwithinitpres4step (a .csv.gz, the
    braid states from the log before each window)."""
    assert load_robot("thesis_arm_2dof_lab").imperfections.braid is not None
    _lab_predict(LAB_PRES4)


@pytest.mark.skipif(not SHARED.is_dir(), reason="the shared lab elbow logs are not here")
def test_the_lab_robot_predicts_the_shared_held_out_log_as_documented():
    _lab_predict(SHARED / "simwithinitpres2step.csv.gz")


@pytest.mark.skipif(not SHARED.is_dir(), reason="the shared lab elbow logs are not here")
def test_the_lab_robot_predicts_the_multisine_as_documented():
    """Two windows of the multisine log (never trained on): the documented misfit, so that
    a model change that moves it shows here (docs/identification.md, the multisine)."""
    _lab_predict(SHARED / "simwithinitpres1multisine.csv.gz")


@pytest.mark.skipif(not SHARED.is_dir(), reason="the shared lab elbow logs are not here")
def test_the_lab_robot_predicts_a_co_contraction_log_as_documented():
    """A co-contraction log (never trained on): the documented misfit at another pressure
    sum (docs/identification.md, the co-contraction logs)."""
    _lab_predict(SHARED / "compliancetestinitpres2step15.csv.gz")
