"""Past one machine: the sim in one network namespace, camera and controller in another, joined
by a veth pair, discovery over the subnet (``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``): two hosts
as far as DDS can tell. Shared memory is off for these processes (a Fast DDS profile with UDPv4
alone): both namespaces share /dev/shm, and annvs's own profile puts shared memory first; the
veth's byte counters show the data crossed it (with annvs's profile it did too, 1.70 MB from the
sim's side in one run: Fast DDS takes shared memory only to participants it sees on its own
host). Needs root (CAP_NET_ADMIN) and iproute2; skipped, saying why, without."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from annvs_rclpy import launch

ROOT = Path(__file__).resolve().parents[1]
UDP_ONLY = """<?xml version="1.0" encoding="UTF-8"?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor><transport_id>udp</transport_id><type>UDPv4</type></transport_descriptor>
  </transport_descriptors>
  <participant profile_name="udp_only" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>udp</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
"""


def tx_bytes(ns: str, dev: str) -> int:
    out = subprocess.run(["ip", "-n", ns, "-j", "-s", "link", "show", "dev", dev], check=True,
                         capture_output=True, text=True).stdout
    return int(json.loads(out)[0]["stats64"]["tx"]["bytes"])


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
        yield (a, f"va{tag}"), (b, f"vb{tag}")
    finally:
        for ns in (a, b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def test_sim_on_one_host_camera_and_controller_on_another_converge(two_hosts, tmp_path):
    profile = tmp_path / "udp_only.xml"
    profile.write_text(UDP_ONLY)
    sent0 = {ns: tx_bytes(ns, dev) for ns, dev in two_hosts}
    with launch.reserved_domain_id() as domain:
        env = dict(launch.ros_env(domain), FASTRTPS_DEFAULT_PROFILES_FILE=str(profile))
        runs = {}
        for (ns, _), nodes in zip(two_hosts, ("sim", "camera,controller"), strict=True):
            runs[nodes] = subprocess.Popen(
                ["ip", "netns", "exec", ns, sys.executable, str(ROOT / "run_all.py"),
                 "--nodes", nodes, "--discovery-range", "SUBNET", "--domain-id", str(domain),
                 "--no-record", "--no-progress", "--out", str(tmp_path / ns),
                 "--real-time-factor", "0.5"],  # sim time: the processes may starve at 1
                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        outputs = {nodes: p.communicate(timeout=240)[0] for nodes, p in runs.items()}
    sent = {ns: tx_bytes(ns, dev) - sent0[ns] for ns, dev in two_hosts}
    for (nodes, p), (ns, _) in zip(runs.items(), two_hosts, strict=True):
        assert p.returncode == 0, outputs[nodes]
        summary = json.loads((tmp_path / ns / "summary.json").read_text())
        assert summary["converged"] and summary["final_pose_error_mm"] < 2.0
        print(f"{nodes}: converged in {summary['time_to_converge_s']:.2f} s, "
              f"{sent[ns] / 1e6:.2f} MB sent over the veth")
    sim_ns, loop_ns = two_hosts[0][0], two_hosts[1][0]
    assert set(json.loads((tmp_path / sim_ns / "summary.json").read_text())["logs"]) == {
        "annvs-sim"}  # each host ran only its own nodes
    # the data crossed the veth: the sim's 100 Hz clock, joint states, camera pose and TF one
    # way (~100 kB/s of sim time), the commands the other (discovery alone is a few kB/s)
    assert sent[sim_ns] > 1e6 and sent[loop_ns] > 2e5, sent
