"""Cost of one camera frame (annvs_vision.Scene), without ROS: prints a markdown table.

    .venv/bin/python bench/camera_frame.py [--frames 2000] [--cv-threads 1]

Rows: the projected path (projection, interaction matrix, F, epipoles), the image path at
1000 x 1000 (render, the image's CDR read, detect while tracking and acquiring), the features
node's frame (read + detect + F; goal: 50 Hz within 0.3 of a core, issue 38) and a full
detected frame of the camera node; then the same for the AprilTag roof (``fiducials.DEFAULT``:
render, corners while tracking and acquiring, the features node's frame; goal 0.3 of a core,
issue 39).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import cv2
import numpy as np
from report import Report, add_json_argument

from annvs_msgs_py import convert
from annvs_msgs_py.poses import pose_from_xyz_rpy
from annvs_vision import fiducials
from annvs_vision import image as img
from annvs_vision.image_features import ImageFeatures
from annvs_vision.scene import Scene
from annvs_vision.target import box_points
from annvs_vision.targets import Dots


def measure(fn: Callable[[], object], frames: int) -> np.ndarray:
    """Wall time (us) of each of ``frames`` calls, after a few warm-up calls."""
    for _ in range(10):
        fn()
    out = np.empty(frames)
    for i in range(frames):
        t0 = time.perf_counter_ns()
        fn()
        out[i] = (time.perf_counter_ns() - t0) / 1e3
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000, help="frames per cheap row")
    parser.add_argument("--cv-threads", type=int, default=1, help="OpenCV threads (node: 1)")
    add_json_argument(parser)
    args = parser.parse_args()
    frames = args.frames
    cv2.setNumThreads(args.cv_threads)
    twisted = box_points(twist=np.radians(20))
    projected = Scene(target=twisted, noise_sigma=0.2, seed=0)
    detected = Scene(target=twisted, feature_source="detected", noise_sigma=0.2, seed=0)
    estimated = Scene(target=twisted, fundamental_source="estimated", seed=0)
    T = projected.desired_camera_pose(0.0) @ pose_from_xyz_rpy([0.05, -0.03, -0.1, 0.1, 0.1, 0.2])

    def frame(scene: Scene) -> Callable[[], object]:
        def run():
            f = scene.observe(T, 0.0)
            scene.camera.visjac_p(f.uv, f.depth)
            return scene.epipolar(T, 0.0, f)
        return run

    f = projected.project(T, 0.0)
    buffer = np.zeros((1000, 1000), np.uint8)
    image = projected.render(T, 0.0)
    raw = convert.image_cdr(image, "mono8", "camera_optical", 1.0)
    camera = convert.camera_model(convert.to_camera_info(projected.camera.K, (1000, 1000),
                                                         "camera_optical"))
    core = ImageFeatures(Dots(twisted), projected.desired_pose).with_camera(camera)
    core.frame(image)  # acquired: the rows below track, as every frame after the first does
    tags = Scene(target=fiducials.DEFAULT, seed=0)
    tag_image = tags.render(T, 0.0)
    tag_raw = convert.image_cdr(tag_image, "mono8", "camera_optical", 1.0)
    tag_core = ImageFeatures(fiducials.DEFAULT, tags.desired_pose).with_camera(camera)
    tag_core.frame(tag_image)

    def features_frame(core: ImageFeatures, raw: bytes) -> Callable[[], object]:
        def run():  # annvs-features' work on one image, but the publishing
            pixels, encoding, _, _ = convert.image_from_cdr(raw)
            f, _ = core.frame(img.mono8(pixels, encoding))
            return core.epipolar(f)
        return run

    def acquire(core: ImageFeatures, image: np.ndarray) -> Callable[[], object]:
        def run():
            core.detector.reset()
            return core.frame(image)
        return run

    n_img = max(frames // 5, 50)
    rows = [
        ("project_point (8 points)", measure(lambda: projected.project(T, 0.0), frames)),
        ("observe, projected + noise", measure(lambda: projected.observe(T, 0.0), frames)),
        ("visjac_p (16 x 6)", measure(lambda: projected.camera.visjac_p(f.uv, f.depth), frames)),
        ("F analytic + epipoles", measure(lambda: projected.epipolar(T, 0.0, f), frames)),
        ("**projected frame** (observe + visjac_p + F + epipoles)",
         measure(frame(projected), frames)),
        ("F estimated (OpenCV 8-point) + epipoles", measure(lambda: estimated.epipolar(T, 0.0, f),
                                                              frames)),
        ("render 1000x1000 (discs in perspective), reused buffer",
         measure(lambda: projected.render(T, 0.0, buffer), n_img)),
        ("image_from_cdr (1 MB Image)", measure(lambda: convert.image_from_cdr(raw), n_img)),
        ("detect, tracking (region of interest, PnP, bias)",
         measure(lambda: core.detector.detect(image), n_img)),
        ("detect, acquiring (whole image, P3P hypotheses)",
         measure(acquire(core, image), max(n_img // 10, 20))),
        ("**features frame** (image_from_cdr + detect + F + epipoles: annvs-features)",
         measure(features_frame(core, raw), n_img)),
        ("**detected frame** (render + detect + visjac_p + F + epipoles)",
         measure(frame(detected), n_img)),
        ("tags: render 1000x1000 (two AprilTags in perspective), reused buffer",
         measure(lambda: tags.render(T, 0.0, buffer), n_img)),
        ("tags: corners, tracking (region, cv2.aruco, edge lines, PnP)",
         measure(lambda: tag_core.detector.detect(tag_image), n_img)),
        ("tags: corners, acquiring (whole image)",
         measure(acquire(tag_core, tag_image), max(n_img // 10, 20))),
        ("**tags: features frame** (image_from_cdr + corners + F + epipoles: annvs-features)",
         measure(features_frame(tag_core, tag_raw), n_img)),
    ]
    rep = Report("camera_frame")
    rep.note(f"camera frame cost, {frames} frames per row ({n_img} for image rows), "
             f"OpenCV threads {cv2.getNumThreads()}\n")
    rep.table("frame", [("step", "s"), ("median (µs)", ".1f"), ("p95 (µs)", ".1f"),
                        ("core share at 50 Hz", ".2%")],
              [(name, np.median(us), np.percentile(us, 95), np.median(us) * 50 / 1e6)
               for name, us in rows])
    rep.write(args.json)


if __name__ == "__main__":
    main()
