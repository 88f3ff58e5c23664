"""Still targets read as moving: per family and law, how many still-target runs the servo read as
a moving target (its ∂ê/∂t average above ``tracking_rate`` plus ``tracking_gap_share`` of the
camera's own feature rate: those steps run at ``tracking_gain``), for how many frames, and the
steps to converge with ``tracking_gain`` at its default and at 0 (``annvs-bench``'s rows, twice).

    .venv/bin/python bench/still_targets.py --starts 200 --json out/still_targets.json
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from report import Report, add_json_argument

from annvs_controller.ann import SHIPPED_MODEL
from annvs_learning.evaluate import evaluate
from annvs_msgs_py.defaults import TRACKING_GAIN
from annvs_scenarios.scenarios import FAMILIES


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--model", type=Path, default=SHIPPED_MODEL)
    p.add_argument("--starts", type=int, default=200)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--families", nargs="+", choices=list(FAMILIES), default=None)
    add_json_argument(p)
    a = p.parse_args()
    t0 = time.perf_counter()
    rows = {g: evaluate(a.model, a.starts, a.workers, families=a.families, progress=False,
                        refine=(0,), teachers=("jacobian",), tracking_gain=g)
            for g in (TRACKING_GAIN, 0.0)}
    rep = Report("still_targets")
    out = []
    for key, r in rows[TRACKING_GAIN].items():
        if not r["still_runs"]:
            continue  # the moving family: no still target
        r0 = rows[0.0][key]
        out.append((*key, f"{r['still_read_moving']}/{r['still_runs']}",
                    r["still_moving_steps"], r["steps"], r0["steps"],
                    f"{100 * r['success']:.1f} / {100 * r0['success']:.1f} %"))
    rep.table("still", [("family", "s"), ("law", "s"),
                        (f"still runs read as moving (tracking_gain {TRACKING_GAIN:g})", "s"),
                        ("their frames (median)", ".0f"),
                        (f"steps (median), tracking_gain {TRACKING_GAIN:g}", ".0f"),
                        ("steps (median), tracking_gain 0", ".0f"),
                        (f"success, tracking_gain {TRACKING_GAIN:g} / 0", "s")], out)
    rep.note(f"{a.starts} held-out seeds per row, model {a.model}, "
             f"{time.perf_counter() - t0:.0f} s wall on {a.workers} workers")
    rep.write(a.json)


if __name__ == "__main__":
    main()
