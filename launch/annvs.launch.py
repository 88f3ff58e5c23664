"""annvs with ``ros2 launch`` (a full ROS 2 install), as ``annvs-run`` starts it from PyPI.

    ros2 launch annvs annvs.launch.py
    ros2 launch annvs annvs.launch.py namespace:=/robot1 law:=ann nodes:=camera,controller
    ros2 launch annvs annvs.launch.py features:=image   # camera images -> annvs-features
    ros2 launch annvs annvs.launch.py features:=image target:=apriltag  # two AprilTags

Starts sim, camera and controller (and the recorder with ``record:=true``) with the shipped
params file (``share/annvs/config/annvs.yaml``, or ``params_file:=...``), in ``namespace``
(``/clock`` remapped into it, so two systems on one domain keep their own clocks). The
executables are the installed console scripts (on PATH after ``pip install``), from the table
annvs-run starts (``annvs.nodes.NODES``). Unlike
annvs-run it does not wait for the camera before starting the controller: the controller
holds until its inputs and ``wait_for_subscribers`` are there.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from annvs.nodes import NODES
from launch import LaunchDescription


def nodes(context) -> list:
    arg = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    ns, record = arg("namespace").rstrip("/"), arg("record") == "true"
    images = arg("features") == "image"
    selected = arg("nodes").split(",") + ["recorder"] * record + ["features"] * images
    overrides = {
        "sim": {"commander": "annvs_controller"},
        "camera": {"feature_source": "image" if images else "projected", "target": arg("target")},
        "features": {"target": arg("target")},
        "controller": {"law": arg("law"), "wait_for_subscribers": 1 + record,
                       "wait_for_status_subscribers": int(record)},
        "recorder": {"exclude": f"^{ns}/camera/image_raw$"},
    }
    return [Node(executable=exe, name=name, namespace=ns or None, output="screen",
                 parameters=[arg("params_file"), overrides[key]] if key != "recorder" else
                 [overrides[key]], remappings=[("/clock", f"{ns}/clock")] if ns else [])
            for key, (exe, name) in NODES.items() if key in selected]


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory("annvs")
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="", description="e.g. /robot1"),
        DeclareLaunchArgument("law", default_value="jacobian", choices=["jacobian", "ann"]),
        DeclareLaunchArgument("nodes", default_value="sim,camera,controller",
                              description="some of sim,camera,controller"),
        DeclareLaunchArgument("record", default_value="false", choices=["true", "false"]),
        DeclareLaunchArgument("features", default_value="projected",
                              choices=["projected", "image"],
                              description="image: the camera's images, annvs-features detects"),
        DeclareLaunchArgument("target", default_value="box",
                              description="box, apriltag, aruco, apriltag_one or a target .yaml "
                                          "(law:=jacobian on any; the ann law's network must be "
                                          "the target's: model_path)"),
        DeclareLaunchArgument("params_file",
                              default_value=os.path.join(share, "config", "annvs.yaml")),
        OpaqueFunction(function=nodes),
    ])
