"""Closed-loop servoing without ROS: simulator, camera scene and servo core in one process.

``run_episode`` is paper Fig. 3 in one loop, on the node's code path: the annvs_sim
``Simulator`` (full PUMA 560 dynamics, 1 kHz) under the joint-velocity commands of the same
``servo.Servo`` the ``annvs-controller`` node runs, fed by the camera node's ``Scene`` (projected
or rendered and detected features, pixel noise, miscalibration) a frame every ``frame_dt``
(20 ms), deterministic for a seed. ``run_free_camera`` is the free-flying camera of MVTB's
``IBVS`` class (no arm: the camera pose is integrated by the exponential map), to compare the
law with Corke's toolbox on the book's examples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from annvs_controller.laws import Law, feature_error, ibvs_velocity
from annvs_controller.params import ServoParams
from annvs_controller.servo import Servo
from annvs_msgs_py.defaults import CONVERGE_PX, FRAME_DT
from annvs_msgs_py.status import StatusCode
from annvs_scenarios.scenarios import Scenario
from annvs_sim.simulator import Simulator
from annvs_vision.camera import CentralCamera
from annvs_vision.scene import Scene
from annvs_vision.target import TargetMotion


@dataclass
class EpisodeResult:
    """Outcome and trajectories of one closed-loop run (one row per law step, the converged one
    included)."""

    converged: bool
    reason: str  # converged | timeout | lost_features
    steps: int  # visual samples (law steps)
    time: float  # simulation time at the end, s
    final_error_px: float
    pose_error_mm: float  # camera position error at the end, mm
    pose_error_deg: float  # camera orientation error at the end, degrees
    features: np.ndarray = field(repr=False)  # (K, 2, N) pixels
    q: np.ndarray = field(repr=False)  # (K, n) rad
    qd_cmd: np.ndarray = field(repr=False)  # (K, n) rad/s
    errors: np.ndarray = field(repr=False)  # (K,) ‖e‖ px
    dq_prev: np.ndarray = field(repr=False)  # (K, n) Δq_{k-1} rad
    times: np.ndarray = field(repr=False)  # (K,) s since the start
    pose_errors_mm: np.ndarray = field(repr=False)  # (K,) camera to the (moving) desired pose
    compute_us: np.ndarray = field(repr=False)  # (K,) Servo.step's own time (its status), µs
    target_rates: np.ndarray = field(repr=False)  # (K,) the servo's ‖∂ê/∂t‖ average, px/s
    moving: np.ndarray = field(repr=False)  # (K,) the servo read a moving target (bool)
    at_limit: np.ndarray = field(repr=False)  # (K,) joints the joint margin stopped (status)

    @property
    def moving_steps(self) -> int:
        """The steps the servo read as a moving target: those run at ``tracking_gain`` when
        it is set."""
        return int(np.count_nonzero(self.moving))

    @property
    def limit_steps(self) -> int:
        """The steps whose command the joint margin stopped a joint of, at a limit."""
        return int(np.count_nonzero(self.at_limit))


def pose_error(T: np.ndarray, T_star: np.ndarray) -> tuple[float, float]:
    """Position (mm) and rotation angle (deg) between two 4x4 poses."""
    dT = np.linalg.inv(T_star) @ T
    return (float(np.linalg.norm(dT[:3, 3]) * 1e3),
            float(np.degrees(np.linalg.norm(pin.log3(dT[:3, :3])))))


def position_error_mm(T: np.ndarray, T_star: np.ndarray) -> float:
    """``pose_error``'s position part, ‖p - p*‖ (mm; the same distance in either frame), without
    the inverse and the rotation's log: run_episode takes it every frame."""
    d = T[:3, 3] - T_star[:3, 3]
    return math.sqrt(d @ d) * 1e3


def scenario_scene(
    scenario: Scenario, camera: CentralCamera | None = None, motion: TargetMotion | None = None,
    noise_px: float = 0.0, focal_scale: float = 1.0, pp_offset: tuple[float, float] = (0.0, 0.0),
    feature_source: str = "projected", seed: int = 0,
) -> Scene:
    """The camera node's ``Scene`` for a scenario: ``camera`` is the assumed camera (the image is
    made by ``camera.miscalibrated(focal_scale, pp_offset)``), ``motion`` moves the target
    (default: static at ``scenario.target_pose``), ``noise_px`` is the pixel noise σ."""
    return Scene(camera, motion or TargetMotion(scenario.target_pose), scenario.target,
                 scenario.desired_pose, noise_px, focal_scale, pp_offset, feature_source,
                 seed=seed)


def run_episode(
    scenario: Scenario,
    law: Law,
    scene: Scene | None = None,
    max_time: float = 20.0,
    frame_dt: float = FRAME_DT,
    converge_px: float = CONVERGE_PX,
    sim: Simulator | None = None,
    params: ServoParams | None = None,
    until_converged: bool = True,
) -> EpisodeResult:
    """Servo the arm from ``scenario.q0`` until converged (‖e‖ < ``converge_px``) or
    ``max_time`` (sim s), through ``Servo`` as the node does (``params``: its parameters; a
    moving target is tracked to ``max_time``; ``until_converged=False`` or ``converge_px`` 0
    runs to ``max_time`` whatever the error).

    ``scene`` makes the features (default: ``scenario_scene(scenario)``, noise-free, projected);
    ``law`` is the law the servo runs. The episode fails as ``lost_features`` as soon as the
    servo holds because a point left the image, as ``hold`` on any other hold.
    """
    scene = scene or scenario_scene(scenario)
    if sim is None:
        sim = Simulator(q0=scenario.q0)
    else:
        sim.reset(scenario.q0)
    t_start = sim.t
    params = params or ServoParams()
    if converge_px > 0:
        params = replace(params, converge_threshold=converge_px)
    else:  # no threshold: run to max_time
        until_converged = False
    servo = Servo(params, lambda _robot, _camera: law)
    servo.set_robot(sim.robot)
    servo.set_camera(scene.camera.K, scene.camera.imagesize)
    servo.set_desired(scene.desired_features())
    rows: list[tuple] = []
    reason, e_norm = "timeout", np.inf
    for _ in range(int(round(max_time / frame_dt))):
        t = sim.t
        servo.set_joints(sim.q.copy(), t)
        T = sim.camera_pose()
        frame = scene.observe(T, t - t_start)
        cmd = servo.step(frame, t, t)
        status = cmd.status
        if status.holding:
            reason = "lost_features" if status.code == StatusCode.NOT_VISIBLE else "hold"
            break
        e_norm = status.value("error_px")
        mm = position_error_mm(T, scene.desired_camera_pose(t - t_start))
        rows.append((frame.uv, cmd.q, cmd.qd, e_norm, cmd.q - rows[-1][1] if rows else
                     np.zeros_like(cmd.q), t - t_start, mm, status.value("compute_us"),
                     status.value("target_rate_px_s", 0.0),
                     status.value("target_moving", 0.0) > 0, status.value("at_limit", 0.0)))
        if status.code == StatusCode.CONVERGED and until_converged:
            reason = "converged"
            break
        sim.command(cmd.qd)
        sim.advance(frame_dt)
    T_star = scene.desired_camera_pose(sim.t - t_start)
    mm, deg = pose_error(sim.camera_pose(), T_star)
    return EpisodeResult(reason == "converged", reason, len(rows), sim.t - t_start, e_norm, mm, deg,
                         *_stack(rows, scenario.points.shape[1], len(scenario.q0)))


def _stack(rows: list[tuple], n: int, joints: int) -> tuple[np.ndarray, ...]:
    if not rows:
        zq = np.zeros((0, joints))
        return (np.zeros((0, 2, n)), zq, zq, np.zeros(0), zq, *(np.zeros(0),) * 4,
                np.zeros(0, dtype=bool), np.zeros(0))
    return tuple(np.array(col) for col in zip(*rows, strict=True))


def run_free_camera(
    camera: CentralCamera, P: np.ndarray, T0: np.ndarray, T_star: np.ndarray,
    gain: float = 0.1, dt: float = 1.0, max_steps: int = 200, interaction: str = "current",
    converge_px: float = CONVERGE_PX,
) -> tuple[bool, int, np.ndarray, np.ndarray]:
    """MVTB's IBVS example: a free-flying camera from pose ``T0`` servoed to ``T_star``.

    Each step v = -λ·L⁺·e (Eq. 4) and T ← T · exp(v·dt) (Pinocchio's exp6, camera frame), with
    the true depths. Returns (converged, steps, errors ‖e‖ per step, final 4x4 pose).
    """
    uv_star, depth_star, _ = camera.project_point(P, T_star)
    T = pin.SE3(T0)
    errors = []
    for k in range(max_steps):
        uv, depth, _ = camera.project_point(P, T.homogeneous)
        errors.append(float(np.linalg.norm(feature_error(uv, uv_star))))
        if errors[-1] < converge_px:
            return True, k, np.array(errors), T.homogeneous
        v = ibvs_velocity(uv, uv_star, depth, camera, gain, interaction, depth_star)
        T = T * pin.exp6(pin.Motion(v * dt))
    return False, max_steps, np.array(errors), T.homogeneous
