"""Rebuild a bag whose writer never finished it, like ``ros2 bag reindex``.

A killed recorder leaves its last file without summary, index or footer (and metadata.yaml
without that file, or none at all); a full disk leaves it sealed without summary. Each such
file is rebuilt from its complete chunks (CRC-checked; the torn tail is left out) into a
new file with summary, indexes and footer; complete files are kept (``out``: copied).
Then metadata.yaml lists every file. In place, each file is rebuilt beside the original
and renamed over it; ``out=DIR`` writes the repaired bag to ``DIR/<bag name>`` and leaves
the original untouched, for a bag on a full disk. Nothing half-made is left behind.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.records import Metadata as McapMetadata
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from .bag_io import (
    MCAP_MAGIC,
    RESERVE_NAME,
    Counts,
    Topic,
    dump_yaml,
    mcap_files,
    metadata,
    read_metadata_yaml,
    write_metadata_yaml,
)

__all__ = ["ReindexReport", "has_summary", "reindex"]

_DAMAGED = (McapError, EOFError, ValueError, KeyError, OSError, struct.error)


@dataclass
class ReindexReport:
    messages: int
    chunks: int
    topics: int
    files: int
    rebuilt: int
    bag: Path  # where the repaired bag is


def has_summary(path: Path) -> bool:
    """The file ends with a footer that points at a summary (a writer finished it)."""
    try:
        with open(path, "rb") as fh:
            if fh.seek(0, os.SEEK_END) < 37 + len(MCAP_MAGIC):
                return False
            fh.seek(-37, os.SEEK_END)
            tail = fh.read(37)
    except OSError:
        return False
    if tail[-8:] != MCAP_MAGIC or tail[0] != 0x02:
        return False
    return struct.unpack_from("<Q", tail, 9)[0] != 0


def _complete_records(path: Path) -> Iterator[object]:
    """The records of an MCAP file up to its first incomplete or damaged one; a chunk is
    yielded (as itself, then its records) only when it is whole and its CRC matches."""
    with open(path, "rb") as fh:
        reader = StreamReader(fh, skip_magic=False, emit_chunks=True, validate_crcs=True)
        it = iter(reader.records)
        while True:
            try:
                rec = next(it)
                inner = breakup_chunk(rec, validate_crc=True) if isinstance(rec, Chunk) else []
            except StopIteration:
                return
            except _DAMAGED:
                return  # a truncated tail: the chunk being written when the writer died
            yield rec
            yield from inner


def _qos(meta: dict) -> list:
    text = meta.get("offered_qos_profiles", "")
    return (yaml.safe_load(text) or []) if text else []


def _rebuild(src: Path, dst: Path, topics: dict[str, Topic]) -> tuple[Counts, int]:
    """src's complete chunks -> dst, a finished MCAP file; (its counts, chunks read)."""
    counts = Counts()
    schemas: dict[int, int] = {}
    schema_names: dict[int, str] = {}
    channels: dict[int, tuple[int, str]] = {}
    chunks = 0
    with open(dst, "xb") as out:
        w = McapWriter(out, chunk_size=1024 * 1024, compression=CompressionType.NONE)
        w.start(profile="ros2", library="tdct_ros.bag_repair (mcap)")
        for rec in _complete_records(src):
            if isinstance(rec, Schema) and rec.id not in schemas:
                schemas[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                schema_names[rec.id] = rec.name
            elif isinstance(rec, Channel) and rec.id not in channels:
                if rec.schema_id not in schemas:
                    continue
                cid = w.register_channel(rec.topic, rec.message_encoding,
                                         schemas[rec.schema_id], dict(rec.metadata))
                channels[rec.id] = (cid, rec.topic)
                topics.setdefault(rec.topic, Topic(rec.topic, schema_names[rec.schema_id],
                                                   _qos(rec.metadata),
                                                   rec.metadata.get("topic_type_hash", "")))
            elif isinstance(rec, Message) and rec.channel_id in channels:
                cid, topic = channels[rec.channel_id]
                w.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
                counts.add(topic, rec.log_time)
            elif isinstance(rec, Chunk):
                chunks += 1
            elif isinstance(rec, McapMetadata) and rec.name != "rosbag2":
                w.add_metadata(rec.name, dict(rec.metadata))
        # (rosbag2's own record: the file's part of the bag's metadata)
        w.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(
            metadata([(src.name, counts)], {t: topics[t] for t in counts.topics}))})
        w.finish()
        out.flush()
        os.fsync(out.fileno())
    return counts, chunks


def _summarized(path: Path, topics: dict[str, Topic]) -> tuple[Counts, int]:
    """A finished file's counts, from its summary (no message read)."""
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    if summary is None or summary.statistics is None:
        msg = f"{path}: no summary statistics"
        raise ValueError(msg)
    st = summary.statistics
    counts = Counts(start=st.message_start_time, end=st.message_end_time,
                    count=st.message_count)
    for cid, ch in summary.channels.items():
        schema = summary.schemas.get(ch.schema_id)
        topics.setdefault(ch.topic, Topic(ch.topic, schema.name if schema else "",
                                          _qos(ch.metadata),
                                          ch.metadata.get("topic_type_hash", "")))
        n = st.channel_message_counts.get(cid, 0)
        if n:
            counts.topics[ch.topic] = counts.topics.get(ch.topic, 0) + n
    return counts, st.chunk_count


def _no_space(bag: Path, exc: OSError) -> OSError:
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return OSError(exc.errno, f"no space left on the disk of {bag} ({exc.strerror}): "
                                  "reindex into another directory with --out DIR")
    return exc


def reindex(bag: str | Path, out: str | Path | None = None) -> ReindexReport:
    """Make ``bag`` whole (in place), or write the whole bag to ``out/<bag name>``."""
    bag = Path(bag)
    files = mcap_files(bag)
    if not files:
        msg = f"{bag}: no .mcap file"
        raise FileNotFoundError(msg)
    dest = bag if out is None else Path(out) / bag.name
    if out is not None:
        if dest.resolve() == bag.resolve():
            msg = f"--out {out}: that is where {bag} is; leave --out away to reindex in place"
            raise ValueError(msg)
        dest.mkdir(parents=True)  # FileExistsError: never overwrite a bag
    old = read_metadata_yaml(bag) or {}
    topics: dict[str, Topic] = {}
    listed: list[tuple[str, Counts]] = []
    chunks = rebuilt = 0
    made: list[Path] = []  # what to take away if this fails
    if out is not None:
        made.append(dest)
    try:
        for src in files:
            counts, n, was_rebuilt = _repair_file(src, dest, topics, made)
            chunks += n
            rebuilt += was_rebuilt
            listed.append((src.name, counts))
        meta = metadata(listed, topics, old.get("custom_data") or {})
        write_metadata_yaml(dest, meta)
        if out is None:  # a killed recorder's space reserve
            with contextlib.suppress(OSError):
                (bag / RESERVE_NAME).unlink()
    except OSError as exc:
        _take_away(made)
        raise _no_space(bag, exc) from exc
    except BaseException:
        _take_away(made)
        raise
    total = Counts()
    for _, c in listed:
        total.merge(c)
    return ReindexReport(messages=total.count, chunks=chunks, topics=len(topics),
                         files=len(listed), rebuilt=rebuilt, bag=dest)


def _repair_file(src: Path, dest: Path, topics: dict[str, Topic],
                 made: list[Path]) -> tuple[Counts, int, bool]:
    """One file to ``dest`` (its own directory: in place): a finished one kept (copied),
    another rebuilt. (counts, chunks, rebuilt)"""
    in_place = dest == src.parent
    if has_summary(src):
        counts, n = _summarized(src, topics)
        if not in_place:
            shutil.copyfile(src, dest / src.name)
        return counts, n, False
    tmp = src.with_name(src.name + ".reindex") if in_place else dest / src.name
    made.append(tmp)
    counts, n = _rebuild(src, tmp, topics)
    if in_place:
        os.replace(tmp, src)
    made.remove(tmp)
    return counts, n, True


def _take_away(paths: list[Path]) -> None:
    for p in reversed(paths):
        with contextlib.suppress(OSError):
            if p.is_dir():
                shutil.rmtree(p)
            else:
                p.unlink()
