"""The feature streams a frame publishes, the camera node's and the features node's alike:
``camera/features``, ``camera/epipoles``, ``camera/fundamental`` as CDR (``convert.Serialized``),
and ``camera/features_desired`` (latched)."""

from __future__ import annotations

import functools

import numpy as np
from geometry_msgs.msg import PolygonStamped
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from annvs_msgs_py import convert, qos, topics
from annvs_msgs_py.features import Features
from annvs_vision.epipolar import EpipolarView


class FeatureStreams:
    """The four publishers of a node that makes features, in ``camera_optical``."""

    def __init__(self, node: Node):
        pub = functools.partial(node.create_publisher, event_callbacks=qos.NO_PUB_EVENTS)
        self.features = pub(PolygonStamped, topics.FEATURES, qos.STREAM)
        self.desired = pub(PolygonStamped, topics.FEATURES_DESIRED, qos.LATCHED)
        self.epipoles = pub(PolygonStamped, topics.EPIPOLES, qos.STREAM)
        self.fundamental = pub(Float64MultiArray, topics.FUNDAMENTAL, qos.STREAM)
        self.cdr = {t: convert.Serialized() for t in (topics.FEATURES, topics.EPIPOLES,
                                                       topics.FUNDAMENTAL)}

    def publish_desired(self, f: Features, t: float) -> None:
        self.desired.publish(convert.to_features(f, topics.CAMERA_FRAME, t))

    def messages(self, f: Features, view: EpipolarView, t: float) -> list:
        """(publisher, CDR) of one frame's features, epipoles and F, stamped t."""
        e = np.array([view.epipoles.e1, view.epipoles.e2])
        uvz = convert.join_features(f)
        frame, cdr = topics.CAMERA_FRAME, self.cdr
        return [
            (self.features, cdr[topics.FEATURES](
                lambda: convert.to_polygon(uvz, frame, t), convert.polygon_values(uvz), t)),
            (self.epipoles, cdr[topics.EPIPOLES](
                lambda: convert.to_polygon(e, frame, t), convert.polygon_values(e), t)),
            (self.fundamental, cdr[topics.FUNDAMENTAL](
                lambda: convert.to_multiarray(view.F, ["rows", "cols"]),
                convert.multiarray_values(view.F))),
        ]
