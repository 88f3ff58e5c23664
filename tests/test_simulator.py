"""The ROS-free simulator: passive dynamics, servo tracking, hold, halt, limits, bad input."""

import numpy as np
import pinocchio as pin
import pytest

from annvs_sim.puma560 import Puma560
from annvs_sim.simulator import Q_HOME, Simulator

# near the hanging equilibrium (0, -1.598, -1.515, 0, -0.028, 0): swings stay inside qlim for 1 s
Q_SWING = np.array([0.2, -1.45, -1.35, 0.3, 0.3, 0.2])
QD_SWING = np.array([0.5, -0.3, 0.4, 1.0, -0.8, 1.5])


def energy(sim: Simulator, data: pin.Data) -> float:
    """Kinetic (links + rotors, via the armature) plus potential energy, J."""
    M = sim.robot.inertia(sim.q)
    return 0.5 * sim.qd @ M @ sim.qd + pin.computePotentialEnergy(sim.model, data, sim.q)


def test_energy_is_conserved_without_friction_or_torque():
    sim = Simulator(q0=Q_SWING, friction=False, servo=False)
    sim.qd[:] = QD_SWING
    data = sim.model.createData()
    E0, E, kinetic = energy(sim, data), [], []
    lo, hi = sim.robot.qlim
    for _ in range(1000):  # 1 s at 1 kHz
        sim.step()
        assert np.all(sim.q > lo) and np.all(sim.q < hi)  # no hard stop took energy away
        E.append(energy(sim, data))
        kinetic.append(0.5 * sim.qd @ sim.robot.inertia(sim.q) @ sim.qd)
    kinetic = np.array(kinetic)
    assert kinetic.max() - kinetic.min() > 0.5  # J: energy really moved between forms
    # semi-implicit Euler at 1 kHz: |E - E0| within 0.5 % of the peak kinetic energy
    assert np.max(np.abs(np.array(E) - E0)) < 5e-3 * kinetic.max()


def test_zero_torque_arm_falls_under_gravity():
    sim = Simulator(q0=Q_HOME, servo=False)
    sim.advance(0.05)
    g = sim.robot.gravload(Q_HOME)
    # starting from rest, joints accelerate against their gravity load: qdd = -M^-1 g
    expected = -np.linalg.solve(sim.robot.inertia(Q_HOME), g)
    assert np.sign(sim.qd[1]) == np.sign(expected[1]) and abs(sim.qd[1]) > 0.05


@pytest.mark.parametrize("q0", [Q_HOME, np.array([0.5, 0.8, -0.5, 1.0, 1.2, -2.0])])
def test_servo_holds_against_gravity(q0):
    sim = Simulator(q0=q0)
    sim.advance(2.0)
    assert np.max(np.abs(sim.q - q0)) < 1e-4
    assert np.abs(sim.tau[1]) > 10  # it really is holding a gravity load (N m)


def test_velocity_step_is_tracked_to_95_percent_within_50_ms():
    sim = Simulator()
    cmd = np.array([0.5, -0.5, 0.5, -0.5, 1.0, -1.0])
    for _ in range(50):  # a fresh command every ms, as a fast controller would
        sim.command(cmd)
        sim.step()
    assert np.all(np.abs(sim.qd - cmd) <= 0.05 * np.abs(cmd)), sim.qd / cmd


def test_commands_are_scaled_as_a_whole_to_the_speed_limits():
    sim = Simulator()
    cmd = np.array([100.0, -50.0, 20.0, 10.0, -5.0, 1.0])
    peak = np.zeros(6)
    for _ in range(30):
        sim.command(cmd)
        sim.step(10)
        peak = np.maximum(peak, np.abs(sim.qd))
    qd_max = sim.robot.qd_max
    expected = cmd * qd_max[0] / 100.0  # joint 1 is the binding one; the direction is kept
    np.testing.assert_allclose(sim.qd_cmd, expected)
    # torque saturation scales the whole acceleration demand: no joint overshoots its limit
    assert np.all(peak <= 1.001 * qd_max)
    np.testing.assert_allclose(sim.qd, expected, rtol=1e-3, atol=1e-3)


def test_halts_when_commands_stop_then_holds_position():
    sim = Simulator(command_timeout=0.1)
    sim.command(np.full(6, 0.4))
    sim.advance(0.09)
    assert np.all(sim.qd > 0.35)
    sim.advance(0.11)  # 0.2 s after the command: timeout 0.1 s + 0.02 s ramp + settling
    assert not sim.commanded
    assert np.max(np.abs(sim.qd)) < 5e-3
    q_stop = sim.q.copy()
    sim.advance(1.0)
    assert np.max(np.abs(sim.q - q_stop)) < 1e-3


def test_stale_stamped_command_is_ignored():
    sim = Simulator(command_timeout=0.1)
    sim.advance(0.5)
    sim.command(np.full(6, 0.4), t=sim.t - 0.2)  # issued 0.2 s ago: already stale
    sim.advance(0.05)
    assert np.max(np.abs(sim.qd)) < 1e-6


def test_joint_limits_are_never_exceeded():
    robot = Puma560()
    lo, hi = robot.qlim
    for servo in (True, False):  # driven into the stops at full speed / falling freely
        sim = Simulator(robot, servo=servo)
        signs = np.array([1, -1, 1, -1, 1, -1])
        for k in range(300):
            if servo:  # full speed one way for 1.5 s, then the other way
                sim.command(signs * robot.qd_max * (-1) ** (k // 150))
            sim.step(10)
            assert np.all(np.isfinite(sim.q)) and np.all(np.isfinite(sim.qd))
            assert np.all(sim.q >= lo) and np.all(sim.q <= hi)
            assert np.all(np.abs(sim.tau) <= robot.tau_max)
        if servo:
            assert np.any(np.isclose(sim.q, lo) | np.isclose(sim.q, hi))  # a stop was reached


def test_bad_commands_raise_and_leave_the_target_alone():
    sim = Simulator()
    sim.command(np.full(6, 0.1))
    for bad in (np.zeros(5), np.zeros(7), [0, 0, np.nan, 0, 0, 0], [np.inf, 0, 0, 0, 0, 0]):
        with pytest.raises(ValueError, match="qd_cmd"):
            sim.command(bad)
    np.testing.assert_array_equal(sim.qd_cmd, np.full(6, 0.1))


def test_bad_construction_raises():
    with pytest.raises(ValueError, match="q0"):
        Simulator(q0=Puma560().qn)  # qn's elbow (pi) is outside the Toolbox qlim (+-135 deg)
    with pytest.raises(ValueError, match="dt"):
        Simulator(dt=0.0)
    with pytest.raises(ValueError, match="command_timeout"):
        Simulator(command_timeout=float("nan"))
    with pytest.raises(ValueError, match="too long for the servo"):
        Simulator(dt=0.01)


def test_reset_returns_to_rest():
    sim = Simulator()
    q_view = sim.q
    sim.command(np.full(6, 0.3))
    sim.advance(0.05)
    t = sim.t
    sim.reset()
    assert q_view is sim.q  # state arrays are updated in place
    np.testing.assert_array_equal(sim.q, Q_HOME)
    assert not sim.qd.any() and not sim.commanded and sim.t == t
    q = np.array([0.1, 0.2, -1.0, 0.3, -0.4, 0.5])
    sim.reset(q)
    sim.advance(0.1)
    assert np.max(np.abs(sim.q - q)) < 1e-4


def test_camera_pose_is_forward_kinematics_of_the_camera_frame():
    mount = pin.SE3(pin.utils.rotate("z", np.pi / 2), np.array([0, 0, 0.05])).homogeneous
    sim = Simulator(Puma560(camera_mount=mount))
    sim.command(np.full(6, 0.2))
    sim.advance(0.05)
    np.testing.assert_allclose(sim.camera_pose(), sim.robot.fkine(sim.q) @ mount, atol=1e-12)
    assert sim.camera_pose()[2, 2] < -0.9  # default start: looking down


def test_plant_friction_is_the_model_friction():
    sim = Simulator(servo=False, coulomb_velocity=0.02)
    sim.qd[:] = [0.5, -0.01, 0.015, -2.0, 0.0, 0.004]
    qd = sim.qd.copy()
    sim.step()
    M = sim.robot.inertia(Q_HOME)
    tau_f = M @ sim.qdd + sim.robot.rne(Q_HOME, qd, np.zeros(6), friction=False)
    np.testing.assert_allclose(tau_f, sim.robot.friction(qd, 0.02), atol=1e-9)
