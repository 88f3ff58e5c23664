"""The ros2_control controller models (ROS-free) and the one-publisher rule of their topics."""

from collections import Counter

import numpy as np
import pytest

from annvs_msgs_py import topics
from annvs_sim.commander import CommandError, SolePublisher
from annvs_sim.controllers import (
    P_GAIN,
    ForwardVelocity,
    Trajectory,
    TrajectoryFollower,
)
from annvs_sim.simulator import Simulator

NAMES = topics.JOINT_NAMES
PERIOD = 0.01
Q0 = np.array([0.1, -0.5, 0.3, 0.0, -0.8, 0.2])


def points(rng, n=3):
    return (Q0 + rng.uniform(-0.3, 0.3, (n, 6)), rng.uniform(-0.5, 0.5, (n, 6)),
            0.4 * np.arange(1, n + 1))


def run(model, q, t0, seconds, dt=PERIOD):
    """The model's commands integrated by an ideal velocity-controlled arm; (t, q)."""
    t = t0
    for _ in range(round(seconds / dt)):
        q = q + model.velocity(t, q, np.zeros(6)) * dt
        t += dt
    return t, q


def test_spline_is_exact_at_the_points_and_continuous():
    P, V, T = points(np.random.default_rng(1))
    qd0 = np.full(6, 0.05)
    traj = Trajectory(2.0, Q0, qd0, 2.0, P, V, T)
    np.testing.assert_allclose(traj.sample(2.0), (Q0, qd0), atol=1e-12)  # the state before
    for k, tk in enumerate(2.0 + T):
        np.testing.assert_allclose(traj.sample(tk), (P[k], V[k]), atol=1e-12)
        left, right = traj.sample(tk - 1e-9), traj.sample(tk + 1e-9)
        np.testing.assert_allclose(left, right, atol=1e-7)  # position and velocity
    # the velocity is the position's derivative between the points
    s, h = 2.0 + 0.6, 1e-6
    (p_minus, _), (p_plus, _), (_, v) = traj.sample(s - h), traj.sample(s + h), traj.sample(s)
    np.testing.assert_allclose((p_plus - p_minus) / (2 * h), v, atol=1e-6)


def test_linear_without_velocities():
    P, _, T = points(np.random.default_rng(2), 2)
    traj = Trajectory(0.0, Q0, np.full(6, 0.3), 0.0, P, None, T)
    np.testing.assert_allclose(traj.sample(0.2), ((Q0 + P[0]) / 2, (P[0] - Q0) / 0.4))
    np.testing.assert_allclose(traj.sample(9.0), (P[-1], np.zeros(6)))  # past the end


def test_holds_the_start_then_follows_and_holds_the_last_point():
    model = TrajectoryFollower(Q0, PERIOD, NAMES)
    np.testing.assert_allclose(model.velocity(0.0, Q0 + 0.01, np.zeros(6)), -P_GAIN * 0.01)
    assert not model.commanded and "start" in model.state(0.0)
    P, V, T = points(np.random.default_rng(3))
    V[-1] = 0.0
    model.accept(P, V, T, 0.0, now=1.0)
    t, q = run(model, Q0, 1.0, 0.8)
    assert model.commanded and "following" in model.state(t)
    t, q = run(model, q, t, 2.0)  # 0.8 s past the last point (at 1.0 + 1.2 s)
    np.testing.assert_allclose(q, P[-1], atol=1e-3)
    assert "past the last point" in model.state(t)
    t, q = run(model, q + 0.02, t, 1.0)  # pushed away: pulled back, no timeout
    np.testing.assert_allclose(q, P[-1], atol=1e-5)


def test_the_command_is_the_velocity_ahead_plus_the_position_error():
    P, V, T = points(np.random.default_rng(4))
    model = TrajectoryFollower(Q0, PERIOD, NAMES)
    V[-1] = 0.0
    model.accept(P, V, T, 0.0, now=0.0)
    qd0 = np.full(6, 0.1)
    np.testing.assert_allclose(model.velocity(0.0, Q0, qd0), model.trajectory.sample(PERIOD)[1])
    desired, _ = model.trajectory.sample(0.5)
    _, ahead = model.trajectory.sample(0.5 + PERIOD)
    np.testing.assert_allclose(model.velocity(0.5, Q0, qd0), ahead + P_GAIN * (desired - Q0))


def test_a_nonzero_end_velocity_is_refused_unless_allowed():
    model = TrajectoryFollower(Q0, PERIOD, NAMES)
    point, v = (Q0 + 0.05)[None], np.array([[0.0, 0.1, 0.0, 0.0, 0.0, 0.0]])
    with pytest.raises(CommandError, match="Velocity of last trajectory point of joint joint2 "
                       "is not zero: 0.100000000000000") as err:
        model.accept(point, v, np.array([0.1]), 0.0, now=0.0)
    assert err.value.kind == "refused"
    _, q = run(model, Q0, 0.0, 0.5)
    np.testing.assert_allclose(q, Q0)  # still holding
    model.allow_nonzero_end = True
    model.accept(point, v, np.array([0.1]), 0.0, now=0.5)
    _, q = run(model, Q0, 0.5, 2.0)
    # past the end it keeps commanding v: the arm settles v / p past the point
    np.testing.assert_allclose(q, point[0] + v[0] / P_GAIN, atol=1e-6)


def test_a_new_trajectory_replaces_the_running_one_from_the_measured_state():
    P, V, T = points(np.random.default_rng(5))
    model = TrajectoryFollower(Q0, PERIOD, NAMES)
    V[-1] = 0.0
    model.accept(P, V, T, 0.0, now=0.0)
    t, q = run(model, Q0, 0.0, 0.5)
    q_measured = q + 0.01  # the arm is off the trajectory
    model.accept(P[:1], np.zeros((1, 6)), np.array([0.3]), 0.0, now=t)
    model.velocity(t, q_measured, np.full(6, 0.2))
    traj = model.trajectory
    np.testing.assert_allclose(traj.sample(t), (q_measured, np.full(6, 0.2)))
    assert traj.end == pytest.approx(t + 0.3)
    _, q = run(model, q_measured, t, 1.0)
    np.testing.assert_allclose(q, P[0], atol=1e-3)


def test_stamped_trajectories():
    model = TrajectoryFollower(Q0, PERIOD, NAMES)
    with pytest.raises(CommandError, match="ends in the past"):
        model.accept(Q0[None], None, np.array([0.5]), 10.0, now=11.0)
    model.accept((Q0 + 0.1)[None], None, np.array([0.5]), 12.0, now=11.0)  # starts at 12
    model.velocity(11.0, Q0, np.zeros(6))
    assert model.trajectory.end == 12.5


def test_forward_command_has_no_timeout():
    model = ForwardVelocity()
    np.testing.assert_array_equal(model.velocity(0.0, Q0, np.zeros(6)), 0.0)
    assert not model.commanded and model.state(0.0) == "no command yet"
    qd = np.array([0.1, -0.2, 0.0, 0.3, 0.0, 0.1])
    model.accept(qd)
    np.testing.assert_array_equal(model.velocity(1e6, Q0, np.zeros(6)), qd)
    assert model.commanded


def test_joint_order():
    from annvs_msgs_py.topics import joint_indices

    joints = ["joint2", "joint1", "joint3", "joint4", "joint6", "joint5"]
    values = np.arange(6.0)  # in the order of joints
    np.testing.assert_array_equal(values[joint_indices(NAMES, joints)], [1, 0, 2, 3, 5, 4])
    with pytest.raises(ValueError, match="in any order"):
        joint_indices(NAMES, joints[:5])


def test_sole_publisher_holds_while_contested_and_until_the_next_command():
    count = [1]
    counts = Counter()
    sole = SolePublisher(lambda: count[0], counts, graph_period=0.0)
    assert sole.update() == "" and not sole.held
    sole.admit()
    count[0] = 2
    assert sole.update() == "contested" and sole.held
    with pytest.raises(CommandError, match="2 publishers"):
        sole.admit()
    assert counts["contested"] == 1 and sole.update() == ""
    count[0] = 1
    assert sole.update() == "alone" and sole.held  # held until the next command
    sole.admit()
    sole.held = False  # the caller, once the command is accepted


def test_jtc_model_drives_the_simulator_to_a_point(robot):
    """The model on the Simulator's velocity servo, updated every 10 physics steps (100 Hz) as
    the node does: a one-point trajectory is reached and held."""
    sim = Simulator(robot, q0=Q0)
    model = TrajectoryFollower(sim.q.copy(), 10 * sim.dt, NAMES)
    goal = Q0 + np.array([0.05, -0.05, 0.05, 0.1, -0.1, 0.1])
    model.accept(goal[None], np.zeros((1, 6)), np.array([0.5]), 0.0, sim.t)
    for _ in range(150):
        sim.command(model.velocity(sim.t, sim.q, sim.qd), sim.t)
        sim.step(10)
    np.testing.assert_allclose(sim.q, goal, atol=2e-3)
    assert np.max(np.abs(sim.qd)) < 0.01
