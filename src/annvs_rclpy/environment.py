"""A ROS process's environment with the PyPI wheels, set by an explicit call where a process
starts (``spin.spin_node``, ``annvs-run``, the tests), never at import.

``AMENT_PREFIX_PATH`` names the virtual environment: the PyPI ROS wheels install into it but no
``setup.bash`` sets it, and rclpy needs it to load its rmw implementation and
``ament_index_python`` to find message packages. ``FASTRTPS_DEFAULT_PROFILES_FILE`` names
``fastdds.xml``: shared-memory segments sized for the 1 MB camera image (see the file). A value
already set wins.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

FASTDDS_PROFILE = str(Path(__file__).with_name("fastdds.xml"))


def variables() -> dict[str, str]:
    """The variables a ROS process of annvs needs, with their values here."""
    return {"AMENT_PREFIX_PATH": sys.prefix, "FASTRTPS_DEFAULT_PROFILES_FILE": FASTDDS_PROFILE}


def setup(env: dict[str, str] | os._Environ = os.environ) -> None:
    """Set each of ``variables`` in ``env`` (this process's by default) that is unset; call it
    before ``rclpy.init``."""
    for key, value in variables().items():
        env.setdefault(key, value)
