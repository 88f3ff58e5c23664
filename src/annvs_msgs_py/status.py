"""The servo's typed status (MoveIt Servo's ``StatusCode``): one code, one map from code to text.

Consumers switch on ``Status.code``, never on the message text. On the wire (``/servo/status``,
diagnostic_msgs/DiagnosticArray) the code travels as the ``code`` value and the text as the
DiagnosticStatus message; ``annvs_msgs_py.convert.to_status`` / ``from_status`` convert.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum


class StatusCode(IntEnum):
    """What the servo did with its last input, one value per member. Codes from ``HOLDING``
    up hold the arm still."""

    SERVOING = 0
    CONVERGED = 1
    TRACKING = 2  # below the threshold while the target moves: the servo goes on
    DECELERATE_FOR_APPROACHING_SINGULARITY = 3  # MoveIt Servo's: slowed by cond(J_c), moving
    DECELERATE_FOR_LEAVING_SINGULARITY = 4  # moving away from a singularity, slowed less
    WAITING = 10  # an input has not arrived yet
    WAITING_FOR_SUBSCRIBERS = 11
    NO_FEATURES = 12
    STALE_FEATURES = 13
    OLD_FEATURES = 14
    STALE_JOINT_STATES = 15
    MALFORMED_FEATURES = 16
    NOT_VISIBLE = 17
    LAW_REFUSED = 18  # the law refused its inputs (the ANN outside its range, no fallback)
    LAW_ERROR = 19  # the law raised or returned a non-finite command
    NO_CLOCK = 20
    MOUNT_CHANGED = 21
    PAUSED = 22  # ~/pause_servo (MoveIt Servo's)
    STOPPED = 23  # ~/stop, or a managed controller not active; ~/start servos anew
    HALT_FOR_SINGULARITY = 24  # cond(J_c) above the hard stop and the command moves towards it


HOLDING = StatusCode.WAITING
"""The first code that holds the arm: ``code >= HOLDING`` holds (a threshold, not a status)."""


TEXT: dict[StatusCode, str] = {
    StatusCode.SERVOING: "servoing",
    StatusCode.CONVERGED: "converged",
    StatusCode.TRACKING: "tracking",
    StatusCode.DECELERATE_FOR_APPROACHING_SINGULARITY: "decelerating: approaching a singularity",
    StatusCode.DECELERATE_FOR_LEAVING_SINGULARITY: "decelerating: leaving a singularity",
    StatusCode.WAITING: "waiting for inputs",
    StatusCode.WAITING_FOR_SUBSCRIBERS: "waiting for subscribers",
    StatusCode.NO_FEATURES: "no features",
    StatusCode.STALE_FEATURES: "stale features",
    StatusCode.OLD_FEATURES: "old features",
    StatusCode.STALE_JOINT_STATES: "stale joint states",
    StatusCode.MALFORMED_FEATURES: "malformed features",
    StatusCode.NOT_VISIBLE: "points not visible",
    StatusCode.LAW_REFUSED: "law refused its inputs",
    StatusCode.LAW_ERROR: "law error",
    StatusCode.NO_CLOCK: "no clock",
    StatusCode.MOUNT_CHANGED: "camera mount changed",
    StatusCode.PAUSED: "paused",
    StatusCode.STOPPED: "stopped",
    StatusCode.HALT_FOR_SINGULARITY: "halted at a singularity",
}


@dataclass(frozen=True)
class Status:
    """``code``; ``reason`` (a hold's cause in words, default ``TEXT[code]``); ``values``: the
    numbers and law details of this step (error_px, iteration, compute_us, servo_time_s, law, and
    what the law reports: gain, cond, damping / source, reason)."""

    code: StatusCode
    reason: str = ""
    values: dict[str, float | str] = field(default_factory=dict)

    @property
    def holding(self) -> bool:
        return self.code >= HOLDING

    @property
    def message(self) -> str:
        """``servoing``, ``converged`` or ``holding: <reason>``."""
        if not self.holding:
            return TEXT[self.code]
        return f"holding: {self.reason or TEXT[self.code]}"

    def value(self, key: str, default: float = math.nan) -> float:
        """A numeric value as float (``default`` when absent or not a number)."""
        try:
            return float(self.values[key])
        except (KeyError, TypeError, ValueError):
            return default
