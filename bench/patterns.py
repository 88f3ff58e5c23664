"""Training-pattern throughput (``annvs-dataset``'s ``dataset.build``) and the patterns' SHA-256.

    .venv/bin/python bench/patterns.py [--episodes 200] [--workers 2] [--json out/patterns.json]

Two rows on the same seeds: the Jacobian-law teacher as shipped (the fused ``JacobianLaw.step``)
and the teacher on ``JacobianLaw.reference_step`` (the composition of the named functions, the
step before issue 14), whose patterns are bit-identical to those of commit c57552e (sha256
94f2769c… for seeds 1000-1019): the simulator and the ANN are bit-identical; the fused law
changes the labels by rounding only (the table shows by how much).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from report import Report, add_json_argument

from annvs_controller import dataset, laws


def build(seeds: range, workers: int, reference: bool) -> tuple[dataset.Patterns, float]:
    """Patterns of the default training mix, and the wall time (s)."""
    fused = laws.JacobianLaw.step
    if reference:  # forked workers inherit the class attribute
        laws.JacobianLaw.step = laws.JacobianLaw.reference_step
    try:
        t0 = time.perf_counter()
        patterns, _ = dataset.build(seeds, dataset.Config(), workers=workers, progress=False)
        return patterns, time.perf_counter() - t0
    finally:
        laws.JacobianLaw.step = fused


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed-start", type=int, default=dataset.SEED_START)
    p.add_argument("--workers", type=int, default=2)
    add_json_argument(p)
    a = p.parse_args()
    seeds = range(a.seed_start, a.seed_start + a.episodes)
    fast, t_fast = build(seeds, a.workers, reference=False)
    ref, t_ref = build(seeds, a.workers, reference=True)
    same_shape = fast.X.shape == ref.X.shape
    dX = float(np.abs(fast.X - ref.X).max()) if same_shape else float("nan")
    dY = float(np.abs(fast.Y - ref.Y).max()) if same_shape else float("nan")
    rep = Report("patterns")
    rep.note(f"{a.episodes} episodes (seeds {seeds.start}-{seeds.stop - 1}) on {a.workers} "
             f"workers, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}\n")
    rep.table("throughput", [
        ("teacher", "s"), ("patterns", "d"), ("wall (s)", ".1f"), ("episodes/min", ".0f"),
        ("sha256 of X, Y", "s")],
        [("`JacobianLaw.step` (fused, as shipped)", len(fast.X), t_fast,
          60 * a.episodes / t_fast, fast.meta["sha256"][:16]),
         ("`JacobianLaw.reference_step`", len(ref.X), t_ref, 60 * a.episodes / t_ref,
          ref.meta["sha256"][:16])])
    same = same_shape and bool(np.array_equal(fast.episode, ref.episode))
    rep.note(f"fused vs reference teacher: same episode lengths {same}, max |ΔX| {dX:.1e}, "
             f"max |ΔY| {dY:.1e} rad")
    rep.write(a.json)


if __name__ == "__main__":
    main()
