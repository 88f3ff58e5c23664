"""Every default of the annvs system, defined once (the nodes, the ROS-free loop, the benches).

The default scenario (all poses ``x y z`` in metres, ``roll pitch yaw`` in radians,
R = Rz(yaw)·Ry(pitch)·Rx(roll), REP 103): the target (a 0.2 x 0.2 x 0.1 m box) stands in
``world`` at ``TARGET_POSE``; the desired camera pose is ``DESIRED_POSE`` in the target frame
(0.5 m along the target's -z axis, facing it), which puts the camera at (0.60, -0.15, 0.60) in
world looking along +x with the image upright. The arm starts at ``INITIAL_Q``: the camera at
``START_OFFSET`` from the desired camera pose (5 cm, 5 cm, -10 cm in the desired camera frame,
then roll -10°, pitch -10°, yaw 30°), found by inverse kinematics
(``annvs_scenarios.scenarios.default_scenario``; a test checks the two agree).
"""

from __future__ import annotations

import math

# --- scenario ------------------------------------------------------------------------------------
TARGET_POSE = (1.1, -0.15, 0.6, -math.pi / 2, 0.0, -math.pi / 2)
"""Target frame in world (x y z m, roll pitch yaw rad)."""
DESIRED_POSE = (0.0, 0.0, -0.5, 0.0, 0.0, 0.0)
"""Desired camera_optical pose in the target frame (x y z m, roll pitch yaw rad)."""
START_OFFSET = (0.05, 0.05, -0.10, math.radians(-10), math.radians(-10), math.radians(30))
"""Start camera pose in the desired camera frame (x y z m, roll pitch yaw rad)."""
INITIAL_Q = (-0.0981329584764995, -1.1405538603424008, 0.29318546921826494, 0.4548791741918121,
             -0.845652374736007, -1.391065008290295)
"""Joint angles (rad) that put the camera at ``START_OFFSET``: the sim's default start."""
BOX_SIZE = (0.2, 0.2, 0.1)
"""Target box (x, y, z) in metres: about 320 x 320 px at 0.5 m with the default camera."""

# --- camera (Corke's CentralCamera defaults) -----------------------------------------------------
FOCAL_LENGTH = 8e-3  # m
PIXEL_SIZE = 10e-6  # m, square pixels
IMAGE_SIZE = (1000, 1000)  # width, height, px
PRINCIPAL_POINT = (500.0, 500.0)  # u0, v0, px
FRAME_RATE = 50.0  # feature frames per second of sim time
FRAME_DT = 1.0 / FRAME_RATE  # s

# --- servo ---------------------------------------------------------------------------------------
GAIN = 2.0  # λ (1/s): 99.9 % of envelope starts converge, median 3.4 s (bench/accuracy.py)
INTERACTION = "current"  # where the interaction matrix is evaluated
MAX_JOINT_VELOCITY = 1.0  # rad/s, the whole command vector is scaled to it
JOINT_MARGIN = 0.05  # rad: no motion further towards a joint limit closer than this
CONVERGE_PX = 0.5  # converged when ‖e‖₂ over the stacked 16-vector is below (px), as MVTB
INPUT_TIMEOUT = 0.2  # s: features or joint states older than this make the arm hold
CLOCK_TIMEOUT = 0.5  # s of wall time without sim time advancing: "no clock"
TARGET_COMPENSATION = True  # estimate the target's motion and feed it forward
# α-β-γ filter of e (annvs_controller.tracking), fading memory θ = 0.7: α = 1 − θ³,
# β = 1.5 (1 − θ)² (1 + θ), γ = 0.5 (1 − θ)³ (bench/tracking.py compares θ = 0.65 … 0.9)
TRACKING_ALPHA = 0.657
TRACKING_BETA = 0.2295
TRACKING_GAMMA = 0.0135
INTEGRAL_GAIN = 0.0  # λ_i (1/s) of the optional integral term, 0 = off
ANN_REFINE = 0  # ANN law: corrections of its Δq against the forward model (Eq. 2); 0 = alone
TRACKING_RATE = 10.0  # px/s: below the threshold with ‖∂ê/∂t‖ (0.25 s average) above: tracking
TRACKING_GAIN = 4.0  # λ (1/s) while the target moves (Servo._moving), 0 = keep GAIN
TRACKING_GAP_SHARE = 0.25  # of the own feature rate: a model gap is not a moving target
MAX_JOINT_ACCELERATION = 10.0  # rad/s²: from MAX_JOINT_VELOCITY to rest within JOINT_MARGIN (v²/2a)
# singularity handling by cond(J_c), MoveIt Servo's rule with thresholds measured on the PUMA
# (bench/singularity.py): the scenarios' feasible goals reach 33-36, ordinary paths stay below
# 25 (0 % of nominal frames above, 0.2 % of the workspace's); the wrist (q5 -> 0) is at 25 for
# |q5| ≈ 0.145 rad and at 40 for |q5| ≈ 0.09 (cond ≈ 3.6/|q5|). MoveIt's 17/30 would halt goals
# the scenarios accept
SINGULARITY_LENGTH = 0.5  # m: J_c's linear rows over this length are comparable to its angular
LOWER_SINGULARITY_THRESHOLD = 25.0  # cond above: decelerate
HARD_STOP_SINGULARITY_THRESHOLD = 40.0  # cond above, moving towards it: halt
LEAVING_SINGULARITY_THRESHOLD_MULTIPLIER = 2.0  # leaving: the deceleration band this much wider

# --- simulator -----------------------------------------------------------------------------------
SIM_RATE = 1000.0  # physics steps per second of sim time
PUBLISH_RATE = 100.0  # /clock, /joint_states, /camera/pose per second of sim time (2 per camera
# frame; 250 cost every subscriber 2.5x the callbacks: the default run took 3.7-5.3 s vs 3.35)
COMMAND_TIMEOUT = 0.1  # s of sim time without a command after which the arm halts
COMMAND_MAX_AGE = 0.3  # s: an older command is stale (frames up to INPUT_TIMEOUT old, + latency)
