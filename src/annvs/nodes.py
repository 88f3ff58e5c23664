"""The annvs nodes, one table: ``annvs-run`` starts them from it and the launch file
(``launch/annvs.launch.py``) declares them from it."""

NODES = {  # --nodes name (annvs-run) / nodes:= (launch): (console script, node name)
    "sim": ("annvs-sim", "annvs_sim"),
    "camera": ("annvs-camera", "annvs_camera"),
    "controller": ("annvs-controller", "annvs_controller"),
    "recorder": ("annvs-record", "annvs_recorder"),
}
LOOP = ("sim", "camera", "controller")
"""The loop's nodes, in start order; the recorder comes with recording."""


def script(name: str) -> str:
    """The console script of node ``name``."""
    return NODES[name][0]
