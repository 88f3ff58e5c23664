"""Past one machine: the sim in one network namespace, camera and controller in another, joined
by a veth pair, discovery over the subnet (``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``): two hosts
as far as DDS can tell. Needs root (CAP_NET_ADMIN) and iproute2; skipped, saying why, without."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from annvs_msgs_py import launch

ROOT = Path(__file__).resolve().parents[1]


def ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@pytest.fixture
def two_hosts():
    """Two network namespaces joined by a veth pair, 10.213.N.1 and .2/24, multicast routed."""
    if shutil.which("ip") is None:
        pytest.skip("no ip command (apt-get install iproute2)")
    tag = f"{os.getpid() % 10000}"
    a, b = f"annvs_a{tag}", f"annvs_b{tag}"
    try:
        ip("netns", "add", a)
    except subprocess.CalledProcessError as err:
        pytest.skip(f"cannot make network namespaces here: {err.stderr.strip()}")
    try:
        ip("netns", "add", b)
        ip("link", "add", f"va{tag}", "type", "veth", "peer", "name", f"vb{tag}")
        net = f"10.213.{os.getpid() % 250}"
        for ns, dev, host in ((a, f"va{tag}", 1), (b, f"vb{tag}", 2)):
            ip("link", "set", dev, "netns", ns)
            ip("-n", ns, "addr", "add", f"{net}.{host}/24", "dev", dev)
            ip("-n", ns, "link", "set", "lo", "up")
            ip("-n", ns, "link", "set", dev, "up", "multicast", "on")
            ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)  # DDS discovery
        yield a, b
    finally:
        for ns in (a, b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def test_sim_on_one_host_camera_and_controller_on_another_converge(two_hosts, tmp_path):
    with launch.reserved_domain_id() as domain:
        env = launch.ros_env(domain)
        runs = {}
        for ns, nodes in zip(two_hosts, ("sim", "camera,controller"), strict=True):
            runs[nodes] = subprocess.Popen(
                ["ip", "netns", "exec", ns, sys.executable, str(ROOT / "run_all.py"),
                 "--nodes", nodes, "--discovery-range", "SUBNET", "--domain-id", str(domain),
                 "--no-record", "--no-progress", "--out", str(tmp_path / ns),
                 "--real-time-factor", "0.5"],  # sim time: the processes may starve at 1
                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        outputs = {nodes: p.communicate(timeout=240)[0] for nodes, p in runs.items()}
    for (nodes, p), ns in zip(runs.items(), two_hosts, strict=True):
        assert p.returncode == 0, outputs[nodes]
        summary = json.loads((tmp_path / ns / "summary.json").read_text())
        assert summary["converged"] and summary["final_pose_error_mm"] < 2.0
        print(f"{nodes}: converged in {summary['time_to_converge_s']:.2f} s")
    assert set(json.loads((tmp_path / two_hosts[0] / "summary.json").read_text())["logs"]) == {
        "annvs-sim"}  # each host ran only its own nodes
