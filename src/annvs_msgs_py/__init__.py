"""annvs_msgs_py: the interface contract between the annvs nodes, in code.

Topic names, QoS profiles, frames, joint names, and validated numpy <-> message conversions.
Importing this package sets ``AMENT_PREFIX_PATH`` to the virtual environment when it is unset,
which the PyPI ROS wheels need for ``ament_index_python`` (message type lookup, rclpy), and
``FASTRTPS_DEFAULT_PROFILES_FILE`` to the package's ``fastdds.xml`` when it is unset (shared-memory
segments sized for the 1 MB camera image; see the file).
"""

import os
import sys
from pathlib import Path

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
FASTDDS_PROFILE = str(Path(__file__).with_name("fastdds.xml"))
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", FASTDDS_PROFILE)
