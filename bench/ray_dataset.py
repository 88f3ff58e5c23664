"""Training-pattern generation on Ray (``annvs-dataset --ray-address``) vs the local process pool.

    .venv/bin/python bench/ray_dataset.py [--episodes 40] [--rounds 2] [--json out/ray_dataset.json]

Each round runs ``dataset.build`` on the same seeds (the training mix, ``Config()``) four ways,
each in a fresh interpreter: the local fork pool on 1 and 2 workers, and Ray tasks on a local
Ray instance started with ``ray.init(num_cpus=1)`` and ``num_cpus=2``. Ray's start-up
(``ray.init``) is timed apart from the episodes; the episode wall includes Ray starting its worker
processes and their imports, as a user's first run does. Speed-ups are against the same
engine on 1 worker, per round, medians over rounds. All four give the same SHA-256 of X, Y.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np
from report import Report, add_json_argument

from annvs_learning import dataset

CHILD = """
import json, sys, time
from annvs_learning import dataset
engine, workers, start, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
t0 = time.perf_counter()
if engine == "ray":
    import ray
    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
t1 = time.perf_counter()
p, s = dataset.build(range(start, start + n), dataset.Config(), workers, False,
                     ray_address="local" if engine == "ray" else None)
t2 = time.perf_counter()
print(json.dumps({"startup": t1 - t0, "wall": t2 - t1, "sha256": p.sha256(),
                  "patterns": len(p.X), "converged": sum(r["converged"] for r in s)}))
"""
RUNS = (("pool", 1), ("pool", 2), ("ray", 1), ("ray", 2))


def run(engine: str, workers: int, start: int, episodes: int) -> dict:
    res = subprocess.run([sys.executable, "-c", CHILD, engine, str(workers), str(start),
                          str(episodes)], check=True, capture_output=True, text=True)
    return json.loads(res.stdout.splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--seed-start", type=int, default=dataset.SEED_START)
    add_json_argument(p)
    a = p.parse_args()
    got: dict[tuple[str, int], list[dict]] = {r: [] for r in RUNS}
    loads = []
    for i in range(a.rounds):
        for key in RUNS if i % 2 == 0 else RUNS[::-1]:  # alternate the order over rounds
            got[key].append(run(*key, a.seed_start, a.episodes))
            loads.append(os.getloadavg()[0])
    rows = []
    for engine, workers in RUNS:
        r = got[(engine, workers)]
        wall = np.array([x["wall"] for x in r])
        one = np.array([x["wall"] for x in got[(engine, 1)]])
        rows.append((f"local pool, {workers} worker{'s' * (workers > 1)}" if engine == "pool"
                     else f"Ray, ray.init(num_cpus={workers})", r[0]["patterns"],
                     float(np.median([x["startup"] for x in r])) if engine == "ray" else "–",
                     float(np.median(wall)), 60 * a.episodes / float(np.median(wall)),
                     float(np.median(one / wall)), r[0]["sha256"][:16]))
    shas = {x["sha256"] for r in got.values() for x in r}
    rep = Report("ray_dataset")
    rep.note(f"{a.episodes} episodes (seeds {a.seed_start}-{a.seed_start + a.episodes - 1}, the "
             f"training mix), {a.rounds} rounds, {os.cpu_count()} cores, load average "
             f"{min(loads):.1f}-{max(loads):.1f} during the runs\n")
    rep.table("throughput", [("engine", "s"), ("patterns", "d"), ("Ray start-up (s)", ".1f"),
                             ("episodes wall (s)", ".1f"), ("episodes/min", ".0f"),
                             ("speed-up vs 1 worker", ".2f"), ("sha256 of X, Y", "s")], rows)
    rep.note(f"the same patterns on every engine and round: {len(shas) == 1}")
    rep.data["extra"]["runs"] = {f"{e}-{w}": v for (e, w), v in got.items()}
    rep.data["extra"]["load_averages"] = loads
    rep.write(a.json)


if __name__ == "__main__":
    main()
