"""What a camera sees of the target: printed discs in true perspective, and their blobs back.

The target's dots are discs of radius ``radius`` (m) centred on its points, printed in the
planes of the box's ±z faces (normal: the target's z axis). In an image a disc is an ellipse
(a curve, through a distorting lens) whose centroid is not the image of the disc's centre:
``centroid_bias`` is that difference, which the detector takes off (``annvs_vision.detection``).

Rendering (``render``): each disc's outline (``N_OUTLINE`` points) is projected through the
camera and its lens (``lens.distort``, ``cv2.projectPoints``) and filled on a grid
``SUPERSAMPLE`` times finer than the pixels, which is then averaged down: a pixel's level is
the share of it the disc covers (to 1/64 and 1/255), white (255) on black. Optional box edges
in grey (``EDGE_LEVEL``, straight lines between the points' images: cosmetic), below the
detection threshold, Gaussian blur and pixel noise. Detection (``blobs``): threshold, outer
contours, intensity-weighted centroid of each blob (image moments), in a region of interest;
``match`` puts detections in target order by the nearest unique reference.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from annvs_vision.lens import Lens, distort

N_OUTLINE = 128  # the inscribed polygon of a disc 20 px across is 0.006 px inside its circle
SUPERSAMPLE = 8
EDGE_LEVEL = 60
THRESHOLD = 100
BOX_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
             (0, 4), (1, 5), (2, 6), (3, 7))
"""Edges of ``target.box_points`` (vertex index pairs)."""
NO_LENS = Lens()


def disc_outlines(points: np.ndarray, radius: float, n: int = N_OUTLINE) -> np.ndarray:
    """(N, 3, n) outlines of the discs of ``radius`` (m) centred on ``points`` (3xN, target
    frame, m), in the target's xy planes, counter-clockwise about +z."""
    phi = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = radius * np.array([np.cos(phi), np.sin(phi), np.zeros(n)])
    return np.asarray(points, dtype=float).T[:, :, None] + ring[None]


def image_outlines(
    K: np.ndarray, D: Lens, T: np.ndarray, outlines: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """((N, 2, n) image pixels, (N,) in front) of ``outlines`` ((N, 3, n), target frame) seen
    from a camera with intrinsics K and lens D, the target at pose T (4x4) in the camera frame.
    A disc is in front when all its outline is (its pixels are NaN otherwise)."""
    N, _, n = outlines.shape
    Pc = np.einsum("ij,kjn->kin", T[:3, :3], outlines) + T[:3, 3][None, :, None]
    front = np.all(Pc[:, 2] > 1e-6, axis=1)
    uv = np.full((N, 2, n), np.nan)
    if front.any():
        P = Pc[front].transpose(1, 0, 2).reshape(3, -1)
        ideal = (K @ P)[:2] / P[2]
        uv[front] = distort(ideal, K, D).reshape(2, -1, n).transpose(1, 0, 2)
    return uv, front


def outline_centroids(uv: np.ndarray) -> np.ndarray:
    """2xN area centroids of closed polygons ((N, 2, n) vertices; the shoelace formula)."""
    x, y = uv[:, 0], uv[:, 1]
    xn, yn = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
    cross = x * yn - xn * y
    area6 = 3.0 * cross.sum(axis=1)
    return np.array([((x + xn) * cross).sum(axis=1), ((y + yn) * cross).sum(axis=1)]) / area6


def centroid_bias(
    K: np.ndarray, D: Lens, T: np.ndarray, points: np.ndarray, radius: float
) -> np.ndarray:
    """2xN image pixels: the centroid of each disc's image minus the image of its centre, the
    target at pose T (4x4) in the camera frame (NaN for a disc not in front). A disc of 5 mm at
    0.5 m, tilted 30°, is 0.03 px; the lens adds its curvature across the disc."""
    uv, front = image_outlines(K, D, T, disc_outlines(points, radius))
    Pc = T[:3, :3] @ points + T[:3, 3:]
    with np.errstate(divide="ignore", invalid="ignore"):
        centre = distort((K @ Pc)[:2] / Pc[2], K, D)
    return np.where(front, outline_centroids(uv) - centre, np.nan)


def render(
    K: np.ndarray,
    imagesize: tuple[int, int],
    T: np.ndarray,
    points: np.ndarray,
    radius: float,
    D: Lens = NO_LENS,
    edges: tuple[tuple[int, int], ...] | None = None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """mono8 image (height x width) of the discs of ``radius`` (m) on ``points`` (3xN, target
    frame), the target at pose T (4x4) in the frame of a camera with intrinsics K, lens D.
    ``edges`` (index pairs) are drawn between points in front of the camera. ``out``: an image
    buffer to reuse (cleared first)."""
    w, h = imagesize
    img = np.zeros((h, w), np.uint8) if out is None else out
    img.fill(0)
    if edges:
        uv, front = image_outlines(K, D, T, np.asarray(points, dtype=float).T[:, :, None])
        fixed = np.rint(np.nan_to_num(uv[:, :, 0]) * 16).astype(np.int64)
        for i, j in edges:
            if front[i] and front[j] and np.all(np.abs(uv[[i, j], :, 0]) < 1e5):
                cv2.line(img, tuple(fixed[i].tolist()), tuple(fixed[j].tolist()), EDGE_LEVEL,
                         1, cv2.LINE_AA, 4)
    outlines, front = image_outlines(K, D, T, disc_outlines(points, radius))
    return fill(img, outlines[front])


def fill(img: np.ndarray, outlines: np.ndarray) -> np.ndarray:
    """``img`` (mono8) with the closed outlines ((M, 2, n) px) filled white, each pixel at the
    share of it they cover (module docstring), in place; where two overlap, the brighter."""
    for poly in outlines:
        paint(img, [(255, [poly])])
    return img


def paint(img: np.ndarray, layers: list[tuple[int, list[np.ndarray] | np.ndarray]],
          inset: float = 0.0, opaque: bool = False) -> np.ndarray:
    """``img`` (mono8) with ``layers`` painted in order, each a grey level and its closed
    polygons (2 x m px; or k x 2 x m, k of m vertices), on a grid ``SUPERSAMPLE`` finer than
    the pixels around them, averaged down and kept where brighter than the image (light on
    black: the discs); ``opaque``: over the image, the first layer's polygons hiding what is
    under them by the share of each pixel they cover (a tag's paper over a farther tag); in
    place. ``inset`` (fine pixels): every side moved inwards first (cv2.fillPoly rounds
    vertices to the grid and fills the pixels on the boundary: half a fine pixel more on
    every side)."""
    h, w = img.shape
    S = SUPERSAMPLE
    every = np.hstack([p for _, polys in layers for p in polys])
    x0, y0 = np.floor(every.min(axis=1)).astype(int) - 1
    x1, y1 = np.ceil(every.max(axis=1)).astype(int) + 2
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 <= x0 or y1 <= y0:
        return img
    fine = np.zeros(((y1 - y0) * S, (x1 - x0) * S), np.uint8)
    size, patch, cover = (x1 - x0, y1 - y0), img[y0:y1, x0:x1], None
    opaque = opaque and patch.any()  # over black, opaque is the same as the brighter
    for k, (value, polys) in enumerate(layers):
        # a pixel k spans [k - 1/2, k + 1/2); the fine grid's centres are (i + 1/2)/S of it
        fixed = [np.rint(((_inset(p, inset / S) if inset else p) - np.array([[x0], [y0]]) + 0.5)
                         * S * 16 - 8).astype(np.int32).swapaxes(-1, -2) for p in
                 (polys if isinstance(polys, list) else [polys])]
        pts = [q for f in fixed for q in (f if f.ndim == 3 else [f])]
        cv2.fillPoly(fine, pts, value, cv2.LINE_8, 4)
        if k == 0 and opaque:  # the share of each pixel the first layer covers (of 255)
            cover = cv2.resize(fine, size, interpolation=cv2.INTER_AREA)
    # the mean of each S x S block, rounded (the grid holds only 0 and 255: 127.5, the one tie,
    # rounds up as np.rint does); 6x faster than numpy's mean
    level = cv2.resize(fine, size, interpolation=cv2.INTER_AREA)
    if cover is None:
        np.maximum(patch, level, out=patch)
    else:  # what the polygons leave of the image, and theirs
        left = (patch.astype(np.uint16) * (255 - cover) + 127) // 255
        patch[:] = np.minimum(left + level, 255)
    return img


def _inset(poly: np.ndarray, delta: float) -> np.ndarray:
    """A closed polygon (2 x m px; or k x 2 x m, k polygons) with every side moved ``delta`` px
    inwards."""
    e = np.roll(poly, -1, axis=-1) - poly
    ex, ey = e[..., 0, :], e[..., 1, :]
    n = np.stack([-ey, ex], axis=-2) / np.hypot(ex, ey)[..., None, :]
    x, y = poly[..., 0, :], poly[..., 1, :]
    area = np.sum(x * np.roll(y, -1, axis=-1) - np.roll(x, -1, axis=-1) * y, axis=-1)
    n = n * np.where(area < 0, -1.0, 1.0)[..., None, None]  # clockwise: the normals point out
    prev = np.roll(n, 1, axis=-1)
    return poly + delta * (prev + n) / (1.0 + np.sum(prev * n, axis=-2))[..., None, :]


def degrade(
    image: np.ndarray, blur: float = 0.0, noise: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """``image`` (mono8) with a Gaussian blur of ``blur`` px (σ) and Gaussian pixel noise of
    ``noise`` grey levels (σ), in place."""
    if blur > 0:
        cv2.GaussianBlur(image, (0, 0), blur, dst=image)
    if noise > 0:
        rng = rng or np.random.default_rng()
        noisy = image + rng.standard_normal(image.shape, dtype=np.float32) * noise
        np.clip(noisy, 0, 255, out=noisy)
        image[:] = np.rint(noisy)
    return image


@functools.cache
def _disc(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def blobs(
    image: np.ndarray, min_pixels: int = 4, mask: np.ndarray | None = None,
    background: float = 0.0, margin: int = 1,
    roi: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """Sub-pixel centres (2xM px) of the bright blobs of a mono8 image: pixels above
    ``THRESHOLD`` form blobs (outer contours); each centre is the centroid of the blob and the
    pixels within ``margin`` of it (its rim, a blurred dot's tails; not a neighbour's further
    away), weighted by intensity above ``background`` (image moments). Blobs whose bounding
    box has fewer than ``min_pixels`` pixels, or that touch the image border or the edge of
    ``roi`` (x0, y0, x1, y1: the part of the image searched; cut dots, biased centres), are
    ignored. ``mask``: a buffer of the image's size to reuse (a fresh 1 MB allocation per
    frame costs more than the detection itself)."""
    x0, y0, x1, y1 = roi or (0, 0, image.shape[1], image.shape[0])
    view = image[y0:y1, x0:x1]
    mask = None if mask is None else mask[y0:y1, x0:x1]
    _, mask = cv2.threshold(view, THRESHOLD, 255, cv2.THRESH_BINARY, dst=mask)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    h, w = view.shape
    out = []
    for c in contours:
        x, y, bw, bh = cv2.boundingRect(c)
        if bw * bh < min_pixels or x == 0 or y == 0 or x + bw == w or y + bh == h:
            continue
        xa, ya = max(x - margin, 0), max(y - margin, 0)
        patch = view[ya:min(y + bh + margin, h), xa:min(x + bw + margin, w)]
        own = np.zeros(patch.shape, np.uint8)  # the blob and what is within margin of it
        cv2.drawContours(own, [c - np.array([xa, ya])], -1, 255, -1)
        own = cv2.dilate(own, _disc(margin))
        weights = cv2.subtract(patch, background) if background > 0 else patch
        m = cv2.moments(cv2.bitwise_and(weights, own))
        if m["m00"] > 0:
            out.append((x0 + xa + m["m10"] / m["m00"], y0 + ya + m["m01"] / m["m00"]))
    return np.array(out, dtype=float).T.reshape(2, -1)


def match_index(found: np.ndarray, reference: np.ndarray, gate: float) -> np.ndarray:
    """The detection (column of ``found``, 2xM) of each reference point (2xN), -1 for none:
    repeatedly pair the closest unassigned (reference, detection), up to ``gate`` px.
    References that are NaN match nothing."""
    n, m = reference.shape[1], found.shape[1]
    index = np.full(n, -1)
    if m == 0 or n == 0:
        return index
    d = np.linalg.norm(reference[:, :, None] - found[:, None, :], axis=0)
    d[~np.isfinite(d)] = np.inf
    used = np.zeros(m, bool)
    for k in np.argsort(d, axis=None):
        i, j = divmod(int(k), m)
        if d[i, j] > gate:
            break
        if index[i] < 0 and not used[j]:
            index[i], used[j] = j, True
    return index


def match(found: np.ndarray, reference: np.ndarray, gate: float) -> tuple[np.ndarray, np.ndarray]:
    """Detected centres (2xM) in target order (``match_index``): (uv 2xN, matched N bool), uv
    NaN where unmatched."""
    index = match_index(found, reference, gate)
    matched = index >= 0
    uv = np.full((2, reference.shape[1]), np.nan)
    uv[:, matched] = found[:, index[matched]]
    return uv, matched
