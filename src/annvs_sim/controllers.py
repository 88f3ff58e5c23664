"""ROS-free models of the two ros2_control controllers a real arm's commands go through.

The sim takes their topics (``command_interface``) and drives the arm as they would, no more
kindly, so a test shows whether the controller's own commands stop the arm. Followed: Jazzy's
ros2_controllers (the branch ``jazzy``): ``forward_command_controller/src/
forward_controllers_base.cpp`` and ``joint_trajectory_controller/src/{joint_trajectory_controller,
trajectory}.cpp`` with their parameters' defaults (``..._parameters.yaml``).

- ``ForwardVelocity``: forward_command_controller on velocity interfaces. Its ``update`` writes
  the last command it received to the interfaces on every cycle, with no timeout; before the
  first one it writes nothing, and the sim's velocity target stays zero.
- ``TrajectoryFollower``: joint_trajectory_controller with the ``velocity`` command interface
  alone (its ``position`` and ``velocity`` state interfaces are then required), which closes a
  PID loop (``use_closed_loop_pid_adapter_``): the command is ``ff_velocity_scale`` times the
  velocity sampled one update period ahead plus ``p`` times the position error (sampled minus
  measured). Modelled with ``ff_velocity_scale`` 1, ``p`` = ``P_GAIN``, ``i`` = ``d`` = 0 (the
  yaml's defaults are all 0: a JTC left at them commands zero on a velocity interface).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from annvs_sim.commander import CommandError

P_GAIN = 10.0
"""1/s: the JTC's position gain (``gains.<joint>.p``) in the model: a position error decays in
1/P_GAIN = 0.1 s, stable for update periods well past the sim's (P_GAIN times 0.01 s = 0.1)."""
FLOAT_EPSILON = float(np.finfo(np.float32).eps)  # JTC: |v| > float epsilon is non-zero


class ForwardVelocity:
    """forward_command_controller on velocity interfaces: the last accepted command is applied
    on every update until the next one, without a timeout (``update``: ``joint_commands_`` is
    kept; the callback drops only non-finite commands)."""

    def __init__(self, n: int = 6):
        self.qd = np.zeros(n)
        self.commanded = False

    def accept(self, qd: np.ndarray) -> None:
        self.qd, self.commanded = np.array(qd, dtype=float), True

    def velocity(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The command of the update at ``t`` (the state is not read: the controller has no
        state interfaces)."""
        return self.qd

    def state(self, t: float) -> str:
        return f"forwarding {np.round(self.qd, 4).tolist()}" if self.commanded \
            else "no command yet"


class Trajectory:
    """A trajectory as the JTC samples it (``Trajectory::sample``): the measured state at
    ``t0`` (``set_point_before_trajectory_msg``), then the points, point i at ``start +
    times[i]``. Between two states a cubic in position and velocity where both have velocities,
    else linear (``interpolate_between_points``); from the last point on, the last point (its
    velocities, or zeros)."""

    def __init__(self, t0: float, q0: np.ndarray, qd0: np.ndarray, start: float,
                 positions: np.ndarray, velocities: np.ndarray | None, times: np.ndarray):
        self.t = np.concatenate([[t0], start + np.asarray(times, dtype=float)])
        self.p = np.vstack([q0, positions])
        self.v = None if velocities is None else np.vstack([qd0, velocities])

    @classmethod
    def hold(cls, q: np.ndarray) -> Trajectory:
        """The JTC's hold (``set_hold_position``): one point at ``q``, zero velocity, already
        reached."""
        zero = np.zeros_like(q)
        return cls(-np.inf, q, zero, -np.inf, q[None], zero[None], np.zeros(1))

    @property
    def end(self) -> float:
        return float(self.t[-1])

    def sample(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) at time ``s`` (not before ``t0``)."""
        if s >= self.t[-1]:
            return self.p[-1], np.zeros(self.p.shape[1]) if self.v is None else self.v[-1]
        i = int(np.searchsorted(self.t, s, side="right")) - 1  # t[i] <= s < t[i + 1]
        T, x = self.t[i + 1] - self.t[i], s - self.t[i]
        p0, p1 = self.p[i], self.p[i + 1]
        if self.v is None:
            c1 = (p1 - p0) / T
            return p0 + c1 * x, c1
        v0, v1 = self.v[i], self.v[i + 1]
        c2 = (-3.0 * p0 + 3.0 * p1 - 2.0 * v0 * T - v1 * T) / T**2
        c3 = (2.0 * p0 - 2.0 * p1 + v0 * T + v1 * T) / T**3
        return p0 + v0 * x + c2 * x**2 + c3 * x**3, v0 + 2.0 * c2 * x + 3.0 * c3 * x**2


class TrajectoryFollower:
    """joint_trajectory_controller (Jazzy) on velocity command interfaces, at its defaults.

    ``accept`` checks a trajectory as ``validate_trajectory_msg`` does (the structural checks
    are ``convert.from_joint_trajectory``'s) and keeps it; the next ``velocity`` call (the next
    update) replaces the running one with it ("always replace old msg with new one"), from the
    measured state (``interpolate_from_desired_state`` false) and, for a stamp of 0, starting
    then. Before any trajectory it holds the position it started at (``on_activate``:
    ``set_hold_position``). After the last point it keeps sampling the last point: it holds that
    position, and with a non-zero end velocity (``allow_nonzero_end``) keeps commanding it, the
    arm settling ``v / p`` past the point. ``cmd_timeout`` is 0 by default: no timeout
    (``update``'s abort needs ``cmd_timeout_ > 0``), nor a goal-time or path tolerance."""

    def __init__(self, q0: np.ndarray, period: float, names: Sequence[str],
                 allow_nonzero_end: bool = False, p: float = P_GAIN):
        self.period, self.names, self.p = period, tuple(names), p
        self.allow_nonzero_end = allow_nonzero_end
        self.trajectory = Trajectory.hold(np.array(q0, dtype=float))
        self.pending: tuple | None = None
        self.commanded = False

    def accept(self, positions: np.ndarray, velocities: np.ndarray | None, times: np.ndarray,
               stamp: float, now: float) -> None:
        """Keep a decoded trajectory (joints in ``names`` order) for the next update, or
        CommandError ('refused', JTC's log line as the reason)."""
        if velocities is not None and not self.allow_nonzero_end:
            for name, v in zip(self.names, velocities[-1], strict=True):
                if abs(v) > FLOAT_EPSILON:
                    raise CommandError("refused", f"Velocity of last trajectory point of joint "
                                       f"{name} is not zero: {v:.15f}")
        if stamp != 0.0 and stamp + times[-1] < now:
            raise CommandError("refused", f"Received trajectory with non-zero start time "
                               f"({stamp:f}) that ends in the past ({stamp + times[-1]:f})")
        self.pending = (positions, velocities, times, stamp)

    def velocity(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The velocity command of the update at ``t`` with the measured ``q``, ``qd``: the
        velocity sampled one period ahead (``command_next_``) plus ``p`` times the error to the
        position sampled now (``state_desired_``)."""
        if self.pending is not None:
            positions, velocities, times, stamp = self.pending
            self.trajectory = Trajectory(t, q, qd, stamp or t, positions, velocities, times)
            self.pending, self.commanded = None, True
        desired, _ = self.trajectory.sample(t)
        _, ahead = self.trajectory.sample(t + self.period)
        return ahead + self.p * (desired - q)

    def state(self, t: float) -> str:
        if not self.commanded:
            return "holding its start position (no trajectory yet)"
        left = self.trajectory.end - t
        return f"following a trajectory ({left:.3f} s to its last point)" if left > 0 \
            else "past the last point: holding it"
