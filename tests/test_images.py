"""1 MB camera images must not delay the small reliable topics (annvs_msgs_py/fastdds.xml)."""

import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PolygonStamped
from sensor_msgs.msg import Image

from annvs_msgs_py import convert, qos, topics
from annvs_rclpy import launch

NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
READER = """
import rclpy
from sensor_msgs.msg import Image
from annvs_msgs_py import qos
rclpy.init()
node = rclpy.create_node("image_reader")
node.create_subscription(Image, "/camera/image_raw", lambda _m: None, qos.IMAGE)
try:
    rclpy.spin(node)
except KeyboardInterrupt:
    pass
"""


def test_every_process_gets_the_profile_with_shared_memory_for_images():
    path = Path(launch.ros_env(1)["FASTRTPS_DEFAULT_PROFILES_FILE"])
    root = ET.parse(path).getroot()
    shm = [d for d in root.iterfind(".//f:transport_descriptor", NS)
           if d.findtext("f:type", namespaces=NS) == "SHM"]
    assert len(shm) == 1
    assert int(shm[0].findtext("f:segment_size", namespaces=NS)) >= 4 * 1_000_000
    participant = root.find("f:participant", NS)
    assert participant.get("is_default_profile") == "true"
    first = participant.find("f:rtps/f:userTransports/f:transport_id", NS).text
    assert first == shm[0].findtext("f:transport_id", namespaces=NS)


def test_features_arrive_on_time_while_two_readers_take_30_hz_images(ros, tmp_path):
    arrivals: list[tuple[float, float]] = []  # (wall arrival, stamp)
    images: list = []

    def on_features(msg: PolygonStamped) -> None:
        arrivals.append((ros.node.get_clock().now().nanoseconds * 1e-9,
                         convert.from_stamp(msg.header.stamp)))

    ros.node.create_subscription(PolygonStamped, topics.FEATURES, on_features, qos.STREAM)
    ros.node.create_subscription(Image, topics.IMAGE_RAW, images.append, qos.IMAGE)
    ros.spawn("annvs-sim")
    ros.spawn("annvs-camera", {"image_rate": 30.0})
    reader = launch.start([sys.executable, "-c", READER], ros.env, tmp_path / "reader.log")
    ros.procs.append(reader)
    assert ros.spin_until(lambda: len(images) >= 5, timeout=40), ros.procs[1].log.read_text()
    arrivals.clear(), images.clear()
    ros.spin_for(5.0)

    wall, stamps = np.array(arrivals).T
    gaps = np.diff(wall)
    # The camera ticks at 50 Hz: no frame is held back for a resend (with rmw_fastrtps's 512 KiB
    # segments the largest gap was 1-2 s; a loaded machine alone makes it up to ~0.2 s)
    assert (np.diff(stamps) > 0).all()
    assert gaps.max() < 0.5, f"features delayed up to {gaps.max():.3f} s"
    assert len(images) >= 0.5 * 5.0 * 25  # 30 Hz on a 50 Hz tick: one image every 40 ms
