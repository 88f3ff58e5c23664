"""The isolated-graph test fixture and process launcher themselves."""

import sys

from std_msgs.msg import String

from annvs_rclpy import launch

TALKER = """
import rclpy, time
from std_msgs.msg import String
rclpy.init()
n = rclpy.create_node('talker')
p = n.create_publisher(String, '/chatter', 10)
try:
    while True:
        p.publish(String(data='hi'))
        time.sleep(0.02)
except KeyboardInterrupt:
    pass
"""


def test_child_process_reaches_test_node_and_stops_on_sigint(ros, tmp_path):
    got = ros.collect(String, "/chatter", 10)
    proc = launch.start([sys.executable, "-c", TALKER], ros.env, tmp_path / "talker.log")
    assert ros.spin_until(lambda: len(got) >= 3, timeout=15.0)
    assert launch.stop(proc, timeout=5.0) is not None
    assert proc.poll() is not None


def test_graphs_get_distinct_reserved_domain_ids():
    with launch.reserved_domain_id() as a, launch.reserved_domain_id() as b:
        assert a != b and 1 <= a <= 100 and 1 <= b <= 100
        env = launch.ros_env(a)
        assert env["ROS_DOMAIN_ID"] == str(a)
        assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert launch.ros_env(3, discovery="SUBNET")["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"


def test_a_child_started_nicer_runs_at_that_lower_priority(tmp_path):
    import os
    from pathlib import Path

    log = tmp_path / "nice.log"
    code = ("import os, pathlib; g = pathlib.Path('/proc/self/autogroup'); "
            "print(os.nice(0), g.read_text().split('nice')[1] if g.exists() else 'none')")
    proc = launch.start([sys.executable, "-c", code], dict(os.environ), log, nice=10)
    assert proc.wait(30) == 0
    nice, group = log.read_text().split()
    assert int(nice) == min(os.nice(0) + 10, 19)
    if Path("/proc/self/autogroup").exists():  # autogroup: the child's new session's group
        assert int(group) == 10                   # (which starts at nice 0) is niced too
