"""CDR bytes of the streamed shape messages, written straight from the model's arrays.

Why: at a 500 Hz stream, filling 51 ``geometry_msgs/Pose`` objects and letting rclpy convert
and serialise them cost ~0.2 ms per prediction (as much as a third of the solve; measured in
``bench/bench_ros.py``), while ``Publisher.publish`` of ready bytes costs ~3 µs. The layout
written here is the plain little-endian CDR that rmw_fastrtps and rclpy's
``serialize_message`` produce for these types; ``tests/tdct_ros/test_cdr.py`` checks it
byte for byte against ``rclpy.serialization.serialize_message`` (padding aside: Fast-CDR
leaves padding bytes uninitialised, these are zero) and that rclpy reads it back exactly.
Only the two fixed-layout types of the stream are written here; everything else is a
normal message object.
"""

from __future__ import annotations

import struct

import numpy as np

__all__ = ["pose_stamped_bytes", "robot_shape_bytes"]

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian; alignment counts after it


def _align(buf: bytearray, n: int) -> None:
    buf += b"\x00" * (-(len(buf) - 4) % n)


def _header(buf: bytearray, sec: int, nanosec: int, frame_id: str) -> None:
    name = frame_id.encode("utf-8") + b"\x00"
    buf += struct.pack("<iII", sec, nanosec, len(name))
    buf += name


def _doubles(buf: bytearray, values: np.ndarray, *, align_empty: bool) -> None:
    # Fast-CDR aligns a primitive array even when it is empty; a sequence of structs is
    # written element by element, so an empty one adds no padding
    if values.size or align_empty:
        _align(buf, 8)
    buf += np.ascontiguousarray(values, dtype="<f8").tobytes()


def robot_shape_bytes(sec: int, nanosec: int, frame_id: str, *, s: np.ndarray,
                      positions: np.ndarray, quaternions: np.ndarray) -> bytes:
    """``tdct_msgs/RobotShape``: header, ``arc_length`` = s (N,), ``poses`` from positions
    (N, 3) and unit quaternions x, y, z, w (N, 4)."""
    s = np.asarray(s, dtype=float).ravel()
    poses = np.hstack([np.asarray(positions, dtype=float).reshape(-1, 3),
                       np.asarray(quaternions, dtype=float).reshape(-1, 4)])
    buf = bytearray(_ENCAPSULATION)
    _header(buf, sec, nanosec, frame_id)
    _align(buf, 4)
    buf += struct.pack("<I", s.size)
    _doubles(buf, s, align_empty=True)
    _align(buf, 4)
    buf += struct.pack("<I", poses.shape[0])
    _doubles(buf, poses, align_empty=False)
    return bytes(buf)


def pose_stamped_bytes(sec: int, nanosec: int, frame_id: str, *, position: np.ndarray,
                       quaternion: np.ndarray) -> bytes:
    """``geometry_msgs/PoseStamped`` from a position (3,) and a quaternion x, y, z, w (4,)."""
    buf = bytearray(_ENCAPSULATION)
    _header(buf, sec, nanosec, frame_id)
    _doubles(buf, np.concatenate([np.asarray(position, dtype=float).ravel(),
                                  np.asarray(quaternion, dtype=float).ravel()]),
             align_empty=False)
    return bytes(buf)


def robot_shape_from_bytes(data: bytes) -> tuple[int, int, str, np.ndarray, np.ndarray,
                                                  np.ndarray]:
    """Read a serialized ``tdct_msgs/RobotShape`` (little-endian CDR, as received from a
    raw subscription) into ``(sec, nanosec, frame_id, s (N,), positions (M, 3),
    quaternions (M, 4))`` without building 2 M message objects.

    Raises:
        ValueError: not a little-endian CDR RobotShape (truncated, wrong sizes).
    """
    buf = memoryview(data)
    if len(buf) < 16 or bytes(buf[:2]) != b"\x00\x01":
        msg = "not a little-endian CDR message"
        raise ValueError(msg)
    try:
        sec, nanosec, n_name = struct.unpack_from("<iII", buf, 4)
        pos = 16
        frame_id = bytes(buf[pos:pos + n_name]).rstrip(b"\x00").decode("utf-8")
        pos += n_name
        pos += -(pos - 4) % 4
        (n_s,) = struct.unpack_from("<I", buf, pos)
        pos += 4
        if n_s:  # (rclpy does not align an empty sequence)
            pos += -(pos - 4) % 8
        s = np.frombuffer(buf, dtype="<f8", count=n_s, offset=pos).astype(float)
        pos += 8 * n_s
        pos += -(pos - 4) % 4
        (n_p,) = struct.unpack_from("<I", buf, pos)
        pos += 4
        if n_p:
            pos += -(pos - 4) % 8
        poses = np.frombuffer(buf, dtype="<f8", count=7 * n_p, offset=pos).reshape(n_p, 7)
    except (struct.error, ValueError, UnicodeDecodeError) as exc:
        msg = f"truncated or malformed RobotShape: {exc}"
        raise ValueError(msg) from None
    return sec, nanosec, frame_id, s, poses[:, :3].astype(float), poses[:, 3:].astype(float)
