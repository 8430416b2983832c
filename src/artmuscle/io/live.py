"""A live view of a run in Foxglove: the topics of :mod:`artmuscle.io.mcap_log`, streamed.

``artmuscle run --live`` starts a Foxglove WebSocket server (optional package
``foxglove-sdk``, ``pip install 'artmuscle[live]'``; open ``ws://127.0.0.1:8765`` in Foxglove)
and publishes, as the run goes on, the rows of its streamed CSV log on the topics of the MCAP
log: ``/joint_states`` (``name``, ``position`` rad, ``velocity`` rad/s) and
``/artmuscle/pressure_desired`` (``name`` per muscle, ``effort`` Pa), JSON-encoded with the
fields of ``sensor_msgs/JointState``. The view reads the log file in its own thread (it never
touches the control loop): rows appear as the loop flushes them (``run --live`` flushes every
0.1 s), and the rows of the end are published when the view is closed.
"""

from __future__ import annotations

import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from artmuscle.errors import InputError
from artmuscle.io.mcap_log import JOINT_TOPIC, P_TOPIC, PDES_TOPIC, muscle_names
from artmuscle.units import PA_PER_BAR

#: Default port of the Foxglove WebSocket server (Foxglove's own default).
DEFAULT_PORT = 8765
#: How often the log file is polled for new rows, s.
POLL_S = 0.05
_ARRAY = {"type": "array", "items": {"type": "number"}}
JOINT_STATE_SCHEMA = {
    "type": "object", "title": "sensor_msgs/JointState (JSON)",
    "properties": {"header": {"type": "object", "properties": {
        "stamp": {"type": "object", "properties": {"sec": {"type": "integer"},
                                                   "nanosec": {"type": "integer"}}},
        "frame_id": {"type": "string"}}},
        "name": {"type": "array", "items": {"type": "string"}},
        "position": _ARRAY, "velocity": _ARRAY, "effort": _ARRAY}}


def _foxglove() -> Any:
    try:
        import foxglove
    except ImportError:
        raise InputError("--live needs the optional package foxglove-sdk "
                         "(pip install 'artmuscle[live]')") from None
    return foxglove


class LiveView:
    """Stream a growing CSV log (the project's header) to Foxglove (module docstring).

    Args:
        log_path: the CSV log the run writes (None: a temporary file, deleted on close).
        joint_names: the arm's joint names.
        port: the WebSocket port (default :data:`DEFAULT_PORT`; 0: any free one, see
            :attr:`port`); ``server=False``
            starts none (the messages go to the ``context``'s other sinks, e.g. an MCAP
            file in tests).
        context: a ``foxglove.Context`` (default: the SDK's global one).
    """

    def __init__(self, log_path: Path | None, joint_names: Sequence[str], *,
                 port: int | None = None, server: bool = True, context: Any = None) -> None:
        fg = _foxglove()
        self._tmp = None
        if log_path is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="artmuscle-live-")
            log_path = Path(self._tmp.name) / "run.csv"
        self.path = Path(log_path)
        self.joint_names = list(joint_names)
        self.muscle_names = muscle_names(joint_names)
        kw = {} if context is None else {"context": context}
        self._channels = {t: fg.Channel(t, schema=JOINT_STATE_SCHEMA, **kw)
                          for t in (JOINT_TOPIC, PDES_TOPIC, P_TOPIC)}
        port = DEFAULT_PORT if port is None else port
        try:
            self._server = fg.start_server(port=port, **kw) if server else None
        except Exception as e:  # the SDK raises its own error types (a port in use, ...)
            raise InputError(f"--live: cannot start the Foxglove server on port {port} "
                             f"({type(e).__name__}: {e})") from None
        self.port = self._server.port if self._server is not None else None
        self.rows = 0
        self._columns: list[str] | None = None
        self._pending = ""
        self._offset = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, name="artmuscle-live", daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._stop.wait(POLL_S):
            self.publish_new_rows()

    def publish_new_rows(self) -> int:
        """Publish the complete rows written since the last call; returns how many."""
        try:
            with self.path.open("r", encoding="utf-8") as f:
                f.seek(self._offset)
                chunk = f.read()
                self._offset = f.tell()
        except OSError:
            return 0
        lines = (self._pending + chunk).split("\n")
        self._pending = lines.pop()  # an incomplete last line waits for the next read
        n = 0
        for line in lines:
            if not line:
                continue
            if self._columns is None:
                self._columns = line.split(",")
                continue
            self._publish(dict(zip(self._columns, line.split(","), strict=False)))
            n += 1
        self.rows += n
        return n

    def _publish(self, row: dict[str, str]) -> None:
        def vals(names: list[str], scale: float = 1.0) -> list[float]:
            return [float(row[c]) * scale for c in names if c in row]

        n, m = len(self.joint_names), len(self.muscle_names)
        ns = round(float(row["t_s"]) * 1e9)
        header = {"stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000},
                  "frame_id": ""}
        msgs = {JOINT_TOPIC: {"name": self.joint_names,
                              "position": vals([f"q{i + 1}_rad" for i in range(n)]),
                              "velocity": vals([f"dq{i + 1}_rad_s" for i in range(n)]),
                              "effort": []},
                PDES_TOPIC: {"name": self.muscle_names, "position": [], "velocity": [],
                             "effort": vals([f"pdes{j + 1}_bar" for j in range(m)],
                                            PA_PER_BAR)}}
        p = vals([f"p{j + 1}_bar" for j in range(m)], PA_PER_BAR)
        if p:
            msgs[P_TOPIC] = {"name": self.muscle_names, "position": [], "velocity": [],
                             "effort": p}
        for topic, msg in msgs.items():
            if not np.all(np.isfinite(msg["position"] + msg["velocity"] + msg["effort"])):
                continue  # JSON has no NaN
            self._channels[topic].log({"header": header, **msg}, log_time=ns)

    def close(self) -> None:
        """Publish the last rows, stop the thread and the server, delete a temporary log."""
        self._stop.set()
        self._thread.join()
        self.publish_new_rows()
        if self._server is not None:
            self._server.stop()
        if self._tmp is not None:
            self._tmp.cleanup()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
