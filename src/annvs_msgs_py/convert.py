"""Validated conversions between numpy arrays and the standard messages annvs uses.

Every ``from_*`` function raises ``ValueError`` naming the message, the field and what is wrong
(wrong length, NaN or inf, unknown joint name), so a node can log it and carry on.

Feature layout (``/camera/features``, ``/camera/features_desired``): a PolygonStamped whose point
i is target point i as ``(u px, v px, z)``. ``z > 0`` is the point's depth in metres along the
camera's optical axis and means *visible* (in front of the camera and inside the image).
``z <= 0`` means *not visible*: ``z = -depth`` for a point in front of the camera but outside the
image (u, v are still its projection), ``z = 0`` for a point behind the camera (u = v = 0).
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Callable, Sequence
from typing import NamedTuple, TypeVar

import numpy as np
import pinocchio as pin
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point32, PolygonStamped, PoseStamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from annvs_msgs_py import cdr
from annvs_msgs_py.features import Features
from annvs_msgs_py.status import Status, StatusCode
from annvs_msgs_py.topics import JOINT_NAMES


def _finite(name: str, a: np.ndarray) -> np.ndarray:
    if not np.isfinite(a).all():  # the method: half the cost of np.all on a small array
        raise ValueError(f"{name}: non-finite value (NaN or inf) in {np.asarray(a).tolist()}")
    return a


def to_stamp(t: float) -> Time:
    """Seconds (float) -> builtin_interfaces/Time."""
    sec, nanosec = cdr.stamp(t)
    return Time(sec=sec, nanosec=nanosec)


def clock_cdr(t: float) -> bytes:
    """The serialised (CDR, little endian) rosgraph_msgs/Clock of time t (s)."""
    return cdr.CDR_LE + struct.pack("<iI", *cdr.stamp(t))


def from_stamp(stamp: Time) -> float:
    """builtin_interfaces/Time -> seconds (float)."""
    return stamp.sec + stamp.nanosec * 1e-9


Stamped = TypeVar("Stamped", PoseStamped, PolygonStamped, CameraInfo)


def _stamped(msg: Stamped, frame_id: str, stamp: float) -> Stamped:
    """``msg`` with its header's frame_id and stamp (s) set."""
    msg.header.frame_id = frame_id
    msg.header.stamp = to_stamp(stamp)
    return msg


class Serialized:
    """One publisher's messages as CDR bytes (``Publisher.publish`` takes them): the first made
    by ``build()`` and serialised by rclpy, each later one that message's ``cdr.Template``
    filled with its values (the message's last bytes: ``pose_values``, ``polygon_values``,
    ``multiarray_values``, ``viz.point_cloud_values``) and stamp. A message whose values change
    length (another number of points) is serialised anew. Tested to decode to the message ``build``
    makes, at the length of rclpy's serialisation of it (tests/test_properties.py)."""

    def __init__(self):
        self.template: cdr.Template | None = None

    def __call__(self, build: Callable[[], object], values: np.ndarray | bytes,
                 t: float | None = None) -> bytes:
        """The CDR of ``build()``, whose last bytes are ``values`` and stamp ``t`` (None: a
        message without a header)."""
        values = values if isinstance(values, bytes) else values.tobytes()
        if self.template is None or self.template.size != len(values):
            self.template = cdr.Template(serialize_message(build()), len(values), t is not None)
        return self.template.fill(values, t)


# --- JointState -------------------------------------------------------------------------------

def to_joint_state(
    position: Sequence[float] | None = None,
    velocity: Sequence[float] | None = None,
    effort: Sequence[float] | None = None,
    stamp: float = 0.0,
    names: Sequence[str] = JOINT_NAMES,
) -> JointState:
    """Arrays in joint order -> JointState. Omitted fields stay empty (as ROS allows)."""
    msg = JointState()
    msg.header.stamp = to_stamp(stamp)
    msg.name = list(names)
    for field, values in (("position", position), ("velocity", velocity), ("effort", effort)):
        if values is not None:
            a = _finite(f"JointState.{field}", np.asarray(values, dtype=float).ravel())
            if a.size != len(names):
                raise ValueError(f"JointState.{field}: {a.size} values for {len(names)} joints")
            setattr(msg, field, a.tolist())
    return msg


def from_joint_state(
    msg: JointState, field: str = "position", names: Sequence[str] = JOINT_NAMES
) -> np.ndarray:
    """One field of a JointState, reordered to ``names`` (the message may list joints in any order).

    Raises ValueError on an unknown or missing joint name, a field of the wrong length, or a
    non-finite value.
    """
    if field not in ("position", "velocity", "effort"):
        raise ValueError(f"JointState: no field {field!r}")
    return _ordered(field, list(getattr(msg, field)), list(msg.name), names)


def _ordered(field: str, values: Sequence[float], msg_names: Sequence[str],
             names: Sequence[str]) -> np.ndarray:
    """``values`` of a JointState's ``field`` (listed by ``msg_names``) in the order ``names``,
    checked as ``from_joint_state`` says."""
    if len(values) != len(msg_names):
        raise ValueError(
            f"JointState.{field}: {len(values)} values for {len(msg_names)} names"
        )
    index = {n: i for i, n in enumerate(msg_names)}
    if len(index) != len(msg_names):
        raise ValueError(f"JointState.name: duplicate joint names {list(msg_names)}")
    unknown = sorted(set(index) - set(names))
    if unknown:
        raise ValueError(f"JointState.name: unknown joints {unknown} (expected {list(names)})")
    missing = [n for n in names if n not in index]
    if missing:
        raise ValueError(f"JointState.name: missing joints {missing}")
    a = np.array([values[index[n]] for n in names], dtype=float)
    return _finite(f"JointState.{field}", a)


def features_from_cdr(raw: bytes, n: int | None = None) -> tuple[Features, float]:
    """(Features, header stamp s) of a serialised (CDR) PolygonStamped of features, read from
    the bytes with numpy: what ``from_features(deserialize_message(raw))`` returns, with its
    checks and errors, at a fraction of the cost (no Point32 objects). The controller takes its
    camera frames raw this way."""
    stamp, _, at = cdr.read_header(raw)
    order = cdr.byte_order(raw)
    count, at = cdr.read_count(raw, at, order, "no PolygonStamped.polygon.points")
    if len(raw) != at + 12 * count:
        raise ValueError(f"{len(raw)} bytes: not a PolygonStamped of {count} points")
    if n is not None and count != n:
        raise ValueError(f"PolygonStamped.polygon.points: {count} points, expected {n}")
    a = np.frombuffer(raw, order + "f4", 3 * count, at).reshape(-1, 3)
    return split_features(_finite("PolygonStamped.polygon.points", a.astype(float))), stamp


_CUT_SHORT = "JointState cut short"


def joint_state_from_cdr(raw: bytes, field: str = "position",
                         names: Sequence[str] = JOINT_NAMES) -> tuple[np.ndarray, float]:
    """(one field in the order ``names``, header stamp s) of a serialised (CDR) JointState,
    read from the bytes: what ``from_joint_state(deserialize_message(raw))`` returns, with its
    checks and errors, at a fraction of the cost (10 µs against 25 µs to decode a JointState
    into a Python message and 12 µs more to read it). Bytes after the message are ignored, as
    rclpy's deserializer does (its own serializer leaves some). The controller takes its joint
    states raw this way."""
    if field not in ("position", "velocity", "effort"):
        raise ValueError(f"JointState: no field {field!r}")
    stamp, _, at = cdr.read_header(raw)
    order = cdr.byte_order(raw)
    at = cdr.align(at, 4)
    expected = _names_cdr(tuple(names))
    if raw.startswith(expected, at):  # the names as expected: values in order
        at += len(expected)
        msg_names = names
    else:
        msg_names, at = _read_names(raw, at, order)
    spans = {}  # field: (count, offset)
    for f in ("position", "velocity", "effort"):
        n, at = cdr.read_count(raw, at, order, _CUT_SHORT)
        if n:
            at = cdr.align(at, 8)
            if len(raw) < at + 8 * n:
                raise ValueError(f"{len(raw)} bytes: JointState.{f} cut short ({n} values)")
        spans[f] = n, at
        at += 8 * n
    n, at = spans[field]
    values = np.frombuffer(raw, order + "f8", n, at)
    if msg_names is names and len(values) == len(names):
        return _finite(f"JointState.{field}", values.astype(float)), stamp
    return _ordered(field, values, msg_names, names), stamp


@functools.cache
def _names_cdr(names: tuple[str, ...]) -> bytes:
    """The CDR of a JointState's ``name`` (count and strings, from a 4-aligned offset)."""
    buf = bytearray(cdr.CDR_LE)
    buf.extend(struct.pack("<I", len(names)))
    for name in names:
        cdr.write_string(buf, name)
    return bytes(buf[4:])


def _read_names(raw: bytes, at: int, order: str) -> tuple[list[str], int]:
    """A JointState's ``name`` from ``at`` in ``raw`` (CDR of byte ``order``) and the offset
    after it."""
    n_names, at = cdr.read_count(raw, at, order, _CUT_SHORT)
    if 5 * n_names > len(raw) - at:  # each name: a length and at least its NUL
        raise ValueError(f"{len(raw)} bytes: no room for {n_names} joint names")
    msg_names = []
    for _ in range(n_names):
        n, at = cdr.read_count(raw, at, order, _CUT_SHORT)
        if not 0 < n <= len(raw) - at or raw[at + n - 1] != 0:
            raise ValueError(f"{len(raw)} bytes: malformed joint name (length {n})")
        try:
            msg_names.append(raw[at:at + n - 1].decode())
        except UnicodeDecodeError:
            raise ValueError("JointState.name is not UTF-8") from None
        at += n
    return msg_names, at


def joint_state_cdr(position: Sequence[float] | None, velocity: Sequence[float] | None,
                    effort: Sequence[float] | None, stamp: float = 0.0, frame_id: str = "",
                    names: Sequence[str] = JOINT_NAMES) -> bytes:
    """The serialised (CDR, little endian) JointState of ``to_joint_state`` (omitted fields
    empty) with that ``header.frame_id``, packed with ``struct``: the controller publishes its
    commands this way (filling a JointState and rclpy's conversion of it cost many times more,
    bench/loop.py)."""
    buf = bytearray(cdr.CDR_LE)
    cdr.write_header(buf, stamp, frame_id)
    cdr.pad(buf, 4)
    buf.extend(struct.pack("<I", len(names)))
    for name in names:
        cdr.write_string(buf, name)
    for field, values in (("position", position), ("velocity", velocity), ("effort", effort)):
        cdr.pad(buf, 4)
        if values is None:
            buf.extend(bytes(4))  # an empty sequence: its count only
            continue
        a = _finite(f"JointState.{field}", np.asarray(values, dtype=float).ravel())
        if a.size != len(names):
            raise ValueError(f"JointState.{field}: {a.size} values for {len(names)} joints")
        buf.extend(struct.pack("<I", a.size))
        cdr.pad(buf, 8)
        buf.extend(a.astype("<f8").tobytes())
    return bytes(buf)


# --- PoseStamped <-> 4x4 -------------------------------------------------------------------------

def pose_values(T: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform -> its Pose's x y z (m), qx qy qz qw (qw >= 0)."""
    T = _finite("pose", np.asarray(T, dtype=float))
    if T.shape != (4, 4):
        raise ValueError(f"pose: expected a 4x4 matrix, got shape {T.shape}")
    # not pin.Quaternion(R): that constructor leaks 80 B per call (pin 4.1.0; the sim's memory
    # grew 1.2 MB per minute at 250 poses/s); SE3ToXYZQUAT gives the same Eigen quaternion
    v = pin.SE3ToXYZQUAT(pin.SE3(T))
    if v[6] < 0:
        v[3:] = -v[3:]
    return v


def to_pose_stamped(T: np.ndarray, frame_id: str, stamp: float = 0.0) -> PoseStamped:
    """4x4 homogeneous transform (child pose in ``frame_id``, metres) -> PoseStamped."""
    v = pose_values(T)
    msg = _stamped(PoseStamped(), frame_id, stamp)
    p, q = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z, q.x, q.y, q.z, q.w = (float(a) for a in v)
    return msg


def from_pose_values(v: np.ndarray) -> np.ndarray:
    """A Pose's x y z, qx qy qz qw -> 4x4 transform. Rejects non-finite values and quaternions
    far from unit."""
    v = _finite("PoseStamped.pose", np.asarray(v, dtype=float))
    n = math.sqrt(v[3:] @ v[3:])
    if abs(n - 1.0) > 1e-3:
        raise ValueError(f"PoseStamped.pose.orientation: quaternion norm {n:.6f}, expected 1")
    T = np.eye(4)
    x, y, z, w = v[3:] / n
    T[:3, :3] = pin.Quaternion(w, x, y, z).toRotationMatrix()
    T[:3, 3] = v[:3]
    return T


def from_pose_stamped(msg: PoseStamped) -> np.ndarray:
    """PoseStamped -> 4x4 transform (``from_pose_values``)."""
    p, o = msg.pose.position, msg.pose.orientation
    return from_pose_values(np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w]))


def pose_stamped_from_cdr(raw: bytes) -> tuple[np.ndarray, float, str]:
    """(4x4 transform, header stamp s, frame_id) of a serialised (CDR) PoseStamped, read with
    ``struct`` (``from_pose_values``'s checks; ValueError on bytes that are not one)."""
    stamp, frame_id, at = cdr.read_header(raw)
    at = cdr.align(at, 8)
    if len(raw) < at + 56:
        raise ValueError(f"{len(raw)} bytes: no PoseStamped.pose")
    return from_pose_values(struct.unpack_from(cdr.byte_order(raw) + "7d", raw, at)), stamp, \
        frame_id


# --- PolygonStamped <-> Nx3 points, Features ----------------------------------------------------

def polygon_values(points: np.ndarray) -> np.ndarray:
    """Nx3 array -> the Nx3 float32 values of its PolygonStamped's points (as Point32 carries
    them)."""
    points = _finite("polygon", np.asarray(points, dtype=float))
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"polygon: expected an Nx3 array, got shape {points.shape}")
    return points.astype("<f4")


def to_polygon(points: np.ndarray, frame_id: str, stamp: float = 0.0) -> PolygonStamped:
    """Nx3 array -> PolygonStamped (float32 on the wire, ``polygon_values``)."""
    msg = _stamped(PolygonStamped(), frame_id, stamp)
    msg.polygon.points = [Point32(x=float(x), y=float(y), z=float(z))
                          for x, y, z in polygon_values(points)]
    return msg


def from_polygon(msg: PolygonStamped, n: int | None = None) -> np.ndarray:
    """PolygonStamped -> Nx3 array; ``n`` checks the point count."""
    pts = msg.polygon.points
    if n is not None and len(pts) != n:
        raise ValueError(f"PolygonStamped.polygon.points: {len(pts)} points, expected {n}")
    a = np.array([[p.x, p.y, p.z] for p in pts], dtype=float).reshape(-1, 3)
    return _finite("PolygonStamped.polygon.points", a)


def to_features(f: Features, frame_id: str, stamp: float = 0.0) -> PolygonStamped:
    """Features -> PolygonStamped of (u px, v px, z) (layout in the module docstring)."""
    return to_polygon(join_features(f), frame_id, stamp)


def from_features(msg: PolygonStamped, n: int | None = None) -> Features:
    """PolygonStamped of (u, v, z) -> Features; ``n`` checks the point count."""
    return split_features(from_polygon(msg, n))


def split_features(uvz: np.ndarray) -> Features:
    """Nx3 (u, v, z) -> Features (uv 2xN pixels, depth N metres, visible N); layout above."""
    return Features(uvz[:, :2].T.copy(), np.abs(uvz[:, 2]), uvz[:, 2] > 0)


def join_features(f: Features) -> np.ndarray:
    """Features -> Nx3 (u, v, z) with the visibility encoding above."""
    uv = np.asarray(f.uv, dtype=float)
    depth = np.asarray(f.depth, dtype=float)
    behind = depth <= 0
    z = np.where(f.visible & ~behind, depth, np.where(behind, 0.0, -depth))
    u = np.where(behind, 0.0, uv[0])
    v = np.where(behind, 0.0, uv[1])
    return np.column_stack([u, v, z])


# --- Float64MultiArray <-> matrix ----------------------------------------------------------------

def multiarray_values(M: np.ndarray) -> np.ndarray:
    """n-d array -> its Float64MultiArray's data (row-major, float64)."""
    return _finite("matrix", np.asarray(M, dtype="<f8")).ravel()


def to_multiarray(M: np.ndarray, labels: Sequence[str] | None = None) -> Float64MultiArray:
    """n-d array -> Float64MultiArray, row-major, with one layout dimension per axis."""
    data = multiarray_values(M)
    M = np.asarray(M)
    labels = labels or [f"dim{i}" for i in range(M.ndim)]
    if len(labels) != M.ndim:
        raise ValueError(f"matrix: {len(labels)} labels for {M.ndim} dimensions")
    msg = Float64MultiArray()
    stride = M.size
    for label, size in zip(labels, M.shape, strict=True):
        msg.layout.dim.append(MultiArrayDimension(label=label, size=size, stride=stride))
        stride //= max(size, 1)
    msg.data = data.tolist()
    return msg


def from_multiarray(msg: Float64MultiArray, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """Float64MultiArray -> array shaped by its layout (``shape`` checks it)."""
    dims = tuple(d.size for d in msg.layout.dim)
    data = np.asarray(msg.data, dtype=float)
    off = msg.layout.data_offset
    if not dims:
        dims = (data.size - off,)
    need = int(np.prod(dims))
    if data.size - off != need:
        raise ValueError(
            f"Float64MultiArray.data: {data.size - off} values for layout {dims} ({need})"
        )
    if shape is not None and dims != tuple(shape):
        raise ValueError(f"Float64MultiArray.layout: shape {dims}, expected {tuple(shape)}")
    return _finite("Float64MultiArray.data", data[off:].reshape(dims))


# --- ros2_control's command topics --------------------------------------------------------------

def to_joint_trajectory(names: Sequence[str], position: Sequence[float],
                        velocity: Sequence[float], time_from_start: float) -> JointTrajectory:
    """One point of joints ``names``: ``position`` (rad) and ``velocity`` (rad/s) reached
    ``time_from_start`` s after the header stamp, which is 0: "start now", as MoveIt Servo streams
    to a joint_trajectory_controller (``<controller>/joint_trajectory``)."""
    p = _finite("JointTrajectory positions", np.asarray(position, dtype=float).ravel())
    v = _finite("JointTrajectory velocities", np.asarray(velocity, dtype=float).ravel())
    if not p.size == v.size == len(names):
        raise ValueError(f"JointTrajectory: {p.size} positions, {v.size} velocities for "
                         f"{len(names)} joints")
    if not (math.isfinite(time_from_start) and time_from_start > 0):
        raise ValueError(f"JointTrajectory: time_from_start {time_from_start!r}, expected > 0")
    sec, nanosec = cdr.stamp(time_from_start)
    point = JointTrajectoryPoint(positions=p.tolist(), velocities=v.tolist())
    point.time_from_start.sec, point.time_from_start.nanosec = sec, nanosec
    return JointTrajectory(joint_names=list(names), points=[point])


def from_joint_trajectory(msg: JointTrajectory, names: Sequence[str]
                          ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, float]:
    """(positions (P, n) rad, velocities (P, n) rad/s or None when the points give none, each
    point's time_from_start (P,) s, the header stamp s) of a JointTrajectory, reordered to
    ``names``. ValueError on unknown, missing or repeated joints, no points, a point of the
    wrong length, a non-finite value, or times that do not increase."""
    if not msg.points:
        raise ValueError("JointTrajectory: no points")
    given = list(msg.joint_names)
    if sorted(given) != sorted(names) or len(set(given)) != len(given):
        raise ValueError(f"JointTrajectory.joint_names {given}: expected the joints "
                         f"{list(names)} in any order")
    order = np.array([given.index(n) for n in names])
    pos, vel, times = [], [], []
    for k, pt in enumerate(msg.points):
        if len(pt.positions) != len(order):
            raise ValueError(f"JointTrajectory.points[{k}]: {len(pt.positions)} positions for "
                             f"{len(order)} joints")
        if len(pt.velocities) not in (0, len(order)):
            raise ValueError(f"JointTrajectory.points[{k}]: {len(pt.velocities)} velocities "
                             f"for {len(order)} joints")
        pos.append(np.asarray(pt.positions, dtype=float)[order])
        vel.append(np.asarray(pt.velocities, dtype=float)[order] if len(pt.velocities) else None)
        times.append(from_stamp(pt.time_from_start))
    t = np.array(times)
    if np.any(np.diff(t) <= 0) or t[0] < 0:
        raise ValueError(f"JointTrajectory: time_from_start {t.tolist()} s does not increase")
    has_v = [v is not None for v in vel]
    if any(has_v) and not all(has_v):
        raise ValueError("JointTrajectory: velocities on some points only")
    P = _finite("JointTrajectory positions", np.array(pos))
    V = _finite("JointTrajectory velocities", np.array(vel)) if all(has_v) else None
    return P, V, t, from_stamp(msg.header.stamp)


def to_forward_command(values: Sequence[float]) -> Float64MultiArray:
    """A forward_command_controller's command (``<controller>/commands``): one value per joint of
    its ``joints`` parameter, in that order, no layout (the controller reads only ``data``)."""
    return Float64MultiArray(data=multiarray_values(values).tolist())


def from_forward_command(msg: Float64MultiArray, n: int) -> np.ndarray:
    """A forward command's ``n`` values (a layout, if any, is ignored, as the controller does);
    ValueError on another count or a non-finite value."""
    if len(msg.data) != n:
        raise ValueError(f"Float64MultiArray.data: {len(msg.data)} values for {n} joints")
    return _finite("Float64MultiArray.data", np.asarray(msg.data, dtype=float))


# --- CameraInfo <-> K, image size ----------------------------------------------------------------

DISTORTION_MODELS = {"plumb_bob": 5, "rational_polynomial": 8}
"""CameraInfo's distortion models annvs reads: the number of coefficients of each (k1 k2 p1 p2
k3 [k4 k5 k6]; no coefficients is no distortion)."""


def to_camera_info(
    K: np.ndarray, imagesize: tuple[int, int], frame_id: str, stamp: float = 0.0,
    distortion_model: str = "plumb_bob", D: Sequence[float] = (0.0,) * 5,
) -> CameraInfo:
    """3x3 intrinsics K (pixels), image size (width, height) and the lens (``distortion_model``
    and its coefficients D) -> CameraInfo of a raw image (R = I, P = [K | 0])."""
    K = _finite("K", np.asarray(K, dtype=float))
    if K.shape != (3, 3):
        raise ValueError(f"K: expected 3x3, got shape {K.shape}")
    msg = _stamped(CameraInfo(), frame_id, stamp)
    msg.width, msg.height = int(imagesize[0]), int(imagesize[1])
    msg.distortion_model = distortion_model
    msg.d = [float(d) for d in D]
    msg.k = K.ravel().tolist()
    msg.r = np.eye(3).ravel().tolist()
    msg.p = np.hstack([K, np.zeros((3, 1))]).ravel().tolist()
    return msg


def from_camera_info(msg: CameraInfo) -> tuple[np.ndarray, tuple[int, int]]:
    """CameraInfo -> (K 3x3, (width, height))."""
    K = _finite("CameraInfo.k", np.asarray(msg.k, dtype=float).reshape(3, 3))
    if msg.width == 0 or msg.height == 0 or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(
            f"CameraInfo: image {msg.width}x{msg.height}, fx={K[0, 0]}, fy={K[1, 1]} not usable"
        )
    return K, (int(msg.width), int(msg.height))


class CameraModel(NamedTuple):
    """What a CameraInfo says of its image: K (3x3 px), (width, height), the distortion model
    and its coefficients D, the rectification R (3x3) and the projection P (3x4 px)."""

    K: np.ndarray
    imagesize: tuple[int, int]
    distortion_model: str
    D: tuple[float, ...]
    R: np.ndarray
    P: np.ndarray


def camera_model(msg: CameraInfo, rectified: bool = False) -> CameraModel:
    """A usable CameraInfo -> CameraModel; ValueError in one line naming what cannot be used:
    a zero or non-finite K, a principal point off the image by more than its size, an unknown
    distortion model or a wrong count of coefficients, and for a ``rectified`` image a P or R
    that is not a projection and a rotation."""
    K = np.asarray(msg.k, dtype=float).reshape(3, 3)
    w, h = int(msg.width), int(msg.height)
    if w == 0 or h == 0:
        raise ValueError(f"CameraInfo: image size {w}x{h}")
    if not np.all(np.isfinite(K)) or not (K[0, 0] > 0 and K[1, 1] > 0 and K[2, 2] == 1):
        raise ValueError(f"CameraInfo.k {K.ravel().tolist()}: not a camera matrix (finite, "
                         "fx, fy > 0, k[8] = 1)")
    if not (-w <= K[0, 2] <= 2 * w and -h <= K[1, 2] <= 2 * h):
        raise ValueError(f"CameraInfo.k: principal point ({K[0, 2]}, {K[1, 2]}) far off the "
                         f"{w}x{h} image")
    model, D = msg.distortion_model, tuple(float(d) for d in msg.d)
    if model not in DISTORTION_MODELS and (D or model):
        raise ValueError(f"CameraInfo.distortion_model {model!r}: not one of "
                         f"{sorted(DISTORTION_MODELS)}")
    if D and len(D) != DISTORTION_MODELS[model]:
        raise ValueError(f"CameraInfo.d: {len(D)} coefficients for {model} (expected "
                         f"{DISTORTION_MODELS[model]})")
    if not all(math.isfinite(d) for d in D):
        raise ValueError(f"CameraInfo.d {list(D)}: not finite")
    R = np.asarray(msg.r, dtype=float).reshape(3, 3)
    P = np.asarray(msg.p, dtype=float).reshape(3, 4)
    if rectified:
        if not (np.all(np.isfinite(R)) and np.allclose(R @ R.T, np.eye(3), atol=1e-6)
                and np.linalg.det(R) > 0):
            raise ValueError(f"CameraInfo.r {R.ravel().tolist()}: not a rotation (a rectified "
                             "image needs it)")
        if not (np.all(np.isfinite(P)) and P[0, 0] > 0 and P[1, 1] > 0 and P[2, 2] == 1):
            raise ValueError(f"CameraInfo.p {P.ravel().tolist()}: not a projection (a "
                             "rectified image needs it)")
    return CameraModel(K, (w, h), model or "plumb_bob", D, R, P)


# --- Image <-> numpy (CDR read and written with struct: a 1 MB image is one copy) ---------------

IMAGE_ENCODINGS = {"mono8": 1, "rgb8": 3, "bgr8": 3}
"""The raw encodings annvs reads: channels of 8 bits."""


def image_cdr(img: np.ndarray, encoding: str, frame_id: str, stamp: float) -> bytes:
    """sensor_msgs/Image CDR of an 8-bit image (H x W, or H x W x 3 for rgb8/bgr8)."""
    h, w = img.shape[:2]
    buf = bytearray(cdr.CDR_LE)
    cdr.write_header(buf, stamp, frame_id)
    cdr.pad(buf, 4)
    buf.extend(struct.pack("<II", h, w))
    cdr.write_string(buf, encoding)
    buf.append(0)  # is_bigendian
    cdr.pad(buf, 4)
    buf.extend(struct.pack("<II", w * IMAGE_ENCODINGS[encoding], img.nbytes))
    return bytes(buf) + np.ascontiguousarray(img, np.uint8).tobytes()


def _read_string(raw: bytes, at: int, order: str, what: str) -> tuple[str, int]:
    n, at = cdr.read_count(raw, at, order, f"no {what}")
    if not 0 < n <= 256 or len(raw) < at + n:
        raise ValueError(f"{len(raw)} bytes: {what} of {n} bytes")
    return raw[at:at + n - 1].decode(errors="replace"), at + n


def image_from_cdr(raw: bytes) -> tuple[np.ndarray, str, float, str]:
    """(image H x W or H x W x 3 uint8, a view of ``raw``; encoding; stamp s; frame_id) of a
    serialised sensor_msgs/Image of ``IMAGE_ENCODINGS``; ValueError naming what is wrong."""
    stamp, frame_id, at = cdr.read_header(raw)
    order = cdr.byte_order(raw)
    at = cdr.align(at, 4)
    if len(raw) < at + 8:
        raise ValueError(f"{len(raw)} bytes: Image cut short")
    h, w = struct.unpack_from(order + "II", raw, at)
    encoding, at = _read_string(raw, at + 8, order, "Image.encoding")
    if encoding not in IMAGE_ENCODINGS:
        raise ValueError(f"Image.encoding {encoding!r}: not one of {sorted(IMAGE_ENCODINGS)}")
    at = cdr.align(at + 1, 4)
    if len(raw) < at + 8:
        raise ValueError(f"{len(raw)} bytes: Image cut short")
    step, n = struct.unpack_from(order + "II", raw, at)
    c = IMAGE_ENCODINGS[encoding]
    if step < w * c or n != step * h or len(raw) < at + 8 + n or h == 0 or w == 0:
        raise ValueError(f"Image {w}x{h} {encoding}: step {step}, {n} bytes of data, "
                         f"{len(raw) - at - 8} there")
    rows = np.frombuffer(raw, np.uint8, n, at + 8).reshape(h, step)[:, :w * c]
    return (rows if c == 1 else rows.reshape(h, w, c)), encoding, stamp, frame_id


def compressed_image_from_cdr(raw: bytes) -> tuple[np.ndarray, str, float, str]:
    """(the compressed bytes as a uint8 array, a view of ``raw``; format; stamp s; frame_id) of
    a serialised sensor_msgs/CompressedImage."""
    stamp, frame_id, at = cdr.read_header(raw)
    order = cdr.byte_order(raw)
    fmt, at = _read_string(raw, at, order, "CompressedImage.format")
    n, at = cdr.read_count(raw, at, order, "no CompressedImage.data")
    if n == 0 or len(raw) < at + n:
        raise ValueError(f"CompressedImage: {n} bytes of data, {len(raw) - at} there")
    return np.frombuffer(raw, np.uint8, n, at), fmt, stamp, frame_id


# --- DiagnosticArray <-> Status ------------------------------------------------------------------

def _status_fields(status: Status) -> tuple[bytes, dict[str, str]]:
    """(level, values as text) of a Status's DiagnosticStatus (``to_status``)."""
    values = {"code": int(status.code), "holding_reason": status.reason if status.holding else "",
              **status.values}
    return DiagnosticStatus.WARN if status.holding else DiagnosticStatus.OK, \
        {k: str(v) for k, v in values.items()}


def to_status(status: Status, name: str, hardware_id: str, stamp: float) -> DiagnosticArray:
    """Status -> DiagnosticArray of one DiagnosticStatus: WARN while holding, else OK; the values
    as text, first ``code`` (the StatusCode number) and ``holding_reason``."""
    level, values = _status_fields(status)
    out = DiagnosticArray(status=[DiagnosticStatus(
        level=level, name=name, hardware_id=hardware_id, message=status.message,
        values=[KeyValue(key=k, value=v) for k, v in values.items()])])
    out.header.stamp = to_stamp(stamp)
    return out


def status_cdr(status: Status, name: str, hardware_id: str, stamp: float) -> bytes:
    """The serialised (CDR, little endian) DiagnosticArray of ``to_status``, packed with
    ``struct``: the controller publishes its status with each command this way."""
    level, values = _status_fields(status)
    buf = bytearray(cdr.CDR_LE)
    cdr.write_header(buf, stamp, "")
    cdr.pad(buf, 4)
    buf.extend(struct.pack("<I", 1) + level)
    for text in (name, status.message, hardware_id):
        cdr.write_string(buf, text)
    cdr.pad(buf, 4)
    buf.extend(struct.pack("<I", len(values)))
    for k, v in values.items():
        cdr.write_string(buf, k)
        cdr.write_string(buf, v)
    return bytes(buf)


def from_status(msg: DiagnosticArray) -> Status:
    """DiagnosticArray written by ``to_status`` -> Status (numbers as float, the rest as text)."""
    if not msg.status:
        raise ValueError("DiagnosticArray.status: empty")
    values: dict[str, float | str] = {}
    for kv in msg.status[0].values:
        try:
            values[kv.key] = float(kv.value)
        except ValueError:
            values[kv.key] = kv.value
    try:
        code = StatusCode(int(values.pop("code")))
    except (KeyError, ValueError, TypeError) as err:
        raise ValueError(f"DiagnosticArray: no valid servo status code ({err})") from err
    reason = str(values.pop("holding_reason", ""))
    return Status(code, reason, values)


SERVO_STATE = ("code", "error_px", "iteration", "servo_time_s", "compute_us", "target_rate_px_s")
"""The numbers of ``servo/state``, in this order (NaN where the status has none)."""


def servo_state_values(status: Status) -> np.ndarray:
    """The numbers ``SERVO_STATE`` of a status: the code, then the values of those names."""
    return np.array([float(status.code)] + [status.value(k) for k in SERVO_STATE[1:]],
                    dtype="<f8")


def to_servo_state(status: Status) -> Float64MultiArray:
    """The status as the numbers ``SERVO_STATE`` (a plot panel takes ``servo/state.data[1]``);
    the layout's one dimension is labelled with their names."""
    msg = Float64MultiArray()
    msg.layout.dim.append(MultiArrayDimension(label=" ".join(SERVO_STATE), size=len(SERVO_STATE),
                                              stride=len(SERVO_STATE)))
    msg.data = servo_state_values(status).tolist()
    return msg
