"""A full disk is an event, handled once (issue 18): on a 3 MiB tmpfs.

- the writer: writing stops at the first ENOSPC with the file sealed at its last complete
  chunk (readable at once, metadata.yaml says where it ends), later messages are dropped and
  counted with nothing kept in memory, and writing goes on in the next file once space is
  back (the gap in metadata.yaml);
- `tdct-bag reindex` of a killed recorder's bag with the disk still full: in place it is
  refused with the way out and leaves nothing behind; ``--out DIR`` recovers it;
- the recorder node: WARN for low space at start, one ERROR (one message, no flapping) from
  the full disk until space is back, its RSS flat while ~40 MB are dropped, SIGINT ends it
  with exit 0 and a readable bag. Times are printed, not asserted.

Skipped only where a tmpfs cannot be mounted (not root).
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import subprocess
import sys
import threading
import time
import tracemalloc
from contextlib import redirect_stderr
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Pose  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from tdct_msgs.msg import RobotShape  # noqa: E402

from tdct_ros import bag_cli, bag_io  # noqa: E402
from tdct_ros.bag_io import (  # noqa: E402
    BagReader,
    BagWriter,
    iso_time,
    mcap_files,
    read_metadata_yaml,
    stop_notes,
)
from tdct_ros.bag_repair import has_summary  # noqa: E402

from .ros_helpers import Collector, Spinner  # noqa: E402

BIN = Path(sys.executable).parent
TOPIC = "/tdct/tendons/joint_states"
T0 = 1_700_000_000 * 10**9
MiB = 1024 * 1024


@pytest.fixture
def small_disk(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(disk)],
                       capture_output=True, text=True, check=False)
    if r.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield disk
    finally:
        if subprocess.run(["umount", str(disk)], check=False).returncode:
            subprocess.run(["umount", "-l", str(disk)], check=False)


def _state(i: int, n: int = 1000) -> bytes:
    """A JointState of ~8n bytes whose first effort is its number. (Every array filled:
    rclpy 7.1's serialize_message appends 8 stray bytes when one is empty, and rosbags then
    refuses the message.)"""
    n //= 3
    return serialize_message(JointState(name=["t1"] * n, position=[0.0] * n,
                                        velocity=[0.0] * n,
                                        effort=[float(i)] + [0.0] * (n - 1)))


def _fill(path: Path) -> None:
    """Take every byte left on path's file system."""
    with open(path, "wb", buffering=0) as fh, contextlib.suppress(OSError):
        while True:
            fh.write(bytes(4096))


def _cli(*argv: str) -> tuple[int, str]:
    err = io.StringIO()
    with redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = bag_cli.main(list(argv))
    return code, err.getvalue()


def test_writer_stops_once_keeps_nothing_seals_the_bag_and_goes_on_when_space_is_back(
        small_disk, tmp_path, monkeypatch):
    monkeypatch.setattr(bag_io, "RESUME_CHECK_PERIOD", 0.0)  # look for space at every write
    spare = small_disk / "spare"
    spare.write_bytes(bytes(MiB))  # space to give back later
    bag = small_disk / "bag"
    w = BagWriter(bag, chunk_size=64 * 1024)
    w.add_topic(TOPIC, JointState)
    i = 0
    while not w.stopped:
        w.write(TOPIC, T0 + i * 10**7, _state(i))
        i += 1
        assert i < 2000, "3 MiB never filled up"
    assert w.stopped.startswith("ENOSPC")
    on_disk, ends_at = w.messages_flushed, w.ends_at
    assert on_disk > 0

    # full: messages are counted and dropped, nothing is kept (40 MB through, memory flat)
    data = _state(0, 5000)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for _ in range(1000):
        w.write(TOPIC, T0, bytearray(data))  # (a new object each: kept ones would show)
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    print(f"\nwriter: {on_disk} messages on disk, then 1000 x {len(data)} B dropped; "
          f"Python memory grew {grown} B")
    assert grown < MiB
    assert w.dropped >= 1000 and w.dropped_bytes >= 1000 * len(data)
    assert w.messages_flushed == on_disk and w.stopped

    # readable now, up to the last complete chunk, and metadata.yaml says where it ends
    got = [(t, int(m.effort[0])) for _, t, m in BagReader(bag).messages()]
    assert [k for _, k in got] == list(range(on_disk))
    assert got[-1][0] == ends_at
    assert stop_notes(bag) == [f"disk full: bag {bag} ends at {iso_time(ends_at)}"]

    # space back: the next message goes to the next file, the gap is in metadata.yaml
    spare.unlink()
    w.write(TOPIC, T0 + 10**11, _state(10**6))
    assert not w.stopped
    assert w.file.name == "bag_1.mcap"
    w.close()
    meta = read_metadata_yaml(bag)
    assert meta["relative_file_paths"] == ["bag_0.mcap", "bag_1.mcap"]
    assert [e["message_count"] for e in meta["files"]] == [on_disk, 1]
    assert [int(m.effort[0]) for _, _, m in BagReader(bag).messages()][-1] == 10**6
    (note,) = stop_notes(bag)
    assert note.startswith(f"disk full: bag {bag} has no messages from {iso_time(ends_at)} to ")
    assert sorted(os.listdir(bag)) == ["bag_0.mcap", "bag_1.mcap", "metadata.yaml"]


KILLED_WRITER = r"""
import sys, time
from pathlib import Path
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from tdct_ros.bag_io import BagWriter
w = BagWriter(Path(sys.argv[1]), chunk_size=16 * 1024)
w.add_topic("/tdct/tendons/joint_states", JointState)
for i in range(100):
    w.write("/tdct/tendons/joint_states", 10**18 + i * 10**7,
            serialize_message(JointState(name=["t"], position=[0.0], velocity=[0.0],
                                         effort=[float(i)] * 500)))
print(w.messages_flushed, flush=True)
time.sleep(60)
"""


def test_reindex_with_the_disk_still_full(small_disk, tmp_path):
    bag = small_disk / "killed"
    proc = subprocess.Popen([sys.executable, "-c", KILLED_WRITER, str(bag)],
                            stdout=subprocess.PIPE, text=True)
    try:
        flushed = int(proc.stdout.readline())
    finally:
        proc.kill()
        proc.wait()
    assert flushed > 0
    _fill(small_disk / "filler")
    listing = sorted(os.listdir(bag))
    code, err = _cli("reindex", str(bag))
    assert code == 2 and "--out DIR" in err and "no space left" in err
    assert sorted(os.listdir(bag)) == listing  # no half-made or empty file left behind

    code, err = _cli("reindex", str(bag), "--out", str(tmp_path / "rescued"))
    assert code == 0, err
    rescued = tmp_path / "rescued" / "killed"
    assert all(has_summary(f) for f in mcap_files(rescued))
    got = [int(m.effort[0]) for _, _, m in BagReader(rescued).messages()]
    assert got == list(range(len(got))) and len(got) >= flushed


def _rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def _recorder(diags: list, bag: Path) -> list[tuple[int, str, dict]]:
    """(level, message, values) of this recorder's statuses, in order."""
    out = []
    for msg in diags:
        for st in msg.status:
            if st.name == "tdct/recorder" and st.hardware_id == str(bag):
                out.append((st.level[0] if isinstance(st.level, bytes) else int(st.level),
                            st.message, {kv.key: kv.value for kv in st.values}))
    return out


def _latest(diags, bag, key: str) -> float:
    st = _recorder(diags, bag)
    return float(st[-1][2].get(key, 0)) if st else 0.0


def test_recorder_node_one_error_flat_rss_quick_exit_readable_bag(small_disk, tmp_path,
                                                                  ros_context, ros_env):
    spare = small_disk / "spare"
    spare.write_bytes(bytes(MiB))
    bag = small_disk / "full"
    log = (tmp_path / "recorder.log").open("w")
    proc = subprocess.Popen(
        [str(BIN / "recorder_node"), "--ros-args", "-p", f"output_dir:={small_disk}",
         "-p", "bag_name:=full", "-p", f"min_free_space:={int(2.5 * MiB)}",
         "-p", f"topics:=['{TOPIC[6:]}']"],
        env=ros_env, stdout=log, stderr=subprocess.STDOUT)
    node = Node("disk_full_feeder", context=ros_context)
    diags = Collector()
    node.create_subscription(DiagnosticArray, "/diagnostics", diags, 100)
    pub = node.create_publisher(JointState, TOPIC,
                                QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    big = JointState(name=["t1"], position=[0.0] * 10000, velocity=[0.0] * 5000,
                     effort=[1.0] * 5000)  # 160 kB
    small = JointState(name=["t1"], position=[0.0], velocity=[0.0], effort=[2.0])
    # shapes to compare: each pair sets the recorder's status OK "recording" (the flapping
    # of issue 18 came from these) while the disk is full
    pub_p = node.create_publisher(RobotShape, "/tdct/shape/predicted", 10)
    pub_m = node.create_publisher(RobotShape, "/tdct/shape/measured", 10)
    shape = RobotShape(arc_length=[0.0, 0.1])
    shape.poses = [Pose(), Pose()]
    feeding = threading.Event()
    stop = threading.Event()

    def feed() -> None:
        k = 0
        while not stop.is_set():
            pub.publish(big if feeding.is_set() else small)
            if k % 10 == 0:
                shape.header.stamp = node.get_clock().now().to_msg()
                pub_p.publish(shape)
                pub_m.publish(shape)
            k += 1
            stop.wait(0.005)

    feeder = threading.Thread(target=feed, daemon=True)
    try:
        with Spinner(ros_context, node):
            assert diags.wait_for(lambda m: _recorder(m, bag), timeout=60.0)
            feeder.start()
            feeding.set()
            assert diags.wait_for(lambda m: any(s[0] == 2 for s in _recorder(m, bag)),
                                  timeout=60.0)
            # RSS from a steady state (the middleware's own buffers grown) over 40 MB more
            assert diags.wait_for(lambda m: _latest(m, bag, "bytes_dropped") >= 10e6,
                                  timeout=120.0)
            rss_full = _rss_kib(proc.pid)
            t_full = time.monotonic()
            assert diags.wait_for(lambda m: _latest(m, bag, "bytes_dropped") >= 50e6,
                                  timeout=120.0)
            rss_after = _rss_kib(proc.pid)
            dropped_s = time.monotonic() - t_full
            feeding.clear()  # small messages only from now on
            # every big one queued (publisher depth 10, recorder depth <= 100) taken first
            n0 = _latest(diags.messages, bag, "messages")
            assert diags.wait_for(lambda m: _latest(m, bag, "messages") >= n0 + 150,
                                  timeout=60.0)
            on_disk_full = _latest(diags.messages, bag, "messages_on_disk")
            seen_full = len(_recorder(diags.messages, bag))
            spare.unlink()
            assert diags.wait_for(lambda m: _recorder(m, bag)[-1][0] != 2
                                  and _latest(m, bag, "messages_on_disk") > on_disk_full,
                                  timeout=60.0)
            stop.set()
            feeder.join()
            t_int = time.monotonic()
            proc.send_signal(signal.SIGINT)
            code = proc.wait(timeout=60.0)
            exit_s = time.monotonic() - t_int
    finally:
        stop.set()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        node.destroy_node()
        log.close()
    statuses = _recorder(diags.messages, bag)
    levels = [s[0] for s in statuses]
    runs = [lv for k, lv in enumerate(levels) if k == 0 or levels[k - 1] != lv]
    errors = {s[1] for s in statuses if s[0] == 2}
    print(f"\nrecorder on a full disk: RSS {rss_full} -> {rss_after} KiB while "
          f"{_latest(diags.messages, bag, 'bytes_dropped') / 1e6:.0f} MB were dropped "
          f"({dropped_s:.1f} s); exit {exit_s:.2f} s after SIGINT; levels {runs}; "
          f"ERROR: {errors}")
    assert levels[0] == 1 and "free on the bag's disk" in statuses[0][1]  # low space at start
    assert runs.count(2) == 1, f"ERROR came and went: {runs}"  # one event, no flapping
    first_error = levels.index(2)
    assert set(levels[first_error:seen_full]) == {2}  # ERROR until space was given back
    assert any("rmse" in s[2] for s in statuses)  # (shapes were compared meanwhile)
    assert len(errors) == 1 and "ENOSPC" in errors.pop()
    assert rss_after - rss_full < 20 * 1024  # nothing buffered: 40 MB went through
    assert code == 0, (tmp_path / "recorder.log").read_text()[-2000:]
    # the bag: readable as it is, both files, the gap said
    meta = read_metadata_yaml(bag)
    assert meta["relative_file_paths"] == ["full_0.mcap", "full_1.mcap"]
    counts = BagReader(bag).topics()
    assert counts[TOPIC] == meta["message_count"] >= on_disk_full + 1
    assert any("has no messages from" in n for n in stop_notes(bag))
    text = (tmp_path / "recorder.log").read_text()
    assert text.count("bag write stopped") == 1  # logged once
