"""The targets a camera sees: ``Dots`` (the box's vertices printed as white discs, the paper's
target) and ``fiducials.FiducialTarget`` (AprilTag and ArUco tags).

Both are one interface, so that the ``Scene``, the camera node, ``annvs-features`` and the
scenarios take either: ``points()`` (3xN, target frame, m: the features' points, in the
features' order), ``render`` (the mono8 image a camera sees of it at a pose) and ``detector``
(what finds its points in images: ``detect(image)`` gives a ``detection.Detection``,
``reset()`` forgets the track). ``named`` makes one from the ``target`` parameter.

Which laws run on which target: ``annvs_controller.laws.law_refusal`` (the Jacobian law on any
target of 4 points or more; the epipolar law and the network on 8 points, not coplanar).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from annvs_msgs_py.defaults import BOX_SIZE
from annvs_vision import fiducials, render
from annvs_vision.detection import DotDetector
from annvs_vision.fiducials import FiducialTarget
from annvs_vision.lens import Lens
from annvs_vision.target import box_points


@dataclass(frozen=True, eq=False)
class Dots:
    """White discs of ``radius`` (m) on ``vertices`` (3xN, target frame, m; the box's by
    default), ``edges``: the box's edges drawn in grey."""

    vertices: np.ndarray = field(default_factory=box_points)
    radius: float = 0.005
    edges: bool = False

    def points(self) -> np.ndarray:
        return self.vertices

    def render(self, K: np.ndarray, imagesize: tuple[int, int], T: np.ndarray,
               D: Lens = render.NO_LENS, out: np.ndarray | None = None) -> np.ndarray:
        """mono8 image of the discs (``render.render``), the target at pose T (4x4) in the
        camera frame."""
        return render.render(K, imagesize, T, self.vertices, self.radius, D,
                             render.BOX_EDGES if self.edges else None, out)

    def detector(self, K: np.ndarray, D: Lens, imagesize: tuple[int, int],
                 desired: np.ndarray, gate: float = 20.0, tolerance: float = 5.0
                 ) -> DotDetector:
        """``detection.DotDetector`` of the discs (``desired``, 2xN ideal px, decides between
        the box's symmetric labellings)."""
        return DotDetector(self.vertices, self.radius, K, D, imagesize, desired, gate, tolerance,
                           background=render.EDGE_LEVEL if self.edges else 0.0)


Target = Dots | FiducialTarget
BOX = Dots()
TARGET_NAMES = ("box", *fiducials.TARGETS)


def named(name: str, size=BOX_SIZE, twist: float = 0.0, radius: float = 0.005,
          edges: bool = False) -> Target:
    """The target of the ``target`` parameter: ``box`` (``Dots`` on the vertices of
    ``target.box_points(size, twist)``), a shipped fiducial target (``fiducials.TARGETS``) or
    a target file (``fiducials.load``). ValueError naming what is wrong."""
    if name == "box":
        return Dots(box_points(size, twist), radius, edges)
    if edges:
        raise ValueError(f"draw_edges: the box's edges; target {name!r} has none")
    if name in fiducials.TARGETS:
        return fiducials.TARGETS[name]
    if not name.endswith((".yaml", ".yml")):
        raise ValueError(f"target {name!r}: not one of {', '.join(TARGET_NAMES)} nor a .yaml "
                         "target file")
    return fiducials.load(Path(name))
