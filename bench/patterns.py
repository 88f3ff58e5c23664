"""Training-pattern throughput (``annvs-dataset``) and the patterns' SHA-256, vs a baseline commit.

    .venv/bin/python bench/patterns.py [--episodes 200] [--rounds 3] [--baseline c57552e]
                                       [--json out/patterns.json]

Each round runs ``annvs-dataset --episodes N`` (2 workers) twice on the same seeds, alternating:
the code of ``--baseline`` (``git archive`` of its ``src/`` on PYTHONPATH; c57552e is the code
before issue 14) and this code. Speed-ups are per round, medians over rounds. The teacher labels
with ``JacobianLaw.reference_step`` (the composition of the named functions) and the simulator
is bit-identical to the baseline's, so the patterns must have the baseline's SHA-256 (checked).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from report import Report, add_json_argument

from annvs_learning import dataset

ROOT = Path(__file__).resolve().parents[1]


def run(args: list[str], out: Path, pythonpath: Path | None = None) -> tuple[float, dict]:
    """One ``annvs-dataset`` run in a fresh interpreter: (its own wall time in s, its X, Y,
    episode and meta; read directly, since a baseline may write an older pattern format)."""
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    cmd = [sys.executable, "-m", "annvs_learning.dataset"]
    res = subprocess.run([*cmd, *args, "--out", str(out), "--no-progress"], env=env,
                         check=True, capture_output=True, text=True)
    with np.load(out, allow_pickle=False) as z:
        pats = {k: z[k] for k in ("X", "Y", "episode")} | {"meta": json.loads(str(z["meta"]))}
    return float(re.search(r" in ([0-9.]+) s = ", res.stdout).group(1)), pats


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--baseline", default="c57552e", help="git revision to compare with")
    add_json_argument(p)
    a = p.parse_args()
    args = ["--episodes", str(a.episodes), "--workers", str(a.workers)]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", a.baseline, "src"],
                                 check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive, check=True)
        walls: dict[str, list[float]] = {"baseline": [], "this": []}
        pats: dict[str, dict] = {}
        for _ in range(a.rounds):
            for key, path in (("baseline", tmp / "src"), ("this", None)):
                wall, pats[key] = run(args, tmp / f"{key}.npz", path)
                walls[key].append(wall)
    base = np.array(walls["baseline"])
    rows = []
    for key, name in (("baseline", f"baseline {a.baseline}"), ("this", "this code")):
        w = np.array(walls[key])
        rows.append((name, len(pats[key]["X"]), float(np.median(w)),
                     60 * a.episodes / float(np.median(w)), float(np.median(base / w)),
                     pats[key]["meta"]["sha256"][:16]))
    rep = Report("patterns")
    rep.note(f"{a.episodes} episodes (seeds {dataset.SEED_START}-"
             f"{dataset.SEED_START + a.episodes - 1}) on {a.workers} workers, {a.rounds} rounds, "
             f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}\n")
    rep.table("throughput", [("annvs-dataset", "s"), ("patterns", "d"), ("wall (s)", ".1f"),
                             ("episodes/min", ".0f"), ("speed-up vs baseline", ".2f"),
                             ("sha256 of X, Y", "s")], rows)
    sha = {k: pat["meta"]["sha256"] for k, pat in pats.items()}
    rep.note(f"patterns bit-identical to the baseline's: {sha['baseline'] == sha['this']} "
             f"({len(pats['this']['X'])} patterns, SHA-256 of X, Y {sha['this'][:16]})")
    rep.data["extra"]["walls"] = walls
    rep.write(a.json)


if __name__ == "__main__":
    main()
