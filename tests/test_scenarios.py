"""The workspace distribution: every family's samples are feasible and inside their ranges."""

import numpy as np
import pinocchio as pin
import pytest

from annvs_controller.scenarios import (
    FAMILIES,
    TARGET_POSE,
    WORKSPACE,
    sample_scenario,
    visible_with_margin,
)
from annvs_msgs_py.topics import CAMERA_FRAME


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
