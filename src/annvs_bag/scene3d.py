"""The 3-D scene of a run from its bag: the arm at the start and the end, the camera's path, the
target points (``scene3d.png`` of annvs-plot).

The arm comes from ``/tf`` and ``/tf_static`` (the frames' origins, world -> link1 ... link6 ->
flange -> camera_optical), the camera path from ``/camera/pose``, the target points from
``/camera/points`` (metres in ``camera_optical``) and the camera pose of the same stamp.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402

from annvs_bag.bagfile import BagReader  # noqa: E402
from annvs_msgs_py import convert, topics  # noqa: E402
from annvs_msgs_py.schemas import message_class  # noqa: E402
from annvs_msgs_py.tf import from_transform_stamped  # noqa: E402
from annvs_msgs_py.viz import from_point_cloud  # noqa: E402

WANTED = (topics.TF, topics.TF_STATIC, topics.CAMERA_POSE, topics.POINTS)
ARM = ("link1", "link2", "link3", "link4", "link5", "link6", topics.FLANGE_FRAME,
       topics.CAMERA_FRAME)


class Scene:
    """What the figure needs, read from a bag."""

    def __init__(self, path: str | Path):
        self.static: dict[str, tuple[str, np.ndarray]] = {}
        self.arms: list[dict[str, tuple[str, np.ndarray]]] = []  # one per sim /tf message
        self.camera: dict[float, np.ndarray] = {}  # stamp -> 4x4
        self.points: list[tuple[float, np.ndarray]] = []  # (stamp, 3xN in camera_optical)
        for m in BagReader(path).messages():
            name = topics.match(m.topic, WANTED)
            if name is None:
                continue
            msg = deserialize_message(m.data, message_class(m.type))
            if name == topics.CAMERA_POSE:
                self.camera[convert.from_stamp(msg.header.stamp)] = convert.from_pose_stamped(msg)
            elif name == topics.POINTS:
                self.points.append((convert.from_stamp(msg.header.stamp), from_point_cloud(msg)))
            else:
                tree = {t.child_frame_id: (t.header.frame_id, from_transform_stamped(t))
                        for t in msg.transforms}
                if name == topics.TF_STATIC:
                    self.static.update(tree)
                elif "link6" in tree:  # the sim's message, with every link
                    self.arms.append(tree)

    def skeleton(self, tree: dict) -> np.ndarray:
        """3xK world positions of the origins of world, link1 ... camera_optical."""
        tree = {**self.static, **tree}
        out = [np.zeros(3)]
        for frame in ARM:
            T, name = np.eye(4), frame
            while name != topics.WORLD_FRAME:
                if name not in tree:
                    return np.array(out).T
                parent, M = tree[name]
                T, name = M @ T, parent
            out.append(T[:3, 3])
        return np.array(out).T

    def target_points(self) -> np.ndarray | None:
        """3xN target points in world from the last cloud that has a camera pose of its stamp."""
        for t, P in reversed(self.points):
            if t in self.camera:
                T = self.camera[t]
                return T[:3, :3] @ P + T[:3, 3:]
        return None


def plot_scene(path: str | Path, out: Path) -> Path | None:
    """``scene3d.png`` in ``out``, or None when the bag has neither /tf nor /camera/pose."""
    scene = Scene(path)
    if not scene.arms and not scene.camera:
        return None
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    drawn = []
    for tree, style, label in ((scene.arms[0], dict(color="0.65", lw=5), "arm at start"),
                               (scene.arms[-1], dict(color="tab:orange", lw=5), "arm at end")
                               ) if scene.arms else ():
        S = scene.skeleton(tree)
        ax.plot(*S, "-o", ms=4, label=label, **style)
        drawn.append(S)
    if scene.camera:
        C = np.array([T[:3, 3] for _, T in sorted(scene.camera.items())]).T
        ax.plot(*C, color="tab:blue", lw=1.5, label="camera path")
        for T, mark in ((scene.camera[min(scene.camera)], "o"), (scene.camera[max(scene.camera)],
                                                                 "s")):
            z = T[:3, 2] * 0.15  # optical axis
            ax.quiver(*T[:3, 3], *z, color="tab:blue", arrow_length_ratio=0.2)
            ax.plot(*T[:3, 3:], mark, color="tab:blue")
        drawn.append(C)
    P = scene.target_points()
    if P is not None:
        ax.scatter(*P, color="tab:red", s=25, depthshade=False, label="target points")
        drawn.append(P)
    X = np.hstack(drawn)
    lo, hi = X.min(axis=1), X.max(axis=1)
    mid, half = (lo + hi) / 2, max((hi - lo).max() / 2, 0.1)
    ax.set(xlim=(mid[0] - half, mid[0] + half), ylim=(mid[1] - half, mid[1] + half),
           zlim=(max(0.0, mid[2] - half), mid[2] + half), xlabel="x [m]", ylabel="y [m]",
           zlabel="z [m]", title="PUMA 560 servoing: arm, camera path, target")
    ax.set_box_aspect((1, 1, (mid[2] + half - max(0.0, mid[2] - half)) / (2 * half)))
    ax.legend(fontsize=8, loc="upper left")
    ax.view_init(elev=22, azim=-120)
    fig.tight_layout()
    fig.savefig(out / "scene3d.png", dpi=120)
    plt.close(fig)
    return out / "scene3d.png"
