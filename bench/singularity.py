"""Singularities: the servo with ``check_singularities`` off and on, on paths through the PUMA's
wrist singularity (the ``wrist singularity`` family: q5 crosses 0 between start and goal) and on
ordinary ones (``nominal``), and the scaled condition number cond(diag(I3/ℓ, I3)·J_c) over the
scenario families (``annvs_controller.singularity``, ℓ = ``singularity_length``).

    .venv/bin/python bench/singularity.py --starts 20 --laws jacobian ann --json out/sing.json
    .venv/bin/python bench/singularity.py --conditions-only --seeds 200   # cond tables only

Runs: ``run_episode`` (full PUMA 560 dynamics, the node's ``Servo``) per family, law and
setting, seeds 0 .. starts-1 of each family. Per run: success, steps, the steps whose command is
at the velocity saturation (max|q̇_i| / max_joint_velocity ≥ 0.999), whether a joint reached a
hard stop (q on qlim within 1e-6), min |q5| (rad) and the max cond along the run, and the share
of its frames above the lower threshold (those the singularity check slows), saturated or not.
Until the servo reads ``check_singularities`` both settings give the same numbers.

Conditions: cond at q0, at q* and along the straight joint path q0 → q* (51 points) over
``--seeds`` seeds per family, the feasibility check's unscaled cond(J_c) (< 40) beside it, the
share of path frames above candidate thresholds, and cond along the three PUMA singularities
(q5 → 0, the elbow straight q3 → q3_s, the wrist centre over the shoulder axis q2 → q2_s) from
the default goal.
"""

from __future__ import annotations

import argparse
import time
from multiprocessing import get_context

import numpy as np
from report import Report, add_json_argument

from annvs_controller.ann import SHIPPED_MODEL, ANNLaw
from annvs_controller.laws import JacobianLaw
from annvs_controller.params import ServoParams
from annvs_controller.singularity import scaled_jacobian_condition
from annvs_msgs_py.topics import CAMERA_FRAME
from annvs_scenarios.episodes import run_episode, scenario_scene
from annvs_scenarios.scenarios import FAMILIES, default_scenario, sample_scenario
from annvs_sim.puma560 import Puma560
from annvs_sim.simulator import Simulator
from annvs_vision.camera import CentralCamera

SATURATED = 0.999  # max|q̇_i| / max_joint_velocity at or above: the command is saturated
AT_LIMIT = 1e-6  # rad: a joint this close to qlim is at its hard stop
THRESHOLDS = (12, 15, 17, 20, 25, 30, 40)
_W: dict = {}


def _init(model: str, length: float) -> None:
    robot, camera = Puma560(), CentralCamera()
    _W.update(robot=robot, camera=camera, sim=Simulator(robot), model=model, length=length)


def cond_of(robot: Puma560, q: np.ndarray, length: float) -> float:
    return scaled_jacobian_condition(robot.jacobe(q, CAMERA_FRAME), length)


def _run(job: tuple[str, str, bool, int]) -> dict:
    family_name, law_name, check, seed = job
    robot, camera = _W["robot"], _W["camera"]
    family = FAMILIES[family_name]
    s = sample_scenario(seed, family.space, robot, camera)
    jac = JacobianLaw(robot, camera)
    law = jac if law_name == "jacobian" else ANNLaw.load(_W["model"], robot, camera, jac)
    params = ServoParams(check_singularities=check)
    r = run_episode(s, law, scenario_scene(s, seed=seed), sim=_W["sim"], params=params)
    vmax = params.max_joint_velocity
    sat = np.abs(r.qd_cmd).max(axis=1) / vmax >= SATURATED if r.steps else np.zeros(0, bool)
    lo, hi = robot.qlim
    q = r.q if r.steps else s.q0[None]
    conds = np.array([cond_of(robot, qk, _W["length"]) for qk in q])
    return {"family": family_name, "law": law_name, "check": check, "seed": seed,
            "success": bool(r.converged), "reason": r.reason, "steps": r.steps,
            "saturated_steps": int(np.count_nonzero(sat)),
            "saturated_near": int(np.count_nonzero(sat & (conds[:sat.size] >
                                                          params.lower_singularity_threshold))),
            "hard_stop": bool(np.any((q <= lo + AT_LIMIT) | (q >= hi - AT_LIMIT))),
            "min_abs_q5": float(np.abs(q[:, 4]).min()), "max_cond": float(conds.max()),
            "frames_above_lower": int(np.count_nonzero(conds > params.lower_singularity_threshold)),
            "lower": params.lower_singularity_threshold,
            "hard": params.hard_stop_singularity_threshold}


def _pct(x, p) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.percentile(x, p)) if x.size else np.nan


def episode_table(rep: Report, rows: list[dict]) -> None:
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["family"], r["law"], r["check"]), []).append(r)
    out = []
    for (family, law, check), rs in groups.items():
        ok = [r for r in rs if r["success"]]
        frames = sum(r["steps"] for r in rs)
        out.append((family, law, "on" if check else "off",
                    f"{len(ok)}/{len(rs)}",
                    _pct([r["steps"] for r in ok], 50),
                    f"{sum(r['saturated_steps'] > 0 for r in rs)}/{len(rs)}",
                    100 * sum(r["saturated_steps"] for r in rs) / max(frames, 1),
                    100 * sum(r["saturated_near"] for r in rs) / max(frames, 1),
                    f"{sum(r['hard_stop'] for r in rs)}/{len(rs)}",
                    _pct([r["min_abs_q5"] for r in rs], 0),
                    _pct([r["min_abs_q5"] for r in rs], 50),
                    _pct([r["max_cond"] for r in rs], 50),
                    _pct([r["max_cond"] for r in rs], 100),
                    100 * sum(r["frames_above_lower"] for r in rs) / max(frames, 1),
                    ", ".join(sorted({r["reason"] for r in rs if not r["success"]})) or "-"))
    rep.table("episodes", [("family", "s"), ("law", "s"), ("check_singularities", "s"),
                           ("success", "s"), ("steps (median, successes)", ".0f"),
                           ("runs with a saturated step", "s"), ("saturated frames %", ".1f"),
                           ("saturated with cond > lower %", ".1f"),
                           ("runs at a hard stop", "s"), ("min \\|q5\\| (min) rad", ".3f"),
                           ("min \\|q5\\| (median) rad", ".3f"), ("max cond (median)", ".1f"),
                           ("max cond (max)", ".3g"),
                           (f"frames cond > lower ({rows[0]['lower']:g}) %", ".2f"),
                           ("failures", "s")], out)


def condition_tables(rep: Report, families: list[str], seeds: int, length: float) -> dict:
    robot, camera = Puma560(), CentralCamera()
    dist, shares, raw = [], [], {}
    for name in families:
        c0, cs, cp, u0, us = [], [], [], [], []
        for seed in range(seeds):
            s = sample_scenario(seed, FAMILIES[name].space, robot, camera)
            c0.append(cond_of(robot, s.q0, length))
            cs.append(cond_of(robot, s.q_star, length))
            u0.append(np.linalg.cond(robot.jacobe(s.q0, CAMERA_FRAME)))
            us.append(np.linalg.cond(robot.jacobe(s.q_star, CAMERA_FRAME)))
            cp += [cond_of(robot, s.q0 + a * (s.q_star - s.q0), length)
                   for a in np.linspace(0, 1, 51)]
        cp_arr = np.array(cp)
        for what, x in (("q0", c0), ("q*", cs), ("path", cp), ("q0 unscaled", u0),
                        ("q* unscaled", us)):
            dist.append((name, what, *(_pct(x, p) for p in (5, 50, 95, 99, 100))))
        ratio = np.array(u0 + us) / np.array(c0 + cs)
        shares.append((name, *(100 * float(np.mean(cp_arr > t)) for t in THRESHOLDS),
                       float(ratio.min()), float(ratio.max())))
        raw[name] = {"q0": c0, "q_star": cs, "q0_unscaled": u0, "q_star_unscaled": us}
    rep.table("conditions", [("family", "s"), ("where", "s"), ("p5", ".1f"), ("p50", ".1f"),
                             ("p95", ".1f"), ("p99", ".1f"), ("max", ".3g")], dist)
    rep.table("path_shares", [("family", "s"),
                              *((f"path frames > {t} %", ".2f") for t in THRESHOLDS),
                              ("unscaled/scaled min", ".2f"), ("unscaled/scaled max", ".2f")],
              shares)
    q = default_scenario(robot).q_star
    sweep = []
    for j, name in ((4, "q5 (wrist)"), (2, "q3 (elbow straight)"), (1, "q2 (wrist over shoulder)")):
        if j == 4:
            q_s = 0.0
        else:
            grid = np.linspace(robot.qlim[0][j], robot.qlim[1][j], 2701)
            q_s = float(grid[np.argmax([cond_of(robot, np.r_[q[:j], v, q[j + 1:]], length)
                                        for v in grid])])
        for d in (0.3, 0.2, 0.15, 0.1, 0.05, 0.02):
            qq = q.copy()
            qq[j] = q_s + d * (np.sign(q[j] - q_s) or 1.0)  # on the goal's side
            sweep.append((name, q_s, d, cond_of(robot, qq, length),
                          float(np.linalg.cond(robot.jacobe(qq, CAMERA_FRAME)))))
    rep.table("sweeps", [("singularity", "s"), ("at (rad)", ".3f"), ("distance (rad)", ".2f"),
                         (f"cond, ℓ = {length:g} m", ".1f"), ("cond unscaled", ".1f")], sweep)
    return raw


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--starts", type=int, default=20, help="seeds per family, law and setting")
    p.add_argument("--families", nargs="+", choices=list(FAMILIES),
                   default=["wrist singularity", "nominal"])
    p.add_argument("--laws", nargs="+", choices=["jacobian", "ann"], default=["jacobian"])
    p.add_argument("--checks", nargs="+", choices=["off", "on"], default=["off", "on"])
    p.add_argument("--model", default=str(SHIPPED_MODEL))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seeds", type=int, default=200, help="seeds per family of the cond tables")
    p.add_argument("--cond-families", nargs="+", choices=list(FAMILIES),
                   default=["nominal", "workspace", "wide starts", "large roll",
                            "target moved", "wrist singularity"])
    p.add_argument("--conditions-only", action="store_true")
    p.add_argument("--no-conditions", action="store_true")
    add_json_argument(p)
    a = p.parse_args()
    length = ServoParams().singularity_length
    t0 = time.perf_counter()
    rep = Report("singularity")
    if not a.no_conditions:
        rep.data["extra"]["conditions"] = condition_tables(rep, a.cond_families, a.seeds, length)
    if not a.conditions_only:
        jobs = [(f, law, c == "on", s) for f in a.families for law in a.laws for c in a.checks
                for s in range(a.starts)]
        with get_context("fork").Pool(a.workers, _init, (a.model, length)) as pool:
            rows = pool.map(_run, jobs, chunksize=1)
        episode_table(rep, rows)
        rep.data["extra"]["runs"] = rows
        if not _servo_reads_check():
            rep.note("note: this Servo does not read check_singularities yet: off and on are the "
                     "same runs")
    d = ServoParams()
    rep.note(f"ℓ = {length:g} m, thresholds lower {d.lower_singularity_threshold:g}, hard stop "
             f"{d.hard_stop_singularity_threshold:g}, multiplier "
             f"{d.leaving_singularity_threshold_multiplier:g}; {a.starts} starts per row, "
             f"{a.seeds} seeds per cond family; {time.perf_counter() - t0:.0f} s wall on "
             f"{a.workers} workers")
    rep.write(a.json)


def _servo_reads_check() -> bool:
    """Whether servo.py mentions ``check_singularities`` (a crude check that the integration
    exists)."""
    import inspect

    from annvs_controller import servo
    return "check_singularities" in inspect.getsource(servo)


if __name__ == "__main__":
    main()
