"""``run --live`` (issue 19): the streamed log's rows reach Foxglove on the MCAP log's topics."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from artmuscle.cli import app
from artmuscle.config import load_robot
from artmuscle.io.mcap_log import JOINT_TOPIC, PDES_TOPIC
from artmuscle.io.trajectory import LogStream, log_columns

foxglove = pytest.importorskip("foxglove")


def _recorded(path) -> list[tuple[str, dict]]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(c.topic, json.loads(m.data)) for _, c, m in make_reader(f).iter_messages()]


def test_live_view_publishes_each_row_once_as_it_is_flushed(tmp_path):
    from artmuscle.io.live import LiveView

    ctx = foxglove.Context()
    sink = foxglove.open_mcap(tmp_path / "seen.mcap", context=ctx)
    log = tmp_path / "run.csv"
    stream = LogStream(log, log_columns(2, extra=("label", "late")), flush_s=1e9, max_rows=4)
    view = LiveView(log, ("shoulder", "elbow"), server=False, context=ctx)
    view._stop.set()  # drive the polls by hand
    view._thread.join()
    for k in range(6):  # 4 rows flushed (max_rows), 2 still buffered
        stream.append([0.01 * k, 0.1 * k, 0.2, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0], (k, 0))
    assert view.publish_new_rows() == 4
    assert view.publish_new_rows() == 0
    stream.close()
    view.close()
    sink.close()
    seen = _recorded(tmp_path / "seen.mcap")
    joints = [m for t, m in seen if t == JOINT_TOPIC]
    pdes = [m for t, m in seen if t == PDES_TOPIC]
    assert view.rows == len(joints) == len(pdes) == 6
    assert joints[5]["name"] == ["shoulder", "elbow"]
    np.testing.assert_allclose(joints[5]["position"], [0.5, 0.2])
    assert joints[5]["header"]["stamp"] == {"sec": 0, "nanosec": 50_000_000}
    np.testing.assert_allclose(pdes[0]["effort"], [1e5, 2e5, 3e5, 4e5])


@pytest.mark.socket
def test_run_live_streams_while_it_runs(tmp_path, monkeypatch):
    from artmuscle.hardware.module_sim import SimulatedModule
    from artmuscle.io import live

    monkeypatch.setattr(live, "DEFAULT_PORT", 0)  # any free port: tests run side by side
    # lockstep: the loop ticks on each frame of the module, which serves from a thread of this
    # process; on the clock, a loaded CI machine once starved that thread of every frame
    # for the whole run (no_feedback), which is not what this test is about
    module = SimulatedModule(load_robot("thesis_arm_2dof"), "127.0.0.1", 0,
                             lockstep=True).start()
    try:
        r = CliRunner().invoke(app, ["run", "--device", "{}:{}".format(*module.address),
                                     "--period-ms", "10", "--duration-s", "0.5", "--live",
                                     "--lockstep", "--json"])
    finally:
        module.stop()
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["log"] is None and doc["log_complete"] is None
    # the loop ran its whole 0.5 s: 50 ticks, each on a frame (the first on the reply to
    # the initialisation, which is not counted as a frame)
    assert doc["stop_reason"] == "completed" and doc["ok"]
    assert doc["ticks"] == 50 and doc["frames_received"] >= 49
