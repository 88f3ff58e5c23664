"""Topic names, frames and joint names of the annvs system (docs/architecture.md, topic table)."""

CLOCK = "/clock"
ROBOT_DESCRIPTION = "/robot_description"
JOINT_STATES = "/joint_states"
JOINT_COMMAND = "/joint_command"
CAMERA_POSE = "/camera/pose"
TARGET_POSE = "/target/pose"
CAMERA_INFO = "/camera/camera_info"
IMAGE_RAW = "/camera/image_raw"
FEATURES = "/camera/features"
FEATURES_DESIRED = "/camera/features_desired"
EPIPOLES = "/camera/epipoles"
FUNDAMENTAL = "/camera/fundamental"
SERVO_STATUS = "/servo/status"
IMAGE_MARKERS = "/camera/image_markers"
POINTS = "/camera/points"
DIAGNOSTICS = "/diagnostics"
TF = "/tf"
TF_STATIC = "/tf_static"

WORLD_FRAME = "world"
FLANGE_FRAME = "flange"
CAMERA_FRAME = "camera_optical"
TARGET_FRAME = "target"

JOINT_NAMES: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, 7))
N_POINTS = 8
