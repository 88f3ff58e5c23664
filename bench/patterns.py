"""Training-pattern throughput (``annvs-dataset``) and the patterns' SHA-256, vs a baseline commit.

    .venv/bin/python bench/patterns.py [--episodes 200] [--rounds 3] [--baseline c57552e]
                                       [--json out/patterns.json]

Each round runs ``annvs-dataset --episodes N`` (2 workers) three times on the same seeds: the code
of ``--baseline`` (``git archive`` of its ``src/`` on PYTHONPATH; c57552e is the code before
issue 14), this code, and this code with the Jacobian-law teacher on
``JacobianLaw.reference_step`` (the composition of the named functions). Speed-ups are per
round, medians over rounds. The simulator and the ANN law are bit-identical to the baseline, so
the reference-teacher patterns have the baseline's SHA-256; the fused ``JacobianLaw.step``
changes the labels by rounding only (the note says by how much).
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

from annvs_controller import dataset

ROOT = Path(__file__).resolve().parents[1]
REFERENCE_TEACHER = ("import sys; from annvs_controller import dataset, laws; "
                     "laws.JacobianLaw.step = laws.JacobianLaw.reference_step; "
                     "raise SystemExit(dataset.main(sys.argv[1:]))")


def run(args: list[str], out: Path, pythonpath: Path | None = None,
        code: str | None = None) -> tuple[float, dict]:
    """One ``annvs-dataset`` run in a fresh interpreter: (its own wall time in s, its X, Y,
    episode and meta; read directly, since a baseline may write an older pattern format)."""
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    cmd = [sys.executable, *(["-c", code] if code else ["-m", "annvs_controller.dataset"])]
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
        walls: dict[str, list[float]] = {"baseline": [], "fused": [], "reference": []}
        pats: dict[str, dict] = {}
        for _ in range(a.rounds):
            for key, kw in (("baseline", {"pythonpath": tmp / "src"}), ("fused", {}),
                            ("reference", {"code": REFERENCE_TEACHER})):
                wall, pats[key] = run(args, tmp / f"{key}.npz", **kw)
                walls[key].append(wall)
    base = np.array(walls["baseline"])
    rows = []
    for key, name in (("baseline", f"baseline {a.baseline} (before issue 14)"),
                      ("fused", "this code (fused `JacobianLaw.step` teacher)"),
                      ("reference", "this code, teacher on `JacobianLaw.reference_step`")):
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
    f, r = pats["fused"], pats["reference"]
    same = f["X"].shape == r["X"].shape and bool(np.array_equal(f["episode"], r["episode"]))
    identical = pats["baseline"]["meta"]["sha256"] == r["meta"]["sha256"]
    rep.note(f"reference-teacher patterns bit-identical to the baseline's: {identical}; "
             f"fused vs reference teacher: same episodes and lengths {same}"
             + (f", max |ΔX| {np.abs(f['X'] - r['X']).max():.1e}, max |ΔY| "
                f"{np.abs(f['Y'] - r['Y']).max():.1e} rad" if same else ""))
    rep.data["extra"]["walls"] = walls
    rep.write(a.json)


if __name__ == "__main__":
    main()
