"""What a command goes out as (ROS-free): ros2_control's command interfaces.

A ``forward_command_controller`` on velocity interfaces takes the joint velocities in the order
of its ``joints`` parameter (``topics.joint_indices``); a ``joint_trajectory_controller`` takes one
trajectory point a frame (``TrajectoryStream``), built as MoveIt Servo streams them: from the
last *commanded* position, not the measured one, so that the measurement's lag and noise do not
enter the positions the arm is sent to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from annvs_msgs_py.defaults import FRAME_DT

HORIZON_PERIODS = 2.0  # a point's time_from_start in command periods: one late frame is no stop
PERIOD_RANGE = (0.005, 0.1)  # s: the command period the horizon follows, clamped
PERIOD_WEIGHT = 0.2  # of each new interval in the period's running mean
RESYNC = 0.1  # rad: a commanded position this far from the measured one starts again from it


@dataclass
class TrajectoryStream:
    """One joint_trajectory point a command: positions q_cmd + q̇·T, velocities q̇, reached
    T = ``HORIZON_PERIODS`` command periods from now (header stamp 0). q_cmd is the last
    commanded position: the last point's position advanced by its velocity over the time since,
    started (and started again, after ``RESYNC`` of drift: a blocked or slower arm) at the
    measured q. At rest it is the last commanded position with zero velocity."""

    q_cmd: np.ndarray | None = None
    qd: np.ndarray = field(default_factory=lambda: np.zeros(0))
    t: float = -math.inf
    period: float = FRAME_DT

    def point(self, q: np.ndarray, qd: np.ndarray, now: float
              ) -> tuple[np.ndarray, np.ndarray, float, bool]:
        """(positions rad, velocities rad/s, time_from_start s, resynced) of the point for the
        command ``qd`` at clock time ``now``, ``q`` the measured joint positions."""
        resynced = False
        if self.q_cmd is None:
            self.q_cmd = np.array(q, dtype=float)
        else:
            dt = now - self.t
            if dt > 0:
                self.q_cmd = self.q_cmd + self.qd * min(dt, PERIOD_RANGE[1])
                self.period += PERIOD_WEIGHT * (float(np.clip(dt, *PERIOD_RANGE)) - self.period)
            if np.max(np.abs(self.q_cmd - q)) > RESYNC:
                self.q_cmd, resynced = np.array(q, dtype=float), True
        self.qd, self.t = np.array(qd, dtype=float), now
        T = HORIZON_PERIODS * self.period
        return self.q_cmd + self.qd * T, self.qd, T, resynced
