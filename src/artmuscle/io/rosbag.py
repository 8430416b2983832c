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
=====================================  ===============================================

Time is the message's header stamp (integer nanoseconds), or its receive time in the bag when
the stamp is zero, counted in seconds from the topic's first message (windows ``@T0:T1`` too):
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


def read_joint_states(path: Path, label: str, topic: str | None,
                      columns: list[str]) -> tuple[list[str], dict[str, Column]]:
    """The header and the columns (``t_s`` and ``columns``) of a ROS log's JointState topic.

    Raises:
        InputError: rosbags missing, an unreadable log, a topic that is absent or not a
            JointState, a joint name no message carries, fewer than 2 messages.
    """
    topic = topic or DEFAULT_TOPIC
    if not path.exists():
        raise InputError(f"log {label!r}: file not found")
    slots = {c: _slot(c) for c in dict.fromkeys(columns)}
    t = array("q")
    vals = {c: array("d") for c in slots}
    try:
        with _open(path, label) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                topics = ", ".join(sorted({c.topic for c in reader.connections})) or "none"
                raise InputError(f"--topic {topic}: no such topic in log {label!r} "
                                 f"(topics: {topics})")
            bad = sorted({c.msgtype for c in conns} - {"sensor_msgs/msg/JointState"})
            if bad:
                raise InputError(f"--topic {topic}: log {label!r} carries {bad[0]} there, "
                                 f"not sensor_msgs/JointState")
            for conn, receive_ns, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                t.append(_stamp_ns(msg, receive_ns))
                for c, (field, key) in slots.items():
                    vals[c].append(_value(msg, field, key))
    except InputError:
        raise
    except Exception as e:  # rosbags raises its own error types for corrupt logs
        raise InputError(f"log {label!r}: cannot read it as a ROS log "
                         f"({type(e).__name__}: {e})") from None
    if len(t) < 2:
        raise InputError(f"log {label!r}: topic {topic} has {len(t)} messages; at least 2 "
                         f"are needed")
    return [TIME_COLUMN, *slots], _table(t, vals, slots, topic, label)


def _table(t: array, vals: dict[str, array], slots: dict[str, tuple[str, int | str]],
           topic: str, label: str) -> dict[str, Column]:
    """Columns of the messages read: times in s from the first stamp, NaN where absent."""
    stamps = np.frombuffer(t, dtype=np.int64)
    table = {TIME_COLUMN: Column((stamps - stamps[0]) * 1e-9, [], [])}
    for c, v in vals.items():
        values = np.frombuffer(v, dtype=float).copy()
        missing = np.nonzero(np.isnan(values))[0].tolist()
        if len(missing) == len(values):
            field, key = slots[c]
            raise InputError(f"--map ...={c}: no message on {topic} in log {label!r} has "
                             f"{field}[{key}] (a joint name of JointState.name, or a slot "
                             f"index from 0)")
        table[c] = Column(values, missing, [])
    return table
