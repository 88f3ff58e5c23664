"""Fiducial targets: AprilTag 36h11 and ArUco markers (OpenCV's ``cv2.aruco``), their image and
their corners found to a few hundredths of a pixel.

A target is a family and its tags (``FiducialTarget``), each tag an id, a size (the side of its
black square, m) and its pose in the target frame. A tag's frame: the tag in its xy plane, its
printed face seen from -z (as the camera sees the box's near face), x to its right, y down: its
corners, in ``cv2.aruco``'s order, are top-left (-s/2, -s/2), top-right, bottom-right and
bottom-left. ``load`` reads a target from YAML; ``DEFAULT`` is two tags on two faces 60° apart
(8 corners, not coplanar: every law runs on them); ``TARGETS`` are the shipped ones by name.

Rendering (``FiducialTarget.render``): each tag is printed on white paper one cell wider than
it on every side; the paper, the black square and its white cells are painted in that order
on a grid ``render.SUPERSAMPLE`` finer than the pixels (their edges through the lens, sampled) and
averaged down, as the dots are. The black square is one polygon of many vertices: cv2.fillPoly
rounds each vertex to the fine grid, and a side made of 8 cells' edges kept their 8 roundings
(0.07 px scatter across the side, 0.16 px p99 corners); many vertices average them out.

Corners (``corners``): ``cv2.aruco.ArucoDetector`` finds the tags and their corners to a pixel or
so; each side of a tag's black square is then found at sub-pixel points along it (the area under
the intensity across the edge, which an area-sampled or blurred step edge keeps), undistorted,
fitted with a line (through a lens, found again along the curve that line makes), and the
corners are the intersections of adjacent lines, in ideal pixels. ``TagDetector`` tracks them
and gives the target's pose and each corner's depth (``detection.Detection``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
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
EDGE_SAMPLES = 24  # points along each side of a tag, its ends left out:
EDGE_SPAN = (0.15, 0.85)  # from 15 % to 85 % of it
EDGE_REACH = 3.0  # px either side of the detector's edge that the sub-pixel edge is looked for
MIN_PERIMETER_RATE = cv2.aruco.DetectorParameters().minMarkerPerimeterRate  # OpenCV's, 0.03
EDGE_RMS = 0.2
"""px: a side whose edge points lie farther than this (RMS) from their line is not one straight
edge (a tag in part behind another: 0.30 px), and its tag is not found; a clean side is 0.03 px,
0.14 at most with a blur of 1.5 px and noise of 8 grey levels."""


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
        n = self.dictionary.bytesList.shape[0]
        ids = [t.id for t in self.tags]
        if not self.tags or len(set(ids)) != len(ids) or not all(0 <= i < n for i in ids):
            raise ValueError(f"tags {ids}: distinct ids of {self.family} (0..{n - 1}) expected")
        if not all(t.size > 0 for t in self.tags):
            raise ValueError("every tag's size must be > 0")

    @cached_property
    def layers(self) -> list[list[tuple[int, np.ndarray]]]:
        """Each tag's polygons in the target frame, in the order they are painted
        (``_layers``)."""
        return [_layers(self, t) for t in self.tags]

    @cached_property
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

    def render(self, K: np.ndarray, imagesize: tuple[int, int], T: np.ndarray,
               D: Lens = render.NO_LENS, out: np.ndarray | None = None) -> np.ndarray:
        """mono8 image of the tags (module docstring), the target at pose T in the camera frame."""
        return _render(self, K, imagesize, T, D, out)

    def detector(self, K: np.ndarray, D: Lens, imagesize: tuple[int, int],
                 desired: np.ndarray, gate: float = 20.0, tolerance: float = 5.0
                 ) -> TagDetector:
        """What finds the tags in images (``TagDetector``; each corner is told by its tag's id
        and its place in the tag, so the desired features and the gate, which tell the dots
        apart, are not needed)."""
        return TagDetector(self, K, D, imagesize, tolerance)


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


def _roof(family: str, ids: tuple[int, int]) -> FiducialTarget:
    """Two 8 cm tags on the two faces of a roof 60° apart, its ridge towards the camera, 2 cm
    either way along the ridge: side by side, the 8 corners and any two camera centres lie on a
    quadric (``epipolar.quadric_family_dim`` 3, as the untwisted box's), which leaves the
    8-point estimate of F undetermined."""
    return FiducialTarget(family, (
        Tag(ids[0], 0.08, pose_from_xyz_rpy([-0.05, -0.02, 0.02, 0.0, np.radians(30), 0.0])),
        Tag(ids[1], 0.08, pose_from_xyz_rpy([0.05, 0.02, 0.02, 0.0, np.radians(-30), 0.0])),
    ))


DEFAULT = _roof("apriltag_36h11", (0, 1))
"""The default fiducial target (``config/targets/apriltag.yaml``): two AprilTags on a roof."""
TARGETS = {
    "apriltag": DEFAULT,
    "aruco": _roof("aruco_4x4_50", (3, 7)),
    "apriltag_one": FiducialTarget("apriltag_36h11", (Tag(0, 0.12, np.eye(4)),)),
}
"""The shipped fiducial targets by name: ``apriltag`` (``DEFAULT``), ``aruco`` (the same roof,
ArUco 4x4 tags 3 and 7), ``apriltag_one`` (one 12 cm tag in the target's xy plane: 4 coplanar
corners, the Jacobian law's only)."""


def _outline(corners: np.ndarray, per_side: int) -> np.ndarray:
    """3 x (4 per_side): a quadrilateral's sides sampled (a lens bends them)."""
    s = np.linspace(0.0, 1.0, per_side, endpoint=False)
    return np.hstack([corners[:, [i]] + (corners[:, [(i + 1) % 4]] - corners[:, [i]]) * s
                      for i in range(4)])


def _layers(target: FiducialTarget, tag: Tag, per_side: int = 8) -> list[tuple[int, np.ndarray]]:
    """What is painted of a tag, in order: (grey level, polygons k x 3 x m in the target frame):
    its paper, its black square as one polygon, densely sampled (its sides are what is
    measured), and its white cells."""
    cells = target.cells(tag)
    k = cells.shape[0]
    pitch = tag.size / k
    r, c = np.nonzero(~cells)
    x0, y0 = -tag.size / 2 + c * pitch, -tag.size / 2 + r * pitch
    x, y = np.array([x0, x0 + pitch, x0 + pitch, x0]), np.array([y0, y0, y0 + pitch, y0 + pitch])
    white = [_outline(np.array([x[:, i], y[:, i], np.zeros(4)]), 2) for i in range(len(r))]
    return [(value, np.array([_in_target(tag, p) for p in polys])) for value, polys in (
        (255, [_outline(_square(tag.size + 2 * pitch), per_side)]),
        (0, [_outline(_square(tag.size), 4 * k)]), (255, white))]


def _render(target: FiducialTarget, K: np.ndarray, imagesize: tuple[int, int],
            T: np.ndarray, D: Lens = render.NO_LENS, out: np.ndarray | None = None
            ) -> np.ndarray:
    """mono8 image of the target's tags on their white paper, the target at pose T (4x4) in the
    frame of a camera with intrinsics K and lens D (the image is black elsewhere). A tag whose
    printed face is turned away from the camera is not seen; the others are painted farthest
    first, each hiding what is behind its paper."""
    w, h = imagesize
    img = np.zeros((h, w), np.uint8) if out is None else out
    img.fill(0)
    centres = T[:3, :3] @ np.array([t.pose[:3, 3] for t in target.tags]).T + T[:3, 3:]
    normals = T[:3, :3] @ np.array([t.pose[:3, 2] for t in target.tags]).T  # the tags' +z
    facing = np.sum(normals * centres, axis=0) > 0  # its face (seen from -z) towards the camera
    for i in sorted(np.flatnonzero(facing), key=lambda i: -np.linalg.norm(centres[:, i])):
        layers = target.layers[i]
        P = np.hstack([polys.transpose(1, 0, 2).reshape(3, -1) for _, polys in layers])
        Pc = T[:3, :3] @ P + T[:3, 3:]
        if not np.all(Pc[2] > 1e-6):
            continue
        uv = distort((K @ Pc)[:2] / Pc[2], K, D)
        to_px, at = [], 0
        for value, polys in layers:
            k, _, m = polys.shape
            to_px.append((value, uv[:, at:at + k * m].reshape(2, k, m).transpose(1, 0, 2)))
            at += k * m
        render.paint(img, to_px, inset=0.5, opaque=True)  # the squares' edges where they are
    return img


def aruco_detector(target: FiducialTarget) -> cv2.aruco.ArucoDetector:
    """OpenCV's detector for the target's family. Its corners need only be within
    ``EDGE_REACH`` px: ``corners`` refines them (``CORNER_REFINE_SUBPIX`` cost 1-8 ms more).
    No margin to the image's border (OpenCV's 3 px missed a whole 12 cm tag whose paper came
    within 5 px of it); a tag cut by the border has sides without an edge, which ``corners``
    refuses."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    params.minDistanceToBorder = 0
    return cv2.aruco.ArucoDetector(target.dictionary, params)


def _sample(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear intensities of ``image`` at the points ``uv`` (2 x ...)."""
    x = uv[0].astype(np.float32)
    y = uv[1].astype(np.float32)
    return cv2.remap(image, x.reshape(1, -1), y.reshape(1, -1), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)[0].astype(float).reshape(uv.shape[1:])


def _edge_points(image: np.ndarray, base: np.ndarray, normal: np.ndarray, reach: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel points of m step edges (2 x m x k image px, and m x k bool: an edge there)
    near the points ``base`` (2 x m x k px) along their unit ``normal`` (2 x m x k): the edge's
    place on the normal from the area under the intensity across it (``reach`` px either side,
    one per edge), levelled between its two ends. An area-sampled or blurred step keeps that
    area: the mid-level crossing of the interpolated profile was 0.07 px off, the area 0.01."""
    s = np.linspace(-1.0, 1.0, 49)  # times the reach
    offsets = reach[:, None] * s  # m x 49
    prof = _sample(image, base[..., None] + normal[..., None] * offsets[None, :, None])
    first, last = prof[..., :4].mean(axis=-1), prof[..., -4:].mean(axis=-1)
    ok = np.abs(last - first) > 40
    frac = (prof - last[..., None]) / np.where(ok, first - last, 1.0)[..., None]  # 1 before it
    ds = (offsets[:, 1] - offsets[:, 0])[:, None]
    area = ds * (frac[..., 1:-1].sum(axis=-1) + 0.5 * (frac[..., 0] + frac[..., -1]))
    return base + normal * (area - reach[:, None])[None], ok


def _sides(a: np.ndarray, b: np.ndarray, K: np.ndarray, D: Lens
           ) -> tuple[np.ndarray, np.ndarray]:
    """Where to look for the m sides from ``a`` to ``b`` (2 x m ideal px of K): the images of
    ``EDGE_SAMPLES`` points along each (through the lens: a side is curved in the image) and
    their unit normals there (2 x m x k each)."""
    t = np.linspace(*EDGE_SPAN, EDGE_SAMPLES)
    along = (a[:, :, None] + (b - a)[:, :, None] * t)
    h = 0.5 * (b - a)[:, :, None] / np.linalg.norm(b - a, axis=0)[:, None]  # half a px
    ends = [distort((along + d).reshape(2, -1), K, D).reshape(along.shape) for d in (-h, h)]
    tangent = ends[1] - ends[0]
    normal = np.array([-tangent[1], tangent[0]]) / np.hypot(*tangent)
    return 0.5 * (ends[0] + ends[1]), normal


def _lines(points: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """m x 3: the lines (a, b, c; a² + b² = 1) a x + b y + c = 0 fitted to the ``ok`` of each
    row of points (2 x m x k), total least squares (the principal axis of their scatter)."""
    w = ok.astype(float)
    c = (points * w).sum(axis=-1) / w.sum(axis=-1)
    d = (points - c[..., None]) * w
    theta = 0.5 * np.arctan2(2 * (d[0] * d[1]).sum(axis=-1),
                             (d[0] ** 2).sum(axis=-1) - (d[1] ** 2).sum(axis=-1))
    a, b = -np.sin(theta), np.cos(theta)
    return np.column_stack([a, b, -(a * c[0] + b * c[1])])


def corners(image: np.ndarray, target: FiducialTarget, K: np.ndarray, D: Lens = render.NO_LENS,
            aruco: cv2.aruco.ArucoDetector | None = None,
            roi: tuple[int, int, int, int] | None = None, min_perimeter: float = 0.0
            ) -> tuple[np.ndarray, np.ndarray]:
    """The target's corners in a mono8 image, in ``points()`` order: (2 x 4n ideal px of K,
    NaN where a tag was not found; 4n bool found). The tags are looked for in ``roi`` (x0, y0,
    x1, y1 image px; None: the whole image), none of a perimeter below ``min_perimeter`` px
    (OpenCV's default otherwise: 3 % of the image's side; the contours of a tag's cells, which
    cv2.aruco decodes as candidates, took 8-10 ms of a region's 9-11). Each side's sub-pixel
    edge points are undistorted before the line fit; a lens bends the sides, so they are looked
    for again along the curves the first lines make (a 270 px side near the image's corner
    bows by more than the edge search's reach: its corners were 0.56 px off). A tag with a
    side of fewer than half its points on an edge, or not straight (``EDGE_RMS``), is not
    found."""
    n = len(target.tags)
    uv = np.full((2, 4 * n), np.nan)
    found = np.zeros(4 * n, bool)
    x0, y0, x1, y1 = roi or (0, 0, image.shape[1], image.shape[0])
    aruco = aruco or aruco_detector(target)
    params = aruco.getDetectorParameters()
    params.minMarkerPerimeterRate = max(MIN_PERIMETER_RATE, min_perimeter / max(x1 - x0, y1 - y0))
    aruco.setDetectorParameters(params)
    quads, ids, _ = aruco.detectMarkers(image[y0:y1, x0:x1])
    index = {t.id: i for i, t in enumerate(target.tags)}
    tags = [(index[int(i)], q) for q, i in zip(quads, [] if ids is None else ids.ravel(),
                                               strict=True) if int(i) in index]
    if not tags:
        return uv, found
    q = np.hstack([quad.reshape(4, 2).T for _, quad in tags]).astype(float) + [[x0], [y0]]
    nxt = (np.arange(q.shape[1]) // 4) * 4 + (np.arange(q.shape[1]) + 1) % 4  # side k: k, k+1
    ideal = undistort(q, K, D)
    cells = target.dictionary.markerSize + 2
    for _ in range(2 if D.distorted else 1):  # again along the sides the first pass found
        base, normal = _sides(ideal, ideal[:, nxt], K, D)
        # within the border's cells on either side: across a side they span its neighbours'
        # length over the cells (a tag seen at a grazing angle: 4 px, against 3 px of reach)
        span = np.linalg.norm(base[:, :, -1] - base[:, :, 0], axis=0)
        length = (span / (EDGE_SPAN[1] - EDGE_SPAN[0])).reshape(-1, 4)
        across = np.minimum(length, np.minimum(np.roll(length, 1, axis=1),
                                               np.roll(length, -1, axis=1))).ravel()
        reach = np.minimum(EDGE_REACH, 0.4 * across / cells)
        pts, ok = _edge_points(image, base, normal, reach)
        pts = undistort(pts.reshape(2, -1), K, D).reshape(pts.shape)
        lines = _lines(pts, ok)
        x = np.cross(np.roll(lines.reshape(-1, 4, 3), 1, axis=1), lines.reshape(-1, 4, 3))
        ideal = (x[..., :2] / x[..., 2:]).reshape(-1, 2).T  # corner k: sides k-1 and k meet
    off = lines[:, :1] * pts[0] + lines[:, 1:2] * pts[1] + lines[:, 2:]  # px from its line
    rms = np.sqrt(np.sum(np.where(ok, off, 0.0) ** 2, axis=1) / np.maximum(ok.sum(axis=1), 1))
    whole = ((ok.sum(axis=1) >= EDGE_SAMPLES // 2) & (rms <= EDGE_RMS)).reshape(-1, 4).all(axis=1)
    for j, ((i, _), good) in enumerate(zip(tags, whole, strict=True)):
        if good:
            uv[:, 4 * i:4 * i + 4] = ideal[:, 4 * j:4 * j + 4]
            found[4 * i:4 * i + 4] = True
    return uv, found


class TagDetector:
    """The features of a fiducial target in mono8 images, as ``detection.DotDetector`` gives
    the dots' (``detect`` returns a ``detection.Detection``): the corners (``corners``), the
    target's pose by PnP, each corner's depth by it. With two tags or more seen the 8 corners
    are not coplanar and SQPnP has one answer; one tag alone is a square, whose IPPE pose is
    ambiguous on a small tag (two poses, mirrored about the line of sight, fit it about as
    well): the one nearer the last pose is taken, else the better fitting. The tags are looked
    for around where the last pose puts their paper (``roi_margin`` px more), in the whole image
    when one is not there, and none smaller than half the smallest one at the last pose (a
    1000x1000 image takes ``cv2.aruco`` 7-12 ms, the region 1-2 ms)."""

    def __init__(self, target: FiducialTarget, K: np.ndarray, D: Lens,
                 imagesize: tuple[int, int], tolerance: float = 5.0, roi_margin: int = 40):
        self.target, self.K, self.D, self.imagesize = target, np.asarray(K, float), D, imagesize
        self.tolerance, self.roi_margin = float(tolerance), int(roi_margin)
        self.points = target.points()
        self.paper = np.hstack([layers[0][1][0] for layers in target.layers])  # its outline
        self.aruco = aruco_detector(target)
        self.last: np.ndarray | None = None  # the last pose (4x4)
        self.roi: tuple[int, int, int, int] | None = None
        self.min_perimeter = 0.0  # px, of a tag in the region

    def reset(self) -> None:
        self.last, self.roi = None, None

    def detect(self, image: np.ndarray) -> Detection:
        """The corners of one mono8 image (``Detection``): a corner is visible when its tag is
        found and the pose reprojects every found corner within ``tolerance`` px."""
        n = self.points.shape[1]
        uv, found = corners(image, self.target, self.K, self.D, self.aruco, self.roi,
                            self.min_perimeter)
        if self.roi is not None and not found.all():  # left the region: the whole image
            uv, found = corners(image, self.target, self.K, self.D, self.aruco)
        missing = sorted({self.target.tags[i // 4].id for i in np.flatnonzero(~found)})
        if found.sum() < 4:
            return self._lost(f"target not found: tags {missing} not seen")
        T = self._pose(uv[:, found], found)
        Pc = T[:3, :3] @ self.points + T[:3, 3:]
        reprojected = (self.K @ Pc)[:2] / Pc[2]
        residual = np.linalg.norm(reprojected[:, found] - uv[:, found], axis=0)
        rms = float(np.sqrt(np.mean(residual ** 2)))
        if residual.max() > self.tolerance:
            return self._lost(f"the tags' pose reprojects a corner {residual.max():.1f} px off "
                              f"(tolerance {self.tolerance:g} px)")
        visible = found & (Pc[2] > 0) & in_image(uv, self.imagesize)
        self.last = T
        self._region(T)
        return Detection(np.where(visible, uv, np.nan), np.where(visible, Pc[2], np.nan),
                         visible, np.zeros(n, bool), T, rms,
                         f"tags {missing} not seen" if missing else "")

    def _region(self, T: np.ndarray) -> None:
        """The next search's region: where the tags' paper is at pose T (image px,
        ``roi_margin`` more; None when some of it is behind the camera or the region is empty)
        and half the smallest black square's perimeter there."""
        self.roi, self.min_perimeter = None, 0.0
        Pc = T[:3, :3] @ np.hstack([self.paper, self.points]) + T[:3, 3:]
        if not np.all(Pc[2] > 1e-6):
            return
        px = distort((self.K @ Pc)[:2] / Pc[2], self.K, self.D)
        lo = np.floor(px.min(axis=1)).astype(int) - self.roi_margin
        hi = np.ceil(px.max(axis=1)).astype(int) + self.roi_margin
        w, h = self.imagesize
        x0, y0, x1, y1 = max(lo[0], 0), max(lo[1], 0), min(hi[0], w), min(hi[1], h)
        if x1 - x0 < 2 or y1 - y0 < 2:
            return
        squares = px[:, self.paper.shape[1]:].T.reshape(-1, 4, 2)
        sides = np.linalg.norm(squares - np.roll(squares, 1, axis=1), axis=2).sum(axis=1)
        self.roi, self.min_perimeter = (x0, y0, x1, y1), 0.5 * float(sides.min())

    def _lost(self, reason: str) -> Detection:
        n = self.points.shape[1]
        self.reset()
        return Detection(np.full((2, n), np.nan), np.full(n, np.nan), np.zeros(n, bool),
                         np.zeros(n, bool), None, float("nan"), reason)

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

