"""The annvs nodes, one table: ``annvs-run`` starts them from it and the launch file
(``launch/annvs.launch.py``) declares them from it."""

NODES = {  # --nodes name (annvs-run) / nodes:= (launch): (console script, node name)
    "sim": ("annvs-sim", "annvs_sim"),
    "camera": ("annvs-camera", "annvs_camera"),
    "features": ("annvs-features", "annvs_features"),
    "controller": ("annvs-controller", "annvs_controller"),
    "recorder": ("annvs-record", "annvs_recorder"),
}
LOOP = ("sim", "camera", "features", "controller")
"""The loop's nodes, in start order; the recorder comes with recording, the features node with
features from images (``annvs-run --features image``)."""


def script(name: str) -> str:
    """The console script of node ``name``."""
    return NODES[name][0]
