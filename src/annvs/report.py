"""What a run of ``annvs-run`` reports: its summary (``summary.json``) and the table that sets
several runs side by side."""

from __future__ import annotations

import sys

import numpy as np

from annvs.cli import node_params
from annvs.monitor import Monitor
from annvs_bag import bagfile
from annvs_msgs_py import topics
from annvs_scenarios.episodes import pose_error
from annvs_scenarios.scenarios import Scenario


def summarise(args, scenario: Scenario, monitor: Monitor, outcome: str) -> dict:
    """The summary of one run (``summary.json``): outcome, final status and pose error,
    tracking statistics, message counts (the bag's, else the monitor's), bag and logs."""
    s = monitor.status
    bag, counts = None, dict(monitor.counts)
    if not args.no_record:
        try:
            bag, counts = str(args.out / "bag"), bagfile.counts(args.out / "bag")
        except bagfile.BagError as err:
            print(f"annvs: no bag: {err}", file=sys.stderr)
    mm = deg = None
    camera, target = monitor.pose(topics.CAMERA_POSE), monitor.pose(topics.TARGET_POSE)
    if camera is not None and target is not None:
        mm, deg = pose_error(camera, target @ scenario.desired_pose)
    return {
        "law": args.law, "outcome": outcome, "converged": outcome == "converged",
        "target_motion": args.target_motion, "time_to_track_s": monitor.tracking_at,
        "tracking": monitor.tracking(scenario.desired_pose)
        if args.target_motion != "static" else None,
        "final_status": s.message if s else None,
        "final_error_px": s.value("error_px") if s and np.isfinite(s.value("error_px")) else None,
        "time_to_converge_s": monitor.converged_at,
        "iterations": int(s.value("iteration", 0)) if s else 0,
        "final_pose_error_mm": mm, "final_pose_error_deg": deg, "seed": args.seed,
        "initial_q": [float(v) for v in scenario.q0], "message_counts": counts,
        "bag": bag,
        "logs": {name: str(args.out / f"{name}.log") for name in node_params(args, scenario)},
    }


def print_table(summaries: list[dict]) -> None:
    """The summaries side by side, one column per run."""
    keys = ["law", "outcome", "final_error_px", "time_to_converge_s", "iterations",
            "final_pose_error_mm", "final_pose_error_deg", "bag"]
    topics_seen = sorted({t for s in summaries for t in s["message_counts"]})
    rows = [(k, [s[k] for s in summaries]) for k in keys]
    if any(s["tracking"] for s in summaries):
        keys = ["time_to_track_s"] + [f"tracking {k}" for k in ("from_servo_time_s",
                "mean_error_px", "median_error_px", "p95_error_px", "mean_lag_mm", "p95_lag_mm")]
        rows += [(k, [s["tracking"].get(k.split()[-1]) if k.startswith("tracking") else s[k]
                      for s in summaries]) for k in keys]
    rows += [(f"count {t}", [s["message_counts"].get(t) for s in summaries]) for t in topics_seen]
    width = max(len(k) for k, _ in rows)
    cell = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)  # noqa: E731
    widths = [max(len(cell(vals[i])) for _, vals in rows) for i in range(len(summaries))]
    for k, vals in rows:
        print(f"  {k:<{width}}  " + "  ".join(f"{cell(v):<{w}}" for v, w in zip(vals, widths,
                                                                                strict=True)))
