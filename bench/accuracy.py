"""Closed-loop accuracy of the Jacobian-inverse law over seeded envelope starts (ROS-free).

    .venv/bin/python bench/accuracy.py            # 1000 starts, 2 worker processes
    .venv/bin/python bench/accuracy.py --n 100

Each start is ``random_scenario(seed)`` (±30°, ±15 cm from the desired camera pose, all points
visible), run by ``run_episode`` with full PUMA 560 dynamics at 1 kHz and a camera frame every
20 ms, until ‖e‖ < 0.5 px or 20 s. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import time
from multiprocessing import Pool

import numpy as np
from report import Report, add_json_argument
from tqdm import tqdm

from annvs_controller.laws import JacobianLaw
from annvs_scenarios.episodes import run_episode
from annvs_scenarios.scenarios import random_scenario
from annvs_sim.puma560 import Puma560
from annvs_sim.simulator import Simulator
from annvs_vision.camera import CentralCamera

_state: dict = {}


def _episode(seed: int) -> tuple[int, bool, str, int, float, float, float, float]:
    if not _state:
        robot, camera = Puma560(), CentralCamera()
        _state.update(robot=robot, camera=camera, sim=Simulator(robot))
    robot, camera = _state["robot"], _state["camera"]
    r = run_episode(random_scenario(seed, robot, camera), JacobianLaw(robot, camera),
                    sim=_state["sim"])
    return (seed, r.converged, r.reason, r.steps, r.time, r.final_error_px, r.pose_error_mm,
            r.pose_error_deg)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=1000, help="number of seeded starts")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2)
    add_json_argument(p)
    args = p.parse_args()
    seeds = range(args.first_seed, args.first_seed + args.n)
    t0 = time.perf_counter()
    with Pool(args.workers) as pool:
        rows = list(tqdm(pool.imap(_episode, seeds, chunksize=8), total=args.n, unit="episode"))
    wall = time.perf_counter() - t0
    ok = [r for r in rows if r[1]]
    steps = np.array([r[3] for r in ok])
    t = np.array([r[4] for r in ok])
    print()
    rep = Report("accuracy")
    rep.table("convergence", [
        ("starts", "d"), ("converged", "s"), ("steps median / p95", "s"),
        ("time to converge median / p95 (s)", "s"), ("final ‖e‖ max (px)", ".3f"),
        ("pose error median (mm, deg)", "s"), ("wall (s)", ".0f")],
        [(args.n, f"{len(ok)} ({100 * len(ok) / args.n:.1f}%)",
          f"{np.median(steps):.0f} / {np.percentile(steps, 95):.0f}",
          f"{np.median(t):.2f} / {np.percentile(t, 95):.2f}", max(r[5] for r in ok),
          f"{np.median([r[6] for r in ok]):.2f}, {np.median([r[7] for r in ok]):.3f}", wall)])
    failed = [(r[0], r[2]) for r in rows if not r[1]]
    if failed:
        rep.note(f"not converged (seed, reason): {failed}")
    rep.data["extra"]["episodes"] = [list(r) for r in rows]
    rep.write(args.json)


if __name__ == "__main__":
    main()
