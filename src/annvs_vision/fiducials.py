"""Fiducial targets: AprilTag 36h11 and ArUco markers (OpenCV's ``cv2.aruco``), their image and
their corners found to a few hundredths of a pixel.

A target is a family and its tags (``FiducialTarget``), each tag an id, a size (the side of its
black square, m) and its pose in the target frame. A tag's frame: the tag in its xy plane, its
printed face seen from -z (as the camera sees the box's near face), x to its right, y down: its
corners, in ``cv2.aruco``'s order, are top-left (-s/2, -s/2), top-right, bottom-right and
bottom-left. ``load`` reads a target from YAML; ``DEFAULT`` is two tags on two faces 60° apart
(8 corners, not coplanar: every law runs on them).

Rendering (``render_tags``): each tag is printed on white paper one cell wider than it on every
side; the paper, the black square and its white cells are painted in that order on a grid
``render.SUPERSAMPLE`` finer than the pixels (their edges through the lens, sampled) and
averaged down, as the dots are. The black square is one polygon of many vertices: cv2.fillPoly
rounds each vertex to the fine grid, and a side made of 8 cells' edges kept their 8 roundings
(0.07 px scatter across the side, 0.16 px p99 corners); many vertices average them out.

Corners (``corners``): ``cv2.aruco.ArucoDetector`` finds the tags and their corners to a pixel or
so; each side of a tag's black square is then found at sub-pixel points along it (the area under
the intensity across the edge, which an area-sampled or blurred step edge keeps), undistorted,
fitted with a line, and the corners are the intersections of adjacent lines, in ideal pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_vision import render
from annvs_vision.camera import in_image
from annvs_vision.detection import Detection, pose_of
from annvs_vision.lens import Lens, distort, undistort

FAMILIES = {"apriltag_36h11": cv2.aruco.DICT_APRILTAG_36h11, "aruco_4x4_50": cv2.aruco.DICT_4X4_50,
            "aruco_5x5_100": cv2.aruco.DICT_5X5_100, "aruco_6x6_250": cv2.aruco.DICT_6X6_250}
"""The families a target may use: OpenCV's dictionaries."""
EDGE_SAMPLES = 24  # points along each side of a tag, its ends left out
EDGE_REACH = 3.0  # px either side of the detector's edge that the sub-pixel edge is looked for


@dataclass(frozen=True)
class Tag:
    """One tag: its ``id`` in the family, ``size`` (the black square's side, m) and ``pose``
    (4x4, the tag's frame in the target frame)."""

    id: int
    size: float
    pose: np.ndarray


@dataclass(frozen=True)
class FiducialTarget:
    family: str
    tags: tuple[Tag, ...]

    def __post_init__(self):
        if self.family not in FAMILIES:
            raise ValueError(f"family {self.family!r} not one of {sorted(FAMILIES)}")
        n = cv2.aruco.getPredefinedDictionary(FAMILIES[self.family]).bytesList.shape[0]
        ids = [t.id for t in self.tags]
        if not self.tags or len(set(ids)) != len(ids) or not all(0 <= i < n for i in ids):
            raise ValueError(f"tags {ids}: distinct ids of {self.family} (0..{n - 1}) expected")
        if not all(t.size > 0 for t in self.tags):
            raise ValueError("every tag's size must be > 0")

    @property
    def dictionary(self) -> cv2.aruco.Dictionary:
        return cv2.aruco.getPredefinedDictionary(FAMILIES[self.family])

    def points(self) -> np.ndarray:
        """3 x 4n: the tags' corners in the target frame (m), tag by tag, in cv2.aruco's order."""
        return np.hstack([_in_target(t, _square(t.size)) for t in self.tags])

    def cells(self, tag: Tag) -> np.ndarray:
        """The tag's cells, its black border included (bool, True = black), rows down."""
        d = self.dictionary
        k = d.markerSize + 2
        return cv2.aruco.generateImageMarker(d, tag.id, k, borderBits=1) < 128


def _square(size: float) -> np.ndarray:
    h = size / 2
    return np.array([[-h, h, h, -h], [-h, -h, h, h], [0.0, 0.0, 0.0, 0.0]])


def _in_target(tag: Tag, P: np.ndarray) -> np.ndarray:
    return tag.pose[:3, :3] @ P + tag.pose[:3, 3:]


def load(path: str | Path) -> FiducialTarget:
    """A target from YAML: ``family``, and ``tags``, each ``id``, ``size`` (m) and ``pose``
    (x y z m, roll pitch yaw rad, the tag in the target frame). ValueError naming the file."""
    try:
        data = yaml.safe_load(Path(path).read_text())
        return FiducialTarget(data["family"], tuple(
            Tag(int(t["id"]), float(t["size"]), pose_from_xyz_rpy(t["pose"]))
            for t in data["tags"]))
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError) as err:
        raise ValueError(f"target file {path}: {err}") from None


DEFAULT = FiducialTarget("apriltag_36h11", (
    Tag(0, 0.08, pose_from_xyz_rpy([-0.05, 0.0, 0.02, 0.0, np.radians(30), 0.0])),
    Tag(1, 0.08, pose_from_xyz_rpy([0.05, 0.0, 0.02, 0.0, np.radians(-30), 0.0])),
))
"""Two 8 cm AprilTags on the two faces of a roof 60° apart, its ridge towards the camera."""


def _outline(corners: np.ndarray, per_side: int) -> np.ndarray:
    """3 x (4 per_side): a quadrilateral's sides sampled (a lens bends them)."""
    s = np.linspace(0.0, 1.0, per_side, endpoint=False)
    return np.hstack([corners[:, [i]] + (corners[:, [(i + 1) % 4]] - corners[:, [i]]) * s
                      for i in range(4)])


def render_tags(target: FiducialTarget, K: np.ndarray, imagesize: tuple[int, int],
                T: np.ndarray, D: Lens = render.NO_LENS, out: np.ndarray | None = None,
                per_side: int = 8) -> np.ndarray:
    """mono8 image of the target's tags on their white paper, the target at pose T (4x4) in the
    frame of a camera with intrinsics K and lens D (the image is black elsewhere)."""
    w, h = imagesize
    img = np.zeros((h, w), np.uint8) if out is None else out
    img.fill(0)
    for tag in target.tags:
        cells = target.cells(tag)
        k = cells.shape[0]
        pitch = tag.size / k
        paper = _square(tag.size + 2 * pitch)
        white = []  # the data cells that are white, on the black square
        for r, c in zip(*np.nonzero(~cells), strict=True):
            x0, y0 = -tag.size / 2 + c * pitch, -tag.size / 2 + r * pitch
            white.append(_outline(np.array([[x0, x0 + pitch, x0 + pitch, x0],
                                            [y0, y0, y0 + pitch, y0 + pitch],
                                            [0.0] * 4]), 2))
        # the black square as one polygon, densely sampled: its sides are what is measured
        layers = [(255, [_outline(paper, per_side)]), (0, [_outline(_square(tag.size), 4 * k)]),
                  (255, white)]
        to_px = []
        for value, polys in layers:
            P = np.hstack([_in_target(tag, p) for p in polys])
            Pc = T[:3, :3] @ P + T[:3, 3:]
            if not np.all(Pc[2] > 1e-6):
                break
            uv = distort((K @ Pc)[:2] / Pc[2], K, D)
            sizes = np.cumsum([p.shape[1] for p in polys])[:-1]
            to_px.append((value, np.split(uv, sizes, axis=1)))
        else:
            render.paint(img, to_px, inset=0.5)  # the black square's edges where they are
    return img


def detector(target: FiducialTarget) -> cv2.aruco.ArucoDetector:
    """OpenCV's detector for the target's family, its corners refined to sub-pixel."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(target.dictionary, params)


def _sample(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear intensities of ``image`` at the points ``uv`` (2 x ...)."""
    x = uv[0].astype(np.float32)
    y = uv[1].astype(np.float32)
    return cv2.remap(image, x.reshape(1, -1), y.reshape(1, -1), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)[0].astype(float).reshape(uv.shape[1:])


def _edge_points(image: np.ndarray, a: np.ndarray, b: np.ndarray, cells: int) -> np.ndarray:
    """2 x m sub-pixel points of the step edge from ``a`` to ``b`` (image px) of a square of
    ``cells`` cells a side: at each of ``EDGE_SAMPLES`` points along it, the edge's place on its
    normal from the area under the intensity across it (``EDGE_REACH`` px either side, less for
    small cells), levelled between its two ends. An area-sampled or blurred step keeps that
    area: the mid-level crossing of the interpolated profile was 0.07 px off, the area 0.01."""
    length = np.linalg.norm(b - a)
    d = (b - a) / length
    n = np.array([-d[1], d[0]])
    reach = min(EDGE_REACH, 0.4 * length / cells)
    t = np.linspace(0.15, 0.85, EDGE_SAMPLES)
    s = np.linspace(-reach, reach, 49)
    base = a[:, None] + (b - a)[:, None] * t[None]
    pts = base[:, :, None] + n[:, None, None] * s[None, None, :]  # 2 x samples x offsets
    prof = _sample(image, pts)
    first, last = prof[:, :4].mean(axis=1), prof[:, -4:].mean(axis=1)
    ok = np.abs(last - first) > 40
    frac = (prof - last[:, None]) / np.where(ok, first - last, 1.0)[:, None]  # 1 before the edge
    ds = s[1] - s[0]
    area = ds * (frac[:, 1:-1].sum(axis=1) + 0.5 * (frac[:, 0] + frac[:, -1]))
    edge = -reach + area
    return (base + n[:, None] * edge[None])[:, ok]


def _line(points: np.ndarray) -> np.ndarray:
    """The line (a, b, c; a² + b² = 1) a x + b y + c = 0 fitted to points (2 x m), total least
    squares."""
    c = points.mean(axis=1)
    _, _, vt = np.linalg.svd((points - c[:, None]).T, full_matrices=False)
    a, b = vt[-1]
    return np.array([a, b, -(a * c[0] + b * c[1])])


def corners(image: np.ndarray, target: FiducialTarget, K: np.ndarray, D: Lens = render.NO_LENS,
            aruco: cv2.aruco.ArucoDetector | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The target's corners in a mono8 image, in ``points()`` order: (2 x 4n ideal px of K,
    NaN where a tag was not found; 4n bool found). Each side's sub-pixel edge points are
    undistorted before the line fit (a lens bends the sides)."""
    n = len(target.tags)
    uv = np.full((2, 4 * n), np.nan)
    found = np.zeros(4 * n, bool)
    quads, ids, _ = (aruco or detector(target)).detectMarkers(image)
    index = {t.id: i for i, t in enumerate(target.tags)}
    for quad, tag_id in zip(quads, [] if ids is None else ids.ravel(), strict=True):
        i = index.get(int(tag_id))
        if i is None:
            continue
        q = quad.reshape(4, 2).T.astype(float)
        lines = []
        for k in range(4):
            pts = _edge_points(image, q[:, k], q[:, (k + 1) % 4], target.dictionary.markerSize + 2)
            if pts.shape[1] < EDGE_SAMPLES // 2:
                break
            lines.append(_line(undistort(pts, K, D)))
        else:
            for k in range(4):  # corner k is where side k-1 meets side k
                x = np.cross(lines[k - 1], lines[k])
                uv[:, 4 * i + k] = x[:2] / x[2]
            found[4 * i:4 * i + 4] = True
    return uv, found


class TagDetector:
    """The features of a fiducial target in mono8 images, as ``detection.DotDetector`` gives
    the dots' (``detect`` returns a ``detection.Detection``): the corners (``corners``), the
    target's pose by PnP, each corner's depth by it. With two tags or more seen the 8 corners
    are not coplanar and SQPnP has one answer; one tag alone is a square, whose IPPE pose is
    ambiguous on a small tag (two poses, mirrored about the line of sight, fit it about as
    well): the one nearer the last pose is taken, else the better fitting."""

    def __init__(self, target: FiducialTarget, K: np.ndarray, D: Lens,
                 imagesize: tuple[int, int]):
        self.target, self.K, self.D, self.imagesize = target, np.asarray(K, float), D, imagesize
        self.points = target.points()
        self.aruco = detector(target)
        self.last: np.ndarray | None = None  # the last pose (4x4)

    def reset(self) -> None:
        self.last = None

    def detect(self, image: np.ndarray):
        n = self.points.shape[1]
        uv, found = corners(image, self.target, self.K, self.D, self.aruco)
        missing = sorted({self.target.tags[i // 4].id for i in np.flatnonzero(~found)})
        if found.sum() < 4:
            self.last = None
            return Detection(np.full((2, n), np.nan), np.full(n, np.nan), np.zeros(n, bool),
                             np.zeros(n, bool), None, float("nan"),
                             f"target not found: tags {missing} not seen")
        T = self._pose(uv[:, found], found)
        Pc = T[:3, :3] @ self.points + T[:3, 3:]
        reprojected = (self.K @ Pc)[:2] / Pc[2]
        rms = float(np.sqrt(np.mean(np.sum((reprojected[:, found] - uv[:, found]) ** 2,
                                           axis=0))))
        visible = found & (Pc[2] > 0) & in_image(uv, self.imagesize)
        self.last = T
        return Detection(np.where(visible, uv, np.nan), np.where(visible, Pc[2], np.nan),
                         visible, np.zeros(n, bool), T, rms,
                         f"tags {missing} not seen" if missing else "")

    def _pose(self, uv: np.ndarray, found: np.ndarray) -> np.ndarray:
        obj, img = self.points[:, found].T.copy(), uv.T.copy()
        if found.sum() == 4:  # one tag: IPPE's two poses
            _, rvecs, tvecs, errors = cv2.solvePnPGeneric(obj, img, self.K, None,
                                                          flags=cv2.SOLVEPNP_IPPE)
            poses = [pose_of(r, t) for r, t in zip(rvecs, tvecs, strict=True)]
            if self.last is None:
                return poses[int(np.argmin(np.ravel(errors)))]
            return min(poses, key=lambda T: np.linalg.norm(T[:3, :3] - self.last[:3, :3]))
        _, rvec, tvec = cv2.solvePnP(obj, img, self.K, None, flags=cv2.SOLVEPNP_SQPNP)
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, self.K, None, rvec, tvec)
        return pose_of(rvec, tvec)

