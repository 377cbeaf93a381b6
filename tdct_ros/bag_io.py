"""rosbag2 (MCAP) bags as rosbag2 Jazzy writes them, crash-safe, split, with the tdct_msgs types.

rosbag2 is not on PyPI. Bags are written with the `mcap` package (the MCAP reference
writer) in the layout of rosbag2 Jazzy's MCAP storage plugin (``rosbag2_storage_mcap``):
profile ``ros2``, schemas ``ros2msg`` with the full message definition, channels ``cdr``
whose metadata carry ``offered_qos_profiles`` (the publishers' QoS, serialised as
``rosbag2_storage::serialize_rclcpp_qos_vector`` does: a YAML sequence with policy names)
and ``topic_type_hash`` (``RIHS01_...``, from rosbags' Typestore), a ``rosbag2`` metadata
record, and a ``metadata.yaml`` of version 9 next to the files.

Splitting: like ``ros2 bag record --max-bag-size/--max-bag-duration``, a file is closed
(summary, footer) once it holds ``max_file_size`` bytes or ``max_file_duration`` of
messages, checked at each chunk's end, and the next one, ``<bag>_<k>.mcap``, starts with
every channel; ``metadata.yaml`` lists every file (``relative_file_paths``, ``files`` with
each one's start, duration and count), and readers read the bag as one.

Crash safety: messages are grouped in chunks that close by size *and* by age; mcap's writer
writes into memory and each chunk is written and fsynced as it closes, so a killed recorder
loses at most the open chunk (``tdct_ros.bag_repair.reindex`` rebuilds such a file).

A failed write (disk full) is an event, handled once: the file is cut back to its last
complete chunk and sealed (footer, no summary: readable by scanning), metadata.yaml says
where the bag ends (``custom_data``), and from then on messages are counted and dropped,
nothing is buffered. A small reserve file kept in the bag directory is given up then, so
the seal and metadata.yaml fit. Once space is back the recording goes on in the next file.

Reading uses `rosbags` (an independent implementation of the format).
"""

from __future__ import annotations

import contextlib
import errno
import functools
import os
import re
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import yaml
from mcap.data_stream import RecordBuilder
from mcap.records import DataEnd, Footer
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

__all__ = ["BagReader", "BagWriter", "Counts", "Topic", "UnfinalizedBag", "dump_yaml",
           "free_bytes", "is_finalized", "iso_time", "mcap_files", "metadata", "msgtype_name",
           "qos_dicts", "read_metadata_yaml", "stop_notes", "type_hash", "typestore",
           "write_metadata_yaml"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
METADATA_VERSION = 9  # rosbag2 Jazzy
ROS_DISTRO = "jazzy"
LIBRARY = "tdct_ros.bag_io (mcap)"
# rmw's RMW_DURATION_INFINITE, as rosbag2 writes it
_INFINITE_NS = 9223372036854775807
RESERVE_NAME = ".space_reserve"  # given up when the disk is full, for the seal and metadata
RESERVE_BYTES = 64 * 1024
RESUME_CHECK_PERIOD = 1.0  # s between free-space checks while the disk is full
# custom_data keys (rosbag2 metadata: string -> string) saying where a recording stopped
STOPPED_KEY = "tdct.write_stopped"  # "<errno name>: <reason>"
ENDS_AT_KEY = "tdct.ends_at"  # ISO time of the last message on disk when writing stopped
GAPS_KEY = "tdct.gaps"  # "<ISO> to <ISO>; ..." : writing stopped, then went on
_SPACE_ERRNOS = (errno.ENOSPC, errno.EDQUOT)


class UnfinalizedBag(RuntimeError):
    """The bag's writer did not finish it (killed): ``tdct-bag reindex BAG`` repairs it."""


def msgtype_name(cls: type) -> str:
    """``tdct_msgs.msg.RobotShape`` class -> ``tdct_msgs/msg/RobotShape``."""
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


def _share_dirs() -> list[Path]:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(p) / "share" for p in prefixes]


def _tdct_msg_dir() -> Path:
    for share in _share_dirs():
        d = share / "tdct_msgs" / "msg"
        if d.is_dir():
            return d
    msg = ("tdct_msgs' .msg files not found under share/tdct_msgs/msg of AMENT_PREFIX_PATH or "
           f"{sys.prefix}: source the install's setup.bash (or run scripts/bootstrap)")
    raise FileNotFoundError(msg)


@functools.cache
def typestore():
    """Jazzy's standard types plus every tdct_msgs message (built once per process)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for f in sorted(_tdct_msg_dir().glob("*.msg")):
        types.update(get_types_from_msg(f.read_text(), f"tdct_msgs/msg/{f.stem}"))
    store.register(types)
    return store


def type_hash(msgtype: str) -> str:
    """The type's RIHS01 hash (rosbags' Typestore; the same as rosidl's generated type
    description, tested), '' for a type the store does not know. Publishers report the
    same hash over discovery; this is the fallback when none is known yet."""
    try:
        return str(typestore().hash_rihs01(msgtype))
    except (KeyError, ValueError):
        return ""


def free_bytes(path: str | Path) -> int:
    """Bytes an unprivileged writer can still put on the file system holding ``path``."""
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize


def iso_time(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, UTC).isoformat(timespec="milliseconds")


def _duration(ns: int) -> dict[str, int]:
    ns = min(int(ns), _INFINITE_NS)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _policy(value: object) -> str:
    """rclpy QoS enum -> the name rmw_qos_*_policy_to_str gives (``keep_last``, ...)."""
    name = getattr(value, "name", str(value))
    return name.lower()


def qos_dicts(profiles: list) -> list[dict]:
    """rclpy QoSProfiles -> rosbag2's (version 9) serialised form, one dict per profile."""
    out = []
    for q in profiles:
        out.append({
            "history": _policy(q.history),
            "depth": int(q.depth),
            "reliability": _policy(q.reliability),
            "durability": _policy(q.durability),
            "deadline": _duration(q.deadline.nanoseconds),
            "lifespan": _duration(q.lifespan.nanoseconds),
            "liveliness": _policy(q.liveliness),
            "liveliness_lease_duration": _duration(q.liveliness_lease_duration.nanoseconds),
            "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions),
        })
    return out


class _Dumper(yaml.SafeDumper):
    """Block style, no anchors/aliases (yaml-cpp's Dump writes none)."""

    def ignore_aliases(self, data: object) -> bool:
        return True


def dump_yaml(obj: object) -> str:
    return yaml.dump(obj, Dumper=_Dumper, sort_keys=False, default_flow_style=False)


@dataclass
class Topic:
    """A recorded topic as rosbag2's metadata describes it."""

    name: str
    msgtype: str
    qos: list[dict]
    type_hash: str


@dataclass
class Counts:
    """Messages of a stretch of a bag: time span and count, in all and per topic."""

    start: int = 0
    end: int = 0
    count: int = 0
    topics: dict[str, int] = field(default_factory=dict)

    def add(self, topic: str, t: int, n: int = 1) -> None:
        self.topics[topic] = self.topics.get(topic, 0) + n
        self.start = t if not self.count else min(self.start, t)
        self.end = max(self.end, t)
        self.count += n

    def merge(self, other: Counts) -> None:
        if not other.count:
            return
        self.start = other.start if not self.count else min(self.start, other.start)
        self.end = max(self.end, other.end)
        self.count += other.count
        for name, n in other.topics.items():
            self.topics[name] = self.topics.get(name, 0) + n


def metadata(files: list[tuple[str, Counts]], topics: dict[str, Topic],
             custom_data: dict[str, str] | None = None) -> dict:
    """rosbag2_storage's BagMetadata (yaml.hpp, version 9) for the files of one bag."""
    total = Counts()
    for _, c in files:
        total.merge(c)

    def span(c: Counts) -> tuple[dict, dict]:
        return ({"nanoseconds_since_epoch": c.start},
                {"nanoseconds": c.end - c.start if c.count else 0})

    start, duration = span(total)
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": duration,
        "starting_time": start,
        "message_count": total.count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.msgtype,
                                "serialization_format": "cdr",
                                "offered_qos_profiles": t.qos,
                                "type_description_hash": t.type_hash},
             "message_count": total.topics.get(t.name, 0)}
            for t in topics.values()],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [name for name, _ in files],
        "files": [{"path": name, "starting_time": span(c)[0], "duration": span(c)[1],
                   "message_count": c.count} for name, c in files],
        "custom_data": dict(custom_data or {}),
        "ros_distro": ROS_DISTRO,
    }


def write_metadata_yaml(bag: Path, meta: dict, *, fsync: bool = True) -> None:
    """metadata.yaml replaced whole (a temporary file renamed over it), never half-written."""
    tmp = bag / "metadata.yaml.tmp"
    try:
        with open(tmp, "w") as fh:
            fh.write(dump_yaml({"rosbag2_bagfile_information": meta}))
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
        os.replace(tmp, bag / "metadata.yaml")
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def read_metadata_yaml(bag: Path) -> dict | None:
    """The bag's metadata.yaml (rosbag2_bagfile_information), None when absent/unreadable."""
    try:
        meta = yaml.safe_load((Path(bag) / "metadata.yaml").read_text())
        return meta["rosbag2_bagfile_information"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return None


def _file_index(p: Path) -> tuple[int, str]:
    m = re.search(r"_(\d+)$", p.stem)
    return (int(m.group(1)) if m else -1, p.name)


def mcap_files(bag: str | Path) -> list[Path]:
    """The bag's MCAP files in recording order (``<bag>_2`` before ``<bag>_10``)."""
    return sorted(Path(bag).glob("*.mcap"), key=_file_index)


def seal_bytes() -> bytes:
    """DataEnd + a Footer without summary + the magic: an MCAP file cut after a complete
    record ends with these and is whole (readers scan it; reindex adds the summary)."""
    b = RecordBuilder()
    DataEnd(data_section_crc=0).write(b)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
    return b.end() + MCAP_MAGIC


class _File:
    """One MCAP file being written. mcap's writer writes its records here, into memory
    (``write``/``tell``: the stream it expects); ``put_on_disk`` moves them to the file."""

    def __init__(self, path: Path, fsync: bool) -> None:
        self.path = path
        self.fsync = fsync
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self.on_disk = 0  # bytes in the file, every one of them complete records
        self.pending = bytearray()
        self.channels: dict[str, int] = {}  # topic -> channel id in this file
        self.schemas: dict[str, int] = {}  # msgtype -> schema id in this file
        self.counts = Counts()  # messages on disk
        self.open_counts = Counts()  # messages in the open chunk
        self.mcap = McapWriter(self, chunk_size=2**62,  # chunks are closed by BagWriter
                               compression=CompressionType.NONE, enable_crcs=True)
        try:
            self.mcap.start(profile="ros2", library=LIBRARY)
            self.put_on_disk()
        except BaseException:
            self.discard()
            raise

    def write(self, data: bytes) -> int:  # (the stream mcap's writer writes to)
        self.pending += data
        return len(data)

    def tell(self) -> int:
        return self.on_disk + len(self.pending)

    def flush(self) -> None:
        pass

    def put_on_disk(self) -> None:
        """Write what mcap's writer produced and fsync; on an OSError nothing counts as
        written (``on_disk`` stays at the last complete record)."""
        with memoryview(self.pending) as view:
            done = 0
            while done < len(view):
                done += os.pwrite(self.fd, view[done:], self.on_disk + done)
        if self.fsync:
            os.fsync(self.fd)
        self.on_disk += len(self.pending)
        self.pending.clear()
        self.counts.merge(self.open_counts)
        self.open_counts = Counts()

    def finish(self, topics: dict[str, Topic]) -> None:
        """rosbag2's metadata record, summary, footer, magic: the file is complete."""
        counts = Counts()
        counts.merge(self.counts)
        counts.merge(self.open_counts)
        meta = metadata([(self.path.name, counts)], topics)
        self.mcap.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(meta)})
        self.mcap.finish()
        self.put_on_disk()
        os.close(self.fd)
        self.fd = -1

    def seal(self) -> None:
        """After a failed write: cut the file back to its last complete record and end it
        there (``seal_bytes``); what was not on disk is dropped, not kept in memory."""
        self.pending = bytearray()
        self.open_counts = Counts()
        try:
            os.ftruncate(self.fd, self.on_disk)
            os.pwrite(self.fd, seal_bytes(), self.on_disk)
            os.fsync(self.fd)
        finally:
            os.close(self.fd)
            self.fd = -1

    def discard(self) -> None:
        """A file that could not even be started: gone (no empty file left behind)."""
        with contextlib.suppress(OSError):
            os.close(self.fd)
        with contextlib.suppress(OSError):
            self.path.unlink()
        self.fd = -1


class BagWriter:
    """One MCAP bag directory, opened at construction; ``close()`` is safe to call twice.

    ``write`` appends to the open chunk; the chunk is closed and put on disk (fsync) when it
    holds ``chunk_size`` bytes or is ``chunk_duration`` seconds old, checked on every write
    and by :meth:`maybe_flush` (call it periodically when writes may stop). A file is split
    off at a chunk's end past ``max_file_size`` bytes or ``max_file_duration`` seconds of
    message time (0 = no limit). A failed write stops writing (``stopped`` says why,
    ``ends_at`` where the bag ends; messages are dropped and counted) until, for a full
    disk, ``resume_free`` bytes are free again. Not thread-safe: one thread writes.
    """

    def __init__(self, path: str | Path, *, chunk_size: int = 256 * 1024,
                 chunk_duration: float = 0.1, fsync: bool = True, max_file_size: int = 0,
                 max_file_duration: float = 0.0, resume_free: int | None = None) -> None:
        self.path = Path(path)
        if self.path.exists():
            msg = f"bag {self.path} exists already"
            raise FileExistsError(msg)
        self.path.mkdir(parents=True)
        self._store = typestore()
        self._chunk_size = chunk_size
        self._chunk_duration = chunk_duration
        self._fsync = fsync
        self._max_size = int(max_file_size)
        self._max_duration = int(max_file_duration * 1e9)
        self.resume_free = (2 * chunk_size + 2 * RESERVE_BYTES if resume_free is None
                            else int(resume_free))
        self._topics: dict[str, Topic] = {}
        self._schema_text: dict[str, bytes] = {}
        self._done: list[tuple[str, Counts]] = []  # closed files
        self._file: _File | None = None
        self._chunk_bytes = 0
        self._chunk_opened: float | None = None
        self.chunks_flushed = 0
        self.messages_flushed = 0
        self.stopped = ""  # why writing stopped ('' = writing)
        self._stopped_errno = 0
        self.ends_at = 0  # ns, the last message on disk when writing stopped
        self.gaps: list[tuple[int, int]] = []  # (ends at, went on at) ns
        self.dropped = 0  # messages not written since writing stopped
        self.dropped_bytes = 0
        self._next_check = 0.0
        self.closed = False
        self._file = self._open_file()

    # -- what the node reads
    @property
    def file(self) -> Path:
        """The file being written (the last one once stopped or closed)."""
        if self._file is not None:
            return self._file.path
        return self.path / (self._done[-1][0] if self._done else f"{self.path.name}_0.mcap")

    @property
    def files(self) -> list[str]:
        return [name for name, _ in self._done] + ([self._file.path.name] if self._file
                                                  else [])

    def has_topic(self, topic: str) -> bool:
        return topic in self._topics

    def add_topic(self, topic: str, cls: type | str, offered_qos: list[dict] | None = None,
                  topic_type_hash: str | None = None) -> None:
        """Register a channel (before its first message). ``offered_qos``: the publishers'
        QoS as :func:`qos_dicts` gives them; ``topic_type_hash``: '' = the type's own."""
        msgtype = cls if isinstance(cls, str) else msgtype_name(cls)
        if msgtype not in self._schema_text:
            text, _ = self._store.generate_msgdef(msgtype, ros_version=2)
            self._schema_text[msgtype] = text.encode()
        info = Topic(topic, msgtype, list(offered_qos or []),
                     topic_type_hash or type_hash(msgtype))
        self._topics[topic] = info
        if self._file is not None:
            self._register(self._file, info)

    def _register(self, f: _File, info: Topic) -> None:
        if info.msgtype not in f.schemas:
            f.schemas[info.msgtype] = f.mcap.register_schema(
                info.msgtype, "ros2msg", self._schema_text[info.msgtype])
        f.channels[info.name] = f.mcap.register_channel(
            topic=info.name, message_encoding="cdr", schema_id=f.schemas[info.msgtype],
            metadata={"offered_qos_profiles": dump_yaml(info.qos),
                      "topic_type_hash": info.type_hash})

    def write(self, topic: str, timestamp_ns: int, data: bytes, *,
              publish_time: int | None = None, sequence: int = 0) -> None:
        if topic not in self._topics:
            raise KeyError(topic)
        if self._file is None:  # writing stopped: look for space now and then, else drop
            self._maybe_resume()
            if self._file is None:
                self.dropped += 1
                self.dropped_bytes += len(data)
                return
        f = self._file
        f.mcap.add_message(f.channels[topic], log_time=timestamp_ns, data=data,
                           publish_time=timestamp_ns if publish_time is None
                           else publish_time, sequence=sequence)
        f.open_counts.add(topic, timestamp_ns)
        self._chunk_bytes += len(data) + 31
        if self._chunk_opened is None:
            self._chunk_opened = time.monotonic()
        if self._chunk_bytes >= self._chunk_size:
            self.flush()
        else:
            self.maybe_flush()

    def seconds_to_flush(self) -> float | None:
        """Seconds until the open chunk is due (None: no open chunk)."""
        if self._chunk_opened is None:
            return None
        return max(0.0, self._chunk_opened + self._chunk_duration - time.monotonic())

    def maybe_flush(self) -> None:
        """Close and flush the open chunk if it is ``chunk_duration`` old (and, while
        writing is stopped, look whether space is back)."""
        if self._file is None and not self.closed:
            self._maybe_resume()
        elif self.seconds_to_flush() == 0.0:
            self.flush()

    def flush(self) -> None:
        """Close the open chunk and put it on disk (what a SIGKILL can no longer take)."""
        f = self._file
        self._chunk_opened, self._chunk_bytes = None, 0
        if self.closed or f is None or not f.open_counts.count:
            return
        n = f.open_counts.count
        f.mcap.flush()  # the chunk and its message index -> f.pending
        try:
            f.put_on_disk()
        except OSError as exc:
            self._stop(exc)
            return
        self.chunks_flushed += 1
        self.messages_flushed += n
        if (self._max_size and f.on_disk >= self._max_size) or (
                self._max_duration and f.counts.end - f.counts.start >= self._max_duration):
            self._split()

    def _split(self) -> None:
        f = self._file
        try:
            f.finish(self._topics)
        except OSError as exc:
            self._stop(exc)
            return
        self._done.append((f.path.name, f.counts))
        self._file = None
        self._write_metadata()
        try:
            self._file = self._open_file()
        except OSError as exc:
            self._stop(exc)

    def _open_file(self) -> _File:
        """The next file, with every channel known; the space reserve taken again."""
        f = _File(self.path / f"{self.path.name}_{len(self._done)}.mcap", self._fsync)
        try:
            for info in self._topics.values():
                self._register(f, info)
        except BaseException:
            f.discard()
            raise
        self._take_reserve()
        return f

    def _take_reserve(self) -> None:
        reserve = self.path / RESERVE_NAME
        if reserve.exists():
            return
        try:
            with open(reserve, "wb") as fh:
                fh.write(b"\0" * RESERVE_BYTES)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError:
            with contextlib.suppress(OSError):
                reserve.unlink()

    def _give_up_reserve(self) -> None:
        with contextlib.suppress(OSError):
            (self.path / RESERVE_NAME).unlink()

    def _stop(self, exc: OSError) -> None:
        """Writing failed: the file is sealed at its last complete chunk, the bag's metadata
        says where it ends, and from now on messages are dropped (counted)."""
        f = self._file
        self._file = None
        self._chunk_opened, self._chunk_bytes = None, 0
        self._stopped_errno = exc.errno or 0
        name = errno.errorcode.get(exc.errno or 0, "error")
        self.stopped = f"{name}: {exc.strerror or exc}"
        self._give_up_reserve()
        if f is not None:
            self.dropped += f.open_counts.count
            with contextlib.suppress(OSError):  # a torn tail is left to reindex
                f.seal()
            self._done.append((f.path.name, f.counts))
        self.ends_at = max((c.end for _, c in self._done), default=0)
        self._next_check = time.monotonic() + RESUME_CHECK_PERIOD
        with contextlib.suppress(OSError):
            self._write_metadata()

    def _maybe_resume(self) -> None:
        now = time.monotonic()
        if now < self._next_check or self._stopped_errno not in _SPACE_ERRNOS:
            return  # (another failure, an I/O error, stays until the node is restarted)
        self._next_check = now + RESUME_CHECK_PERIOD
        try:
            if free_bytes(self.path) < self.resume_free:
                return
            self._file = self._open_file()
        except OSError:
            return
        self.gaps.append((self.ends_at, time.time_ns()))
        self.stopped, self._stopped_errno = "", 0
        with contextlib.suppress(OSError):
            self._write_metadata()

    def custom_data(self) -> dict[str, str]:
        out = {}
        if self.stopped:
            out[STOPPED_KEY] = self.stopped
            out[ENDS_AT_KEY] = iso_time(self.ends_at)
        if self.gaps:
            out[GAPS_KEY] = "; ".join(f"{iso_time(a)} to {iso_time(b)}" for a, b in self.gaps)
        return out

    def _write_metadata(self) -> None:
        meta = metadata(self._done, self._topics, self.custom_data())
        write_metadata_yaml(self.path, meta, fsync=self._fsync)

    def close(self) -> None:
        """Finish the open file (summary, footer), write metadata.yaml listing every file."""
        if self.closed:
            return
        f = self._file
        if f is not None:
            n = f.open_counts.count
            try:
                f.finish(self._topics)
            except OSError as exc:
                self._stop(exc)
            else:
                self.messages_flushed += n
                self._done.append((f.path.name, f.counts))
                self._file = None
        self.closed = True
        try:
            self._write_metadata()
        finally:
            self._give_up_reserve()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def is_finalized(bag: str | Path) -> bool:
    """The bag has metadata.yaml listing every MCAP file, and each ends with the magic."""
    bag = Path(bag)
    files = mcap_files(bag)
    meta = read_metadata_yaml(bag)
    if not files or meta is None:
        return False
    if set(meta.get("relative_file_paths") or []) != {f.name for f in files}:
        return False
    for f in files:
        with open(f, "rb") as fh:
            if fh.seek(0, os.SEEK_END) < 2 * len(MCAP_MAGIC):
                return False
            fh.seek(-len(MCAP_MAGIC), os.SEEK_END)
            if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                return False
    return True


def stop_notes(bag: str | Path) -> list[str]:
    """What a user must hear about how a recording ended: a full disk (where the bag ends,
    the gaps), a write failure, a bag left unfinalized. [] for a bag that is whole."""
    bag = Path(bag)
    meta = read_metadata_yaml(bag)
    out = []
    if meta is not None:
        custom = meta.get("custom_data") or {}
        what = custom.get(STOPPED_KEY, "")
        if what:
            full = what.startswith(("ENOSPC", "EDQUOT"))
            head = "disk full" if full else f"write failed ({what})"
            out.append(f"{head}: bag {bag} ends at {custom.get(ENDS_AT_KEY, '?')}")
        for gap in filter(None, custom.get(GAPS_KEY, "").split("; ")):
            out.append(f"disk full: bag {bag} has no messages from {gap}")
    if mcap_files(bag) and not is_finalized(bag):
        out.append(f"bag {bag} was not finalized: run `tdct-bag reindex {bag}`")
    return out


class BagReader:
    """Iterate a bag's messages (every file, in time order) deserialized with the same type
    store (via `rosbags`). Raises UnfinalizedBag for a bag whose writer did not finish it."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if mcap_files(self.path) and not is_finalized(self.path):
            msg = (f"{self.path} was not finalized (still recording, or the recorder was "
                   f"killed): run `tdct-bag reindex {self.path}` to rebuild its index")
            raise UnfinalizedBag(msg)
        self._store = typestore()

    def messages(self, topics: list[str] | None = None) -> Iterator[tuple[str, int, object]]:
        with Reader(self.path) as reader:
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            for conn, stamp, raw in reader.messages(connections=conns):
                yield conn.topic, stamp, self._store.deserialize_cdr(raw, conn.msgtype)

    def topics(self) -> dict[str, int]:
        with Reader(self.path) as reader:
            out: dict[str, int] = {}
            for c in reader.connections:  # (one connection per topic and file)
                out[c.topic] = out.get(c.topic, 0) + c.msgcount
            return out
