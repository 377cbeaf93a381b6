"""Recorder node: writes the rig's topics to a rosbag2 MCAP bag and publishes shape error.

Messages arrive already serialized (``raw=True`` subscriptions) and are taken by the node's
writer thread itself (:mod:`tdct_ros.thread_served`: no executor, no hand-off, every queued
message of a topic per wake), which puts them in the bag unchanged
(:class:`~tdct_ros.bag_io.BagWriter`, rosbag2 Jazzy's MCAP layout): the recorder takes
~600 messages/s of the idle suite, and rclpy's executor cost ~0.45 ms for each. A topic's channel is
created at its first message, with the QoS its publishers offer and its type hash, as
``ros2 bag record`` does, so ``ros2 bag play`` offers the same QoS again. Chunks close every
``chunk_duration`` (0.1 s) or ``chunk_size`` bytes and are flushed to disk as they close: a
SIGKILL or power cut loses at most the open chunk, and ``tdct-bag reindex BAG`` rebuilds
the index of such a bag. Bags go to ``$ROS_HOME/tdct_bags`` (``~/.ros/tdct_bags``) unless
``output_dir`` says otherwise, and split into files of ``max_bag_size`` (1 GiB) or
``max_bag_duration`` like ``ros2 bag record``. A full disk is one ERROR on /diagnostics until
space is back: the bag ends at its last complete chunk, readable, and messages are dropped
and counted, never buffered (:class:`~tdct_ros.bag_io.BagWriter`); below ``min_free_space``
it WARNs. Each topic is subscribed once it has publishers, with the QoS they
all offer (reliable if all are, as ``ros2 bag record``: :mod:`tdct_ros.record_qos`); a
message the middleware reports lost is counted on /diagnostics (``messages_lost``, a WARN
from then on). Each measured shape is compared with the latest prediction (Eq. 39) and the
result is published on ``shape/error`` and recorded too. The bag is
closed on every clean exit path (Ctrl-C, SIGTERM, ``~/close``).
"""

from __future__ import annotations

import collections
import os
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger
from tdct_msgs.msg import Actuation, ExperimentCase, RobotShape, ShapeError, TensionSetpoint

from tdct_model.shape_error import shape_error

from . import cdr
from .bag_io import BagWriter, free_bytes, iso_time, qos_dicts
from .diagnostics import ERROR, OK, WARN, DiagnosticsUpdater
from .node_support import descriptor, run_node
from .record_qos import adapted_qos
from .thread_served import ThreadServedGroup

__all__ = ["DEFAULT_TOPICS", "RecorderNode", "main"]

# topic (relative to the node namespace) -> message class
DEFAULT_TOPICS: dict[str, type] = {
    "shape/measured": RobotShape,
    "shape/predicted": RobotShape,
    "shape/predicted_tip": PoseStamped,
    "shape/error": ShapeError,
    "tendons/joint_states": JointState,
    "tendons/tension_setpoint": TensionSetpoint,
    "insertion/joint_states": JointState,
    "insertion/setpoint": Float64,
    "actuation": Actuation,
    "experiment/case": ExperimentCase,
    "model/tip_wrench": WrenchStamped,
    "model/tip_wrench_estimate": WrenchStamped,
    "sim/payload": WrenchStamped,
    "force/tendon_1": WrenchStamped,
    "force/tendon_2": WrenchStamped,
    "force/tendon_3": WrenchStamped,
    "force/tendon_4": WrenchStamped,
    "/diagnostics": DiagnosticArray,
}

# The writer thread wakes at most this often: the messages that arrived meanwhile are taken
# in one wait-set round instead of one round each (~650 messages/s from 13 unsynchronised
# publishers in the idle suite). The readers hold RECORD_DEPTH messages, 0.1 s at 1 kHz.
WAKE_INTERVAL = 0.01  # s

# the live shape comparison (not the recording): predictions kept to pair frames by stamp
COMPARE_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
PREDICTIONS_KEPT = 64  # ~1 s of predictions at the FBGS rate
DISCOVERY_PERIOD = 0.1  # s, how often topics not yet published are looked for (as rosbag2)
DEFAULT_MAX_BAG_SIZE = 2**30  # B, one file per GiB (~30 min of the idle suite)
DEFAULT_MIN_FREE_SPACE = 2**30  # B
SPACE_CHECK_PERIOD = 5.0  # s between free-space checks while recording


def default_output_dir() -> Path:
    """Where bags go unless told: ``$ROS_HOME/tdct_bags`` (ROS_HOME defaults to ~/.ros,
    where ROS 2 keeps its logs too), never the directory the user happens to be in."""
    home = os.environ.get("ROS_HOME") or str(Path.home() / ".ros")
    return Path(home).expanduser() / "tdct_bags"


def unique_name(out: Path, name: str) -> str:
    """``name``, or ``name_2``, ``name_3``, ... when a bag of that name exists (two
    recorders started in the same second)."""
    k, candidate = 1, name
    while (out / candidate).exists():
        k += 1
        candidate = f"{name}_{k}"
    return candidate


class RecorderNode(Node):
    """Node ``recorder`` (namespace /tdct)."""

    def __init__(self, **kwargs) -> None:
        kwargs.setdefault("namespace", "/tdct")
        super().__init__("recorder", **kwargs)
        self.declare_parameter("output_dir", "", ParameterDescriptor(
            description="Directory that receives one bag directory per recording ('' = "
                        "$ROS_HOME/tdct_bags, ROS_HOME defaulting to ~/.ros)",
            read_only=True))
        self.declare_parameter("bag_name", "", ParameterDescriptor(
            description="Bag directory name ('' = tdct_<UTC time>)", read_only=True))
        self.declare_parameter("max_prediction_age", 0.5, ParameterDescriptor(
            description="Compare a measured shape only with a prediction received less than "
                        "this long before it [s]"))
        self.declare_parameter("topics", list(DEFAULT_TOPICS), ParameterDescriptor(
            description="Topics to record (known tdct topics only)", read_only=True))
        self.declare_parameter("chunk_duration", 0.1, descriptor(
            "A chunk is closed and flushed to disk when its first message is this old [s]: "
            "the most a killed recorder loses", fmin=0.01, fmax=10.0, read_only=True))
        self.declare_parameter("chunk_size", 262144, descriptor(
            "... or when it holds this many bytes", imin=4096, imax=64 * 2**20,
            read_only=True))
        self.declare_parameter("fsync", True, descriptor(
            "fsync each flushed chunk (survives a power cut, not only a killed process)",
            read_only=True))
        self.declare_parameter("max_bag_size", DEFAULT_MAX_BAG_SIZE, descriptor(
            "Split: a bag file is closed and the next one started once it holds this many "
            "bytes (as ros2 bag record --max-bag-size; 0 = no limit) [B]", imin=0,
            imax=2**50, read_only=True))
        self.declare_parameter("max_bag_duration", 0.0, descriptor(
            "Split: ... or once it spans this much message time (as ros2 bag record "
            "--max-bag-duration; 0 = no limit) [s]", fmin=0.0, fmax=1e7, read_only=True))
        self.declare_parameter("min_free_space", DEFAULT_MIN_FREE_SPACE, descriptor(
            "WARN on /diagnostics while the bag's disk has less free space than this "
            "(checked at start and every few seconds; 0 = never) [B]", imin=0, imax=2**50,
            read_only=True))
        out = Path(self.get_parameter("output_dir").value or default_output_dir())
        name = self.get_parameter("bag_name").value or unique_name(
            out, "tdct_" + datetime.now(UTC).strftime("%Y%m%dT%H%M%S"))
        topics = list(self.get_parameter("topics").value)
        unknown = [t for t in topics if t not in DEFAULT_TOPICS]
        if unknown:
            msg = f"topics: unknown topic(s) {unknown}; known: {sorted(DEFAULT_TOPICS)}"
            raise ValueError(msg)
        out.mkdir(parents=True, exist_ok=True)
        self.bag_path = out / name
        self._lock = threading.Lock()
        self._min_free = int(self.get_parameter("min_free_space").value)
        if self.bag_path.exists():  # (a bag is never overwritten: a clear refusal, no trace)
            msg = (f"output_dir/bag_name: {self.bag_path} exists already; the recorder "
                   "never writes over a bag: name a new one")
            raise ValueError(msg)
        self._writer = BagWriter(
            self.bag_path, chunk_size=int(self.get_parameter("chunk_size").value),
            chunk_duration=float(self.get_parameter("chunk_duration").value),
            fsync=bool(self.get_parameter("fsync").value),
            max_file_size=int(self.get_parameter("max_bag_size").value),
            max_file_duration=float(self.get_parameter("max_bag_duration").value))
        self._stopped_logged = ""  # the write failure already logged (once per event)
        self._low_space = ""  # the free-space WARN, '' = enough space
        self._next_space_check = 0.0
        self._status = (OK, "recording")
        self._qos_problems: dict[str, str] = {}
        self._lost: dict[str, int] = {}
        self._types: dict[str, type] = {}
        # served by the writer thread
        self._group = ThreadServedGroup(self.context, min_wake_interval=WAKE_INTERVAL)
        self._taken: list[tuple[str, int, bytes]] = []  # (writer thread only)
        self._closing = False
        self._counts: dict[str, int] = {}
        # (stamp ns, s, positions) of recent predictions; frames waiting for their pair
        self._predictions: collections.deque = collections.deque(maxlen=PREDICTIONS_KEPT)
        self._frames: collections.deque = collections.deque(maxlen=PREDICTIONS_KEPT)
        self._unpaired = 0
        self._pub_error = self.create_publisher(ShapeError, "shape/error", 10)
        self._diag = DiagnosticsUpdater(self, "tdct/recorder", str(self.bag_path))
        self._waiting: list[str] = []  # topics subscribed once a publisher shows up
        for topic in topics:
            full = self.resolve_topic_name(topic)
            self._types[full] = DEFAULT_TOPICS[topic]
            self._waiting.append(full)
        self._discovery = self.create_timer(DISCOVERY_PERIOD, self._discover)
        self._discover()  # the publishers already known: subscribed now
        self._check_space()  # at start: a disk about to fill is said before it does
        self._thread = threading.Thread(target=self._write_loop, name="recorder-writer",
                                        daemon=True)
        self._thread.start()
        self._group.subscribe(self, RobotShape, "shape/predicted", self._on_predicted,
                              COMPARE_QOS, raw=True)
        self._group.subscribe(self, RobotShape, "shape/measured", self._on_measured,
                              COMPARE_QOS, raw=True)
        self.create_service(Trigger, "~/close", self._srv_close)
        self._set_status(OK, "recording", bag=str(self.bag_path))
        self.get_logger().info(f"recording {len(topics)} topics to {self.bag_path}")

    def _discover(self) -> None:
        """Subscribe to each waiting topic once it has publishers, with the QoS they all
        offer (:func:`~tdct_ros.record_qos.adapted_qos`); a later publisher that does not
        match, and every message the middleware reports lost, go on /diagnostics."""
        for full in list(self._waiting):
            offers = [i.qos_profile for i in self.get_publishers_info_by_topic(full)]
            if not offers:
                continue
            qos = adapted_qos(offers)
            try:
                self._subscribe(full, qos, lost=True)
            except UnsupportedEventTypeError:  # a middleware without message-lost events
                self._subscribe(full, qos, lost=False)
            self._waiting.remove(full)
        if not self._waiting:
            self._discovery.cancel()

    def _subscribe(self, full: str, qos: QoSProfile, *, lost: bool) -> None:
        events = SubscriptionEventCallbacks(
            incompatible_qos=lambda st, t=full: self._on_incompatible(t, st),
            message_lost=(lambda st, t=full: self._on_lost(t, st)) if lost else None)
        self._group.subscribe(self, self._types[full], full, self._writer_callback(full), qos,
                              raw=True, event_callbacks=events)
        self._group.wake()  # the writer thread waits on the new subscription from now on

    def _on_incompatible(self, topic: str, status) -> None:
        why = (f"{topic}: a publisher's QoS does not match the recording's (policy "
               f"{status.last_policy_kind}); its messages are not recorded")
        self._qos_problems[topic] = why
        self.get_logger().warning(why)
        self._set_status(WARN, why)

    def _on_lost(self, topic: str, status) -> None:
        self._lost[topic] = int(status.total_count)
        why = f"{topic}: {status.total_count} messages lost before the recorder took them"
        self.get_logger().warning(why, throttle_duration_sec=2.0)
        self._set_status(WARN, why)

    def _writer_callback(self, topic: str):
        taken = self._taken

        def receive(data: bytes) -> None:  # writer thread: stamp, write after the batch
            taken.append((topic, time.time_ns(), data))
        return receive

    def _write_loop(self) -> None:
        """The writer thread: takes the subscribed messages itself and writes them into the
        bag; the open chunk flushed when due even if no message comes."""
        writer = self._writer
        while True:
            closing = self._closing  # (once set: one more round takes what is queued)
            due = writer.seconds_to_flush()
            try:
                self._group.spin_once(0.0 if closing else 0.5 if due is None
                                      else max(due, 0.001))
            except Exception as exc:  # a bad message or a callback's error: say so, go on
                if not self.context.ok():
                    return
                self.get_logger().error(f"recording failed: {exc!r}", throttle_duration_sec=2.0)
            batch, self._taken[:] = list(self._taken), []
            with self._lock:
                for topic, stamp, data in batch:
                    if writer.closed:
                        break
                    if not writer.has_topic(topic) and not self._guarded(self._add_channel,
                                                                          topic):
                        continue
                    chunks = writer.chunks_flushed
                    if self._guarded(writer.write, topic, stamp, data):
                        self._counts[topic] = self._counts.get(topic, 0) + 1
                    if writer.chunks_flushed != chunks:
                        self._set_status(None, None)
                if (not batch or writer.stopped) and not writer.closed:
                    self._guarded(writer.maybe_flush)
                    self._set_status(None, None)  # (the figures: dropped while stopped)
                self._watch_writer()
            if closing:
                return

    def _watch_writer(self) -> None:
        """Say once when writing stops (disk full) and once when it goes on; look at the
        free space now and then (WARN below ``min_free_space``)."""
        w = self._writer
        log = self.get_logger()
        if w.stopped and w.stopped != self._stopped_logged:
            self._stopped_logged = w.stopped
            log.error(f"bag write stopped ({w.stopped}): bag {self.bag_path} ends at "
                      f"{iso_time(w.ends_at)} ({w.file.name} sealed there); new messages are "
                      "dropped, not buffered, until space is back")
            self._set_status(None, None)
            self._diag.publish_soon()
        elif not w.stopped and self._stopped_logged:
            self._stopped_logged = ""
            a, b = w.gaps[-1]
            log.warning(f"space is back: recording again into {w.file.name} (no messages "
                        f"from {iso_time(a)} to {iso_time(b)}; {w.dropped} dropped)")
            self._set_status(None, None)
            self._diag.publish_soon()
        if time.monotonic() >= self._next_space_check and not w.closed:
            self._check_space()

    def _check_space(self) -> None:
        """WARN (and log once) while the bag's disk has less than ``min_free_space``."""
        if not self._min_free:
            return
        log = self.get_logger()
        self._next_space_check = time.monotonic() + SPACE_CHECK_PERIOD
        try:
            free = free_bytes(self.bag_path)
        except OSError:
            return
        low = (f"only {free / 2**20:.0f} MiB free on the bag's disk (min_free_space "
               f"{self._min_free / 2**20:.0f} MiB)") if free < self._min_free else ""
        if low and not self._low_space:
            log.warning(f"{low}: {self.bag_path}")
        self._low_space = low
        self._set_status(None, None, free_space=free)

    def _set_status(self, level: bytes | None, message: str | None, **values: object) -> None:
        """Update /diagnostics; level None keeps the level and message (figures only).
        A stopped bag is ERROR until writing goes on; a loss, a gap or low space keeps an OK
        a WARN (a loss is not forgotten)."""
        if level is not None:
            self._status = (level, message)
        shown = self._status
        w = self._writer
        if w.stopped:
            shown = (ERROR, f"bag write stopped ({w.stopped}): bag ends at "
                            f"{iso_time(w.ends_at)}; messages dropped until space is back")
        elif shown[0] == OK:
            problems = [*self._qos_problems.values(),
                        *(f"{t}: {n} messages lost" for t, n in self._lost.items()),
                        *(f"disk was full: no messages from {iso_time(a)} to {iso_time(b)}"
                          for a, b in w.gaps)]
            if self._low_space:
                problems.append(self._low_space)
            if problems:
                shown = (WARN, "; ".join(problems))
        values.update(messages=sum(self._counts.values()),
                      messages_lost=sum(self._lost.values()),
                      topics_waiting=len(self._waiting),
                      messages_on_disk=w.messages_flushed,
                      chunks_on_disk=w.chunks_flushed,
                      messages_dropped=w.dropped,
                      bytes_dropped=w.dropped_bytes,
                      bag_files=len(w.files))
        self._diag.update(*shown, **values)

    def _add_channel(self, topic: str) -> None:
        """The topic's channel, with the QoS and type hash of the publishers seen now."""
        infos = self.get_publishers_info_by_topic(topic)
        for _ in range(5):  # a message came, so its publisher is known or about to be
            if infos or self._closing:
                break
            time.sleep(0.02)
            infos = self.get_publishers_info_by_topic(topic)
        qos = qos_dicts([i.qos_profile for i in infos])
        hashes = {f"RIHS{i.topic_type_hash.version:02d}_{bytes(i.topic_type_hash.value).hex()}"
                  for i in infos if i.topic_type_hash.version > 0}
        self._writer.add_topic(topic, self._types[topic], qos, min(hashes) if hashes else "")

    def _guarded(self, fn, *args) -> bool:
        try:
            fn(*args)
        except OSError as exc:  # disk full etc.: say so, keep the node alive
            self._set_status(ERROR, f"bag write failed: {exc}")
            self.get_logger().error(f"bag write failed: {exc}", throttle_duration_sec=2.0)
            return False
        return True

    def _on_predicted(self, data: bytes) -> None:
        try:
            sec, nsec, _, s, pos, _ = cdr.robot_shape_from_bytes(data)
        except ValueError as exc:
            self._set_status(WARN, f"shape/predicted not readable: {exc}")
            return
        self._predictions.append((sec * 1_000_000_000 + nsec, s, pos))
        self._pair_frames()

    def _on_measured(self, data: bytes) -> None:
        try:
            sec, nsec, frame_id, s, pos, _ = cdr.robot_shape_from_bytes(data)
        except ValueError as exc:
            self._set_status(WARN, f"shape/measured not readable: {exc}")
            return
        if len(self._frames) == self._frames.maxlen:
            self._unpaired += 1  # (the oldest waited too long: no prediction came)
        self._frames.append((sec, nsec, frame_id, s, pos))
        self._pair_frames()

    def _pair_frames(self) -> None:
        """Compare every waiting frame whose prediction is known: the newest one stamped at
        or before the frame, once a prediction stamped after it has arrived (predictions
        arrive in stamp order; a later one means no other can still come for the frame)."""
        preds = self._predictions
        if not preds:
            return
        newest = preds[-1][0]
        max_age = int(float(self.get_parameter("max_prediction_age").value) * 1e9)
        while self._frames:
            sec, nsec, frame_id, s_m, p_m = self._frames[0]
            t = sec * 1_000_000_000 + nsec
            if newest < t:
                return  # the prediction in force at the frame may still be on its way
            self._frames.popleft()
            before = [p for p in preds if p[0] <= t]
            if not before or t - before[-1][0] > max_age:
                # the model stopped predicting (rejected input, failed solve): no prediction
                # of the inputs in force, so no error for this frame
                self._unpaired += 1
                self._set_status(WARN, "no prediction for the inputs in force at a measured "
                                 f"frame ({self._unpaired} frames unpaired): shape error "
                                 "skipped", unpaired=self._unpaired)
                continue
            _, s_p, p_p = before[-1]
            try:
                err = shape_error(s_m, p_m, s_p, p_p)
            except ValueError as exc:
                self._set_status(WARN, f"shape error not computed: {exc}")
                continue
            out = ShapeError(rmse=err.rmse, tip_error=err.tip_error, max_error=err.max_error,
                             point_count=err.point_count)
            out.header.stamp.sec, out.header.stamp.nanosec = sec, nsec
            out.header.frame_id = frame_id
            if not self.context.ok():
                return
            self._pub_error.publish(out)
            self._set_status(OK, "recording", rmse=err.rmse, tip_error=err.tip_error)

    def _srv_close(self, _req, resp):
        self.close()
        resp.success = True
        resp.message = f"closed {self.bag_path}"
        return resp

    @property
    def counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    def close(self) -> None:
        """Write what is queued, then finish the bag (summary, footer, metadata.yaml)."""
        self._closing = True
        self._group.wake()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=10.0)
        with self._lock:
            if not self._writer.closed:
                self._guarded(self._writer.close)
                self._set_status(WARN, "bag closed", bag=str(self.bag_path))

    def destroy_node(self) -> None:
        self.close()
        if not self._thread.is_alive():
            self._group.destroy()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(RecorderNode, args, threads=1, name="recorder_node")  # destroy_node closes the bag


if __name__ == "__main__":
    main()
