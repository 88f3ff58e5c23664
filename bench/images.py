"""Does the camera image disturb control? run_all with and without 30 Hz images, side by side.

    .venv/bin/python bench/images.py --repeats 3

Each run is ``run_all.py`` on the default scenario (Jacobian law, recorder on). Without images:
``--image-rate 0``. With images: ``--image-rate 30``, the recorder takes /camera/image_raw and one
more process subscribes to it. Reported per condition: time to converge (sim s), the controller's
holds for late or stale inputs after it started servoing ("old features", "stale features",
"stale joint states"), and the images the recorder got. ``FASTRTPS_DEFAULT_PROFILES_FILE=FILE``
runs it with another Fast DDS profile (an empty one: rmw_fastrtps's defaults).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from loop import start_image_reader, stop_image_reader
from rclpy.serialization import deserialize_message

from annvs_bag.bagfile import BagReader
from annvs_msgs_py import convert, topics
from annvs_msgs_py.schemas import message_class
from annvs_msgs_py.status import StatusCode
from annvs_rclpy import launch

ROOT = Path(__file__).resolve().parent.parent
LATE = (StatusCode.OLD_FEATURES, StatusCode.STALE_FEATURES, StatusCode.STALE_JOINT_STATES)


def holds(bag: Path) -> int:
    """Statuses holding for a late or stale input after the first servoing one."""
    cls, started, n = message_class("diagnostic_msgs/msg/DiagnosticArray"), False, 0
    for m in BagReader(bag).messages():
        if topics.match(m.topic, (topics.SERVO_STATUS,)) is None:
            continue
        code = convert.from_status(deserialize_message(m.data, cls)).code
        started = started or code == StatusCode.SERVOING
        n += started and code in LATE
    return n


def run(image_rate: float, out: Path) -> dict:
    domain = launch.held_domain_id()
    env = launch.ros_env(domain)
    reader = start_image_reader(env) if image_rate else None
    try:
        subprocess.run([sys.executable, str(ROOT / "run_all.py"), "--no-progress",
                        "--domain-id", str(domain), "--image-rate", str(image_rate),
                        "--out", str(out)], env=env, check=False, stdout=subprocess.DEVNULL)
    finally:
        if reader is not None:
            stop_image_reader(reader)
    s = json.loads((out / "summary.json").read_text())
    return {"converge": s["time_to_converge_s"] or float("nan"), "holds": holds(out / "bag"),
            "images": s["message_counts"].get(topics.IMAGE_RAW, 0)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="annvs-bench-images-"))
    rows = {rate: [run(rate, tmp / f"{rate:.0f}-{i}") for i in range(args.repeats)]
            for rate in (0.0, 30.0)}
    print("\n| image | runs | time to converge, sim s (each) | median | late/stale holds "
          "| images recorded |")
    print("|---|---|---|---|---|---|")
    for rate, rs in rows.items():
        t = [r["converge"] for r in rs]
        print(f"| {'none' if not rate else f'{rate:.0f} Hz, recorder + 1 reader'} | {len(rs)} "
              f"| {', '.join(f'{v:.2f}' for v in t)} | {np.median(t):.2f} "
              f"| {sum(r['holds'] for r in rs)} | {', '.join(str(r['images']) for r in rs)} |")


if __name__ == "__main__":
    main()
