"""Messages for viewers (RViz, Foxglove): image markers, metric point clouds, diagnostics.

``/camera/image_markers`` (visualization_msgs/ImageMarker): the current features (green) and the
desired ones (red) as POINTS in pixels, drawn over ``/camera/image_raw``.
``/camera/points`` (sensor_msgs/PointCloud2, x y z float32): the target points in
``camera_optical``, metres. ``/diagnostics`` (diagnostic_msgs/DiagnosticArray): one status per
node and second.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import ImageMarker

from annvs_msgs_py import qos
from annvs_msgs_py.convert import to_stamp
from annvs_msgs_py.topics import DIAGNOSTICS

CURRENT = ColorRGBA(r=0.1, g=0.9, b=0.2, a=1.0)
DESIRED = ColorRGBA(r=0.95, g=0.15, b=0.1, a=1.0)
XYZ = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
       for i, n in enumerate("xyz")]


def to_image_marker(uv: np.ndarray, visible: np.ndarray, ns: str, color: ColorRGBA,
                    frame_id: str, t: float, scale: float = 6.0) -> ImageMarker:
    """Visible points of uv (2xN px) as one ImageMarker POINTS (``scale`` px wide)."""
    m = ImageMarker(ns=ns, id=0, type=ImageMarker.POINTS, action=ImageMarker.ADD, scale=scale,
                    filled=1, fill_color=color, outline_color=color)
    m.header.frame_id, m.header.stamp = frame_id, to_stamp(t)
    pts = np.asarray(uv, dtype=float)[:, np.asarray(visible, dtype=bool)]
    m.points = [Point(x=float(u), y=float(v)) for u, v in pts.T]
    m.outline_colors = [color] * len(m.points)
    return m


def point_cloud_values(P: np.ndarray) -> bytes:
    """3xN points (m) -> the last fields of their PointCloud2: ``data`` (x, y, z float32 per
    point) and ``is_dense`` (one byte)."""
    P = np.asarray(P, dtype="<f4")
    if P.ndim != 2 or P.shape[0] != 3:
        raise ValueError(f"point cloud: expected 3xN points, got shape {P.shape}")
    return np.ascontiguousarray(P.T).tobytes() + bytes([bool(np.isfinite(P).all())])


def to_point_cloud(P: np.ndarray, frame_id: str, t: float) -> PointCloud2:
    """3xN points (m) in ``frame_id`` -> PointCloud2 with float32 fields x, y, z."""
    values = point_cloud_values(P)
    n = np.shape(P)[1]
    msg = PointCloud2(height=1, width=n, fields=XYZ, is_bigendian=False, point_step=12,
                      row_step=12 * n, is_dense=bool(values[-1]))
    msg.header.frame_id, msg.header.stamp = frame_id, to_stamp(t)
    msg.data = values[:-1]
    return msg


def from_point_cloud(msg: PointCloud2) -> np.ndarray:
    """PointCloud2 of float32 x, y, z (as ``to_point_cloud`` writes) -> 3xN."""
    if [(f.name, f.offset, f.datatype) for f in msg.fields] != [
            (f.name, f.offset, f.datatype) for f in XYZ] or msg.point_step != 12:
        raise ValueError("PointCloud2: expected float32 fields x, y, z and point_step 12")
    return np.frombuffer(bytes(msg.data), dtype="<f4").reshape(-1, 3).T.astype(float)


Report = tuple[bytes, str, Mapping[str, object]]  # level (DiagnosticStatus.OK...), message, values


class Diagnostics:
    """``/diagnostics`` once a ``period`` (node clock): one status from ``report()``."""

    def __init__(self, node: Node, name: str, report: Callable[[], Report], period: float = 1.0):
        self.node, self.name, self.report = node, name, report
        self.pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS, qos.STREAM)
        node.create_timer(period, self.publish)

    def publish(self) -> None:
        level, message, values = self.report()
        status = DiagnosticStatus(level=level, name=self.name, message=message,
                                  hardware_id="annvs",
                                  values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(msg)
