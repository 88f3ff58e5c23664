"""The ``annvs-sim`` node's parameters (ROS-free schema, ``annvs_msgs_py.params``)."""

from __future__ import annotations

import math

from annvs_msgs_py import defaults
from annvs_msgs_py.params import Param

SCHEMA: list[Param] = [
    Param("initial_q", list(defaults.INITIAL_Q), "start joint angles (rad, 6); default: the "
          "default scenario's start (run_all passes its scenario's)",
          check=lambda v: len(v) == 6 and all(math.isfinite(x) for x in v),
          expect="6 finite joint angles inside qlim"),
    Param("rate", defaults.SIM_RATE, "physics rate, Hz of sim time", 500.0, 100_000.0),
    Param("publish_rate", defaults.PUBLISH_RATE, "clock, joint_states, camera/pose rate, Hz of "
          "sim time", 100.0, 100_000.0, expect="100 <= value <= rate"),
    Param("real_time_factor", 1.0, "sim seconds per wall second", 0.01, 100.0),
    Param("command_timeout", defaults.COMMAND_TIMEOUT, "s of sim time: the arm halts smoothly "
          "(20 rad/s^2) this long after the last accepted command (a safety limit)", 0.005, 1.0,
          live=True),
    Param("command_max_age", defaults.COMMAND_MAX_AGE, "s of sim time: a command stamped more "
          "than this before (or after) the sim's time is stale and rejected (the controller "
          "stamps a command with the camera frame it answers)", 0.005, 1.0, live=True),
    Param("camera_mount", [0.0] * 6, "camera_optical in flange: x y z (m) roll pitch yaw (rad)",
          check=lambda v: len(v) == 6 and all(abs(x) <= 1.0 for x in v[:3])
          and all(abs(x) <= 2 * math.pi for x in v[3:]),
          expect="6 values, |x y z| <= 1 m, |roll pitch yaw| <= 2 pi"),
    Param("commander", "", "the node whose commands the sim obeys (relative names resolve in "
          "the sim's namespace); \"\" = the first identified publisher"),
]
