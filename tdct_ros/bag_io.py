"""rosbag2 (MCAP) bag I/O through `rosbags`, with the tdct_msgs types registered.

rosbag2 is not on PyPI; `rosbags` writes and reads the same format in pure Python. The
custom interfaces are registered from their .msg text (installed share/ or the source tree),
so bags carry full message definitions and open in Foxglove or `ros2 bag` on the rig.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path

from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

__all__ = ["BagReader", "BagWriter", "msgtype_name", "typestore"]

_SOURCE_MSG_DIR = Path(__file__).resolve().parent.parent / "msg_defs" / "msg"


def msgtype_name(cls: type) -> str:
    """``tdct_msgs.msg.RobotShape`` class -> ``tdct_msgs/msg/RobotShape``."""
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


def _tdct_msg_dir() -> Path:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    for prefix in prefixes:
        d = Path(prefix) / "share" / "tdct_msgs" / "msg"
        if d.is_dir():
            return d
    return _SOURCE_MSG_DIR


def typestore():
    """Jazzy's standard types plus every tdct_msgs message."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for f in sorted(_tdct_msg_dir().glob("*.msg")):
        types.update(get_types_from_msg(f.read_text(), f"tdct_msgs/msg/{f.stem}"))
    store.register(types)
    return store


class BagWriter:
    """An MCAP bag opened at construction; ``close()`` is safe to call twice."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._store = typestore()
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: dict[str, object] = {}
        self.closed = False

    def add_topic(self, topic: str, cls: type | str) -> None:
        msgtype = cls if isinstance(cls, str) else msgtype_name(cls)
        self._connections[topic] = self._writer.add_connection(topic, msgtype,
                                                               typestore=self._store)

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        self._writer.write(self._connections[topic], timestamp_ns, data)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class BagReader:
    """Iterate a bag's messages deserialized with the same type store."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._store = typestore()

    def messages(self, topics: list[str] | None = None) -> Iterator[tuple[str, int, object]]:
        with Reader(self.path) as reader:
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            for conn, stamp, raw in reader.messages(connections=conns):
                yield conn.topic, stamp, self._store.deserialize_cdr(raw, conn.msgtype)

    def topics(self) -> dict[str, int]:
        with Reader(self.path) as reader:
            return {c.topic: c.msgcount for c in reader.connections}
