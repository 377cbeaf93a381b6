"""A long recording split like ``ros2 bag record --max-bag-size/--max-bag-duration``.

A simulated 30 min Table 3 run (60 cases of 30 s: case announcements, shape errors, measured
shapes and joint states at their rates, stamped in simulated time) is written through the
recorder's writer with a small file size limit: it lands in several MCAP files, each a whole
file (the `mcap` package's seeking reader, and rosbags with the file's own embedded rosbag2
metadata), one metadata.yaml lists them all with per-file start, duration and count, and
`tdct-analyze` / `tdct-bag` read the split bag as one: the same result as the unsplit bag.
"""

from __future__ import annotations

import io
import json
import shutil
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")
mcap_reader = pytest.importorskip("mcap.reader")

from rclpy.serialization import serialize_message  # noqa: E402
from rosbags.rosbag2 import Reader  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from tdct_msgs.msg import ExperimentCase, RobotShape, ShapeError  # noqa: E402

from tdct_ros import analyze_cli, bag_cli  # noqa: E402
from tdct_ros.bag_io import BagReader, BagWriter, mcap_files, read_metadata_yaml  # noqa: E402

CASES = 60
CASE_SECONDS = 30  # 60 x 30 s = 30 min
T0 = 1_700_000_000 * 10**9
TOPICS = {"/tdct/experiment/case": ExperimentCase, "/tdct/shape/error": ShapeError,
          "/tdct/shape/measured": RobotShape, "/tdct/tendons/joint_states": JointState}


def _stamp(msg, t_ns: int):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 10**9)
    return msg


def simulated_run() -> list[tuple[str, int, bytes]]:
    """(topic, time, CDR) of a 30 min run: per case one announcement, then 2 Hz shape
    errors whose RMSE is the case's own (1 + case/10 mm, noise), 2 Hz shapes, 5 Hz tensions."""
    rng = np.random.default_rng(7)
    out = []
    s = np.linspace(0.0, 0.2, 11)
    for k in range(CASES):
        start = T0 + k * CASE_SECONDS * 10**9
        case = ExperimentCase(case_id=f"table3/c{k:02d}", tendon_tensions=[k % 5, 0.0, 0, 0],
                              insertion_depth=0.01 * (k % 4))
        out.append(("/tdct/experiment/case", start, serialize_message(_stamp(case, start))))
        for i in range(1, CASE_SECONDS * 5):
            t = start + i * 200_000_000
            js = JointState(name=["t1", "t2", "t3", "t4"], position=[0.0] * 4,
                            velocity=[0.0] * 4, effort=[float(k % 5), 0.0, 0.0, 0.0])
            out.append(("/tdct/tendons/joint_states", t, serialize_message(_stamp(js, t))))
            if i % 5 == 0:  # 1 Hz shapes, 1 Hz errors: 5 per case's last 5 s
                rmse = 1e-3 * (1 + k / 10) * (1 + 0.01 * rng.standard_normal())
                err = ShapeError(rmse=rmse, tip_error=2 * rmse, max_error=3 * rmse,
                                 point_count=len(s))
                out.append(("/tdct/shape/error", t, serialize_message(_stamp(err, t))))
                shape = RobotShape(arc_length=s.tolist())
                shape.poses = [_pose(z) for z in s]
                out.append(("/tdct/shape/measured", t, serialize_message(_stamp(shape, t))))
    return out


def _pose(z: float):
    from geometry_msgs.msg import Pose  # noqa: PLC0415

    p = Pose()
    p.position.z = float(z)
    p.orientation.w = 1.0
    return p


@pytest.fixture(scope="module")
def run() -> list[tuple[str, int, bytes]]:
    return simulated_run()


def _record(bag: Path, run, chunk_size: int = 64 * 1024, **limits) -> BagWriter:
    with BagWriter(bag, chunk_size=chunk_size, **limits) as w:
        for topic, cls in TOPICS.items():
            w.add_topic(topic, cls)
        for topic, t, data in run:
            w.write(topic, t, data)
    return w


def _analyze(bag: Path) -> dict:
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert analyze_cli.main([str(bag), "--json"]) == 0
    return json.loads(buf.getvalue())


def _file_stats(path: Path) -> tuple[int, int, int]:
    """(count, first, last stamp) of one file, read alone with the `mcap` seeking reader."""
    with open(path, "rb") as fh:
        summary = mcap_reader.make_reader(fh).get_summary()
        stamps = [m.log_time for _, _, m in mcap_reader.make_reader(fh).iter_messages()]
    assert summary is not None and summary.statistics.message_count == len(stamps)
    return len(stamps), min(stamps), max(stamps)


def test_a_30_min_recording_splits_by_size_into_whole_files_read_as_one(run, tmp_path):
    max_size = 512 * 1024
    split = tmp_path / "split"
    _record(split, run, max_file_size=max_size)
    files = mcap_files(split)
    assert len(files) >= 4
    for f in files[:-1]:  # split at the first chunk's end past the limit
        assert max_size <= f.stat().st_size < max_size + 2 * 64 * 1024
    meta = read_metadata_yaml(split)
    assert meta["relative_file_paths"] == [f.name for f in files]
    assert [e["path"] for e in meta["files"]] == [f.name for f in files]
    first_stamps = []
    for f, entry in zip(files, meta["files"], strict=True):
        count, first, last = _file_stats(f)
        first_stamps.append(first)
        assert entry["message_count"] == count
        assert entry["starting_time"]["nanoseconds_since_epoch"] == first
        assert entry["duration"]["nanoseconds"] == last - first
        # rosbags reads the file alone with the rosbag2 metadata it carries
        alone = tmp_path / "alone" / f.stem
        alone.mkdir(parents=True)
        shutil.copy(f, alone / f.name)
        with open(f, "rb") as fh:
            embedded = next(m for m in mcap_reader.make_reader(fh).iter_metadata()
                            if m.name == "rosbag2").metadata["serialized_metadata"]
        (alone / "metadata.yaml").write_text(yaml.safe_dump(
            {"rosbag2_bagfile_information": yaml.safe_load(embedded)}))
        with Reader(alone) as r:
            assert sum(1 for _ in r.messages()) == count
    assert first_stamps == sorted(first_stamps)  # consecutive in time
    assert meta["message_count"] == sum(e["message_count"] for e in meta["files"]) == len(run)
    # read as one bag: every message once, in time order
    got = [(topic, t) for topic, t, _ in BagReader(split).messages()]
    assert [t for _, t in got] == sorted(t for _, t, _ in run)
    assert sorted(got) == sorted((topic, t) for topic, t, _ in run)

    whole = tmp_path / "whole"
    _record(whole, run)  # max_file_size 0: one file
    assert len(mcap_files(whole)) == 1
    result = _analyze(split)
    assert len(result["table3"]["cases"]) == CASES
    assert result == _analyze(whole)

    buf = io.StringIO()
    with redirect_stdout(buf):
        assert bag_cli.main(["info", str(split)]) == 0
    assert f"{len(run):>9}  messages in {len(files)} files" in buf.getvalue()


def test_split_by_message_time(run, tmp_path):
    """--max-bag-duration: 10 min files of the 30 min run (by message stamps, not wall time:
    the run is written in a few seconds)."""
    bag = tmp_path / "by_time"
    _record(bag, run, chunk_size=16 * 1024, max_file_duration=600.0)
    meta = read_metadata_yaml(bag)
    durations = [e["duration"]["nanoseconds"] / 1e9 for e in meta["files"]]
    assert len(durations) in (3, 4)  # 30 min / 10 min (+ the tail past the last split)
    for d in durations[:-1]:
        assert 600.0 <= d < 620.0  # closed at the first chunk's end past 10 min (~12 s)
    assert sum(e["message_count"] for e in meta["files"]) == len(run)
    assert sum(BagReader(bag).topics().values()) == len(run)


KILLED_SPLIT_WRITER = r"""
import sys, time
from pathlib import Path
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64
from tdct_ros.bag_io import BagWriter
w = BagWriter(Path(sys.argv[1]), chunk_size=4096, max_file_size=16384)
w.add_topic("/tdct/insertion/setpoint", Float64)
for i in range(3000):
    w.write("/tdct/insertion/setpoint", 10**18 + i * 10**6,
            serialize_message(Float64(data=float(i))))
print(w.messages_flushed, len(w.files), flush=True)
time.sleep(60)
"""


def test_a_killed_split_recording_is_reindexed_whole(tmp_path):
    """SIGKILL while the 4th+ file is open: metadata.yaml (written at each split) lists the
    closed files only; reindex keeps those byte for byte, rebuilds the open one from its
    complete chunks and lists them all; every flushed message is read back once, in order."""
    import os  # noqa: PLC0415
    import subprocess  # noqa: PLC0415
    import sys  # noqa: PLC0415

    from tdct_ros.bag_io import UnfinalizedBag  # noqa: PLC0415

    bag = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", KILLED_SPLIT_WRITER, str(bag)],
                            stdout=subprocess.PIPE, text=True)
    try:
        flushed, nfiles = map(int, proc.stdout.readline().split())
    finally:
        proc.kill()
        proc.wait()
    files = mcap_files(bag)
    assert len(files) == nfiles >= 4
    assert read_metadata_yaml(bag)["relative_file_paths"] == [f.name for f in files[:-1]]
    with pytest.raises(UnfinalizedBag):
        BagReader(bag)
    closed = {f.name: f.read_bytes() for f in files[:-1]}
    assert bag_cli.main(["reindex", str(bag)]) == 0
    assert {f.name: f.read_bytes() for f in files[:-1]} == closed
    assert read_metadata_yaml(bag)["relative_file_paths"] == [f.name for f in files]
    got = [int(m.data) for _, _, m in BagReader(bag).messages()]
    assert got == list(range(len(got))) and len(got) >= flushed
    assert sorted(os.listdir(bag)) == sorted([f.name for f in files] + ["metadata.yaml"])
