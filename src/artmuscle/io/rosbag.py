"""ROS logs as tables: ``sensor_msgs/JointState`` messages of one topic, column by column.

Reads ROS 1 ``.bag`` files, rosbag2 folders (``metadata.yaml``) and rosbag2 storage files
(``.db3``, ``.mcap``) with the optional package ``rosbags`` (``pip install 'artmuscle[ros]'``).
A column of a ROS log, as named in ``--map SIGNAL=COLUMN``, is one of

=====================================  ===============================================
``NAME``                               position of the joint called NAME
``position[i]``, ``velocity[i]``,      slot ``i`` (from 0) of that array, e.g. the lab's
``effort[i]``                          16 desired pressures published in ``effort``
``position[NAME]``, ``velocity[NAME]``  the slot of the joint called NAME
``effort[NAME]``
``/TOPIC:COLUMN``                      any of the above on another JointState topic
                                       (its time column is ``/TOPIC:t_s``)
=====================================  ===============================================

Logs in artmuscle's own ROS layout (:mod:`artmuscle.io.mcap_log`, as ``run --log x.mcap``
writes them) are recognised by their desired-pressure topic and read without ``--map``
(:func:`native_mapping`).

Time is the message's header stamp (integer nanoseconds), or its receive time in the bag when
the stamp is zero, counted in seconds from the first message of `topic` (windows too):
epoch seconds in float64 would round every stamp to ~0.2 us. Row ``k`` of the table is
message ``k`` of the topic; the line numbers in messages count messages as a CSV counts rows
(message 0 is "line 2").
"""

from __future__ import annotations

import math
import re
from array import array
from pathlib import Path
from typing import Any

import numpy as np

from artmuscle.errors import InputError
from artmuscle.io.columns import Column
from artmuscle.io.mcap_log import P_TOPIC, PDES_TOPIC, layout_mapping

#: File suffixes read as ROS logs (a folder with ``metadata.yaml`` is a rosbag2 log too).
ROS_SUFFIXES = (".bag", ".mcap", ".db3")
#: The topic read when ``--topic`` is not given.
DEFAULT_TOPIC = "/joint_states"
#: The name of the time column of the table (header stamps, s).
TIME_COLUMN = "t_s"
_SLOT_RE = re.compile(r"^(position|velocity|effort)\[([^\]]+)\]$")


def is_ros_log(path: Path) -> bool:
    """Whether ``path`` is a ROS log by its suffix, or a rosbag2 folder."""
    return path.suffix.lower() in ROS_SUFFIXES or (path.is_dir()
                                                   and (path / "metadata.yaml").is_file())


def _slot(column: str) -> tuple[str, int | str]:
    """``(field, index or joint name)`` of a column name."""
    m = _SLOT_RE.match(column.strip())
    if m is None:
        return "position", column.strip()
    key = m.group(2).strip()
    return m.group(1), int(key) if key.isdigit() else key


def _stamp_ns(msg: object, receive_ns: int) -> int:
    stamp = getattr(getattr(msg, "header", None), "stamp", None)
    ns = int(getattr(stamp, "sec", 0)) * 1_000_000_000 + int(getattr(stamp, "nanosec", 0))
    return ns if ns != 0 else int(receive_ns)


def _value(msg: object, field: str, key: int | str) -> float:
    names = list(getattr(msg, "name", []))
    arr = getattr(msg, field, None)
    if arr is None:
        return math.nan
    if isinstance(key, str):
        if key not in names:
            return math.nan
        key = names.index(key)
    return float(arr[key]) if 0 <= key < len(arr) else math.nan


def _open(path: Path, label: str) -> Any:
    """An unopened ``rosbags`` AnyReader of the log (ROS 1 or ROS 2 default type store)."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise InputError(f"log {label!r}: reading ROS logs needs the optional package "
                         f"rosbags (pip install 'artmuscle[ros]')") from None
    store = Stores.ROS1_NOETIC if path.suffix.lower() == ".bag" else Stores.ROS2_HUMBLE
    return AnyReader([path], default_typestore=get_typestore(store))


def split_column(column: str) -> tuple[str | None, str]:
    """``(topic or None, column on that topic)`` of a ROS column name (``/TOPIC:COLUMN``)."""
    column = column.strip()
    if column.startswith("/") and ":" in column:
        topic, col = column.split(":", 1)
        return topic, col
    return None, column


def time_column_of(column: str) -> str:
    """The time column of a ROS column: ``t_s``, or ``/TOPIC:t_s`` on another topic."""
    topic, _ = split_column(column)
    return TIME_COLUMN if topic is None else f"{topic}:{TIME_COLUMN}"


def native_mapping(path: Path, label: str, n_joints: int) -> dict[str, str] | None:
    """The ``--map`` of a log in artmuscle's own layout (it has the desired-pressure topic),
    else None. Raises InputError as :func:`read_joint_states` for an unreadable log."""
    if not path.exists():
        raise InputError(f"log {label!r}: file not found")
    try:
        with _open(path, label) as reader:
            topics = {c.topic for c in reader.connections}
    except InputError:
        raise
    except Exception as e:  # rosbags raises its own error types for corrupt logs
        raise InputError(f"log {label!r}: cannot read it as a ROS log "
                         f"({type(e).__name__}: {e})") from None
    return layout_mapping(n_joints, P_TOPIC in topics) if PDES_TOPIC in topics else None


def _check_topics(reader: Any, topics: list[str], label: str) -> dict[str, list[Any]]:
    """``{topic: connections}``, each topic present and carrying JointState."""
    out = {}
    for topic in topics:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            names = ", ".join(sorted({c.topic for c in reader.connections})) or "none"
            raise InputError(f"--topic {topic}: no such topic in log {label!r} "
                             f"(topics: {names})")
        bad = sorted({c.msgtype for c in conns} - {"sensor_msgs/msg/JointState"})
        if bad:
            raise InputError(f"--topic {topic}: log {label!r} carries {bad[0]} there, "
                             f"not sensor_msgs/JointState")
        out[topic] = conns
    return out


def read_joint_states(path: Path, label: str, topic: str | None,
                      columns: list[str]) -> tuple[list[str], dict[str, Column]]:
    """The header and the columns (``t_s`` and ``columns``) of a ROS log's JointState topic.

    Columns ``/TOPIC:COLUMN`` are read from another JointState topic, whose times come as
    the column ``/TOPIC:t_s`` (same origin: the first message of ``topic``).

    Raises:
        InputError: rosbags missing, an unreadable log, a topic that is absent or not a
            JointState, a joint name no message carries, fewer than 2 messages.
    """
    topic = topic or DEFAULT_TOPIC
    if not path.exists():
        raise InputError(f"log {label!r}: file not found")
    cols = list(dict.fromkeys(columns))
    where = {c: split_column(c)[0] or topic for c in cols}
    topics = list(dict.fromkeys([topic, *where.values()]))
    slots = {c: _slot(split_column(c)[1]) for c in cols}
    t = {tp: array("q") for tp in topics}
    vals = {c: array("d") for c in slots}
    by_topic = {tp: [c for c in cols if where[c] == tp] for tp in topics}
    try:
        with _open(path, label) as reader:
            conns = _check_topics(reader, topics, label)
            for conn, receive_ns, raw in reader.messages(
                    connections=[c for cs in conns.values() for c in cs]):
                msg = reader.deserialize(raw, conn.msgtype)
                t[conn.topic].append(_stamp_ns(msg, receive_ns))
                for c in by_topic[conn.topic]:
                    vals[c].append(_value(msg, *slots[c]))
    except InputError:
        raise
    except Exception as e:  # rosbags raises its own error types for corrupt logs
        raise InputError(f"log {label!r}: cannot read it as a ROS log "
                         f"({type(e).__name__}: {e})") from None
    for tp in topics:
        if len(t[tp]) < 2:
            raise InputError(f"log {label!r}: topic {tp} has {len(t[tp])} messages; at "
                             f"least 2 are needed")
    times = {(TIME_COLUMN if tp == topic else f"{tp}:{TIME_COLUMN}"): t[tp] for tp in topics}
    return [*times, *slots], _table(times, t[topic][0], vals, slots, where, label)


def _table(times: dict[str, array], t0_ns: int, vals: dict[str, array],
           slots: dict[str, tuple[str, int | str]], where: dict[str, str],
           label: str) -> dict[str, Column]:
    """Columns of the messages read: times in s from ``t0_ns``, NaN where absent."""
    table = {name: Column((np.frombuffer(t, dtype=np.int64) - t0_ns) * 1e-9, [], [])
             for name, t in times.items()}
    for c, v in vals.items():
        values = np.frombuffer(v, dtype=float).copy()
        missing = np.nonzero(np.isnan(values))[0].tolist()
        if len(missing) == len(values):
            field, key = slots[c]
            raise InputError(f"--map ...={c}: no message on {where[c]} in log {label!r} has "
                             f"{field}[{key}] (a joint name of JointState.name, or a slot "
                             f"index from 0)")
        table[c] = Column(values, missing, [])
    return table
