"""The workspace distribution: every family's samples are feasible and inside their ranges, for
the PUMA and for the arms of example-robot-data."""

import hashlib

import numpy as np
import pinocchio as pin
import pytest

from annvs_msgs_py.topics import CAMERA_FRAME
from annvs_scenarios.scenarios import (
    FAMILIES,
    MOVING_HORIZON,
    TARGET_POSE,
    WORKSPACE,
    CameraError,
    default_scenario,
    episode_conditions,
    ikine_LM,
    path_min_abs_q5,
    random_scenario,
    robot_name,
    robot_named,
    sample_scenario,
    target_pose_for,
    visible_with_margin,
)


def assert_feasible(s, robot, camera) -> None:
    """Start and goal inside the limits (0.1 rad), cond(J) < 40, every point in view through
    the episodes' focal errors; q* at the desired camera pose."""
    P = s.target_pose[:3, :3] @ s.points + s.target_pose[:3, 3:]
    for q in (s.q0, s.q_star):
        assert q.shape == (robot.n,)
        assert np.all(q > robot.qlim[0] + 0.1) and np.all(q < robot.qlim[1] - 0.1)
        assert np.linalg.cond(robot.jacobe(q, CAMERA_FRAME)) < 40
        for focal in (0.95, 1.0, 1.05):  # the episodes' focal errors too
            assert visible_with_margin(camera.miscalibrated(focal), P,
                                       robot.fkine(q, CAMERA_FRAME))
    np.testing.assert_allclose(robot.fkine(s.q_star, CAMERA_FRAME), s.desired_camera_pose,
                               atol=1e-8)


@pytest.mark.parametrize("family", list(FAMILIES))
def test_family_samples_are_feasible(family, robot, camera):
    for seed in range(8):
        assert_feasible(sample_scenario(seed, FAMILIES[family].space, robot, camera), robot,
                        camera)


ARM_FAMILIES = ["nominal", "workspace", "large roll", "joint limit", "miscalibrated"]


@pytest.mark.parametrize("name", ["ur5", "panda", "xarm7"])
def test_the_families_place_any_arm(name, camera):
    """Another arm's samples: feasible, the target about its own placement by the families'
    ranges, as the PUMA's about TARGET_POSE; its default and envelope scenarios too."""
    arm = robot_named(name)
    assert robot_name(arm) == name
    target = target_pose_for(arm)
    for family in ARM_FAMILIES:
        f = FAMILIES[family]
        world, world_camera = f.camera_error.world(arm, camera)
        for seed in range(4):
            s = sample_scenario(seed, f.space, world, world_camera)
            assert_feasible(s, world, world_camera)
            shift = np.abs(s.target_pose[:3, 3] - target[:3, 3])
            assert np.all(shift <= np.array(f.space.target_shift) + 1e-12)
            episode_conditions(seed, f, s, world)
    assert_feasible(default_scenario(arm), arm, camera)
    assert_feasible(random_scenario(0, arm, camera), arm, camera)


def test_a_miscalibrated_world_turns_the_same_arms_camera(camera):
    arm = robot_named("ur5")
    true, _ = CameraError(mount_deg=3.0).world(arm, camera)
    assert type(true) is type(arm) and robot_name(true) == "ur5"
    q = np.random.default_rng(0).uniform(*arm.qlim)
    turn = np.linalg.inv(arm.fkine(q, CAMERA_FRAME)) @ true.fkine(q, CAMERA_FRAME)
    np.testing.assert_allclose(turn[:3, 3], 0.0, atol=1e-12)
    np.testing.assert_allclose(pin.log3(turn[:3, :3]), [np.radians(3.0), 0.0, 0.0], atol=1e-12)


def test_an_arm_without_a_placement_is_refused_by_name():
    described = robot_named("ur5")
    described = type(described).from_description(described.urdf())  # its tip is the flange
    with pytest.raises(ValueError, match="no scenarios, expected one of puma560, ur5"):
        default_scenario(described)


@pytest.mark.parametrize("name", ["puma560", "ur5", "panda"])
def test_joint_limit_goals_have_a_joint_near_its_limit(name, camera):
    """Every goal of the "joint limit" family has a joint 0.1..0.35 rad inside a limit (the
    start the default envelope, a still target); over the seeds several joints do."""
    arm, family = robot_named(name), FAMILIES["joint limit"]
    joints = set()
    for seed in range(8):
        s = sample_scenario(seed, family.space, arm, camera)
        margin = np.minimum(s.q_star - arm.qlim[0], arm.qlim[1] - s.q_star)
        assert 0.1 < margin.min() < 0.35
        joints.add(int(np.argmin(margin)))
        assert episode_conditions(seed, family, s, arm).kind == "static"
    assert len(joints) >= 2


def test_the_pumas_scenarios_are_the_same_bits_as_before_any_arm(robot, camera):
    """30 seeds of three families, q0, q*, target and desired poses, bit for bit as main drew
    them before scenarios took any arm (and before the "joint limit" family)."""
    h = hashlib.sha256()
    for family in ("nominal", "workspace", "large roll"):
        for seed in range(30):
            s = sample_scenario(seed, FAMILIES[family].space, robot, camera)
            for a in (s.q0, s.q_star, s.target_pose, s.desired_pose):
                h.update(np.ascontiguousarray(a, np.float64).tobytes())
    assert h.hexdigest() == "52607cd0e4a841ce8fadb525486b578012f9bfad68c37d6fb51bdd279ef5d64c"


def test_workspace_samples_cover_the_ranges(robot, camera):
    shifts, yaws, dists, rolls = [], [], [], []
    for seed in range(60):
        s = sample_scenario(seed, WORKSPACE, robot, camera)
        shifts.append(s.target_pose[:3, 3] - TARGET_POSE[:3, 3])
        R = TARGET_POSE[:3, :3].T @ s.target_pose[:3, :3]
        yaws.append(pin.rpy.matrixToRpy(s.target_pose[:3, :3] @ TARGET_POSE[:3, :3].T)[2])
        assert np.degrees(np.linalg.norm(pin.log3(R))) < 40  # ±30° yaw, ±15° tilts at most
        dists.append(-s.desired_pose[2, 3])
        rolls.append(pin.rpy.matrixToRpy(s.desired_pose[:3, :3])[2])
    shifts = np.abs(np.array(shifts))
    assert np.all(shifts <= np.array(WORKSPACE.target_shift) + 1e-12)
    assert np.all(shifts.max(0) > 0.6 * np.array(WORKSPACE.target_shift))
    assert 0.35 <= min(dists) < 0.45 and 0.7 < max(dists) <= 0.8
    assert np.degrees(np.abs(yaws)).max() > 15 and np.degrees(np.abs(rolls)).max() > 25


def test_samples_are_deterministic_per_seed(robot, camera):
    a, b = (sample_scenario(3, WORKSPACE, robot, camera) for _ in range(2))
    np.testing.assert_array_equal(a.q0, b.q0)
    np.testing.assert_array_equal(a.target_pose, b.target_pose)
    assert not np.allclose(sample_scenario(4, WORKSPACE, robot, camera).q0, a.q0)


def test_a_moving_targets_goal_stays_reachable_for_the_whole_run(robot, camera):
    """Each moving seed's goal (the desired pose riding on the target) is reachable inside the
    limits along the run, checked on a coarser grid from the static goal; still seeds do not
    move."""
    family = FAMILIES["moving target"]
    redrawn = 0
    for seed in range(12):
        s = sample_scenario(seed, family.space, robot, camera)
        c = episode_conditions(seed, family, s, robot)
        assert c.kind in ("linear", "circular") and 0.01 <= c.motion.speed <= 0.1
        q = s.q_star
        for t in (1.5, 3.0, 4.5, MOVING_HORIZON):
            q, ok = ikine_LM(robot, c.motion.pose(t) @ s.desired_pose, q)
            assert ok and np.all(q > robot.qlim[0] + 0.1) and np.all(q < robot.qlim[1] - 0.1)
        first = np.random.default_rng([seed, 1])
        first.uniform(size=3)
        first.choice(2)
        redrawn += not np.isclose(first.uniform(0.01, 0.1), c.motion.speed)
    assert redrawn < 12  # most seeds keep their first draw
    still = episode_conditions(0, FAMILIES["nominal"], sample_scenario(0, WORKSPACE, robot, camera))
    assert still.kind == "static" and still.motion.speed == 0.0


# q0 and q* of a few seeds as main drew them before the "wrist singularity" family's options
GOLDEN = {
    ("nominal", 0): ([0.25346941460350414, -1.1008019891652867, 0.5526506493168807,
                      -0.7251013202845785, -1.2299604805698703, -1.0703829291338882],
                     [8.333420150144458e-05, -0.9160578027172541, 0.06886476877251385,
                      -0.0001258654889738916, -0.7236032967804773, -1.5707020000638208]),
    ("workspace", 1): ([-0.06271598399397725, -0.7575800755871918, 0.5541591616585865,
                        0.3375275144432409, -1.3924863011767483, -1.5343749479906132],
                       [-0.30423536741450435, -1.1089365463263272, 0.7846990220273715,
                        0.6413921923838507, -1.3000613696663466, -1.6522777975676493]),
    ("large roll", 2): ([-0.09032229724018534, -0.9416214283920067, 0.303627666987127,
                         -0.08374941887508655, -1.0581102411016778, 1.1574469651116353],
                        [8.333420150144458e-05, -0.9160578027172541, 0.06886476877251385,
                         -0.0001258654889738916, -0.7236032967804773, -1.5707020000638208]),
    ("target turned", 3): ([-0.3949123208245036, -0.9493408272432609, 0.08653057855296255,
                            0.9939519136429241, -0.7648953904309701, -2.2891146781744673],
                           [-0.1800560032417773, -0.9109102492693677, -0.20079609471149412,
                            1.0575062787692275, -0.4756884752915563, -2.4954242636099035]),
}


@pytest.mark.parametrize("family, seed", list(GOLDEN))
def test_the_other_families_draw_as_before_the_wrist_singularity_options(family, seed, robot,
                                                                         camera):
    s = sample_scenario(seed, FAMILIES[family].space, robot, camera)
    q0, q_star = GOLDEN[family, seed]
    np.testing.assert_allclose(s.q0, q0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.q_star, q_star, rtol=0, atol=1e-12)


def test_wrist_singularity_paths_pass_near_q5_zero(robot, camera):
    """Every sample's straight joint path comes within 0.1 rad of q5 = 0 (in practice crosses
    it), while its ends stay off the singularity (the feasibility test above) and the goals
    spread over both wrist bends."""
    space = FAMILIES["wrist singularity"].space
    q5_star, crossing = [], 0
    for seed in range(12):
        s = sample_scenario(seed, space, robot, camera)
        path = s.q0 + np.linspace(0, 1, 101)[:, None] * (s.q_star - s.q0)
        assert np.abs(path[:, 4]).min() < 0.1
        assert path_min_abs_q5(s.q0, s.q_star) == pytest.approx(np.abs(path[:, 4]).min(),
                                                                 abs=0.01)
        assert min(abs(s.q0[4]), abs(s.q_star[4])) > 0.05
        crossing += s.q0[4] * s.q_star[4] < 0
        q5_star.append(s.q_star[4])
    assert crossing >= 9
    assert min(q5_star) < -0.1 and max(q5_star) > 0.1


def test_path_min_abs_q5():
    q = np.zeros(6)
    assert path_min_abs_q5(q + 0.3, q - 0.2) == 0.0
    assert path_min_abs_q5(q + 0.3, q + 0.2) == pytest.approx(0.2)
    assert path_min_abs_q5(q - 0.3, q - 0.5) == pytest.approx(0.3)
