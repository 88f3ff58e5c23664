"""``annvs-sim`` as a real process: topics, commands, halt on timeout, bad input, reset."""

from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from annvs_msgs_py import convert, defaults, qos, topics
from annvs_rclpy import graph
from annvs_sim.node import DDS_NICE
from annvs_sim.puma560 import Puma560

TIMEOUT = 0.1


def start_sim(ros, **params):
    proc = ros.spawn("annvs-sim", {"publish_rate": 250.0, "command_timeout": TIMEOUT, **params})
    states = ros.collect(JointState, topics.JOINT_STATES)
    ros.last_stamp = None
    ros.node.create_subscription(Clock, topics.CLOCK, lambda m: setattr(
        ros, "last_stamp", m.clock), qos.STREAM)
    pub = ros.node.create_publisher(JointState, topics.JOINT_COMMAND, qos.STREAM)
    assert ros.spin_until(lambda: len(states) > 5 and pub.get_subscription_count() > 0, 20), (
        proc.log.read_text()
    )
    return proc, states, pub


def command(ros, pub, qd, seconds, rate=50.0, names=topics.JOINT_NAMES, states=None):
    """Publish velocity commands at ``rate`` Hz (wall) for ``seconds``.

    With ``states``: the median joint velocity over the second half of that time (robust to a
    moment in which a loaded machine starves this process past the command timeout).
    """
    n0 = len(states) if states is not None else 0
    gid = ""
    for _ in range(int(seconds * rate)):
        msg = JointState(name=list(names), velocity=list(qd))
        # stamped with the sim time, identified by this publisher's GID (the sim's commander)
        msg.header.stamp = ros.last_stamp
        gid = gid or graph.publisher_gid(ros.node, pub.topic_name)
        msg.header.frame_id = gid
        pub.publish(msg)
        ros.spin_for(1.0 / rate)
    if states is not None:
        window = states[n0 + (len(states) - n0) // 2:]
        return np.median([m.velocity for m in window], axis=0)


def latest(states):
    m = states[-1]
    return convert.from_stamp(m.header.stamp), np.array(m.position), np.array(m.velocity)


def test_publishes_clock_states_pose_and_description(ros):
    clocks = ros.collect(Clock, topics.CLOCK)
    poses = ros.collect(PoseStamped, topics.CAMERA_POSE)
    urdf = ros.collect(String, topics.ROBOT_DESCRIPTION, qos.LATCHED)
    proc, states, _ = start_sim(ros)
    n0 = len(states)
    ros.spin_for(2.0)
    assert proc.poll() is None
    assert urdf and urdf[0].data.startswith("<?xml") and "camera_optical" in urdf[0].data
    m = states[-1]
    assert list(m.name) == list(topics.JOINT_NAMES)
    assert len(m.position) == len(m.velocity) == len(m.effort) == 6
    np.testing.assert_allclose(m.position, defaults.INITIAL_Q, atol=1e-3)  # at rest, holding
    assert abs(m.effort[1]) > 1.0  # N m: holding the arm against gravity
    assert poses and poses[-1].header.frame_id == topics.WORLD_FRAME
    T = convert.from_pose_stamped(poses[-1])
    start = Puma560().fkine(np.array(defaults.INITIAL_Q), topics.CAMERA_FRAME)
    np.testing.assert_allclose(T, start, atol=2e-3)  # the camera at the default scenario's start
    # rates in sim time over the last second of messages (1 s wall = 1 s sim at factor 1)
    stamps = np.array([convert.from_stamp(s.header.stamp) for s in states[n0:]])
    span = stamps[-1] - stamps[0]
    assert span > 1.0 and np.all(np.diff(stamps) > 0)
    assert 0.5 * 250 < (len(stamps) - 1) / span < 1.1 * 250  # loose: shared cores
    clock = np.array([convert.from_stamp(c.clock) for c in clocks])
    clock = clock[clock >= stamps[0]]
    assert (len(clock) - 1) / (clock[-1] - clock[0]) >= 100


def test_follows_commands_and_halts_when_they_stop(ros):
    proc, states, pub = start_sim(ros)
    qd = np.array([0.2, -0.2, 0.2, -0.3, 0.3, -0.3])
    _, q_start, _ = latest(states)
    v = command(ros, pub, qd, 1.0, states=states)
    t_last, q_moving, _ = latest(states)
    np.testing.assert_allclose(v, qd, atol=0.02)
    assert np.all(np.sign(q_moving - q_start) == np.sign(qd))
    ros.spin_for(0.6)
    # the last command arrived no later than t_last (+ delivery); after the timeout plus a
    # 0.1 s margin (ramp at 20 rad/s^2 plus settling) every joint has stopped
    after = [s for s in states if convert.from_stamp(s.header.stamp) > t_last + TIMEOUT + 0.1]
    assert after, "no joint states after the halt"
    assert max(np.max(np.abs(s.velocity)) for s in after) < 0.01
    q_halt = np.array(after[0].position)
    _, q_end, _ = latest(states)
    np.testing.assert_allclose(q_end, q_halt, atol=1e-3)  # and it holds there
    assert proc.poll() is None


def test_bad_commands_are_ignored_and_the_node_lives_on(ros):
    proc, states, pub = start_sim(ros)
    _, q0, _ = latest(states)
    nan = [0.1, np.nan, 0.0, 0.0, 0.0, 0.0]
    for qd, names in (
        (nan, topics.JOINT_NAMES),
        ([0.2] * 5, topics.JOINT_NAMES),  # wrong length
        ([0.2] * 6, ["a", "b", "c", "d", "e", "f"]),  # unknown joint names
        ([np.inf] * 6, topics.JOINT_NAMES),
    ):
        command(ros, pub, qd, 0.3, names=names)
    assert proc.poll() is None
    _, q, v = latest(states)
    np.testing.assert_allclose(q, q0, atol=1e-3)  # held still
    assert np.max(np.abs(v)) < 1e-3
    log = proc.log.read_text()
    assert "command ignored" in log
    assert log.count("command ignored") < 10  # rate-limited: 60 bad messages in 1.2 s
    # a good command still moves the arm
    v = command(ros, pub, [0.3] * 6, 0.5, states=states)
    _, q, _ = latest(states)
    np.testing.assert_allclose(v, 0.3, atol=0.02)
    assert np.all(q - q0 > 0.03)


def test_the_dds_threads_run_below_the_physics(ros):
    """Under a flood the DDS threads must not take the cores the sim's clock needs: every one
    of them runs at DDS_NICE (threads started later within the diagnostics second), the
    threads of the node itself (physics, executor) at 0."""
    proc, _, _ = start_sim(ros)

    def niceness():
        tasks = {}
        for task in Path(f"/proc/{proc.pid}/task").iterdir():
            stat = (task / "stat").read_text().rsplit(")", 1)[1].split()
            tasks[task.name] = ((task / "comm").read_text().strip(), int(stat[16]))  # nice
        return ([nice for name, nice in tasks.values() if name.startswith("dds.")],
                [nice for name, nice in tasks.values() if not name.startswith("dds.")], tasks)

    assert ros.spin_until(lambda: set(niceness()[0]) == {DDS_NICE}, 5), niceness()[2]
    dds, own, tasks = niceness()
    assert len(dds) >= 3 and len(own) >= 2 and 0 in own, tasks


def test_reset_service_returns_to_the_initial_pose(ros):
    q0 = [0.1, 0.2, -1.5, 0.0, -0.5, 0.3]
    proc, states, pub = start_sim(ros, initial_q=q0)
    command(ros, pub, [0.4] * 6, 0.5)
    _, q, _ = latest(states)
    assert np.max(np.abs(q - q0)) > 0.05
    client = ros.node.create_client(Trigger, "/annvs_sim/reset")
    assert client.wait_for_service(timeout_sec=10)
    future = client.call_async(Trigger.Request())
    assert ros.spin_until(future.done, 10) and future.result().success
    ros.spin_for(0.3)
    _, q, v = latest(states)
    np.testing.assert_allclose(q, q0, atol=1e-3)
    assert np.max(np.abs(v)) < 1e-3


def test_bad_parameter_fails_at_start_naming_it(ros):
    for params in ({"rate": -5.0}, {"initial_q": [0.0, 0.0, 3.0, 0.0, 0.0, 0.0]},
                   {"publish_rate": 50.0}, {"camera_mount": [0.0, 0.0, 0.0]},
                   {"robot": "ur6"}, {"robot": "/nowhere/arm.urdf", "tip_frame": "tool0"},
                   {"initial_q": [0.0] * 7}):
        proc = ros.spawn("annvs-sim", params)
        assert proc.wait(timeout=20) == 2
        name = next(iter(params))
        assert f"parameter '{name}'" in proc.log.read_text(), proc.log.read_text()
