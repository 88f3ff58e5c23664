"""The analytic laws (Jacobian, epipolar) and the ANN law per scenario family on held-out
seeds (``annvs-bench``).

Families are ``scenarios.FAMILIES``: nominal; target moved; target turned; desired nearer,
farther, off-axis, rolled; wide starts; moving target; noise; focal ±5 %; and all of them at
once (``workspace``, the training distribution); and that mix through a miscalibrated camera
(``miscalibrated``, ``scenarios.CameraError``: the laws keep the nominal camera and mount unless
``--true-camera``); large roll; and paths through the PUMA's wrist singularity
(``wrist singularity``, q5 crossing 0 between start and goal); goals with a joint near its
limit (``joint limit``). ``--robot``: the arm (``scenarios.ROBOT_NAMES``; another than the PUMA
with the analytic laws only, the ANN's networks being the PUMA's). Seeds 0 .. n-1 of each family:
training uses seeds from ``dataset.SEED_START`` (1000) up, DAgger and its validation from
2 000 000 and 3 000 000 up, the factored fit's extra runs from 4 000 000 and synthetic states
from 5 000 000 up, and the model card's seed ranges are checked
to be disjoint from them. A static episode succeeds when ‖e‖ < 0.5 px (with σ = 0.5 px noise, whose
‖e‖ alone is ≈ 2 px over the 16 coordinates, a measured ‖e‖ < ``NOISY_CONVERGE_PX``); a moving
target's when it is still in view at ``max_time`` with a mean ‖e‖ over the last second below
``dataset.TRACKING_SUCCESS_PX``.

Per law and family: success rate, median visual samples to converge, median final ‖e‖ (px),
median final camera pose error (mm, deg), the camera path over the straight line (median over
the law's successes, and paired: over the starts every row of the family solved), for the ANN
the share of steps the fallback (the Jacobian law) took, how many still-target runs the servo
read as a moving target (its ∂ê/∂t average above ``tracking_rate`` plus
``tracking_gap_share`` of its own feature rate: those steps run at ``tracking_gain``) and for
how many frames, and the paper's own metric (Sec. 5.2):
the largest |Δq_ANN - Δq_Jacobian| (rad) over the first 60 iterations, both laws' saturated
commands at the same states along the ANN's closed-loop run (median over starts, and the worst
start). The ANN law runs as the network alone (``ann r0``, the node's default), or with the
corrections against the forward model that ``--refine`` asks (``ann r2``: two,
``ANNLaw.refine``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from annvs_controller.ann import MAX_REFINE, MLP, shipped_model
from annvs_controller.laws import law_refusal
from annvs_learning import dataset, ray_cluster
from annvs_msgs_py.defaults import ANN_REFINE, MAX_JOINT_ACCELERATION, TRACKING_GAIN
from annvs_scenarios.scenarios import (
    FAMILIES,
    ROBOT_NAMES,
    ann_refusal,
    families_for,
    family_refusal,
)
from annvs_vision import targets

NOISY_CONVERGE_PX = 3.0


def held_out(model: Path, n: int) -> range:
    """Seeds 0 .. n-1, checked against the training seed ranges of the model card."""
    seeds = range(n)
    card = model.with_suffix(".json")
    if card.is_file():
        data = json.loads(card.read_text())
        for lo, hi in data.get("dataset", {}).get("seed_ranges", []):
            if lo < n and hi >= 0:
                raise ValueError(f"{card}: training seeds {lo}..{hi} overlap evaluation 0..{n - 1}")
    return seeds


def summarise(results: list[dict], ann: bool) -> dict:
    """The table row of one law on one family."""
    ok = [r for r in results if r["success"]]

    def med(key: str, rs: list[dict]) -> float:
        return float(np.nanmedian([r[key] for r in rs])) if rs else float("nan")

    row = {"starts": len(results), "success": len(ok) / len(results),
           "steps": med("steps", [r for r in ok if r["converged"]]),
           "final_px": med("final_error_px", results),
           "pose_mm": med("pose_error_mm", results), "pose_deg": med("pose_error_deg", results),
           "path_ratio": med("path_ratio", ok),
           "reasons": {k: sum(r["reason"] == k for r in results)
                       for k in ("converged", "timeout", "lost_features", "hold")}}
    still = [r for r in results if r["kind"] == "static"]
    moved = [r["moving_steps"] for r in still if r["moving_steps"]]
    row["still_runs"], row["still_read_moving"] = len(still), len(moved)
    row["still_moving_steps"] = float(np.median(moved)) if moved else 0.0
    held = [r["limit_steps"] for r in results if r["limit_steps"]]
    row["limit_runs"] = len(held)
    row["limit_steps"] = float(np.median(held)) if held else 0.0
    if ann:
        row["dq60_median"] = med("dq_diff60_max", results)
        row["dq60_worst"] = float(np.nanmax([r["dq_diff60_max"] for r in results]))
        row["not_ann_steps"] = int(sum(r["not_ann_steps"] for r in results))
        row["fallback_share"] = row["not_ann_steps"] / max(1, sum(r["steps"] for r in results))
    return row


def evaluate(model: Path, n: int = 200, workers: int = 2, max_time: float = 10.0,
             families: list[str] | None = None, progress: bool = True,
             refine: tuple[int, ...] = (ANN_REFINE,),
             teachers: tuple[str, ...] = ("jacobian", "epipolar"),
             ray_address: str | None = None, fallback: bool = True,
             true_model: bool = False, tracking_gain: float = TRACKING_GAIN,
             max_joint_acceleration: float = MAX_JOINT_ACCELERATION,
             check_singularities: bool = True, robot: str = "puma560",
             joint_limit_avoidance: bool = True, features: str = "projected",
             target: str = "box") -> dict:
    """Rows keyed (family, law) for the analytic laws ``teachers`` (``dataset.TEACHERS``) and
    the ANN law of ``model`` (with the Jacobian law as its fallback, as the node runs it by
    default; ``fallback`` False: hold, the servo holds where the network's inputs leave its
    range) with each ``refine`` (``ANNLaw.refine``; law "ann r0" is the network alone).
    ``ray_address``: the episodes run as Ray tasks (``dataset.collect``: the same results, so
    the same rows). ``true_model``: the laws get the families' true cameras and mounts
    (``dataset.law_models``). ``tracking_gain``, ``max_joint_acceleration`` (0: no limit) and
    ``check_singularities``: the servo's (default the node's). ``robot``: the arm
    (``scenarios.ROBOT_NAMES``); ``joint_limit_avoidance``: the laws' (a redundant arm's).
    ``features``: projected, or image (each frame rendered and its target detected, as
    ``annvs-features`` does); ``target``: the target (``targets.named``: box, a fiducial
    target)."""
    seeds = held_out(model, n)
    rows = {}
    laws = [(t, None, 0, t) for t in teachers] + [(f"ann r{r}", str(model), r, "jacobian")
                                                  for r in refine]
    for name in families or families_for(robot):
        results = {}
        for law, path, r, teacher in laws:
            cfg = dataset.Config(model=path, teacher=teacher, family=name, converge_px=0.5,
                                 noisy_converge_px=NOISY_CONVERGE_PX, max_time=max_time,
                                 fallback=fallback, record=False, refine=r,
                                 tracking_gain=tracking_gain,
                                 max_joint_acceleration=max_joint_acceleration,
                                 check_singularities=check_singularities,
                                 true_model=true_model, robot=robot,
                                 joint_limit_avoidance=joint_limit_avoidance,
                                 features=features, target=target)
            results[law] = dataset.collect(seeds, cfg, workers, progress, desc=f"{law}, {name}",
                                           ray_address=ray_address)
            rows[(name, law)] = summarise(results[law], path is not None)
        for law, row in common_path_ratios(results).items():
            rows[(name, law)].update(row)
    return rows


def common_path_ratios(results: dict[str, list[dict]]) -> dict[str, dict]:
    """Per law, the median camera path ratio over the starts that every law solved (a paired
    comparison: each law's own successes differ in difficulty), and how many they are."""
    solved = set.intersection(*({r["seed"] for r in res if r["success"]}
                                for res in results.values()))
    return {law: {"common_starts": len(solved),
                  "path_ratio_common": float(np.median([r["path_ratio"] for r in res
                                                        if r["seed"] in solved]))
                  if solved else float("nan")} for law, res in results.items()}


def table(rows: dict) -> str:
    """Markdown table of ``evaluate`` rows."""
    lines = ["| family | law | success | steps (median) | final ‖e‖ px (median) | "
             "pose error mm / deg (median) | camera path / straight line (median) | "
             "the same, starts all rows solve (median, starts) | "
             "fallback steps | still runs read as moving (their frames, median) | "
             "max\\|Δq_ANN−Δq_J\\| first 60 it., rad (median / worst) | "
             "runs a joint stopped at a limit (its frames, median) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for (fam, law), r in rows.items():
        ann = "dq60_median" in r
        dq = f"{r['dq60_median']:.1e} / {r['dq60_worst']:.1e}" if ann else "—"
        fb = f"{100 * r['fallback_share']:.2f} %" if ann else "—"
        still = (f"{r['still_read_moving']}/{r['still_runs']} ({r['still_moving_steps']:.0f})"
                 if r["still_runs"] else "—")
        lines.append(f"| {fam} | {law} | {100 * r['success']:.1f} % "
                     f"({round(r['success'] * r['starts'])}/{r['starts']}) | {r['steps']:.0f} | "
                     f"{r['final_px']:.3f} | {r['pose_mm']:.2f} / {r['pose_deg']:.3f} | "
                     f"{r['path_ratio']:.3f} | "
                     f"{r['path_ratio_common']:.3f} ({r['common_starts']}) | {fb} | "
                     f"{still} | {dq} | {r['limit_runs']}/{r['starts']} "
                     f"({r['limit_steps']:.0f}) |")
    return "\n".join(lines)


def parser() -> argparse.ArgumentParser:
    """``annvs-bench``'s command line."""
    p = argparse.ArgumentParser(description="ANN law vs Jacobian law per scenario family.")
    p.add_argument("--robot", default="puma560", choices=ROBOT_NAMES,
                   help="the arm; one without a network (ann.shipped_model): the analytic "
                        "laws' rows only")
    p.add_argument("--model", type=Path, default=None,
                   help="ANN model file (default the one shipped for --robot, "
                        "ann.shipped_model)")
    p.add_argument("--starts", type=int, default=200, help="held-out starts (seeds 0..n-1)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--max-time", type=float, default=10.0, help="per episode, sim seconds")
    p.add_argument("--families", nargs="+", choices=list(FAMILIES), default=None,
                   help="scenario families (default: all of --robot's, "
                        "scenarios.families_for)")
    p.add_argument("--refine", type=int, nargs="+", default=None,
                   choices=range(MAX_REFINE + 1), metavar="N",
                   help="ANN law rows with these ANNLaw.refine corrections (0: the network alone, "
                        f"the node's default ann_refine {ANN_REFINE}, alone by default)")
    p.add_argument("--laws", nargs="+", choices=list(dataset.TEACHERS),
                   default=list(dataset.TEACHERS), help="the analytic laws' rows")
    p.add_argument("--fallback", choices=["jacobian", "hold"], default="jacobian",
                   help="the ANN law's fallback outside its training range (the controller's "
                        "fallback parameter: hold, the servo holds there)")
    p.add_argument("--tracking-gain", type=float, default=TRACKING_GAIN,
                   help="the servo's tracking_gain (1/s; 0: gain throughout; default the node's)")
    p.add_argument("--max-joint-acceleration", type=float, default=MAX_JOINT_ACCELERATION,
                   help="the servo's max_joint_acceleration (rad/s^2, all joints; 0: no limit; "
                        "default the node's)")
    p.add_argument("--no-singularity-check", action="store_true",
                   help="the servo's check_singularities false (default the node's, true)")
    p.add_argument("--no-joint-limit-avoidance", action="store_true",
                   help="the laws' joint_limit_avoidance false (a redundant arm's null-space "
                        "task; default the node's, true)")
    p.add_argument("--features", choices=["projected", "image"], default="projected",
                   help="the features: the points' projection, or image (each frame rendered "
                        "in true perspective and its dots detected, as annvs-features does)")
    p.add_argument("--target", default="box",
                   help=f"the target: {', '.join(targets.TARGET_NAMES)} (targets.named) or a "
                        "target .yaml file; laws that cannot run on it are left out, saying so")
    p.add_argument("--true-camera", action="store_true",
                   help="the laws get the true camera and mount of a miscalibrated family "
                        "(default: the nominal ones, as the node has)")
    p.add_argument("--json", type=Path, default=None, help="also write the rows as JSON")
    p.add_argument("--ray-address", metavar="ADDR", default=None,
                   help="run the episodes as Ray tasks: local, auto or HOST:PORT of a cluster "
                        "(as annvs-dataset --ray-address)")
    p.add_argument("--no-progress", action="store_true")
    return p


def _range_problem(a: argparse.Namespace) -> str:
    """The first numeric option out of its range, as an error line ('' if none)."""
    checks = (
        (1 <= a.starts <= 1000 and a.workers >= 1,
         "--starts must be in 1..1000 (seeds 1000+ are training) and --workers >= 1"),
        (math.isfinite(a.max_time) and 0 < a.max_time <= 600,
         f"--max-time {a.max_time}: expected 0 < value <= 600 (sim seconds)"),
        (0 <= a.tracking_gain <= 100,
         f"--tracking-gain {a.tracking_gain}: expected 0 <= value <= 100 (1/s)"),
        (0 <= a.max_joint_acceleration <= 1000,
         f"--max-joint-acceleration {a.max_joint_acceleration}: expected 0 <= value <= 1000 "
         "(rad/s^2)"))
    return next((why for ok, why in checks if not ok), "")


def _target_refusals(p: argparse.ArgumentParser, a: argparse.Namespace) -> str:
    """``--laws`` without those that cannot run on ``--target`` (each said in one line), and
    why the ANN law cannot ('' if it can); a bad ``--target`` exits 2."""
    try:
        points = targets.named(a.target).points()
    except ValueError as err:
        p.error(f"--target: {err}")
    for law in [law for law in a.laws if law_refusal(law, points)]:
        print(f"--target {a.target}: no {law} rows: {law_refusal(law, points)}")
        a.laws.remove(law)
    return law_refusal("ann", points)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line, checked (a bad option exits 2 naming it), with ``model`` and
    ``refine`` resolved: no ANN rows for an arm the networks are not for."""
    p = parser()
    a = p.parse_args(argv)
    if a.ray_address is not None and (why := ray_cluster.address_error(a.ray_address)):
        p.error(f"--ray-address {a.ray_address}: {why}")
    if why := _range_problem(a):
        p.error(why)
    if a.json is not None and (why := dataset.writable(a.json)):
        p.error(f"--json {a.json}: {why}")
    if why := family_refusal(a.families or [], a.robot):
        p.error(f"--families: {why}")
    refusal = _target_refusals(p, a) or ann_refusal(a.robot, a.model, a.target)
    if refusal and (a.model is not None or a.refine is not None):
        p.error(f"--model, --refine: {refusal}")
    if refusal:
        print(f"no ANN rows: {refusal}")
    a.model = a.model or shipped_model(a.robot, a.target)
    a.refine = () if refusal else tuple(dict.fromkeys(a.refine or [ANN_REFINE]))
    try:
        if a.refine:
            MLP.load(a.model)
        held_out(a.model, a.starts)
    except (OSError, ValueError) as err:
        p.error(f"--model: {err}")
    return a


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    t0 = time.perf_counter()
    try:
        with (ray_cluster.session(a.ray_address, a.workers) if a.ray_address
              else contextlib.nullcontext()):  # one Ray session for all the collect calls
            rows = evaluate(a.model, a.starts, a.workers, a.max_time, a.families,
                            not a.no_progress, a.refine, tuple(dict.fromkeys(a.laws)),
                            a.ray_address, a.fallback == "jacobian", a.true_camera,
                            a.tracking_gain, max_joint_acceleration=a.max_joint_acceleration,
                            check_singularities=not a.no_singularity_check, robot=a.robot,
                            joint_limit_avoidance=not a.no_joint_limit_avoidance,
                            features=a.features, target=a.target)
    except ValueError as err:  # Ray: a bad token, no cluster there
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(table(rows))
    where = f"{a.workers} workers" if a.ray_address is None else f"Ray {a.ray_address}"
    ann = f"model {a.model}, fallback {a.fallback}, " if a.refine else "no ANN, "
    print(f"\n{a.starts} held-out seeds per row, robot {a.robot}, {ann}"
          f"{'the true cameras, ' if a.true_camera else ''}tracking_gain {a.tracking_gain:g}, "
          f"max_joint_acceleration {a.max_joint_acceleration:g}, check_singularities "
          f"{str(not a.no_singularity_check).lower()}, joint_limit_avoidance "
          f"{str(not a.no_joint_limit_avoidance).lower()}, features {a.features}, target "
          f"{a.target}; "
          f"{time.perf_counter() - t0:.0f} s wall on {where}")
    if a.json:
        a.json.write_text(json.dumps({f"{c} | {law}": r for (c, law), r in rows.items()},
                                     indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
