"""QoS profiles of the annvs topics.

Streams are reliable KEEP_LAST 100: the default depth 10 drops messages at >= 500 Hz when a
Python subscriber stalls for a few milliseconds. Latched topics (``/robot_description``,
``/camera/features_desired``) are transient local, depth 1, so late joiners get the last value.
``/camera/image_raw`` is best effort, as camera drivers publish (``qos_profile_sensor_data``):
a 1 MB image whose UDP fragments are dropped is not worth retransmitting, and reliable
retransmissions of images stall the small reliable topics behind them.
``/clock`` uses STREAM too: a reliable publisher serves rclpy's best-effort time source and a
reliable recorder alike.
LATEST (reliable, KEEP_LAST 1) is the subscribers' profile where only the newest sample counts:
the camera's ``camera/pose``, the controller's ``camera/features`` and ``camera/camera_info``. A
subscriber that fell behind for a moment then takes the newest sample
instead of working through a backlog of up to 100 while its clock (rclpy's time source keeps
depth 1) runs ahead: on 2 busy cores a 250 Hz backlog had made the camera's poses 0.1-0.2 s
older than its clock, and it dropped frames as stale.
POLLED (reliable, KEEP_LAST 10) is for a subscription that no executor serves and its node takes
on a tick of its own (``runtime.Polled``): the sim's command topic (the newest 10 per physics
tick) and the controller's ``joint_states`` (every state since the last frame, in order).
NO_PUB_EVENTS / NO_SUB_EVENTS: no QoS event handlers (rclpy's default logs an incompatible QoS
offer or request) for the camera's and the controller's own publishers and executor-served
subscriptions: each handler is two more entities in every wait set their executor rebuilds, in
Python, at each of its ~120 wake-ups a second; the peer on the other side of a mismatch still
logs it.
"""

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)


def keep_last(depth: int, reliability: ReliabilityPolicy = ReliabilityPolicy.RELIABLE,
              durability: DurabilityPolicy = DurabilityPolicy.VOLATILE) -> QoSProfile:
    """A KEEP_LAST profile of ``depth`` (reliable and volatile unless told)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


STREAM = keep_last(100)
LATEST = keep_last(1)
LATCHED = keep_last(1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
IMAGE = keep_last(5, reliability=ReliabilityPolicy.BEST_EFFORT)
IMAGE_LATEST = keep_last(1, reliability=ReliabilityPolicy.BEST_EFFORT)  # a detector's: the newest
POLLED = keep_last(10)

NO_PUB_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
NO_SUB_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)
