"""The workspace distribution: every family's samples are feasible and inside their ranges."""

import numpy as np
import pinocchio as pin
import pytest

from annvs_msgs_py.topics import CAMERA_FRAME
from annvs_scenarios.scenarios import (
    FAMILIES,
    MOVING_HORIZON,
    TARGET_POSE,
    WORKSPACE,
    episode_conditions,
    ikine_LM,
    sample_scenario,
    visible_with_margin,
)


@pytest.mark.parametrize("family", list(FAMILIES))
def test_family_samples_are_feasible(family, robot, camera):
    for seed in range(8):
        s = sample_scenario(seed, FAMILIES[family].space, robot, camera)
        P = s.target_pose[:3, :3] @ s.points + s.target_pose[:3, 3:]
        for q in (s.q0, s.q_star):
            assert np.all(q > robot.qlim[0] + 0.1) and np.all(q < robot.qlim[1] - 0.1)
            assert np.linalg.cond(robot.jacobe(q, CAMERA_FRAME)) < 40
            for focal in (0.95, 1.0, 1.05):  # the episodes' focal errors too
                assert visible_with_margin(camera.miscalibrated(focal), P,
                                           robot.fkine(q, CAMERA_FRAME))
        np.testing.assert_allclose(robot.fkine(s.q_star, CAMERA_FRAME), s.desired_camera_pose,
                                   atol=1e-8)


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
