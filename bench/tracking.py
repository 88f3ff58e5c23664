"""Moving targets: both laws, ROS-free, over seeded envelope starts (``run_episode``, full
PUMA 560 dynamics or another arm's, ``--robot``; the node's ``Servo`` with target-motion
compensation).

    .venv/bin/python bench/tracking.py                 # 10 starts per case, both laws
    .venv/bin/python bench/tracking.py --starts 5 --json runs/tracking.json
    .venv/bin/python bench/tracking.py --robot ur5 --noise 0 --static 0   # the UR5's network

Cases: linear along world x, y and z and the 0.1 m circle, at 2.5, 5 and 10 cm/s; a target that
moves at 5 cm/s along y and stops; each with and without 0.5 px noise. The arm first converges on
the still target (3 s), then the target moves for 3 s (linear: towards the arm along −x, aside
along +y, up along +z, so that it stays within the arm's reach: 30 cm at 10 cm/s) or, for
start-stop, for 2 s and stands still again. "Steady" is from 1 s after the motion starts to its
end. Columns: steady mean / p95 ‖e‖ (px), mean pose lag (mm, camera to the moving desired
pose), time from the motion's start to the first ‖e‖ < 1 px after it left 1 px (s), recovery
after the stop (s until ‖e‖ stays below 0.5 px; with noise, below 1.5× the static noise floor).
``--compensation off`` runs the plain proportional law for comparison. Ends with the static
accuracy check (the Jacobian law on ``--static`` envelope starts) and the goals, pass or fail.
"""

from __future__ import annotations

import argparse
import json
import time
from multiprocessing import get_context

import numpy as np

from annvs_controller.ann import MAX_REFINE, ANNLaw, shipped_model
from annvs_controller.epipolar_law import EpipolarLaw
from annvs_controller.laws import JacobianLaw
from annvs_controller.params import ServoParams
from annvs_msgs_py.defaults import ANN_REFINE, TRACKING_GAIN
from annvs_scenarios.episodes import run_episode, scenario_scene
from annvs_scenarios.scenarios import ROBOT_NAMES, random_scenario, robot_named
from annvs_sim.simulator import Simulator
from annvs_vision.camera import CentralCamera
from annvs_vision.target import TargetMotion

MOVE, STEADY = (3.0, 6.0), 4.0  # the target moves between these times (s); steady from STEADY
STOP = (3.0, 5.0)  # the start-stop target moves between these times (s), the run ends at 7 s
DIRECTIONS = {"x": (-1.0, 0, 0), "y": (0, 1.0, 0), "z": (0, 0, 1.0)}  # towards the arm, aside, up
_W: dict = {}


def cases(noise: list[float]) -> list[dict]:
    out = []
    for sigma in noise:
        for speed in (0.025, 0.05, 0.1):
            out += [{"motion": f"linear {d}", "speed": speed, "noise": sigma} for d in DIRECTIONS]
            out.append({"motion": "circular", "speed": speed, "noise": sigma})
        out.append({"motion": "start-stop y", "speed": 0.05, "noise": sigma})
    return out


def _init(compensation: bool, floor: float = np.nan, integral_gain: float = 0.0,
          model: str = str(shipped_model()), refine: int = ANN_REFINE,
          tracking_gain: float = TRACKING_GAIN, robot: str = "puma560") -> None:
    robot, camera = robot_named(robot), CentralCamera()
    _W.update(robot=robot, camera=camera, sim=Simulator(robot), floor=floor, model=model,
              refine=refine,
              params=ServoParams(target_compensation=compensation, integral_gain=integral_gain,
                                 tracking_gain=tracking_gain))


def _run(job: tuple[str, dict, int]) -> dict:
    law_name, case, seed = job
    robot, camera = _W["robot"], _W["camera"]
    s = random_scenario(seed, robot, camera)
    kind, _, axis = case["motion"].partition(" ")
    t0, t1 = STOP if kind == "start-stop" else MOVE
    motion = TargetMotion(s.target_pose, "circular" if kind == "circular" else "linear",
                          case["speed"], DIRECTIONS.get(axis, (1.0, 0, 0)), 0.1, t0, t1)
    jac = JacobianLaw(robot, camera)
    law = {"jacobian": lambda: jac, "epipolar": lambda: EpipolarLaw(robot, camera),
           "ann": lambda: ANNLaw.load(_W["model"], robot, camera, jac, refine=_W["refine"])
           }[law_name]()
    r = run_episode(s, law, scenario_scene(s, motion=motion, noise_px=case["noise"], seed=seed),
                    max_time=t1 + 2.0 if kind == "start-stop" else t1, sim=_W["sim"],
                    params=_W["params"], until_converged=False)
    steady = (r.times >= STEADY) & (r.times <= t1)
    left = np.flatnonzero((r.times >= t0) & (r.errors >= 1.0))
    reached = np.flatnonzero((r.times > r.times[left[0]]) & (r.errors < 1.0)) if left.size \
        else np.array([])
    out = {"law": law_name, **case, "seed": seed, "reason": r.reason,
           "mean_px": float(np.mean(r.errors[steady])) if steady.any() else np.nan,
           "p95_px": float(np.percentile(r.errors[steady], 95)) if steady.any() else np.nan,
           "lag_mm": float(np.mean(r.pose_errors_mm[steady])) if steady.any() else np.nan,
           "reach_1px_s": float(r.times[reached[0]] - t0) if reached.size else np.nan}
    if kind == "start-stop":
        floor = 0.5 if case["noise"] == 0 else 1.5 * _W["floor"]
        above = np.flatnonzero((r.times >= t1) & (r.errors >= floor))
        out["recovery_s"] = float(r.times[above[-1]] - t1) if above.size else 0.0
    return out


def _static(seed: int) -> tuple[bool, float]:
    robot, camera = _W["robot"], _W["camera"]
    r = run_episode(random_scenario(seed, robot, camera), JacobianLaw(robot, camera),
                    sim=_W["sim"], params=_W["params"])
    return r.converged, r.time


def summarise(rows: list[dict]) -> list[dict]:
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["law"], r["motion"], r["speed"], r["noise"]), []).append(r)
    out = []
    for (law, motion, speed, noise), rs in groups.items():
        row = {"law": law, "motion": motion, "speed_cm_s": 100 * speed, "noise_px": noise,
               "starts": len(rs), "lost": sum(r["reason"] in ("lost_features", "hold") for r in rs)}
        for key in ("mean_px", "p95_px", "lag_mm", "reach_1px_s", "recovery_s"):
            vals = [r[key] for r in rs if key in r]
            if vals:
                row[key] = float(np.nanmax(vals) if key == "recovery_s" else np.nanmean(vals))
        out.append(row)
    return out


def goals(table: list[dict], static: dict, floor: float) -> list[tuple[str, bool]]:
    """The issue's goals, each with its verdict over both laws."""
    def rows(pred):
        return [r for r in table if pred(r)]

    lin5 = rows(lambda r: r["motion"].startswith("linear") and r["speed_cm_s"] == 5
                and r["noise_px"] == 0)
    circ5 = rows(lambda r: r["motion"] == "circular" and r["speed_cm_s"] == 5
                 and r["noise_px"] == 0)
    fast = rows(lambda r: r["speed_cm_s"] == 10 and r["noise_px"] == 0)
    stop = rows(lambda r: r["motion"].startswith("start-stop") and r["noise_px"] == 0)
    noisy = rows(lambda r: r["noise_px"] > 0 and not r["motion"].startswith("start-stop"))
    return [
        ("steady mean < 1 px, 5 cm/s linear, x y z", all(r["mean_px"] < 1 for r in lin5)),
        ("steady mean < 2 px, 0.1 m circle at 5 cm/s", all(r["mean_px"] < 2 for r in circ5)),
        ("steady mean < 3 px at 10 cm/s", all(r["mean_px"] < 3 for r in fast)),
        ("after a stop, < 0.5 px within 1 s", all(r["recovery_s"] <= 1.0 for r in stop)),
        (f"0.5 px noise: steady mean <= 1.5x the static floor ({floor:.2f} px)",
         all(r["mean_px"] <= 1.5 * floor for r in noisy)),
        ("static: >= 99.5 % converged", static["converged"] >= 0.995),
    ]


def markdown(table: list[dict]) -> str:
    lines = ["| law | motion | cm/s | noise px | steady mean ‖e‖ px | p95 px | pose lag mm | "
             "first 1 px, s | recovery s | lost |", "|---|---|---|---|---|---|---|---|---|---|"]
    fmt = lambda v: "—" if v is None or not np.isfinite(v) else f"{v:.2f}"  # noqa: E731
    for r in table:
        lines.append(f"| {r['law']} | {r['motion']} | {r['speed_cm_s']:g} | {r['noise_px']:g} | "
                     f"{fmt(r.get('mean_px'))} | {fmt(r.get('p95_px'))} | {fmt(r.get('lag_mm'))} "
                     f"| {fmt(r.get('reach_1px_s'))} | {fmt(r.get('recovery_s'))} | "
                     f"{r['lost']}/{r['starts']} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--starts", type=int, default=10, help="envelope starts per case")
    p.add_argument("--static", type=int, default=200, help="starts of the static check")
    p.add_argument("--laws", nargs="+", default=["jacobian", "ann"],
                   choices=["jacobian", "ann", "epipolar"])
    p.add_argument("--noise", nargs="+", type=float, default=[0.0, 0.5])
    p.add_argument("--compensation", choices=["on", "off"], default="on")
    p.add_argument("--integral-gain", type=float, default=0.0,
                   help="the servo's integral_gain (1/s; 0: off, the default)")
    p.add_argument("--tracking-gain", type=float, default=TRACKING_GAIN,
                   help="the servo's tracking_gain (1/s; 0: the gain throughout)")
    p.add_argument("--robot", default="puma560", choices=ROBOT_NAMES, help="the arm")
    p.add_argument("--model", default=None,
                   help="the ANN's model file (default the one shipped for --robot)")
    p.add_argument("--refine", type=int, default=ANN_REFINE, choices=range(MAX_REFINE + 1),
                   help="the ANN law's corrections against the forward model (ANNLaw.refine; "
                        "0: the network alone)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", default=None, help="also write the rows and goals as JSON")
    a = p.parse_args()
    t0 = time.perf_counter()
    ctx = get_context("fork")
    a.model = a.model or str(shipped_model(a.robot))
    init = (a.compensation == "on", np.nan, a.integral_gain, a.model, a.refine, a.tracking_gain,
            a.robot)
    with ctx.Pool(a.workers, _init, init) as pool:
        floor_rows = pool.map(_run, [("jacobian", {"motion": "linear y", "speed": 0.0,
                                                    "noise": 0.5}, s) for s in range(a.starts)])
    floor = float(np.mean([r["mean_px"] for r in floor_rows]))  # static target, noise only
    with ctx.Pool(a.workers, _init, (*init[:1], floor, *init[2:])) as pool:
        jobs = [(law, c, s) for law in a.laws for c in cases(a.noise) for s in range(a.starts)]
        rows = pool.map(_run, jobs, chunksize=2)
        conv = pool.map(_static, range(a.static), chunksize=8) if a.static else []
    table = summarise(rows)
    static = {"starts": a.static, "converged": float(np.mean([c for c, _ in conv] or [np.nan])),
              "median_time_s": float(np.median([t for c, t in conv if c] or [np.nan]))}
    verdicts = goals(table, static, floor)
    print(markdown(table))
    print(f"\nstatic noise floor (0.5 px, static target, steady mean ‖e‖): {floor:.2f} px")
    print(f"static accuracy: {100 * static['converged']:.1f} % of {a.static} converged, median "
          f"{static['median_time_s']:.2f} s")
    for text, ok in verdicts:
        print(f"{'PASS' if ok else 'FAIL'}  {text}")
    print(f"\ncompensation {a.compensation}, integral gain {a.integral_gain:g}, tracking gain "
          f"{a.tracking_gain:g}, robot {a.robot}, model "
          f"{a.model}, ANN refine {a.refine}, {a.starts} starts per case, "
          f"{time.perf_counter() - t0:.0f} s wall on {a.workers} workers")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"rows": table, "static": static, "noise_floor_px": floor,
                       "goals": [{"goal": t, "pass": ok} for t, ok in verdicts],
                       "compensation": a.compensation, "integral_gain": a.integral_gain,
                       "tracking_gain": a.tracking_gain,
                       "robot": a.robot, "model": a.model, "refine": a.refine}, f, indent=1)


if __name__ == "__main__":
    main()
