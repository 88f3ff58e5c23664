"""Topic names, frames and joint names of the annvs system (docs/architecture.md, topic table).

Topic names are relative, so ``--ros-args -r __ns:=/robot1`` moves a whole system (and
relative remaps work); only ``/clock`` is absolute, as rclpy's time source expects (run_all
remaps it into a system's namespace). Services are private (``~/reset``, ``~/pause_servo``).
"""

from collections.abc import Sequence

CLOCK = "/clock"
ROBOT_DESCRIPTION = "robot_description"
JOINT_STATES = "joint_states"
JOINT_COMMAND = "joint_command"
COMMAND_TOPICS = {  # command_interface: its default topic (ros2_control's controllers' own)
    "joint_command": JOINT_COMMAND,  # sensor_msgs/JointState, annvs's own, stamped
    "forward_velocity": "forward_velocity_controller/commands",  # std_msgs/Float64MultiArray
    "joint_trajectory": "joint_trajectory_controller/joint_trajectory",  # trajectory_msgs
}
"""The command interfaces the controller publishes and the sim takes, and their default topics:
a forward_command_controller on the velocity interface reads ``<controller>/commands``, a
joint_trajectory_controller ``<controller>/joint_trajectory``."""
CAMERA_POSE = "camera/pose"
TARGET_POSE = "target/pose"
CAMERA_INFO = "camera/camera_info"
IMAGE_RAW = "camera/image_raw"
FEATURES = "camera/features"
FEATURES_DESIRED = "camera/features_desired"
EPIPOLES = "camera/epipoles"
FUNDAMENTAL = "camera/fundamental"
SERVO_STATUS = "servo/status"
SERVO_STATE = "servo/state"  # the status as numbers, for plot panels (convert.SERVO_STATE)
IMAGE_MARKERS = "camera/image_markers"
POINTS = "camera/points"
DIAGNOSTICS = "/diagnostics"  # absolute, as diagnostic aggregators expect
TF = "/tf"  # absolute, as tf2 expects
TF_STATIC = "/tf_static"

WORLD_FRAME = "world"
FLANGE_FRAME = "flange"
CAMERA_FRAME = "camera_optical"
TARGET_FRAME = "target"

JOINT_NAMES: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, 7))
N_POINTS = 8


def joint_indices(wanted: Sequence[str], names: Sequence[str]) -> list[int]:
    """The index in ``names`` of each of ``wanted``: a command's joints and a robot's, the same
    joints in any order (ValueError otherwise)."""
    if sorted(wanted) != sorted(names) or len(set(wanted)) != len(wanted):
        raise ValueError(f"joints {list(wanted)}: expected {list(names)} in any order")
    return [list(names).index(n) for n in wanted]


def resolve(name: str, namespace: str = "/") -> str:
    """The absolute name of topic ``name`` in ``namespace`` (absolute names stay as they are)."""
    if name.startswith("/"):
        return name
    return namespace.rstrip("/") + "/" + name


def relative(name: str, namespace: str = "/") -> str:
    """The annvs topic name of the absolute ``name`` seen in ``namespace`` (inverse of
    ``resolve``; a name outside the namespace is returned as it is)."""
    prefix = namespace.rstrip("/") + "/"
    return name[len(prefix):] if name.startswith(prefix) and name != CLOCK else name


def match(name: str, wanted: tuple[str, ...]) -> str | None:
    """The annvs topic of ``wanted`` that the absolute ``name`` (a bag's, the graph's) is, in
    whatever namespace the run was (``/robot1/camera/pose`` is ``camera/pose``), or None."""
    return next((w for w in wanted if name == w or name.endswith("/" + w.lstrip("/"))), None)
