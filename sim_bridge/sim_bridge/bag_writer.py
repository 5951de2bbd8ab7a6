"""rosbag2 (MCAP) recording of serialized messages, via the pure-Python ``rosbags`` library.

The sim node subscribes to every STAGE topic with ``raw=True`` and hands the CDR bytes here, so
what is stored is exactly what went over DDS (``ros2 bag play`` / ``rosbags`` can read it back).
"""
from __future__ import annotations

import threading
from pathlib import Path
from typing import Dict


class BagWriter:
    """Lazily adds one connection per topic; ``write`` is thread-safe. Use :meth:`close` at the end."""

    def __init__(self, path: str):
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
        self.path = Path(path)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._conns: Dict[str, object] = {}
        self._lock = threading.Lock()
        self.count = 0
        self.closed = False

    def write(self, topic: str, msgtype: str, stamp_ns: int, data: bytes) -> None:
        """``msgtype`` like ``std_msgs/msg/String``; ``data`` the CDR-serialized message."""
        with self._lock:
            if self.closed:
                return
            conn = self._conns.get(topic)
            if conn is None:
                conn = self._conns[topic] = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
            self._writer.write(conn, int(stamp_ns), bytes(data))
            self.count += 1

    def close(self) -> None:
        with self._lock:
            if not self.closed:
                self.closed = True
                self._writer.close()


def read_bag(path: str):
    """``[(topic, msgtype, stamp_ns, deserialized msg)]`` of a bag written by :class:`BagWriter`."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    out = []
    with Reader(path) as r:
        for conn, stamp, raw in r.messages():
            out.append((conn.topic, conn.msgtype, stamp, ts.deserialize_cdr(raw, conn.msgtype)))
    return out
