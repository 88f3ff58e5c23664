"""Servoing scenarios: where the target is, where the camera should be, where the arm starts.

``default_scenario`` is the documented default of ``annvs_msgs_py.defaults`` (target pose,
desired camera pose in the target frame, start offset), the start reached by numerical inverse
kinematics (``ikine_LM``); all poses in ``world`` = robot base, z up, metres and radians.

``random_scenario(seed)`` draws a start from the envelope: a rotation of up to 30° about a random
axis and a translation of up to ±15 cm per axis from the desired camera pose, with all 8 points
inside the image (margin ``IMAGE_MARGIN`` px), the arm within its joint limits (margin 0.1 rad)
and away from singularities (cond(J) < 40).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from annvs_msgs_py import defaults
from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_msgs_py.topics import CAMERA_FRAME
from annvs_sim.puma560 import Puma560
from annvs_vision.camera import CentralCamera
from annvs_vision.target import box_points

IMAGE_MARGIN = 20.0


def ikine_LM(
    robot: Puma560, T: np.ndarray, q0: np.ndarray, frame: str = CAMERA_FRAME,
    tol: float = 1e-10, ilimit: int = 100, damping: float = 1e-6,
) -> tuple[np.ndarray, bool]:
    """Numerical inverse kinematics (Levenberg-Marquardt on the SE(3) log error, as RTB's
    ``ikine_LM``): joint angles (rad) that put ``frame`` at the 4x4 pose ``T`` in world."""
    q = np.array(q0, dtype=float)
    T_goal = pin.SE3(T)
    for _ in range(ilimit):
        err = pin.log6(pin.SE3(robot.fkine(q, frame)).actInv(T_goal)).vector  # frame's own axes
        if err @ err < tol**2:
            return q, True
        J = robot.jacobe(q, frame)
        q += J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), err)
    return q, False


@dataclass(frozen=True)
class Scenario:
    """Target pose in world, desired camera pose in the target frame, initial joint angles."""

    target_pose: np.ndarray  # 4x4 target frame in world
    desired_pose: np.ndarray  # 4x4 desired camera_optical pose in the target frame
    q0: np.ndarray  # (6,) initial joint angles, rad
    q_star: np.ndarray  # (6,) joint angles at the desired camera pose, rad
    points: np.ndarray  # 3x8 target points in the target frame, m
    seed: int | None = None

    @property
    def desired_camera_pose(self) -> np.ndarray:
        """4x4 desired camera pose in world (for a static target)."""
        return self.target_pose @ self.desired_pose


TARGET_POSE = pose_from_xyz_rpy(defaults.TARGET_POSE)
DESIRED_IN_TARGET = pose_from_xyz_rpy(defaults.DESIRED_POSE)
DESIRED_CAMERA_POSE = TARGET_POSE @ DESIRED_IN_TARGET
Q_SEED = np.array([0.0, -0.9, 0.07, 0.0, -0.72, -np.pi / 2])


def _start(robot: Puma560, T_star: np.ndarray, q_star: np.ndarray, offset: np.ndarray):
    q, ok = ikine_LM(robot, T_star @ offset, q_star)
    inside = np.all(q > robot.qlim[0] + 0.1) and np.all(q < robot.qlim[1] - 0.1)
    return q, ok and inside and np.linalg.cond(robot.jacobe(q, CAMERA_FRAME)) < 40


def default_scenario(robot: Puma560 | None = None) -> Scenario:
    """The documented default scenario (module docstring)."""
    robot = robot or Puma560()
    q_star, ok = ikine_LM(robot, DESIRED_CAMERA_POSE, Q_SEED)
    assert ok, "default desired camera pose unreachable"
    q0, ok = _start(robot, DESIRED_CAMERA_POSE, q_star, pose_from_xyz_rpy(defaults.START_OFFSET))
    assert ok, "default start unreachable"
    return Scenario(TARGET_POSE, DESIRED_IN_TARGET, q0, q_star, box_points())


def visible_with_margin(camera: CentralCamera, P_world: np.ndarray, pose: np.ndarray,
                        margin: float = IMAGE_MARGIN) -> bool:
    """True if every point projects in front of the camera and ``margin`` px inside the image."""
    uv, depth, _ = camera.project_point(P_world, pose)
    w, h = camera.imagesize
    return bool(np.all(depth > 0) and np.all(uv[0] >= margin) and np.all(uv[0] < w - margin)
                and np.all(uv[1] >= margin) and np.all(uv[1] < h - margin))


def random_scenario(
    seed: int, robot: Puma560 | None = None, camera: CentralCamera | None = None,
    max_angle: float = np.radians(30), max_shift: float = 0.15,
) -> Scenario:
    """A start drawn from the envelope (module docstring), deterministic for ``seed``."""
    robot, camera = robot or Puma560(), camera or CentralCamera()
    base = default_scenario(robot)
    rng = np.random.default_rng(seed)
    P_world = base.target_pose[:3, :3] @ base.points + base.target_pose[:3, 3:]
    for _ in range(1000):
        axis = rng.normal(size=3)
        R = pin.exp3(axis / np.linalg.norm(axis) * rng.uniform(0, max_angle))
        offset = np.eye(4)
        offset[:3, :3] = R
        offset[:3, 3] = rng.uniform(-max_shift, max_shift, 3)
        T0 = base.desired_camera_pose @ offset
        if not visible_with_margin(camera, P_world, T0):
            continue
        q0, ok = _start(robot, base.desired_camera_pose, base.q_star, offset)
        if ok:
            return replace(base, q0=q0, seed=seed)
    raise RuntimeError(f"random_scenario: no feasible start found for seed {seed}")
