"""ROS logs in (issue 19): JointState topics of rosbag2 (sqlite3, MCAP) and ROS 1 bags read
through the same mapping as CSV exports and give the same resampled log."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from artmuscle.errors import InputError
from artmuscle.io.logs import read_log, write_native_log

rosbags = pytest.importorskip("rosbags")

#: The lab's joint order (issue 19), unlike the robot's: the elbow is "EF", 4th.
LAB_NAMES = ["SA", "SF", "AR", "EF", "WA", "WF", "PS"]
#: The 2-DoF arm's elbow agonist / antagonist desired pressures sit in effort[6], effort[7].
MAPPING = {"q1_rad": "SF", "q2_rad": "EF", "pdes3_bar": "effort[6]", "pdes4_bar": "effort[7]",
           "pdes1_bar": "effort[2]", "pdes2_bar": "effort[3]"}
T0_NS = 1_700_000_000_123_456_789  # an epoch stamp (float64 seconds would keep ~0.2 us)


def _motion(n: int = 120, dt: float = 0.01):
    t = dt * np.arange(n)
    q = np.stack([0.1 * np.sin(t), 0.3 + 0.2 * np.sin(3 * t)], axis=1)
    pdes = np.tile([1.5e5, 1.5e5, 2.0e5, 2.0e5], (n, 1))
    pdes[n // 2:, 2:] = [3.0e5, 1.0e5]
    return t, q, pdes


def _messages(typestore, t, q, pdes):
    js = typestore.types["sensor_msgs/msg/JointState"]
    header = typestore.types["std_msgs/msg/Header"]
    stamp = typestore.types["builtin_interfaces/msg/Time"]
    for k in range(len(t)):
        ns = T0_NS + round(t[k] * 1e9)
        pos = np.zeros(7)
        pos[1], pos[3] = q[k]
        effort = np.zeros(16)
        effort[2:4] = pdes[k, :2] / 1e5
        effort[6:8] = pdes[k, 2:] / 1e5
        seq = {"seq": k} if "seq" in header.__dataclass_fields__ else {}  # ROS 1 only
        yield ns, js(header=header(stamp=stamp(sec=ns // 10**9, nanosec=ns % 10**9),
                                   frame_id="", **seq),
                     name=LAB_NAMES, position=pos, velocity=np.zeros(7), effort=effort)


def _write_rosbag2(path: Path, plugin: str, t, q, pdes) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    with Writer(path, version=9, storage_plugin=getattr(StoragePlugin, plugin)) as w:
        conn = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=store)
        other = w.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        w.write(other, T0_NS, store.serialize_cdr(store.types["std_msgs/msg/String"](data="x"),
                                                  "std_msgs/msg/String"))
        for ns, msg in _messages(store, t, q, pdes):
            w.write(conn, ns, store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
    return path


def _write_rosbag1(path: Path, t, q, pdes) -> Path:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    with Writer(path) as w:
        conn = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=store)
        for ns, msg in _messages(store, t, q, pdes):
            w.write(conn, ns, store.serialize_ros1(msg, "sensor_msgs/msg/JointState"))
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("ros")
    t, q, pdes = _motion()
    csv_path = d / "same.csv"
    write_native_log(csv_path, t, q, pdes)  # a ROS log's time starts at its first message
    return {"csv": csv_path,
            "sqlite3": _write_rosbag2(d / "bag_db3", "SQLITE3", t, q, pdes),
            "mcap": _write_rosbag2(d / "bag_mcap", "MCAP", t, q, pdes),
            "ros1": _write_rosbag1(d / "run.bag", t, q, pdes)}


@pytest.mark.parametrize("kind", ["sqlite3", "mcap", "ros1"])
def test_ros_log_reads_like_the_equivalent_csv(logs, kind):
    ref = read_log(str(logs["csv"]), 2)
    log = read_log(str(logs[kind]), 2, mapping=MAPPING)
    assert log.n_samples == ref.n_samples
    np.testing.assert_allclose(log.t_s, ref.t_s, atol=1e-12)  # integer ns, from the first
    np.testing.assert_allclose(log.q_rad, ref.q_rad, atol=1e-12)
    np.testing.assert_allclose(log.pdes_pa, ref.pdes_pa, atol=1e-6)
    assert log.dt_s == pytest.approx(0.01, abs=1e-9)


def test_a_bare_mcap_file_and_a_window_in_seconds(logs):
    mcap = next(Path(logs["mcap"]).glob("*.mcap"))
    log = read_log(f"{mcap}@0.195:0.505", 2, mapping=MAPPING)
    assert log.n_samples == 31


@pytest.mark.parametrize("kwargs, match", [
    ({"topic": "/nope"}, r"--topic /nope: no such topic .*topics: /chatter, /joint_states"),
    ({"topic": "/chatter"}, "carries std_msgs/msg/String there"),
    ({"mapping": {**MAPPING, "q2_rad": "ELBOW"}}, r"no message .* has position\[ELBOW\]"),
    ({"mapping": {**MAPPING, "pdes3_bar": "effort[40]"}}, r"effort\[40\]"),
    ({"mapping": MAPPING, "time_unit": "ns"}, "apply to CSV logs"),
])
def test_bad_ros_input_names_the_flag(logs, kwargs, match):
    kwargs = {"mapping": MAPPING, **kwargs}
    with pytest.raises(InputError, match=match):
        read_log(str(logs["sqlite3"]), 2, **kwargs)


def test_a_corrupt_bag_is_input_error(tmp_path):
    bad = tmp_path / "broken.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 64)
    with pytest.raises(InputError, match="cannot read it as a ROS log"):
        read_log(str(bad), 2, mapping=MAPPING)


@pytest.mark.slow(minutes=2)
def test_identify_on_a_rosbag2_and_an_mcap_file_gives_the_csv_parameters(logs):
    import json

    from typer.testing import CliRunner

    from artmuscle.cli import app

    common = ["--joint", "elbow", "--hold", "shoulder=0", "--free",
              "damping_nms_rad,eps0_agonist", "--starts", "1", "--max-steps", "8", "--json"]
    docs = []
    ros = ["--topic", "/joint_states",
           *[a for k, v in MAPPING.items() for a in ("--map", f"{k}={v}")]]
    bare_mcap = next(Path(logs["mcap"]).glob("*.mcap"))  # a standalone .mcap file
    for args in ([str(logs["csv"])], [str(logs["sqlite3"]), *ros], [str(bare_mcap), *ros]):
        r = CliRunner().invoke(app, ["identify", *args, *common])
        assert r.exit_code == 0, r.output
        text = r.stdout
        docs.append(json.loads(text[text.index("{"):text.rindex("}") + 1]))
    # the same fit to rounding (compiled at LLVM -O0, as the suite runs, eps0 differed in its
    # 17th digit between the CSV and the bags). The jointly fitted values and their relative
    # stds are compared, not the reported parameters: eps0 sits at the identifiability
    # threshold on this short log, and a CI run once reported it null from the CSV and
    # fitted from the bag (here its relative std is 0.0996 from all three, the threshold 0.1)
    for doc in docs[1:]:
        assert doc["parameters"].keys() == docs[0]["parameters"].keys()
        for name, info in doc["identifiability"].items():
            ref = docs[0]["identifiability"][name]
            assert info["value"] == pytest.approx(ref["value"], rel=1e-9), name
            assert info["relative_std"] == pytest.approx(ref["relative_std"], rel=1e-6), name
    assert docs[1]["decimated"] == docs[2]["decimated"] == {}


def test_identify_cli_names_a_missing_topic(logs):
    from typer.testing import CliRunner

    from artmuscle.cli import app

    r = CliRunner().invoke(app, ["identify", str(logs["ros1"]), "--topic", "/arm/joints",
                                 "--map", "q2_rad=EF", "--joint", "elbow", "--json"])
    assert r.exit_code == 2
    assert "--topic /arm/joints: no such topic" in " ".join(r.output.split())
