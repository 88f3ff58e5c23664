"""``annvs-sim`` on ros2_control's command topics: a forward command holds without a timeout, a
second publisher holds the arm, a trajectory ending in motion is refused unless allowed."""

import numpy as np
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from annvs_msgs_py import convert, qos, topics


def start_sim(ros, interface: str, **params):
    proc = ros.spawn("annvs-sim", {"publish_rate": 250.0, "command_interface": interface,
                                   **params})
    states = ros.collect(JointState, topics.JOINT_STATES)
    msg_type = Float64MultiArray if interface == "forward_velocity" else JointTrajectory
    pub = ros.node.create_publisher(msg_type, topics.COMMAND_TOPICS[interface], qos.STREAM)
    assert ros.spin_until(lambda: len(states) > 5 and pub.get_subscription_count() > 0, 20), (
        proc.log.read_text())
    return proc, states, pub


def since(states, t0):
    """(sim times, positions, velocities) of the joint states stamped after t0."""
    rows = [(convert.from_stamp(m.header.stamp), m.position, m.velocity) for m in states]
    rows = [r for r in rows if r[0] > t0]
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), \
        np.array([r[2] for r in rows])


def now(states) -> float:
    return convert.from_stamp(states[-1].header.stamp)


def test_forward_command_holds_without_timeout_and_a_second_publisher_holds_the_arm(ros):
    joints = ["joint2", "joint1", "joint3", "joint4", "joint5", "joint6"]
    proc, states, pub = start_sim(ros, "forward_velocity", joints=joints)
    qd = np.array([0.1, -0.1, 0.1, -0.15, 0.15, -0.15])  # in the sim's joint order
    pub.publish(convert.to_forward_command(qd[[1, 0, 2, 3, 4, 5]]))  # in the order of joints
    ros.spin_for(0.2)
    t0 = now(states)
    ros.spin_for(1.0)
    t, _, v = since(states, t0)
    assert t[-1] - t0 > 0.5  # well past the 0.1 s command_timeout of joint_command
    np.testing.assert_allclose(np.median(v, axis=0), qd, atol=0.01)
    np.testing.assert_allclose(v[-1], qd, atol=0.02)

    second = ros.node.create_publisher(Float64MultiArray, pub.topic_name, qos.STREAM)
    ros.spin_for(1.5)  # discovery and the sim's graph look-up (every 0.5 s)
    t0 = now(states)
    ros.spin_for(0.5)
    _, q, v = since(states, t0)
    assert np.max(np.abs(v)) < 0.01, "a second publisher must hold the arm"
    pub.publish(convert.to_forward_command(qd))  # ignored while contested
    ros.node.destroy_publisher(second)
    ros.spin_for(1.5)
    t0 = now(states)
    ros.spin_for(0.5)
    _, q2, v = since(states, t0)
    assert np.max(np.abs(v)) < 0.01, "held until the next command"
    np.testing.assert_allclose(q2[-1], q[0], atol=2e-3)
    pub.publish(convert.to_forward_command(-qd))
    ros.spin_for(0.5)
    np.testing.assert_allclose(states[-1].velocity, -qd[[1, 0, 2, 3, 4, 5]], atol=0.02)
    log = proc.log.read_text()
    assert "a second publisher appeared" in log and "one publisher left" in log, log
    assert "command rejected (contested)" in log, log
    assert proc.poll() is None


def test_trajectory_ending_in_motion_is_refused_unless_allowed(ros):
    proc, states, pub = start_sim(ros, "joint_trajectory")
    q0 = np.array(states[-1].position)
    goal, v = q0 + np.array([0.05, -0.05, 0.05, 0.1, -0.1, 0.1]), np.full(6, 0.02)
    names = list(reversed(topics.JOINT_NAMES))  # any order
    msg = convert.to_joint_trajectory(names, goal[::-1], v[::-1], 0.5)
    pub.publish(msg)
    ros.spin_for(1.0)
    np.testing.assert_allclose(states[-1].position, q0, atol=1e-3)  # refused: the arm stays
    assert "Velocity of last trajectory point of joint" in proc.log.read_text()

    client = AsyncParameterClient(ros.node, "/annvs_sim")
    assert client.wait_for_services(timeout_sec=20.0)
    future = client.set_parameters([Parameter("allow_nonzero_velocity_at_trajectory_end",
                                              value=True)])
    assert ros.spin_until(future.done, 10.0)
    assert future.result().results[0].successful
    pub.publish(msg)
    ros.spin_for(1.5)
    # past the end the JTC keeps commanding v: the arm holds v / p (0.002 rad) past the goal
    np.testing.assert_allclose(states[-1].position, goal, atol=5e-3)
    assert np.max(np.abs(states[-1].velocity)) < 0.01
    assert proc.poll() is None


def test_the_sim_runs_any_arm_from_its_urdf(ros):
    """robot:=ur5: joint states named as its URDF, a robot_description that reads back as the
    same arm with its camera, and a forward command in its joints' order moves it."""
    from std_msgs.msg import String

    from annvs_sim.arm import Arm

    descriptions = ros.collect(String, topics.ROBOT_DESCRIPTION, qos.LATCHED)
    proc, states, pub = start_sim(ros, "forward_velocity", robot="ur5")
    assert ros.spin_until(lambda: descriptions, 10)
    arm = Arm.from_description(descriptions[-1].data)
    assert list(states[-1].name) == list(arm.joint_names) == list(Arm.named("ur5").joint_names)
    qd = np.array([0.2, 0.0, 0.0, 0.0, 0.0, -0.1])
    pub.publish(convert.to_forward_command(qd))
    t0 = now(states)
    assert ros.spin_until(lambda: now(states) > t0 + 0.5, 20)
    _, _, v = since(states, t0 + 0.3)
    np.testing.assert_allclose(v[-1], qd, atol=1e-3)
