"""TF as robot_state_publisher sends it: ``/tf`` (moving joints), ``/tf_static`` (fixed, latched).

A transform is ``(parent, child, T)`` with T the 4x4 pose of ``child`` in ``parent`` (metres).
The nodes publish TF serialized here (``to_tf_cdr``, little-endian CDR as rclpy writes it): at
250 Hz, building and serializing six rclpy TransformStamped objects cost ~0.8 ms a message.
``tf2_msgs`` has no PyPI wheel: annvs builds it from ``interfaces/tf2_msgs`` (``make interfaces``).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Sequence

import numpy as np
import pinocchio as pin
from geometry_msgs.msg import TransformStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from tf2_msgs.msg import TFMessage

from annvs_msgs_py import qos
from annvs_msgs_py.cdr import CDR_LE, pad, write_header, write_string
from annvs_msgs_py.convert import pose_values, to_stamp
from annvs_msgs_py.topics import TF, TF_STATIC

# tf2_ros's static broadcaster: reliable, transient local, depth 1 (every transform in one message)
STATIC = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)

Transform = tuple[str, str, np.ndarray]


def _translation_quaternion(parent: str, child: str, T: np.ndarray) -> list[float]:
    """x y z, qx qy qz qw (qw >= 0) of a finite 4x4 transform (``convert.pose_values``: not
    ``pin.Quaternion(R)``, which leaks 80 B a call, 2.9 MB a minute in the sim's /tf)."""
    try:
        return pose_values(T).tolist()
    except ValueError:
        raise ValueError(f"transform {parent} -> {child}: expected a finite 4x4 matrix") from None


def to_transform_stamped(parent: str, child: str, T: np.ndarray, t: float) -> TransformStamped:
    """Pose of ``child`` in ``parent`` (4x4) at time t (s) -> TransformStamped."""
    x, y, z, qx, qy, qz, qw = _translation_quaternion(parent, child, T)
    msg = TransformStamped()
    msg.header.frame_id, msg.child_frame_id = parent, child
    msg.header.stamp = to_stamp(t)
    tr, r = msg.transform.translation, msg.transform.rotation
    tr.x, tr.y, tr.z = x, y, z
    r.x, r.y, r.z, r.w = qx, qy, qz, qw
    return msg


def to_tf_cdr(transforms: Sequence[Transform], t: float) -> bytes:
    """The serialized tf2_msgs/TFMessage of ``to_tf_message`` (CDR, little endian)."""
    buf = bytearray(CDR_LE)
    buf.extend(struct.pack("<I", len(transforms)))
    for parent, child, T in transforms:
        values = _translation_quaternion(parent, child, T)
        write_header(buf, t, parent)
        write_string(buf, child)
        pad(buf, 8)
        buf.extend(struct.pack("<7d", *values))
    return bytes(buf)


def to_tf_message(transforms: Iterable[Transform], t: float) -> TFMessage:
    return TFMessage(transforms=[to_transform_stamped(p, c, T, t) for p, c, T in transforms])


def from_transform_stamped(msg: TransformStamped) -> np.ndarray:
    """TransformStamped -> 4x4 pose of the child in the parent."""
    tr, r = msg.transform.translation, msg.transform.rotation
    T = np.eye(4)
    T[:3, :3] = pin.Quaternion(r.w, r.x, r.y, r.z).normalized().toRotationMatrix()
    T[:3, 3] = tr.x, tr.y, tr.z
    return T


class TfPublisher:
    """Publishes transforms on ``/tf`` and, latched, on ``/tf_static`` for a node."""

    def __init__(self, node: Node, static: Iterable[Transform] = (), stamp: float = 0.0):
        self.pub = node.create_publisher(TFMessage, TF, qos.STREAM)
        static = list(static)
        if static:
            self.pub_static = node.create_publisher(TFMessage, TF_STATIC, STATIC)
            self.pub_static.publish(to_tf_message(static, stamp))

    def send(self, transforms: Sequence[Transform], t: float) -> None:
        self.pub.publish(to_tf_cdr(transforms, t))
