"""Braid hysteresis in the identification and in the robot description: the ``[hysteresis]``
section switches the Bouc-Wen element on, ``identify`` fits it (its states start from each
window's direction of approach) and writes it, ``predict`` reproduces the fit with it."""

from __future__ import annotations

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from typer.testing import CliRunner

import artmuscle.config as config_pkg
from artmuscle.cli import app
from artmuscle.config import load_robot, robot_config
from artmuscle.config.schema import parse_robot, to_arm
from artmuscle.errors import ConfigError
from artmuscle.identify import free_parameters, identify, read_log, write_native_log
from artmuscle.identify.model import approach_path, braid_states_after
from artmuscle.identify.report import summary
from artmuscle.simulate import rollout
from artmuscle.units import PA_PER_BAR
from lab_elbow import ELBOW, LAB_ARGS, LAB_PRES4
from lab_elbow import cli_json as _json

#: The hysteresis of the synthetic robot (N, N/bar, 1).
HYST = {"dry_force_n": 8.0, "force_per_bar_n": 4.0, "yield_contraction": 0.004}


def _robot(hyst: dict | None = None, **elbow) -> dict:
    data = robot_config("thesis_arm_2dof").model_dump(mode="python", exclude_none=True)
    if hyst is not None:
        data["hysteresis"] = dict(hyst)
    data["joints"][1].update(elbow)
    return data


# ----------------------------------------------------------------------------- schema
def test_the_hysteresis_section_switches_the_braid_element_on():
    assert load_robot("thesis_arm_2dof").imperfections is None  # embedded: off
    arm = to_arm(parse_robot(_robot(HYST)))
    assert arm.nx == 8 * arm.n_joints
    braid = arm.imperfections.braid
    np.testing.assert_allclose(np.asarray(braid.dry_force_n), 8.0)
    np.testing.assert_allclose(np.asarray(braid.force_per_pa), 4.0 / PA_PER_BAR)
    assert arm.make_state([0.0, 0.1]).shape == (8 * arm.n_joints,)
    off = to_arm(parse_robot(_robot({**HYST, "enabled": False})))
    assert off.imperfections is None and off.nx == 6 * off.n_joints
    with pytest.raises(ConfigError, match=r"hysteresis\.yield_contraction"):
        parse_robot(_robot({**HYST, "yield_contraction": 0.0}))


def test_the_braid_starts_from_the_path_that_led_to_the_window():
    arm = to_arm(parse_robot(_robot(HYST)))
    t = 0.01 * np.arange(600)
    q = np.zeros((600, 2))

    def z_after(q_elbow: np.ndarray, t0: float = 5.0) -> np.ndarray:
        q[:, 1] = q_elbow
        path = approach_path(t, q, t0)
        assert np.all(np.abs(path[1:-1] - path[:-2]).max(axis=1) >= 2e-3 - 1e-12)
        return np.asarray(braid_states_after(arm, jnp.asarray(path)))

    rise = np.clip((t - 1.0) / 0.5, 0.0, 1.0) * 0.8  # 0 -> 0.8 rad, then rest + noise
    noise = np.random.default_rng(0).normal(0, 5e-4, 600)
    # after a rise the agonist has shortened (z -> +1), the antagonist stretched (z -> -1)
    np.testing.assert_allclose(z_after(rise + noise)[2:], [1.0, -1.0], atol=0.02)
    np.testing.assert_allclose(z_after(0.8 - rise + noise)[2:], [-1.0, 1.0], atol=0.02)
    np.testing.assert_allclose(z_after(rise, t0=0.5), 0.0)  # no motion before: virgin
    # an overshoot then a settle of 0.05 rad from below: the braid is between the two
    over = rise + np.where(t > 1.5, 0.2 * np.clip((2.5 - t), 0, 1) - 0.05 * np.clip(
        (t - 2.5), 0, 1), 0.0)
    z = z_after(over)
    assert -1.0 < z[2] < 0.0 < z[3] < 1.0
    assert z[0] == z[1] == 0.0  # the held shoulder did not move


# ----------------------------------------------------------------------------- synthetic
def _steps(n: int = 700) -> np.ndarray:
    """Elbow settling for 2.5 s, up at 2.5 s, down at 4.5 s (sum 4.2 bar); shoulder at
    1.5 / 1.5 bar."""
    pdes = np.tile([1.5e5, 1.5e5, 1.1e5, 3.1e5], (n, 1))
    pdes[250:, 2:] = [3.1e5, 1.1e5]
    pdes[450:, 2:] = [1.6e5, 2.6e5]
    return pdes


def _simulate(arm, pdes: np.ndarray, delay_samples: int, seed: int) -> np.ndarray:
    """Measured elbow angles ``(N, 2)`` (shoulder held at 0): 2 mrad noise."""
    held = arm.with_imperfections(held_joints=(0,))
    delayed = np.concatenate([np.repeat(pdes[:1], delay_samples, axis=0),
                              pdes[:-delay_samples]])
    x0 = held.make_state([0.0, 0.0], pressures_pa=pdes[0])
    xs = np.asarray(rollout(held, x0, jnp.asarray(delayed), 0.01))[:pdes.shape[0]]
    q = xs[:, :2] + np.random.default_rng(seed).normal(0, 0.002, size=(len(pdes), 2))
    q[:, 0] = 0.0
    return q


FREE = ["elbow.damping_nms_rad", "elbow.k", "valve.flow_constant_m3_s", "delay_s",
        "hysteresis.dry_force_n", "hysteresis.force_per_pa", "hysteresis.yield_contraction"]


@pytest.mark.slow(minutes=2)
def test_synthetic_recovery_with_hysteresis_on(tmp_path):
    """Logs from a perturbed robot (+-20 % on every free parameter, 2 mrad noise, 20 ms
    delay) are identified back within 3 % on every identifiable parameter."""
    base_hyst = {"dry_force_n": 8.0, "force_per_bar_n": 4.0, "yield_contraction": 0.004}
    base = to_arm(parse_robot(_robot(base_hyst, damping_nms_rad=0.8)))
    true_hyst = {"dry_force_n": 9.6, "force_per_bar_n": 3.2, "yield_contraction": 0.0048}
    data = _robot(true_hyst, damping_nms_rad=0.64)
    data["joints"][1]["muscle"]["k"] *= 1.2
    data["valve"]["flow_constant_cm3_s"] *= 0.8
    truth = to_arm(parse_robot(data))
    pdes = _steps()
    logs, paths = [], []
    for seed in (0, 1):
        path = tmp_path / f"steps{seed}.csv"
        write_native_log(path, 0.01 * np.arange(len(pdes)), _simulate(truth, pdes, 2, seed),
                         pdes)
        whole = read_log(str(path), 2)
        logs.append(read_log(f"{path}@2.0:6.99", 2))  # from rest, after the settling
        paths.append(approach_path(whole.t_s, whole.q_rad, 2.0))
    specs = free_parameters(base, (1,), FREE)
    res = identify(base, logs, (1,), specs, hold_rad={0: 0.0}, n_starts=1, max_steps=40,
                   approach=paths)
    want = {"elbow.damping_nms_rad": 0.64, "elbow.k": 1.2 * 1.2,
            "valve.flow_constant_m3_s": 0.8 * 380e-6, "delay_s": 0.02,
            "hysteresis.dry_force_n": 9.6, "hysteresis.force_per_pa": 3.2 / PA_PER_BAR,
            "hysteresis.yield_contraction": 0.0048}
    got = res.parameters()
    identified = [n for n, v in got.items() if v is not None]
    assert {"elbow.damping_nms_rad", "elbow.k", "delay_s"} <= set(identified)
    for name in identified:
        assert got[name] == pytest.approx(want[name], rel=0.03), name
    assert min(f.fit_percent for f in res.files) > 95.0
    # the fit quality report: std from the covariance, correlations of the free parameters
    doc = summary(res)
    corr = np.array(doc["correlation"]["matrix"])
    assert doc["correlation"]["parameters"] == FREE and corr.shape == (7, 7)
    np.testing.assert_allclose(np.diag(corr), 1.0, atol=1e-9)
    np.testing.assert_allclose(corr, corr.T, atol=1e-9)
    for spec, d in zip(specs, doc["identifiability"].values(), strict=True):
        assert d["std"] == pytest.approx(d["relative_std"] * spec.scale)
        assert d["at_bound"] == (d["value"] in (spec.lower, spec.upper))
    # the dry and the pressure part of the braid friction act together on these steps
    i, j = FREE.index("hysteresis.dry_force_n"), FREE.index("hysteresis.force_per_pa")
    assert abs(corr[i, j]) > 0.9


# ----------------------------------------------------------------------------- round trip


def _round_trip(tmp_path: Path, windows: list[str], extra: list[str], free: str
                ) -> tuple[dict, dict]:
    runner = CliRunner()
    out = tmp_path / "fit"
    r1 = runner.invoke(app, ["identify", *windows, *ELBOW, *extra, "--free", free,
                             "--hysteresis", "--starts", "1", "--max-steps", "12",
                             "--out", str(out), "--json"])
    assert r1.exit_code == 0, r1.output
    r2 = runner.invoke(app, ["predict", *windows, *ELBOW, *extra,
                             "--robot", str(out / "robot.toml"), "--json"])
    assert r2.exit_code == 0, r2.output
    fit, pred = _json(r1), _json(r2)
    assert fit["hysteresis"] is True and fit["hysteresis_caveat"] is None
    arm = load_robot(out / "robot.toml")
    assert arm.imperfections.braid is not None
    assert float(arm.imperfections.braid.dry_force_n[0]) == pytest.approx(
        fit["identifiability"]["hysteresis.dry_force_n"]["value"])
    for w in windows:
        assert pred["fit_percent"][w] == pytest.approx(fit["fit_percent"][w], abs=0.01)
    return fit, pred


@pytest.mark.slow(minutes=2)
def test_round_trip_with_hysteresis_on_a_synthetic_log(tmp_path):
    """A window after a rise: its braid states start saturated, in fit and predict alike."""
    base = to_arm(parse_robot(_robot(HYST)))
    pdes = _steps()
    path = tmp_path / "steps.csv"
    write_native_log(path, 0.01 * np.arange(len(pdes)), _simulate(base, pdes, 2, 0), pdes)
    fit, _ = _round_trip(tmp_path, [f"{path}@3.5:6.99"], [],
                         "damping_nms_rad,delay_s,hysteresis.dry_force_n")
    assert fit["fit_percent"][f"{path}@3.5:6.99"] > 90.0


@pytest.mark.slow(minutes=2)
def test_round_trip_with_hysteresis_on_the_shared_logs(tmp_path):
    """An up step and the reversal after it of the real elbow: the first 57.5 s of the
    shared simwithinitpres4step.csv.gz, copied to examples/data (.csv.gz read directly)."""
    log = LAB_PRES4
    windows = [f"{log}@27.6:32.1", f"{log}@52.4:56.9"]
    _round_trip(tmp_path, windows, LAB_ARGS,
                "damping_nms_rad,k,eps0_agonist,eps0_antagonist,angle_offset_rad=-1.5:1.5,"
                "valve.flow_constant_m3_s,delay_s")


LAB_TOML = Path(config_pkg.__file__).parent / "thesis_arm_2dof_lab.toml"


@pytest.mark.parametrize("flag", ["--no-hysteresis", "--hysteresis"])
def test_the_braid_is_written_as_it_was_fitted(tmp_path, flag):
    """``--no-hysteresis`` on ``thesis_arm_2dof_lab`` (which has a braid) fits without the
    element: the written robot has it switched off. ``--hysteresis`` on the same robot with
    its ``[hysteresis]`` switched off and Stribeck values in it fits a braid without them: the
    written robot has none. Either way ``predict`` gives the fit's numbers (the written robot
    used to keep the base's braid on, or its Stribeck values: 0.2-13 points apart on the lab's
    logs)."""
    robot = "thesis_arm_2dof_lab"
    if flag == "--hysteresis":
        text = LAB_TOML.read_text()
        assert text.count("[hysteresis]\nenabled = true\n") == 1
        robot = tmp_path / "braid_off.toml"
        robot.write_text(text.replace("[hysteresis]\nenabled = true\n", "[hysteresis]\n"
                                      "enabled = false\nstribeck_ratio = 40.0\n"
                                      "stribeck_rate_1_s = 0.02\n"))
    win = f"{LAB_PRES4}@27.6:32.1"
    out = tmp_path / "fit"
    runner = CliRunner()
    r1 = runner.invoke(app, ["identify", win, *ELBOW, *LAB_ARGS, "--robot", str(robot), flag,
                             "--free", "damping_nms_rad,eps0_agonist", "--starts", "1",
                             "--max-steps", "3", "--out", str(out), "--json"])
    assert r1.exit_code == 0, r1.output
    fit = _json(r1)
    assert fit["hysteresis"] is (flag == "--hysteresis")
    braid = load_robot(out / "robot.toml").imperfections.braid
    if flag == "--hysteresis":
        assert braid is not None and braid.stribeck_ratio is None
    else:
        assert braid is None and load_robot(robot).imperfections.braid is not None
    r2 = runner.invoke(app, ["predict", win, *ELBOW, *LAB_ARGS, "--robot", str(out / "robot.toml"),
                             "--json"])
    assert r2.exit_code == 0, r2.output
    assert _json(r2)["fit_percent"][win] == pytest.approx(fit["fit_percent"][win], abs=0.01)


# ----------------------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def lab_log(tmp_path_factory) -> Path:
    pdes = _steps(200)
    path = tmp_path_factory.mktemp("bad") / "steps.csv"
    q = np.zeros((200, 2))
    write_native_log(path, 0.01 * np.arange(200), q, pdes)
    return path


def test_hysteresis_parameters_with_no_hysteresis_are_refused(lab_log):
    r = CliRunner().invoke(app, ["identify", str(lab_log), *ELBOW, "--no-hysteresis",
                                 "--free", "damping_nms_rad,hysteresis.dry_force_n", "--json"])
    assert r.exit_code == 2, r.output
    assert "--no-hysteresis" in r.output


@pytest.mark.parametrize("window, match", [
    ("@1.0:9.0", "after the log's last sample"),
    ("@-5:1.0", "before the log's first sample"),
    ("@0.6:1.9", "never change over the window used"),
])
def test_bad_windows_exit_2_with_one_message(lab_log, window, match):
    r = CliRunner().invoke(app, ["identify", f"{lab_log}{window}", *ELBOW, "--json"])
    assert r.exit_code == 2, r.output
    assert match in r.output
    assert "Traceback" not in r.output
