"""The ``annvs-controller`` node's parameters: one schema (``annvs_msgs_py.params.Param``) is
the source of the node's declarations, its checks, the README table, ``config/annvs.yaml`` and
``ServoParams``, the typed parameters of the servo core, generated from it (as MoveIt's
generate_parameter_library makes its struct from its YAML)."""

from __future__ import annotations

import dataclasses
import math

from annvs_controller.ann import MAX_REFINE
from annvs_controller.laws import INTERACTIONS
from annvs_msgs_py import defaults, topics
from annvs_msgs_py.params import Param

LAWS = ("jacobian", "ann", "epipolar")
COMMAND_INTERFACES = tuple(topics.COMMAND_TOPICS)
FALLBACKS = ("jacobian", "hold")


def _per_joint(v: list[float]) -> bool:
    return len(v) >= 1  # one per joint: checked against the arm (servo.check_arm)


def _adaptive(v: list[float]) -> bool:
    return v == [0.0] or (len(v) == 3 and all(0 < x < math.inf for x in v))


SCHEMA: list[Param] = [
    Param("law", "jacobian", "control law: jacobian (Eq. 12), ann (Eq. 15) or epipolar (the "
          "paper's hybrid task, Eq. 13: rotation first)", choices=LAWS),
    Param("model_path", "", "law ann: the model file (safetensors); \"\" = the shipped "
          "models/ann.safetensors", expect="a readable model file (law ann)"),
    Param("fallback", "jacobian", "law ann, inputs far outside the training range: use the "
          "jacobian law or hold", choices=FALLBACKS, live=True),
    Param("ann_refine", defaults.ANN_REFINE, "law ann: corrections of the network's joint change "
          "against the forward model, L(s, Z)·J(q) (Eq. 2); k of them leave ε^(k+1) of its "
          "relative error ε; 0 = the network alone", 0, MAX_REFINE, live=True),
    Param("gain", defaults.GAIN, "IBVS gain lambda (1/s)", 0.0, 100.0, lambda v: v > 0,
          "0 < value <= 100", live=True),
    Param("interaction", defaults.INTERACTION, "interaction matrix at the current, desired or "
          "mean features (as ViSP)", choices=INTERACTIONS, live=True),
    Param("adaptive_gain", [0.0], "ViSP adaptive gain [lambda0, lambda_inf, slope0], or [0.0] "
          "for the constant gain", check=_adaptive, expect="[0.0] or three finite values > 0",
          live=True),
    Param("max_joint_velocity", defaults.MAX_JOINT_VELOCITY, "joint velocity saturation "
          "(rad/s); the whole vector is scaled to it", 0.0, 10.0, lambda v: v > 0,
          "0 < value <= 10", live=True),
    Param("max_joint_acceleration", [defaults.MAX_JOINT_ACCELERATION], "rad/s^2, one value or "
          "one per joint: each command differs from the last by at most this times the time "
          "between them (the change scaled as a whole), on every step and every hold, for "
          "every law; [0.0] = no limit", 0.0, 1000.0, _per_joint,
          "one value or one per joint, each 0 <= value <= 1000", live=True),
    Param("check_singularities", True, "slow down by the condition number of the camera "
          "Jacobian J_c (its linear rows over singularity_length) between the lower and the "
          "hard-stop thresholds, halt above the hard stop unless the command leaves (MoveIt "
          "Servo's rule)", live=True),
    Param("singularity_length", defaults.SINGULARITY_LENGTH, "m: the length that makes J_c's "
          "linear rows (m/s) comparable to its angular ones (rad/s): the target's depth",
          0.0, 10.0, lambda v: v > 0, "0 < value <= 10", live=True),
    Param("lower_singularity_threshold", defaults.LOWER_SINGULARITY_THRESHOLD, "cond(J_c) "
          "above which the command slows down", 1.0, 1e6, live=True),
    Param("hard_stop_singularity_threshold", defaults.HARD_STOP_SINGULARITY_THRESHOLD,
          "cond(J_c) above which a command towards the singularity halts (> the lower)", 1.0,
          1e6, live=True),
    Param("leaving_singularity_threshold_multiplier",
          defaults.LEAVING_SINGULARITY_THRESHOLD_MULTIPLIER, "leaving a singularity, the "
          "slow-down band is this many times wider (and above the hard stop the command keeps "
          "1 - 1/this of its speed)", 1.0, 100.0, live=True),
    Param("converge_threshold", defaults.CONVERGE_PX, "converged when the feature error norm "
          "(16-vector, px) is below", 0.0, 1000.0, lambda v: v > 0, "0 < value <= 1000",
          live=True),
    Param("joint_margin", defaults.JOINT_MARGIN, "rad: a joint closer than this to a limit "
          "does not move further towards it (both laws)", 0.0, 0.5, live=True),
    Param("joint_limit_avoidance", True, "on a redundant arm (more than 6 joints), ViSP's "
          "joint-limit avoidance in the null space of J_c (the Jacobian and epipolar laws); a "
          "6-joint arm has no null space for an 8-point task: no effect", live=True),
    Param("input_timeout", defaults.INPUT_TIMEOUT, "hold when features or joint states are "
          "older than this (s), or a frame arrives older", 0.0, 10.0, lambda v: v > 0,
          "0 < value <= 10", live=True),
    Param("clock_timeout", defaults.CLOCK_TIMEOUT, "hold (no clock) when the clock stands "
          "still for this long (s of wall time)", 0.0, 60.0, lambda v: v > 0, "0 < value <= 60",
          live=True),
    Param("target_compensation", defaults.TARGET_COMPENSATION, "estimate the target's motion "
          "and feed it forward (moving targets)", live=True),
    Param("tracking_alpha", defaults.TRACKING_ALPHA, "alpha of the target-motion filter "
          "(annvs_controller.tracking)", 0.0, 1.0, lambda v: v > 0, "0 < value <= 1"),
    Param("tracking_beta", defaults.TRACKING_BETA, "its beta (rate gain), < alpha", 0.0, 1.0,
          lambda v: 0 < v < 1, "0 < value < 1"),
    Param("tracking_gamma", defaults.TRACKING_GAMMA, "its gamma (acceleration gain), < beta; "
          "0 = alpha-beta", 0.0, 1.0, lambda v: v < 1, "0 <= value < 1"),
    Param("integral_gain", defaults.INTEGRAL_GAIN, "gain of the optional integral term (1/s), "
          "0 = off", 0.0, 100.0, expect="0 <= value <= 100", live=True),
    Param("tracking_rate", defaults.TRACKING_RATE, "px/s: the target moves when the "
          "target-motion estimate exceeds this (plus tracking_gap_share); below "
          "converge_threshold it is then 'tracking'", 0.0, 1e4, lambda v: v > 0,
          "0 < value <= 10000", live=True),
    Param("tracking_gap_share", defaults.TRACKING_GAP_SHARE, "the target moves when the "
          "target-motion estimate exceeds tracking_rate plus this share of the camera's own "
          "feature rate (a model gap's false estimate follows the arm's motion); 0 = "
          "tracking_rate alone", 0.0, 0.9, live=True),
    Param("tracking_gain", defaults.TRACKING_GAIN, "IBVS gain (1/s) while the target moves "
          "(tracking_rate, tracking_gap_share); 0 = gain throughout", 0.0, 100.0,
          expect="0 <= value <= 100", live=True),
    Param("wait_for_subscribers", 1, "hold at start-up until this many subscribers listen to "
          "joint_command (the sim; run_all adds its recorder)", 0, 100),
    Param("wait_for_status_subscribers", 0, "and this many to servo/status (run_all: itself "
          "and its recorder)", 0, 100),
    Param("command_interface", "joint_command", "what the commands go out as: joint_command "
          "(sensor_msgs/JointState, annvs's sim), forward_velocity (std_msgs/Float64MultiArray "
          "for ros2_control's forward_command_controller on velocity interfaces) or "
          "joint_trajectory (trajectory_msgs/JointTrajectory for its "
          "joint_trajectory_controller, one point a frame)", choices=COMMAND_INTERFACES),
    Param("command_topic", "", "the command topic; \"\" = the interface's default: "
          + ", ".join(f"{k}: {v}" for k, v in topics.COMMAND_TOPICS.items())),
    Param("joints", [], "the joints the commands name, in their order (a forward "
          "controller's joints parameter); [] = the URDF's movable joints", of=str,
          check=lambda v: len(set(v)) == len(v) and all(v), expect="distinct joint names"),
    Param("lifecycle", False, "a managed node: comes up unconfigured and waits for the "
          "configure and activate transitions (false: configures and activates itself)"),
]
LIVE = frozenset(p.name for p in SCHEMA if p.live)


def _post_init(self) -> None:
    """Each value checked and coerced by its Param (ParameterError naming it); lists as
    tuples."""
    for p in SCHEMA:
        value = p.validate(getattr(self, p.name))
        object.__setattr__(self, p.name, tuple(value) if p.is_list else value)


ServoParams = dataclasses.make_dataclass(
    "ServoParams",
    [(p.name, tuple[p.kind, ...] if p.is_list else p.kind,
      dataclasses.field(default=tuple(p.default) if p.is_list else p.default)) for p in SCHEMA],
    namespace={"__post_init__": _post_init, "__module__": __name__, "__doc__":
               "The controller's parameters, one field per ``SCHEMA`` entry (its default and "
               "checks); the servo core reads them, the node declares them."},
    frozen=True)
