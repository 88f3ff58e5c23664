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
- the network on the states it was trained on (the first training seeds): capacity vs data.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from annvs_controller import dataset, factors
from annvs_controller.ann import MLP, SHIPPED_MODEL
from annvs_controller.laws import dls_inverse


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
    J, L = factors.factor_targets(p.X[:, 32:38], p.X[:, :16], p.Z)
    A, B = dls_inverse(J.reshape(-1, 6, 6), *model.dls), factors.depth_free_b(L)
    An = dls_inverse(model.jacobe(p.X[:, 32:38]), *model.dls)
    Bn = model.b(p.X[:, :16])
    z = p.X[:, 16:32] + p.X[:, 44:60] / model.gain

    def dq(a, b, zz=z):
        return np.einsum("nij,njk,nk->ni", a, b, zz)

    f32 = dq(A.astype(np.float32).astype(float), B.astype(np.float32).astype(float),
             z.astype(np.float32).astype(float))
    net = dq(An, Bn)
    return {"network": errors(net, p), "network, runs without pixel noise": errors(net, p, ~noisy),
            "network, runs with σ = 0.5 px noise": errors(net, p, noisy),
            "network A, exact B": errors(dq(An, B), p),
            "exact A, network B": errors(dq(A, Bn), p), "exact factors in float32": errors(f32, p)}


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
    print("| states | Δq from | max over first 60 it., median / p90 (rad) | relative error "
          "(median) |\n|---|---|---:|---:|")
    for states, r in out.items():
        for what, e in r.items():
            print(f"| {states} | {what} | {e['max60_median_rad']:.1e} / {e['max60_p90_rad']:.1e}"
                  f" | {100 * e['relative_median']:.2f} % |")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps({"episodes": a.episodes, "model": str(a.model), **out},
                                     indent=1))


if __name__ == "__main__":
    main()
