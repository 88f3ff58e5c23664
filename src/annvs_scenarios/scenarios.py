"""Servoing scenarios: where the target is, where the camera should be, where the arm starts.

``default_scenario`` is the documented default of ``annvs_msgs_py.defaults`` (target pose,
desired camera pose in the target frame, start offset), the start reached by numerical inverse
kinematics (``ikine_LM``); all poses in ``world`` = robot base, z up, metres and radians.

Any arm of ``ROBOT_NAMES`` (the PUMA 560 or an ``Arm`` of example-robot-data, known by
``robot_name``): only the target's placement differs per arm (``TARGET_PLACEMENTS``, where the
arm reaches the default goal well inside its limits); the desired pose, the start envelope and
every family's ranges are relative to the target and the camera, the same for every arm. The
goals' IK starts from ``goal_seed``: the PUMA's ``Q_SEED``, another arm's default goal.

``random_scenario(seed)`` draws a start from the envelope: a rotation of up to 30° about a random
axis and a translation of up to ±15 cm per axis from the desired camera pose, with all 8 points
inside the image (margin ``IMAGE_MARGIN`` px), the arm within its joint limits (margin 0.1 rad)
and away from singularities (cond(J) < 40).

``sample_scenario(seed, space)`` draws from the workspace distribution (paper Sec. 5.1: "different
target posture and a desired location in the working space"), ``ScenarioSpace``: the target
moved and turned about the default pose, the desired camera pose nearer, farther, off-axis, rolled
and tilted, the start from the default envelope or a wide one. ``FAMILIES`` are its named slices
(one thing varied at a time, and all at once: ``workspace``), with the episode conditions
(target motion, pixel noise, focal-length error) that ``episode_conditions`` draws per seed.
Every sample is feasible: the goal and the start reachable by ``ikine_LM`` inside the joint
limits (margin 0.1 rad), away from singularities (cond(J) < 40), all points in view with
``IMAGE_MARGIN`` at the start and at the goal, even through a focal length ``MAX_FOCAL_ERROR``
longer than the nominal one (the episodes' focal errors); with a moving target the goal moves
with it, and stays reachable in the same sense for the whole run (``goal_path_feasible``).
The "wrist singularity" family (``ScenarioSpace.target_pitch``, ``path_q5``) keeps only starts
whose straight joint path to the goal crosses or comes within 0.1 rad of q5 = 0, the PUMA's
wrist singularity (``path_min_abs_q5``); its options are drawn or checked only when set, so
every other family's seeds give the same scenarios as before they existed; so are the "joint
limit" family's (``near_limit``: goals with a joint near a limit, ``_near_limit_goal``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from annvs_msgs_py import defaults
from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_msgs_py.topics import CAMERA_FRAME
from annvs_sim.arm import ROBOTS, Arm
from annvs_sim.puma560 import Puma560
from annvs_vision.camera import CentralCamera
from annvs_vision.target import TargetMotion
from annvs_vision.targets import BOX, Target

IMAGE_MARGIN = 20.0
MAX_FOCAL_ERROR = 0.05  # sample_scenario: the points in view with the focal length 5 % longer
MOVING_HORIZON = 6.0  # s: a moving target's episode (dataset.MAX_TIME_MOVING), checked reachable
PATH_STEP = 0.25  # s between the checked goals along a moving target's path
LIMIT_MARGIN = 0.1  # rad: every start and goal this far inside the joint limits
MAX_COND = 40.0  # and cond(J) below this (away from singularities)
Robot = Puma560 | Arm
ROBOT_NAMES = ("puma560", *ROBOTS)  # the arms scenarios are placed for (TARGET_PLACEMENTS)


def robot_named(name: str, camera_mount: np.ndarray | None = None) -> Robot:
    """The arm ``name`` of ``ROBOT_NAMES`` with its camera at ``camera_mount`` (4x4 in the
    flange; default the identity, as the sim's)."""
    return Puma560(camera_mount) if name == "puma560" else Arm.named(name, camera_mount)


def robot_name(robot: Robot) -> str:
    """The name in ``ROBOT_NAMES`` of ``robot`` (its ``name``: the PUMA's, an ``Arm.named``'s);
    ValueError for another arm (no target placement)."""
    if robot.name not in ROBOT_NAMES:
        raise ValueError(f"robot {robot.model.name!r} (tip {robot.tip_frame!r}): no scenarios, "
                         f"expected one of {', '.join(ROBOT_NAMES)}")
    return robot.name


def ann_refusal(name: str, model: str | Path | None = None, target: str = "box") -> str:
    """Why the ANN law cannot servo the arm ``name`` on ``target`` (``targets.named``'s name)
    with the network ``model`` (default the one shipped for them, ``ann.shipped_model``), '' if
    it can: no such file, a model card that names another kinematic chain
    (``Kinematics.chain_hash``) or another target."""
    from annvs_controller.ann import chain_refusal, shipped_model, target_refusal

    path = Path(model) if model is not None else shipped_model(name, target)
    if not path.is_file():
        make = f"ROBOT={name} " * (name != "puma560") + f"TARGET={target}" * (target != "box")
        return f"no network for robot {name}" + f", target {target}" * (target != "box") + \
            f": no {path}" + (f" (`make model {make.strip()}` trains one)" if model is None
                              else "")
    return chain_refusal(path, robot_named(name).chain_hash) or target_refusal(path, target)


def within_limits(robot: Robot, q: np.ndarray, margin: float = LIMIT_MARGIN) -> bool:
    """Whether every joint of ``q`` is more than ``margin`` (rad) inside its limits."""
    return bool(np.all(q > robot.qlim[0] + margin) and np.all(q < robot.qlim[1] - margin))


def feasible(robot: Robot, q: np.ndarray) -> bool:
    """``q`` inside the joint limits (``LIMIT_MARGIN``) and away from singularities
    (``MAX_COND``): what every start and goal is."""
    return within_limits(robot, q) and np.linalg.cond(robot.jacobe(q, CAMERA_FRAME)) < MAX_COND


def ikine_LM(
    robot: Robot, T: np.ndarray, q0: np.ndarray, frame: str = CAMERA_FRAME,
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
    """Target pose in world, desired camera pose in the target frame, initial joint angles,
    and the target (``targets.Dots`` or a ``fiducials.FiducialTarget``)."""

    target_pose: np.ndarray  # 4x4 target frame in world
    desired_pose: np.ndarray  # 4x4 desired camera_optical pose in the target frame
    q0: np.ndarray  # (n,) initial joint angles, rad
    q_star: np.ndarray  # (n,) joint angles at the desired camera pose, rad
    target: Target = BOX
    seed: int | None = None

    @property
    def points(self) -> np.ndarray:
        """3xN target points in the target frame, m."""
        return self.target.points()

    @property
    def desired_camera_pose(self) -> np.ndarray:
        """4x4 desired camera pose in world (for a static target)."""
        return self.target_pose @ self.desired_pose


TARGET_PLACEMENTS = {  # each arm's target in world (x y z m, roll pitch yaw rad); another
    # arm's where it reaches the default goal well inside its limits, cond(J) ~ 12
    "puma560": defaults.TARGET_POSE,
    "ur5": (0.8, -0.15, 0.35, -np.pi / 2, 0.0, -np.pi / 2),
    "panda": (0.9, -0.15, 0.5, -np.pi / 2, 0.0, -np.pi / 2),
    "xarm7": (0.8, -0.15, 0.5, -np.pi / 2, 0.0, -np.pi / 2),
}
"""The only thing that differs per arm: the desired pose relative to the target, the start
offset relative to the desired camera and every family's ranges about them are the same."""
TARGET_POSE = pose_from_xyz_rpy(defaults.TARGET_POSE)
DESIRED_IN_TARGET = pose_from_xyz_rpy(defaults.DESIRED_POSE)
DESIRED_CAMERA_POSE = TARGET_POSE @ DESIRED_IN_TARGET
Q_SEED = np.array([0.0, -0.9, 0.07, 0.0, -0.72, -np.pi / 2])  # the PUMA's goals' IK seed
IK_STARTS = 20  # another arm's default goal: the best conditioned of this many IK solutions


def target_pose_for(robot: Robot) -> np.ndarray:
    """4x4 default target pose in world of ``robot`` (``TARGET_PLACEMENTS``)."""
    return pose_from_xyz_rpy(TARGET_PLACEMENTS[robot_name(robot)])


def _start(robot: Robot, T_star: np.ndarray, q_star: np.ndarray, offset: np.ndarray):
    q, ok = ikine_LM(robot, T_star @ offset, q_star)
    return q, ok and feasible(robot, q)


def _best_ik(robot: Robot, T_star: np.ndarray) -> np.ndarray:
    """The best-conditioned of ``IK_STARTS`` solutions at the camera pose ``T_star`` inside the
    joint limits, from the middle of the ranges and seeded random starts."""
    rng, best = np.random.default_rng(0), None
    for k in range(IK_STARTS):
        q, ok = ikine_LM(robot, T_star, robot.qlim.mean(axis=0) if k == 0 else
                         rng.uniform(*robot.qlim))
        if ok and within_limits(robot, q):
            c = np.linalg.cond(robot.jacobe(q, CAMERA_FRAME))
            best = (q, c) if best is None or c < best[1] else best
    if best is None:
        raise RuntimeError("default desired camera pose unreachable")
    return best[0]


_SEEDS: dict[tuple[str, bytes], np.ndarray] = {}


def goal_seed(robot: Robot) -> np.ndarray:
    """The IK seed of ``robot``'s goals: the PUMA's ``Q_SEED``; another arm's its default goal
    (``_best_ik``, once per arm and camera mount: its many IK branches, e.g. the UR5's ±2π
    joints, are chosen once, and every goal near the default takes the same one)."""
    if isinstance(robot, Puma560):
        return Q_SEED
    key = (robot_name(robot), robot.camera_mount.tobytes())
    if key not in _SEEDS:
        _SEEDS[key] = _best_ik(robot, target_pose_for(robot) @ DESIRED_IN_TARGET)
        _SEEDS[key].flags.writeable = False
    return _SEEDS[key]


def default_scenario(robot: Robot | None = None, target: Target = BOX) -> Scenario:
    """The documented default scenario (module docstring) for ``robot``, its ``target`` placed
    by ``TARGET_PLACEMENTS``."""
    robot = robot or Puma560()
    placed = target_pose_for(robot)
    T_star = placed @ DESIRED_IN_TARGET
    q_star, ok = ikine_LM(robot, T_star, goal_seed(robot))
    assert ok, "default desired camera pose unreachable"
    q0, ok = _start(robot, T_star, q_star, pose_from_xyz_rpy(defaults.START_OFFSET))
    assert ok, "default start unreachable"
    return Scenario(placed, DESIRED_IN_TARGET, q0, q_star, target)


def visible_with_margin(camera: CentralCamera, P_world: np.ndarray, pose: np.ndarray,
                        margin: float = IMAGE_MARGIN) -> bool:
    """True if every point projects in front of the camera and ``margin`` px inside the image."""
    uv, depth, _ = camera.project_point(P_world, pose)
    w, h = camera.imagesize
    return bool(np.all(depth > 0) and np.all(uv[0] >= margin) and np.all(uv[0] < w - margin)
                and np.all(uv[1] >= margin) and np.all(uv[1] < h - margin))


def random_scenario(
    seed: int, robot: Robot | None = None, camera: CentralCamera | None = None,
    max_angle: float = np.radians(30), max_shift: float = 0.15, target: Target = BOX,
) -> Scenario:
    """A start drawn from the envelope (module docstring), deterministic for ``seed``."""
    robot, camera = robot or Puma560(), camera or CentralCamera()
    base = default_scenario(robot, target)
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


@dataclass(frozen=True)
class ScenarioSpace:
    """Ranges of the workspace distribution (uniform draws; ± about the defaults).

    Target: shift along world x (depth, along the default line of sight), y (across), z (up),
    m; turn about world z (vertical) and about world x and y, rad, applied about its centre.
    Desired camera pose in the target frame: distance to the target centre (m), off-axis shift
    of its optical centre (x, y, m), roll about the optical axis and tilt about its x and y
    axes (rad). Start: the envelope of ``random_scenario`` (angle rad, shift m per axis) with
    probability 1 - ``wide``, else the wide one; with ``start_roll`` (lo, hi, rad) it is also
    rolled about the desired camera's optical axis by ±lo..hi (the "large roll" family).
    With ``target_pitch`` (lo, hi, rad) the target is also turned about world y by lo..hi
    (after the other turns, about its centre): the desired camera orbits it up or down, which
    sets the wrist's bend q5 at the goal (about 0 near -20°, the PUMA's wrist singularity).
    With ``path_q5`` > 0 (rad) only starts whose straight joint path to q* comes within
    ``path_q5`` of q5 = 0 are kept (the "wrist singularity" family). With ``near_limit`` (rad,
    > ``LIMIT_MARGIN``) q* has a joint less than ``near_limit`` inside a limit
    (``_near_limit_goal``; the "joint limit" family).
    """

    target_shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    target_yaw: float = 0.0
    target_tilt: float = 0.0
    distance: tuple[float, float] = (0.5, 0.5)
    off_axis: float = 0.0
    roll: float = 0.0
    tilt: float = 0.0
    wide: float = 0.0
    start: tuple[float, float] = (np.radians(30), 0.15)
    wide_start: tuple[float, float] = (np.radians(45), 0.25)
    start_roll: tuple[float, float] = (0.0, 0.0)
    target_pitch: tuple[float, float] = (0.0, 0.0)
    path_q5: float = 0.0
    near_limit: float = 0.0


@dataclass(frozen=True)
class CameraError:
    """How the true camera differs from the one the laws assume: its focal length times
    ``focal_scale``, its principal point moved by ``pp_offset`` (px), and the hand-eye
    calibration off by a rotation of ``mount_deg`` (degrees) about the camera's x axis (the
    mount turned in ``flange``)."""

    focal_scale: float = 1.0
    pp_offset: tuple[float, float] = (0.0, 0.0)
    mount_deg: float = 0.0

    def world(self, robot: Robot, camera: CentralCamera) -> tuple[Robot, CentralCamera]:
        """The true arm (its camera mount turned) and camera for the assumed ``robot`` and
        ``camera``; the same objects when there is no error."""
        if self == CameraError():
            return robot, camera
        mount = robot.camera_mount.copy()
        mount[:3, :3] = mount[:3, :3] @ pin.exp3(np.array([np.radians(self.mount_deg), 0, 0]))
        return (robot_named(robot_name(robot), mount),
                camera.miscalibrated(self.focal_scale, self.pp_offset))


@dataclass(frozen=True)
class Family:
    """A named slice of the distribution: its ``ScenarioSpace`` and episode conditions (shares
    of seeds with a moving target and with σ = 0.5 px pixel noise; ± focal-length error) in a
    world whose camera may differ from the laws' (``camera_error``), for the arms ``robots``
    (``ROBOT_NAMES``; empty: any)."""

    space: ScenarioSpace = ScenarioSpace()
    moving: float = 0.0
    noisy: float = 0.0
    focal: float = 0.0
    focal_extremes: bool = False
    camera_error: CameraError = CameraError()
    robots: tuple[str, ...] = ()


WORKSPACE = ScenarioSpace(target_shift=(0.15, 0.2, 0.2), target_yaw=np.radians(30),
                          target_tilt=np.radians(15), distance=(0.35, 0.8), off_axis=0.05,
                          roll=np.radians(45), tilt=np.radians(10), wide=0.5)
FAMILIES: dict[str, Family] = {
    "nominal": Family(),
    "target moved": Family(ScenarioSpace(target_shift=WORKSPACE.target_shift)),
    "target turned": Family(ScenarioSpace(target_yaw=WORKSPACE.target_yaw,
                                          target_tilt=WORKSPACE.target_tilt)),
    "desired nearer": Family(ScenarioSpace(distance=(0.35, 0.45))),
    "desired farther": Family(ScenarioSpace(distance=(0.65, 0.8))),
    "desired off-axis": Family(ScenarioSpace(off_axis=WORKSPACE.off_axis, tilt=WORKSPACE.tilt)),
    "desired rolled": Family(ScenarioSpace(roll=WORKSPACE.roll)),
    "wide starts": Family(ScenarioSpace(wide=1.0)),
    "moving target": Family(moving=1.0),
    "noise": Family(noisy=1.0),
    "focal ±5 %": Family(focal=0.05, focal_extremes=True),
    "workspace": Family(WORKSPACE, moving=0.3, noisy=0.25, focal=0.05),
    "large roll": Family(ScenarioSpace(start_roll=(np.radians(60), np.radians(170)))),
    "miscalibrated": Family(WORKSPACE, moving=0.3, noisy=0.25,
                            camera_error=CameraError(0.9, (20.0, 20.0), 3.0)),
    "wrist singularity": Family(ScenarioSpace(target_pitch=(np.radians(-35), np.radians(-5)),
                                              path_q5=0.1), robots=("puma560",)),
    "joint limit": Family(replace(WORKSPACE, wide=0.0, near_limit=0.35)),
}
"""``annvs-bench`` rows: one thing varied at a time, then all of them (the training mix), and
that mix seen by a miscalibrated camera (focal length -10 %, principal point +20 px in u and v,
hand-eye rotation 3°; the laws keep the nominal camera and mount). Last, "wrist singularity":
the target turned about world y by -35° to -5° (at about -20° the goal's wrist bend q5 is 0),
so that |q5*| is up to about 0.6 rad, and only starts (the default envelope) whose straight joint
path to q* comes within 0.1 rad of q5 = 0, in practice crossing it (q5 changes sign): the
servo's way passes near the PUMA's wrist singularity, while start and goal are feasible as
every sample (cond(J) < 40, so neither sits on it); the PUMA's only (``Family.robots``: the
UR5's draws find no such start in 10,000 tries). "joint limit" (any arm): the workspace's
goals (target moved and turned, desired pose nearer, farther, off-axis, rolled) whose q* has a
joint between 0.1 and 0.35 rad inside one of its limits, the default envelope's starts, a still
target: the servo ends near a limit, where the joint margin (``JointLimits``) and a redundant
arm's secondary task act. Measured on 200 seeds, the joint nearest its limit: the UR5's wrist 3
(±2π) in 148, the Panda's joint 5 in 84 and its elbow (joint 4, -3.07..-0.07) in 38, the PUMA's
wrist joints 4 to 6 in 170."""


def family_refusal(families: list[str], robot: str) -> str:
    """Why the first of ``families`` without scenarios for the arm ``robot`` has none
    (``Family.robots``); '' if they all have."""
    for family in families:
        if (arms := FAMILIES[family].robots) and robot not in arms:
            return f"{family!r} is a family of {', '.join(arms)} only, not {robot}"
    return ""


def families_for(robot: str) -> list[str]:
    """The names of ``FAMILIES`` with scenarios for the arm ``robot``, in order."""
    return [f for f in FAMILIES if not family_refusal([f], robot)]


def _rotation(rng: np.random.Generator, roll: float, tilt: float) -> np.ndarray:
    """Rz(±roll) · Ry(±tilt) · Rx(±tilt), uniform draws."""
    a, b, c = rng.uniform(-1, 1, 3) * (roll, tilt, tilt)
    return pin.rpy.rpyToMatrix(c, b, a)


def _goal(rng, space: ScenarioSpace, robot: Robot, camera: CentralCamera, points: np.ndarray):
    """A target pose and desired camera pose drawn from ``space``, with q* (or None)."""
    T_target = target_pose_for(robot)
    T_target[:3, 3] += rng.uniform(-1, 1, 3) * space.target_shift
    T_target[:3, :3] = _rotation(rng, space.target_yaw, space.target_tilt) @ T_target[:3, :3]
    if space.target_pitch != (0.0, 0.0):  # drawn only here: the other families' draws unchanged
        pitch = rng.uniform(*space.target_pitch)
        T_target[:3, :3] = pin.rpy.rpyToMatrix(0.0, pitch, 0.0) @ T_target[:3, :3]
    desired = np.eye(4)
    desired[:3, :3] = _rotation(rng, space.roll, space.tilt)
    # the optical centre off-axis and at the distance, whatever the camera's orientation
    desired[:3, 3] = [*(rng.uniform(-1, 1, 2) * space.off_axis), -rng.uniform(*space.distance)]
    T_star = T_target @ desired
    P_world = T_target[:3, :3] @ points + T_target[:3, 3:]
    if not visible_with_margin(camera, P_world, T_star):
        return None
    if space.near_limit > 0:  # drawn only here: the other families' draws unchanged
        q_star = _near_limit_goal(rng, robot, T_star, space.near_limit)
        if q_star is None:
            return None
    else:
        q_star, ok = ikine_LM(robot, T_star, goal_seed(robot))
        if not (ok and feasible(robot, q_star)):
            return None
    return T_target, desired, q_star, P_world


def _near_limit_goal(rng, robot: Robot, T_star: np.ndarray, near: float) -> np.ndarray | None:
    """A feasible q at the camera pose ``T_star`` with a joint less than ``near`` (rad) inside a
    limit, or None: the IK from the goal seed with one joint set m inside one of its limits
    (m drawn in ``LIMIT_MARGIN``..``near``), for each joint and limit; one of those solutions
    at random. A 6-joint arm reaches its other IK branches so (the UR5's and PUMA's joints of
    more than 2π turn by 2π), a redundant one moves along its self-motion."""
    m, found = rng.uniform(LIMIT_MARGIN, near), []
    for j, limit in np.ndindex(robot.n, 2):
        seed = goal_seed(robot).copy()
        seed[j] = robot.qlim[limit, j] + (m if limit == 0 else -m)
        q, ok = ikine_LM(robot, T_star, seed)
        if ok and feasible(robot, q) and not within_limits(robot, q, near):
            found.append(q)
    return found[rng.integers(len(found))] if found else None


def sample_scenario(
    seed: int, space: ScenarioSpace = WORKSPACE, robot: Robot | None = None,
    camera: CentralCamera | None = None, target: Target = BOX,
) -> Scenario:
    """A feasible scenario drawn from ``space`` (module docstring) for ``target``, deterministic
    for ``seed``."""
    robot, camera = robot or Puma560(), camera or CentralCamera()
    camera = camera.miscalibrated(1.0 + MAX_FOCAL_ERROR)  # in view for every focal error too
    rng = np.random.default_rng([seed, 11])
    points = target.points()
    for _ in range(200):
        goal = _goal(rng, space, robot, camera, points)
        if goal is None:
            continue
        T_target, desired, q_star, P_world = goal
        T_star = T_target @ desired
        max_angle, max_shift = space.wide_start if rng.uniform() < space.wide else space.start
        for _ in range(200):
            axis = rng.normal(size=3)
            offset = np.eye(4)
            offset[:3, :3] = pin.exp3(axis / np.linalg.norm(axis) * rng.uniform(0, max_angle))
            if space.start_roll[1] > 0:  # drawn only here: the other families' draws unchanged
                roll = rng.uniform(*space.start_roll) * rng.choice([-1.0, 1.0])
                offset[:3, :3] = pin.exp3(np.array([0.0, 0.0, roll])) @ offset[:3, :3]
            offset[:3, 3] = rng.uniform(-max_shift, max_shift, 3)
            if not visible_with_margin(camera, P_world, T_star @ offset):
                continue
            q0, ok = _start(robot, T_star, q_star, offset)
            if ok and space.path_q5 > 0:  # no draw: the other families' draws unchanged
                ok = path_min_abs_q5(q0, q_star) < space.path_q5
            if ok:
                return Scenario(T_target, desired, q0, q_star, target, seed)
    raise RuntimeError(f"sample_scenario: no feasible scenario found for seed {seed}")


def path_min_abs_q5(q0: np.ndarray, q_star: np.ndarray) -> float:
    """min |q5| (rad; the PUMA's wrist bend, joint 5, singular at 0) on the straight joint
    path q0 → q*: 0 if q5 changes sign on it, else the smaller end."""
    a, b = float(q0[4]), float(q_star[4])
    return 0.0 if a * b <= 0 else min(abs(a), abs(b))


@dataclass(frozen=True)
class Conditions:
    """One episode's conditions: the target's motion, pixel noise σ (px), true focal length over
    the assumed one."""

    motion: TargetMotion
    kind: str  # static | linear | circular
    noise_px: float
    focal_scale: float
    pp_offset: tuple[float, float] = (0.0, 0.0)  # true principal point minus the assumed, px


def goal_path_feasible(motion: TargetMotion, scenario: Scenario, robot: Robot,
                       horizon: float = MOVING_HORIZON) -> bool:
    """Whether the goal (the desired camera pose on the target, moving with it) stays reachable
    over ``horizon`` s: ``ikine_LM`` every ``PATH_STEP`` s from the previous solution, inside the
    joint limits (margin 0.1 rad), cond(J) < 40. The view at the goal is the static goal's."""
    q = scenario.q_star
    for t in np.arange(PATH_STEP, horizon + 1e-9, PATH_STEP):
        q, ok = ikine_LM(robot, motion.pose(float(t)) @ scenario.desired_pose, q)
        if not (ok and feasible(robot, q)):
            return False
    return True


def episode_conditions(seed: int, family: Family, scenario: Scenario,
                       robot: Robot | None = None) -> Conditions:
    """Per-seed conditions of ``family``: a linear or circular target motion at 1 to 10 cm/s
    (paper Fig. 1; circle radius 5 to 15 cm) on a share ``family.moving`` of the seeds, redrawn
    until its goal path is feasible (``goal_path_feasible``), σ = 0.5 px noise on a share
    ``family.noisy``, the focal length off by up to ± ``family.focal`` (exactly ± with
    ``family.focal_extremes``), times the ``family.camera_error``'s, whose principal point
    offset they take too (``robot``: the true arm, ``CameraError.world``)."""
    rng = np.random.default_rng([seed, 1])
    moving, noisy = rng.uniform() < family.moving, rng.uniform() < family.noisy
    u = rng.uniform(-1, 1)
    focal = family.camera_error.focal_scale * (
        1.0 + family.focal * (np.sign(u) if family.focal_extremes else u))
    noise, pp = 0.5 if noisy else 0.0, family.camera_error.pp_offset
    if not moving:
        return Conditions(TargetMotion(scenario.target_pose), "static", noise, float(focal), pp)
    robot = robot or Puma560()
    for _ in range(100):
        kind = str(rng.choice(["linear", "circular"]))
        speed, direction = rng.uniform(0.01, 0.1), rng.normal(size=3)
        radius = rng.uniform(0.05, 0.15)
        motion = TargetMotion(scenario.target_pose, kind, speed, direction, radius)
        if goal_path_feasible(motion, scenario, robot):
            return Conditions(motion, kind, noise, float(focal), pp)
    raise RuntimeError(f"episode_conditions: no feasible target motion for seed {seed}")
