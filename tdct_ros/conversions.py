"""Pure conversions between tdct_model results and ROS messages (no node, no I/O).

Kept apart from the nodes so they can be tested, and reused by the FBGS node and recorder.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, PoseStamped, Vector3, Wrench
from nav_msgs.msg import Path
from std_msgs.msg import ColorRGBA, Header
from tdct_msgs.msg import RobotShape
from visualization_msgs.msg import Marker, MarkerArray

__all__ = [
    "diagnostic_status",
    "ellipsoid_marker",
    "fill_shape",
    "path_from_shape",
    "pose_from_matrix",
    "poses_from_arrays",
    "shape_arrays",
    "shape_from_arrays",
    "tube_marker",
    "wrench_to_arrays",
]


def quaternions(rotations: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> (N, 4) unit quaternions x, y, z, w with w >= 0
    (compiled Shepperd, :func:`tdct_model.rotations.quaternions_xyzw`). Imported here, on
    first use: the drivers, force sensors and recorder use this module without poses, and
    so start without numba (a node that publishes poses imports it up front)."""
    from tdct_model.rotations import quaternions_xyzw  # noqa: PLC0415 - see above

    return quaternions_xyzw(rotations)


def pose_from_matrix(position: Sequence[float], rotation: np.ndarray) -> Pose:
    return poses_from_arrays(np.asarray(position, dtype=float)[None],
                             np.asarray(rotation, dtype=float)[None])[0]


def poses_from_arrays(positions: np.ndarray, rotations: np.ndarray | None) -> list[Pose]:
    """Positions (N, 3) and rotations (N, 3, 3) or None (identity orientation) -> Poses."""
    pos = np.asarray(positions, dtype=float).reshape(-1, 3)
    quats = quaternions(rotations) if rotations is not None else np.tile([0, 0, 0, 1.0],
                                                                       (len(pos), 1))
    return _write_poses([Pose() for _ in range(len(pos))], pos, quats)


def _write_poses(poses: list[Pose], pos: np.ndarray, quats: np.ndarray) -> list[Pose]:
    """Overwrite the Poses' sub-messages in place (half the object churn of new ones)."""
    for pose, (px, py, pz), (qx, qy, qz, qw) in zip(poses, pos.tolist(), quats.tolist(),
                                                    strict=True):
        p = pose.position
        p.x, p.y, p.z = px, py, pz
        o = pose.orientation
        o.x, o.y, o.z, o.w = qx, qy, qz, qw
    return poses


def shape_from_arrays(header: Header, s: np.ndarray, positions: np.ndarray,
                      rotations: np.ndarray | None) -> RobotShape:
    msg = RobotShape()
    msg.header = header
    msg.arc_length = [float(x) for x in s]
    msg.poses = poses_from_arrays(positions, rotations)
    return msg


def fill_shape(msg: RobotShape, header: Header, s: np.ndarray, positions: np.ndarray,
               rotations: np.ndarray, *, pool: list[Pose]) -> RobotShape:
    """Fill ``msg`` with Pose objects taken from ``pool`` (grown as needed) and overwritten.

    Creating 51 Poses costs ~0.2 ms per message; a thread that builds one message at a time
    and sends it before building the next (rclpy serialises in publish/send_response) can
    reuse the same Pose objects every time.
    """
    pos = np.asarray(positions, dtype=float).reshape(-1, 3)
    while len(pool) < len(pos):
        pool.append(Pose())
    msg.header = header
    msg.arc_length = np.asarray(s, dtype=float).tolist()
    msg.poses = _write_poses(pool[:len(pos)], pos, quaternions(rotations))
    return msg


def shape_arrays(msg: RobotShape) -> tuple[np.ndarray, np.ndarray]:
    """RobotShape -> (s (N,), positions (N, 3))."""
    s = np.asarray(msg.arc_length, dtype=float)
    pos = np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses], dtype=float)
    return s, pos.reshape(-1, 3)


def path_from_shape(shape: RobotShape) -> Path:
    path = Path()
    path.header = shape.header
    path.poses = [PoseStamped(header=shape.header, pose=p) for p in shape.poses]
    return path


def wrench_to_arrays(w: Wrench) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([w.force.x, w.force.y, w.force.z], dtype=float),
            np.array([w.torque.x, w.torque.y, w.torque.z], dtype=float))


def vector3(v: Sequence[float]) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def tube_marker(header: Header, positions: np.ndarray, diameter: float, *, ns: str = "backbone",
                marker_id: int = 0) -> Marker:
    """The robot body as a line strip of the body's diameter (RViz draws it as a tube)."""
    m = Marker(header=header, ns=ns, id=marker_id, type=Marker.LINE_STRIP, action=Marker.ADD)
    m.pose.orientation.w = 1.0
    m.scale.x = float(diameter)
    m.color = ColorRGBA(r=0.85, g=0.55, b=0.35, a=0.8)
    m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in positions]
    return m


def ellipsoid_marker(header: Header, centre: Sequence[float], semi_axes: np.ndarray,
                     axes: np.ndarray, *, scale: float = 0.1, ns: str = "compliance",
                     marker_id: int = 0) -> Marker:
    """Compliance ellipsoid at the tip: semi-axes (m/N) times ``scale`` (N) give metres, i.e.
    the tip displacement a ``scale``-newton force would cause in each principal direction."""
    m = Marker(header=header, ns=ns, id=marker_id, type=Marker.SPHERE, action=Marker.ADD)
    rot = np.asarray(axes, dtype=float).T.copy()  # columns = principal directions
    if np.linalg.det(rot) < 0:
        rot[:, 0] = -rot[:, 0]
    m.pose = pose_from_matrix(centre, rot)
    diam = 2.0 * scale * np.asarray(semi_axes, dtype=float)
    m.scale.x, m.scale.y, m.scale.z = (max(float(x), 1e-6) for x in diam)
    m.color = ColorRGBA(r=0.2, g=0.5, b=0.9, a=0.35)
    return m


def marker_array(markers: Sequence[Marker]) -> MarkerArray:
    return MarkerArray(markers=list(markers))


def diagnostic_status(name: str, level: bytes, message: str, values: dict[str, object],
                      hardware_id: str = "") -> DiagnosticStatus:
    st = DiagnosticStatus(name=name, level=level, message=message, hardware_id=hardware_id)
    st.values = [KeyValue(key=k, value=_fmt(v)) for k, v in values.items()]
    return st


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else str(v)
    return str(v)


def stamp_seconds(t: Time) -> float:
    return t.sec + t.nanosec * 1e-9
