"""MCAP out (issue 19): ``run --log x.mcap`` writes ROS 2 JointState topics that read back
through ``predict`` as the CSV log of the same run does."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from artmuscle.cli import app
from artmuscle.config import load_robot
from artmuscle.errors import InputError
from artmuscle.io.logs import read_log, write_native_log
from artmuscle.io.mcap_log import (
    JOINT_TOPIC,
    P_TOPIC,
    PDES_TOPIC,
    csv_to_mcap,
    layout_mapping,
    write_mcap_log,
)
from artmuscle.io.trajectory import is_complete_log, log_columns, sidecar_path

pytest.importorskip("mcap_ros2")
pytest.importorskip("rosbags")
runner = CliRunner()


def _motion(n: int = 150, dt: float = 0.01):
    t = 0.25 + dt * np.arange(n)  # a log need not start at 0
    q = np.stack([0.1 * np.sin(t), 0.3 + 0.2 * np.sin(3 * t)], axis=1)
    dq = np.stack([0.1 * np.cos(t), 0.6 * np.cos(3 * t)], axis=1)
    pdes = np.tile([1.5e5, 1.5e5, 2.0e5, 2.0e5], (n, 1))
    pdes[n // 2:, 2:] = [3.0e5, 1.0e5]
    p = pdes * 0.97
    return t, q, dq, pdes, p


def test_mcap_topics_are_joint_states_with_names_and_pascal(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    t, q, dq, pdes, p = _motion(5)
    path = write_mcap_log(tmp_path / "x.mcap", log_columns(2, p=True),
                          np.column_stack([t, q, dq, p / 1e5, pdes / 1e5]), ("shoulder", "elbow"))
    with path.open("rb") as f:
        msgs = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert len(msgs) == 15
    assert sorted({c.topic for _, c, _, _ in msgs}) == sorted([JOINT_TOPIC, PDES_TOPIC, P_TOPIC])
    assert {s.name for s, _, _, _ in msgs} == {"sensor_msgs/msg/JointState"}
    first = {c.topic: m for _, c, _, m in msgs[:3]}
    assert list(first[JOINT_TOPIC].name) == ["shoulder", "elbow"]
    np.testing.assert_allclose(first[JOINT_TOPIC].position, q[0], rtol=1e-15)
    assert list(first[PDES_TOPIC].name) == ["shoulder_agonist", "shoulder_antagonist",
                                            "elbow_agonist", "elbow_antagonist"]
    np.testing.assert_allclose(first[PDES_TOPIC].effort, pdes[0], rtol=1e-15)
    np.testing.assert_allclose(first[P_TOPIC].effort, p[0], rtol=1e-15)
    stamp = first[JOINT_TOPIC].header.stamp
    assert stamp.sec * 10**9 + stamp.nanosec == 250_000_000


def test_mcap_reads_back_like_the_csv_without_a_map(tmp_path):
    t, q, dq, pdes, p = _motion()
    csv_path = tmp_path / "log.csv"
    write_native_log(csv_path, t, q, pdes, dq_rad_s=dq, p_pa=p)
    mcap = csv_to_mcap(csv_path, tmp_path / "log.mcap", ("shoulder", "elbow"))
    ref, log = read_log(str(csv_path), 2), read_log(str(mcap), 2)
    assert log.n_samples == ref.n_samples == 150
    np.testing.assert_allclose(log.t_s, ref.t_s - t[0], atol=1e-12)  # from the first message
    for field in ("q_rad", "dq_rad_s", "pdes_pa", "p_pa"):
        np.testing.assert_allclose(getattr(log, field), getattr(ref, field), rtol=1e-12,
                                   atol=1e-12, err_msg=field)  # interpolated on a shifted grid
    windowed = read_log(f"{mcap}@0.195:0.505", 2)  # windows in s from the first message
    assert windowed.n_samples == 31


def test_layout_mapping_and_bad_mcap_input(tmp_path):
    assert layout_mapping(1, False) == {"q1_rad": "position[0]", "dq1_rad_s": "velocity[0]",
                                        "pdes1_pa": f"{PDES_TOPIC}:effort[0]",
                                        "pdes2_pa": f"{PDES_TOPIC}:effort[1]"}
    with pytest.raises(InputError, match="'pdes4_bar' missing for a 2-joint arm"):
        write_mcap_log(tmp_path / "bad.mcap", log_columns(2)[:-1], [], ("a", "b"))


@pytest.mark.slow(minutes=1)
@pytest.mark.socket
def test_run_log_mcap_reads_back_through_predict_as_its_csv(tmp_path):
    from artmuscle.hardware.module_sim import SimulatedModule

    module = SimulatedModule(load_robot("thesis_arm_2dof"), "127.0.0.1", 0).start()
    try:
        device = "{}:{}".format(*module.address)
        docs = {}
        for name in ("run.csv", "run.mcap"):
            r = runner.invoke(app, ["run", "--device", device, "--controller", "pi-track",
                                    "--period-ms", "10", "--duration-s", "1.0", "--log",
                                    str(tmp_path / name), "--json"])
            assert r.exit_code == 0, r.output
            docs[name] = json.loads(r.stdout)
    finally:
        module.stop()
    mcap = tmp_path / "run.mcap"
    assert docs["run.mcap"]["log"] == str(mcap)
    assert not (tmp_path / "run.mcap.csv").exists()
    assert is_complete_log(mcap)
    assert json.loads(sidecar_path(mcap).read_text())["rows"] == docs["run.mcap"]["ticks"]
    # the same run's CSV, converted as `run` converts its own
    converted = csv_to_mcap(tmp_path / "run.csv", tmp_path / "same_run.mcap",
                            load_robot("thesis_arm_2dof").joint_names)
    out = {}
    for log in (tmp_path / "run.csv", converted, mcap):
        r = runner.invoke(app, ["predict", str(log), "--robot", "thesis_arm_2dof", "--json"])
        assert r.exit_code == 0, r.output
        out[log.name] = json.loads(r.stdout)
    fit_csv = out["run.csv"]["fit_percent"][str(tmp_path / "run.csv")]
    fit_mcap = out["same_run.mcap"]["fit_percent"][str(converted)]
    assert np.isfinite(fit_csv) and fit_mcap == pytest.approx(fit_csv, rel=1e-9, abs=1e-9)
    assert out["same_run.mcap"]["rms_error_rad"][str(converted)] == pytest.approx(
        out["run.csv"]["rms_error_rad"][str(tmp_path / "run.csv")], rel=1e-9)
    assert np.isfinite(out["run.mcap"]["fit_percent"][str(mcap)])


@pytest.mark.slow(minutes=1)
def test_simulate_log_mcap_is_its_trajectory_csv(tmp_path):
    """``simulate --log x.mcap`` (the simulated pressures as the measured topic) reads back as
    the trajectory.csv that ``--out`` writes of the same simulation."""
    r = runner.invoke(app, ["simulate", "--pressures-bar", "2,2,2,2", "--step-at-s", "0.1",
                            "--step-to-bar", "3,1,3,1", "--duration-s", "0.3", "--dt-s",
                            "0.002", "--out", str(tmp_path), "--log",
                            str(tmp_path / "sim.mcap"), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["log"] == str(tmp_path / "sim.mcap")
    ref = read_log(str(tmp_path / "trajectory.csv"), 2)
    log = read_log(str(tmp_path / "sim.mcap"), 2)
    assert log.n_samples == ref.n_samples == 151
    for field in ("q_rad", "dq_rad_s", "pdes_pa", "p_pa"):  # the CSV has 9 digits, MCAP 17
        np.testing.assert_allclose(getattr(log, field), getattr(ref, field), rtol=1e-8,
                                   atol=1e-12, err_msg=field)
    assert np.ptp(log.p_pa[:, 0]) > 0.5e5  # the simulated pressures, not the commands
    r = runner.invoke(app, ["simulate", "--pressures-bar", "2,2,2,2", "--duration-s", "0.1",
                            "--log", str(tmp_path / "no" / "x.mcap"), "--json"])
    assert r.exit_code == 2 and "--log" in r.output
