"""The ``annvs-sim`` node's parameters (ROS-free schema, ``annvs_msgs_py.params``)."""

from __future__ import annotations

import math

from annvs_msgs_py import defaults, topics
from annvs_msgs_py.params import Param

SCHEMA: list[Param] = [
    Param("robot", "puma560", "the arm: puma560 (Corke's table), a name of example-robot-data's "
          "collection (ur5, panda, xarm7) or the path of a URDF (with tip_frame)"),
    Param("tip_frame", "", "robot a URDF path: the frame the camera is mounted on (the "
          "flange); \"\" for the named arms (their own)"),
    Param("initial_q", [], "start joint angles (rad, one per joint); [] = the PUMA's default "
          "scenario's start, the middle of another arm's joint ranges (run_all passes its "
          "scenario's)", of=float, check=lambda v: all(math.isfinite(x) for x in v),
          expect="finite joint angles inside qlim, one per joint"),
    Param("rate", defaults.SIM_RATE, "physics rate, Hz of sim time", 500.0, 100_000.0),
    Param("publish_rate", defaults.PUBLISH_RATE, "clock, joint_states, camera/pose rate, Hz of "
          "sim time", 100.0, 100_000.0, expect="100 <= value <= rate"),
    Param("real_time_factor", 1.0, "sim seconds per wall second", 0.01, 100.0),
    Param("command_timeout", defaults.COMMAND_TIMEOUT, "s of sim time: the arm halts smoothly "
          "(20 rad/s^2) this long after the last accepted command (a safety limit; with "
          "forward_velocity or joint_trajectory the controller model commands every tick, and "
          "this must be >= 1 / publish_rate)", 0.005, 1.0, live=True),
    Param("command_max_age", defaults.COMMAND_MAX_AGE, "s of sim time: a command stamped more "
          "than this before (or after) the sim's time is stale and rejected (the controller "
          "stamps a command with the camera frame it answers)", 0.005, 1.0, live=True),
    Param("camera_mount", [0.0] * 6, "camera_optical in flange: x y z (m) roll pitch yaw (rad)",
          check=lambda v: len(v) == 6 and all(abs(x) <= 1.0 for x in v[:3])
          and all(abs(x) <= 2 * math.pi for x in v[3:]),
          expect="6 values, |x y z| <= 1 m, |roll pitch yaw| <= 2 pi"),
    Param("commander", "", "the node whose commands the sim obeys (relative names resolve in "
          "the sim's namespace); \"\" = the first identified publisher"),
    Param("command_interface", "joint_command", "what the sim takes: joint_command "
          "(sensor_msgs/JointState, stamped, identified, command_timeout), forward_velocity "
          "(std_msgs/Float64MultiArray, as ros2_control's forward_command_controller on velocity "
          "interfaces: the last command holds, no timeout) or joint_trajectory "
          "(trajectory_msgs/JointTrajectory, as its joint_trajectory_controller on velocity "
          "interfaces: after the last point it holds that point); on the last two the arm is held "
          "while more than one publisher is on the topic", choices=tuple(topics.COMMAND_TOPICS)),
    Param("command_topic", "", "the command topic; \"\" = the interface's default: "
          + ", ".join(f"{k}: {v}" for k, v in topics.COMMAND_TOPICS.items())),
    Param("joints", [], "the controller's joints parameter: the order of a forward command's "
          "values; [] = the URDF's movable joints", of=str,
          check=lambda v: len(set(v)) == len(v), expect="[] or the arm's joints in any order"),
    Param("allow_nonzero_velocity_at_trajectory_end", False, "joint_trajectory: accept a "
          "trajectory whose last point has a non-zero velocity (the joint_trajectory_controller's "
          "parameter; false refuses it, as its default)", live=True),
]
