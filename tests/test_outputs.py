"""The command interfaces' ROS-free parts: a forward command's joint order and the
joint_trajectory stream's points."""

import numpy as np
import pytest

from annvs_controller.outputs import HORIZON_PERIODS, RESYNC, TrajectoryStream
from annvs_msgs_py.defaults import FRAME_DT
from annvs_msgs_py.topics import joint_indices


def test_a_commands_joints_are_a_permutation_of_the_robots():
    servo = ("j1", "j2", "j3")
    assert joint_indices(servo, servo) == [0, 1, 2]
    assert joint_indices(["j3", "j1", "j2"], servo) == [2, 0, 1]
    for bad in (["j1", "j2"], ["j1", "j2", "x"], ["j1", "j1", "j2", "j3"]):
        with pytest.raises(ValueError, match="in any order"):
            joint_indices(bad, servo)


def test_points_advance_from_the_last_commanded_position_not_the_measured_one():
    stream, qd = TrajectoryStream(), np.array([1.0, -0.5])
    p, v, T, resynced = stream.point(np.zeros(2), qd, 0.0)
    assert pytest.approx(HORIZON_PERIODS * FRAME_DT) == T and not resynced
    np.testing.assert_allclose(p, qd * T)
    np.testing.assert_array_equal(v, qd)
    lagging = np.array([0.005, 0.0])  # the measured arm a little behind: not used
    p, _, T, _ = stream.point(lagging, qd, FRAME_DT)
    np.testing.assert_allclose(p, qd * FRAME_DT + qd * T)
    p, v, _, _ = stream.point(lagging, np.zeros(2), 2 * FRAME_DT)  # a stop: where it was sent
    np.testing.assert_allclose(p, 2 * qd * FRAME_DT)
    assert not v.any()
    p, _, _, resynced = stream.point(np.array([RESYNC + 1.0, 0.0]), np.zeros(2), 3 * FRAME_DT)
    assert resynced  # a blocked arm: start again at the measured q
    np.testing.assert_allclose(p, [RESYNC + 1.0, 0.0])
