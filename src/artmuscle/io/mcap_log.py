"""ROS 2 logs out: the project's log (one header, :mod:`artmuscle.io.trajectory`) as MCAP.

``artmuscle run --log run.mcap`` writes a standalone ``.mcap`` file (optional packages
``mcap`` and ``mcap-ros2-support``: ``pip install 'artmuscle[ros]'``) that opens in Foxglove
and PlotJuggler and reads back through ``identify`` / ``predict`` without ``--map``. Every
row of the log is one message on each topic, all ``sensor_msgs/msg/JointState`` (CDR), with
header stamp and log time the row's ``t_s`` in integer nanoseconds:

=================================  ========================================================
topic                              content
=================================  ========================================================
``/joint_states``                  ``name``: the joints; ``position`` ``q<i>`` (rad),
                                   ``velocity`` ``dq<i>`` (rad/s); ``effort`` empty
``/artmuscle/pressure_desired``    ``name``: the muscles ``<joint>_agonist``,
                                   ``<joint>_antagonist``; ``effort``: ``pdes<j>`` (Pa)
``/artmuscle/pressure_measured``   the same with the measured ``p<j>`` (Pa); only when the
                                   log has ``p<j>_bar`` columns
=================================  ========================================================

Pressures are in Pa, as ROS wants SI (REP 103; ``sensor_msgs/FluidPressure`` is in Pa too).
The reader (:mod:`artmuscle.io.rosbag`) recognises this layout by the desired-pressure topic
and maps it with :func:`layout_mapping`. Extra columns of the log (``label``, ``late``) are
not written. :func:`csv_to_mcap` converts a finished CSV log, which is how ``run`` writes
one: the loop streams its CSV beside the target (:func:`csv_log_path`) and it is converted
when the run ends, its summary sidecar moved along (a cut run leaves the CSV).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from artmuscle.errors import InputError
from artmuscle.io.trajectory import sidecar_path
from artmuscle.units import PA_PER_BAR

MCAP_SUFFIX = ".mcap"
JOINT_TOPIC = "/joint_states"
PDES_TOPIC = "/artmuscle/pressure_desired"
P_TOPIC = "/artmuscle/pressure_measured"
JOINT_STATE = "sensor_msgs/msg/JointState"
#: The ROS 2 message definition of ``sensor_msgs/msg/JointState`` with its dependencies, in
#: the concatenated ``ros2msg`` form MCAP schemas carry.
JOINT_STATE_MSGDEF = "\n".join([
    "std_msgs/Header header", "string[] name", "float64[] position", "float64[] velocity",
    "float64[] effort", "=" * 80, "MSG: std_msgs/Header", "builtin_interfaces/Time stamp",
    "string frame_id", "=" * 80, "MSG: builtin_interfaces/Time", "int32 sec",
    "uint32 nanosec", ""])


def is_mcap(path: str | Path | None) -> bool:
    """Whether ``path`` names an MCAP file (by its suffix)."""
    return path is not None and Path(path).suffix.lower() == MCAP_SUFFIX


def muscle_names(joint_names: Sequence[str]) -> list[str]:
    """The ``2n`` muscle names, per joint agonist first (the order of ``pdes<j>``)."""
    return [f"{j}_{side}" for j in joint_names for side in ("agonist", "antagonist")]


def layout_mapping(n_joints: int, measured: bool) -> dict[str, str]:
    """``{SIGNAL: COLUMN}`` (``--map`` form, :mod:`artmuscle.io.rosbag` columns) of a log in
    this module's layout, for an arm of ``n_joints`` joints."""
    out = {}
    for i in range(n_joints):
        out[f"q{i + 1}_rad"] = f"position[{i}]"
        out[f"dq{i + 1}_rad_s"] = f"velocity[{i}]"
    for j in range(2 * n_joints):
        out[f"pdes{j + 1}_pa"] = f"{PDES_TOPIC}:effort[{j}]"
        if measured:
            out[f"p{j + 1}_pa"] = f"{P_TOPIC}:effort[{j}]"
    return out


def _ros2_writer() -> Any:
    try:
        from mcap_ros2.writer import Writer
    except ImportError:
        raise InputError("--log *.mcap: writing MCAP needs the optional packages mcap and "
                         "mcap-ros2-support (pip install 'artmuscle[ros]'), or give a .csv "
                         "log") from None
    return Writer


def _indices(columns: Sequence[str], n: int) -> dict[str, list[int]]:
    """Positions of the columns of each signal kind in a log header of an ``n``-joint arm."""
    where = {c: k for k, c in enumerate(columns)}
    need = {"t": ["t_s"], "q": [f"q{i + 1}_rad" for i in range(n)],
            "dq": [f"dq{i + 1}_rad_s" for i in range(n)],
            "pdes": [f"pdes{j + 1}_bar" for j in range(2 * n)]}
    missing = [c for cols in need.values() for c in cols if c not in where]
    if missing:
        raise InputError(f"log header: column {missing[0]!r} missing for a {n}-joint arm "
                         f"(columns: {', '.join(columns)})")
    out = {k: [where[c] for c in cols] for k, cols in need.items()}
    p_cols = [f"p{j + 1}_bar" for j in range(2 * n)]
    out["p"] = [where[c] for c in p_cols] if all(c in where for c in p_cols) else []
    return out


class McapLogWriter:
    """Rows of a log (the :func:`~artmuscle.io.trajectory.log_columns` header) into MCAP.

    Args:
        path: the ``.mcap`` file (truncated).
        columns: the log's header; ``t_s``, ``q<i>_rad``, ``dq<i>_rad_s`` and ``pdes<j>_bar``
            are required, ``p<j>_bar`` written when all are there, other columns ignored.
        joint_names: the ``n`` joint names (JointState ``name``), shoulder first.

    Raises:
        InputError: the packages missing, or a required column missing.
    """

    def __init__(self, path: str | Path, columns: Sequence[str],
                 joint_names: Sequence[str]) -> None:
        writer_cls = _ros2_writer()
        self.path = Path(path)
        self.joint_names = list(joint_names)
        self.muscle_names = muscle_names(joint_names)
        self._idx = _indices(list(columns), len(self.joint_names))
        self.rows = 0
        self._f = self.path.open("wb")
        self._w = writer_cls(self._f)
        self._schema = self._w.register_msgdef(JOINT_STATE, JOINT_STATE_MSGDEF)

    def _send(self, topic: str, ns: int, names: list[str], **arrays: list[float]) -> None:
        stamp = {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}
        msg = {"header": {"stamp": stamp, "frame_id": ""}, "name": names,
               "position": [], "velocity": [], "effort": [], **arrays}
        self._w.write_message(topic, self._schema, msg, log_time=ns, publish_time=ns,
                              sequence=self.rows)

    def append(self, row: Sequence[float] | np.ndarray) -> None:
        """One row of the log (a value per column, units as in the CSV header)."""
        v = np.asarray(row, dtype=float)
        ix = self._idx
        ns = round(float(v[ix["t"][0]]) * 1e9)
        self._send(JOINT_TOPIC, ns, self.joint_names, position=v[ix["q"]].tolist(),
                   velocity=v[ix["dq"]].tolist())
        self._send(PDES_TOPIC, ns, self.muscle_names,
                   effort=(v[ix["pdes"]] * PA_PER_BAR).tolist())
        if ix["p"]:
            self._send(P_TOPIC, ns, self.muscle_names,
                       effort=(v[ix["p"]] * PA_PER_BAR).tolist())
        self.rows += 1

    def close(self) -> Path:
        """Write the MCAP summary and close the file; returns its path."""
        if not self._f.closed:
            self._w.finish()
            self._f.close()
        return self.path

    def __enter__(self) -> McapLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_mcap_log(path: str | Path, columns: Sequence[str],
                   rows: Iterable[Sequence[float]], joint_names: Sequence[str]) -> Path:
    """Write ``rows`` (a log with header ``columns``) as an MCAP file; returns its path."""
    with McapLogWriter(path, columns, joint_names) as w:
        for row in rows:
            w.append(row)
    return Path(path)


def csv_log_path(log: Path | None) -> Path | None:
    """Where a CSV log writer should write for the target ``log``: ``log`` itself, or for an
    MCAP target the CSV beside it (``run.mcap`` -> ``run.mcap.csv``) that
    :func:`csv_to_mcap` converts. Checks the MCAP packages before anything runs."""
    if log is None or not is_mcap(log):
        return log
    _ros2_writer()
    return log.with_name(log.name + ".csv")


def csv_to_mcap(csv_path: str | Path, mcap_path: str | Path, joint_names: Sequence[str], *,
                remove: bool = False) -> Path:
    """Convert a CSV log (the project's header) into an MCAP log.

    Args:
        csv_path: the CSV log; with ``remove`` it and its summary sidecar are deleted after.
        mcap_path: the ``.mcap`` file written; a sidecar of the CSV's becomes its own
            (``"log"`` and ``"bytes"`` updated, so :func:`~artmuscle.io.trajectory.
            is_complete_log` judges the MCAP file).
        joint_names: the arm's joint names.

    Returns:
        ``mcap_path``.
    """
    csv_path, mcap_path = Path(csv_path), Path(mcap_path)
    with csv_path.open(newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        columns = next(reader)
        with McapLogWriter(mcap_path, columns, joint_names) as w:
            for line in reader:
                if line:
                    w.append([float(x) if x else np.nan for x in line])
    side = sidecar_path(csv_path)
    if side.exists():
        doc = json.loads(side.read_text(encoding="utf-8"))
        doc.update(log=mcap_path.name, bytes=mcap_path.stat().st_size, format="mcap")
        sidecar_path(mcap_path).write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        if remove:
            side.unlink()
    if remove:
        csv_path.unlink()
    return mcap_path


def write_trajectory_log(path: str | Path, ts: np.ndarray, xs: np.ndarray,
                         pdes_pa: np.ndarray, joint_names: Sequence[str]) -> Path:
    """A trajectory (``ts (N+1,)`` s, ``xs (N+1, 6n)``, ``pdes_pa (N, 2n)``) as a log: MCAP
    for a ``.mcap`` path (the simulated pressures as the measured topic), else the trajectory
    CSV of :func:`~artmuscle.io.trajectory.write_trajectory_csv`. Returns the path.

    Raises:
        InputError: a ``.mcap`` path without the MCAP packages, or a missing directory.
    """
    from artmuscle.io.trajectory import trajectory_columns, trajectory_table, write_trajectory_csv

    path = Path(path)
    if not path.parent.exists():
        raise InputError(f"--log {path}: directory {path.parent} does not exist")
    if not is_mcap(path):
        return write_trajectory_csv(path, ts, xs, pdes_pa)
    table = trajectory_table(ts, xs, pdes_pa)
    return write_mcap_log(path, trajectory_columns(len(joint_names)), table, joint_names)
