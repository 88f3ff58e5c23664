"""What limits the ANN's accuracy (the paper's metric): each factor's error, float precision.

    .venv/bin/python bench/ann_limits.py [--episodes 40] [--json out/ann_limits.json]

On held-out Jacobian-law runs of the workspace distribution (seeds 0..n-1 of
``scenarios.FAMILIES["workspace"]``), at the teacher's own states: the largest |Δq - Δq_J|
(rad, before saturation) over the first 60 iterations of each run (median and p90 over runs),
and the median relative error ‖Δq - Δq_J‖/‖Δq_J‖ over all states, for

- the shipped ``factored`` network, on all runs and on those with and without pixel noise (the
  Jacobian law is given the true depths; the network infers them from the noisy features);
- its A (the inverse of its learned Jacobian) with the exact B, and the exact A with its B
  (which factor limits it);
- the exact factors rounded to float32 (what float precision alone would cost);
- the network on the states it was trained on (the first training seeds): capacity vs data;
- on held-out runs of the ``noise`` family (σ = 0.5 px, nominal camera), what single-frame
  depths can do: the Cramér–Rao bound of each point's depth from its 16 noisy coordinates with
  the focal length known (the pose's 6 parameters) and not known (pose and focal length, the
  7 a network taught on the ``focal ±5 %`` mix must infer), the depths of ``cv2.solvePnP``
  (the focal length known; its Δq with the exact A) and the network's.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from annvs_controller.ann import E_SLICE, EDOT_SLICE, MLP, Q_SLICE, S_SLICE, SHIPPED_MODEL
from annvs_controller.laws import dls_inverse
from annvs_learning import dataset, factors


def errors(dq: np.ndarray, p: dataset.Patterns, runs: np.ndarray | None = None) -> dict:
    """Paper-style max over the first 60 iterations per run, and the relative error, over the
    runs where ``runs`` (a mask over p's episodes; default all)."""
    runs = np.ones(len(p.seeds), bool) if runs is None else runs
    d = np.abs(dq - p.Y).max(1)
    first = [d[(p.episode == e) & (p.step < 60)].max() for e in np.flatnonzero(runs)]
    rel = np.linalg.norm(dq - p.Y, axis=1) / np.maximum(np.linalg.norm(p.Y, axis=1), 1e-15)
    rel = rel[runs[p.episode]]
    return {"max60_median_rad": float(np.median(first)),
            "max60_p90_rad": float(np.percentile(first, 90)),
            "relative_median": float(np.median(rel))}


def rows(model: MLP, p: dataset.Patterns, noisy: np.ndarray) -> dict:
    J, L = factors.factor_targets(p.X[:, Q_SLICE], p.X[:, S_SLICE], p.Z)
    A, B = dls_inverse(J.reshape(-1, 6, 6), *model.dls), factors.depth_free_b(L)
    An = dls_inverse(model.jacobe(p.X[:, Q_SLICE]), *model.dls)
    Bn = model.b(p.X[:, S_SLICE])
    z = p.X[:, E_SLICE] + p.X[:, EDOT_SLICE] / model.gain

    def dq(a, b, zz=z):
        return np.einsum("nij,njk,nk->ni", a, b, zz)

    f32 = dq(A.astype(np.float32).astype(float), B.astype(np.float32).astype(float),
             z.astype(np.float32).astype(float))
    net = dq(An, Bn)
    return {"network": errors(net, p), "network, runs without pixel noise": errors(net, p, ~noisy),
            "network, runs with σ = 0.5 px noise": errors(net, p, noisy),
            "network A, exact B": errors(dq(An, B), p),
            "exact A, network B": errors(dq(A, Bn), p), "exact factors in float32": errors(f32, p)}


def pnp(uv: np.ndarray, K: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The target's pose (rotation vector, translation m) in the camera from its image points
    uv (8, 2) px: ``cv2.solvePnP``'s EPnP, refined by its Levenberg–Marquardt."""
    _, rv, tv = cv2.solvePnP(points, uv, K, None, flags=cv2.SOLVEPNP_EPNP)
    _, rv, tv = cv2.solvePnP(points, uv, K, None, rv, tv, True, flags=cv2.SOLVEPNP_ITERATIVE)
    return rv.ravel(), tv.ravel()


def depth_bounds(poses: list, sigma: float, camera, points: np.ndarray) -> dict:
    """Median over target poses (``pnp``'s) of the median |relative depth error| of an efficient
    estimator (0.674 times each point's Cramér–Rao std, a Gaussian's) for pixel noise ``sigma``
    px, keyed by the parameters estimated (6: the pose, 7: and the focal scale): at each pose,
    the projection's derivatives in the rotation vector, the translation (m)
    and the focal scale by central differences."""
    K = camera.K

    def project(theta):
        R = cv2.Rodrigues(theta[:3])[0]
        X = R @ points.T + theta[3:6, None]
        f = K[0, 0] * (1.0 + theta[6])
        return np.concatenate([f * X[0] / X[2] + K[0, 2], f * X[1] / X[2] + K[1, 2]]), X[2]

    bounds = {6: [], 7: []}
    for rv, tv in poses:
        theta = np.r_[rv, tv, 0.0]
        h, Z = 1e-6, project(theta)[1]
        d = [project(theta + h * e) for e in np.eye(7)], [project(theta - h * e) for e in np.eye(7)]
        Js = np.array([(a[0] - b[0]) / (2 * h) for a, b in zip(*d, strict=True)]).T
        Jz = np.array([(a[1] - b[1]) / (2 * h) for a, b in zip(*d, strict=True)]).T
        for n in bounds:
            C = sigma ** 2 * np.linalg.inv(Js[:, :n].T @ Js[:, :n])
            bounds[n].append(0.674 * np.sqrt(np.einsum("ij,jk,ik->i", Jz[:, :n], C,
                                                       Jz[:, :n])) / Z)
    return {n: float(np.median(b)) for n, b in bounds.items()}


def depth_rows(model: MLP, p: dataset.Patterns, sigma: float) -> dict:
    """Single-frame depths at the states of noisy runs (module docstring)."""
    from annvs_vision.camera import CentralCamera
    from annvs_vision.target import box_points

    camera, points = CentralCamera(), box_points().T.astype(float)
    s = p.X[:, S_SLICE]
    poses = [pnp(uv, camera.K, points) for uv in s.reshape(len(s), -1, 2)]
    Zp = np.array([cv2.Rodrigues(rv)[0][2] @ points.T + tv[2] for rv, tv in poses])
    J, _ = factors.factor_targets(p.X[:, Q_SLICE], s, p.Z)
    _, Lp = factors.factor_targets(p.X[:, Q_SLICE], s, Zp)
    A = dls_inverse(J.reshape(-1, 6, 6), *model.dls)
    z = p.X[:, E_SLICE] + p.X[:, EDOT_SLICE] / model.gain
    bound = depth_bounds(poses[::10], sigma, camera, points)
    return {"Cramér–Rao bound, focal known": bound[6],
            "Cramér–Rao bound, focal unknown": bound[7],
            "cv2.solvePnP, focal known": float(np.median(np.abs(Zp / p.Z - 1))),
            "network": float(np.median(np.abs(
                1.0 / model.depths(s) / p.Z - 1))),
            "Δq with the exact A and solvePnP's depths": errors(
                np.einsum("nij,njk,nk->ni", A, factors.depth_free_b(Lp), z), p)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=SHIPPED_MODEL)
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    model = MLP.load(a.model)
    if model.structure != "factored":
        ap.error(f"--model {a.model}: a factored model is needed")
    cfg = dataset.Config(family="workspace", converge_px=0.5, noisy_converge_px=3.0)
    held, summaries = dataset.build(range(a.episodes), cfg, a.workers, False)
    seen, _ = dataset.build(range(dataset.SEED_START, dataset.SEED_START + a.episodes), cfg,
                            a.workers, False)
    noisy = np.array([r["noise_px"] > 0 for r in summaries])
    out = {"held-out runs": rows(model, held, noisy), "training runs": {"network": errors(
        model(seen.X), seen)}}
    noise, _ = dataset.build(range(a.episodes // 2), dataset.Config(
        family="noise", converge_px=0.5, noisy_converge_px=3.0), a.workers, False)
    depths = depth_rows(model, noise, 0.5)
    print("| states | Δq from | max over first 60 it., median / p90 (rad) | relative error "
          "(median) |\n|---|---|---:|---:|")
    for states, r in out.items():
        for what, e in r.items():
            print(f"| {states} | {what} | {e['max60_median_rad']:.1e} / {e['max60_p90_rad']:.1e}"
                  f" | {100 * e['relative_median']:.2f} % |")
    print("\n| single-frame depths, noise family (σ = 0.5 px) | median \\|relative depth "
          "error\\| |\n|---|---:|")
    for what, v in depths.items():
        if isinstance(v, float):
            print(f"| {what} | {100 * v:.3f} % |")
    e = depths["Δq with the exact A and solvePnP's depths"]
    print(f"\nΔq with the exact A and solvePnP's depths: max over first 60 it. "
          f"{e['max60_median_rad']:.1e} / {e['max60_p90_rad']:.1e} rad (median / p90), "
          f"relative {100 * e['relative_median']:.2f} %")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps({"episodes": a.episodes, "model": str(a.model), **out,
                                      "noise family depths": depths}, indent=1))


if __name__ == "__main__":
    main()
