"""Closed-loop episodes without ROS: the Jacobian-inverse law on the PUMA 560 and a free camera."""

import numpy as np
import pinocchio as pin
import pytest

from annvs_controller.laws import JacobianLaw
from annvs_scenarios.episodes import (
    pose_error,
    position_error_mm,
    run_episode,
    run_free_camera,
    scenario_scene,
)
from annvs_scenarios.scenarios import default_scenario, random_scenario
from annvs_sim.simulator import Simulator
from annvs_vision.camera import CentralCamera


def test_jacobian_law_converges_on_default_scenario(robot, camera):
    res = run_episode(default_scenario(robot), JacobianLaw(robot, camera, gain=2.0))
    assert res.converged, res
    assert res.final_error_px < 0.5
    assert res.pose_error_mm < 1.0 and res.pose_error_deg < 0.1
    assert np.all(np.abs(res.qd_cmd) <= 1.0 + 1e-12)  # saturation held throughout


def test_episode_is_deterministic_for_a_seed(robot, camera):
    s = random_scenario(7, robot, camera)
    a, b, c = (run_episode(s, JacobianLaw(robot, camera), scenario_scene(s, noise_px=0.5,
                                                                         seed=seed), max_time=1.0)
               for seed in (3, 3, 4))
    np.testing.assert_array_equal(a.qd_cmd, b.qd_cmd)
    assert not np.array_equal(a.qd_cmd, c.qd_cmd)  # the noise really is drawn from the seed


def test_jacobian_law_converges_on_95_percent_of_50_envelope_starts(robot, camera):
    sim = Simulator(robot)
    results = [run_episode(random_scenario(seed, robot, camera), JacobianLaw(robot, camera),
                           sim=sim) for seed in range(50)]
    converged = sum(r.converged for r in results)
    assert converged >= 48, [(i, r.reason) for i, r in enumerate(results) if not r.converged]


def test_envelope_starts_stay_within_the_envelope(robot, camera):
    base = default_scenario(robot)
    for seed in range(10):
        s = random_scenario(seed, robot, camera)
        mm, deg = pose_error(robot.fkine(s.q0, "camera_optical"), base.desired_camera_pose)
        assert deg <= 30.0 + 1e-6 and mm <= 150 * np.sqrt(3) + 1e-6
        assert np.all(s.q0 > robot.qlim[0]) and np.all(s.q0 < robot.qlim[1])


def _book_example():
    """RVC (Corke), IBVS example: a 0.5 m square of 4 points at z = 3 m, camera from
    SE3(1, 1, -3)·Rz(0.6), desired p* = 200·[±1, ±1] + pp (a 400 px square)."""
    camera = CentralCamera()
    P = np.array([[-0.25, 0.25, 0.25, -0.25], [-0.25, -0.25, 0.25, 0.25], [3.0, 3.0, 3.0, 3.0]])
    T0 = (pin.SE3(np.eye(3), np.array([1.0, 1.0, -3.0]))
          * pin.SE3(pin.utils.rotate("z", 0.6), np.zeros(3))).homogeneous
    T_star = np.eye(4)
    T_star[2, 3] = 2.0  # 1 m from the square: 800 px · 0.5 m / 1 m = 400 px, centred
    return camera, P, T0, T_star


def test_free_camera_reaches_the_pose_of_the_book_example():
    camera, P, T0, T_star = _book_example()
    ok, steps, errors, T = run_free_camera(camera, P, T0, T_star, gain=0.08, max_steps=400)
    assert ok, errors[-5:]
    mm, deg = pose_error(T, T_star)
    assert mm < 5.0 and deg < 0.5


def test_error_falls_monotonically_for_a_small_gain():
    camera, P, T0, T_star = _book_example()
    _, _, errors, _ = run_free_camera(camera, P, T0, T_star, gain=0.02, max_steps=60)
    assert np.all(np.diff(errors) < 0)


def test_position_error_is_pose_errors_position_part():
    rng = np.random.default_rng(4)
    for _ in range(50):
        T, T_star = (pin.exp6(pin.Motion(rng.normal(size=6))).homogeneous for _ in range(2))
        assert position_error_mm(T, T_star) == pytest.approx(pose_error(T, T_star)[0], rel=1e-12)
