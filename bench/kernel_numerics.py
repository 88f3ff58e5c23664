"""The compiled Jacobian step of this code vs a baseline commit's, timed side by side.

    .venv/bin/python bench/kernel_numerics.py [--baseline 96f51d8] [--rounds 5] [--json PATH]

Why: issue 36 replaced the hand-written 6x6 eigen-solver, Cholesky and LU of the compiled steps
by numba's ``np.linalg`` (LAPACK through SciPy) and let the step take a 6 x n Jacobian. Each
round times ``JacobianLaw.step`` over the PUMA's default-scenario samples in a fresh interpreter,
the baseline's ``src/`` (``git archive``) on PYTHONPATH and then this code's, alternating; the
ratio is per round, medians over rounds. Also this code's step on the Panda (7 joints).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from report import Report, add_json_argument

ROOT = Path(__file__).resolve().parents[1]
TIMER = """
import json, sys, time
import numpy as np
from annvs_controller.laws import JacobianLaw
from annvs_scenarios.episodes import run_episode
from annvs_scenarios.scenarios import default_scenario
from annvs_sim.puma560 import Puma560
from annvs_sim.simulator import Simulator
from annvs_vision.camera import CentralCamera

def samples(robot, sim=None):
    law, obs = JacobianLaw(robot, CentralCamera(), gain=2.0), []
    class Recorder:
        name, feature_motion = "recorder", law.feature_motion
        def step(self, o):
            obs.append(o)
            return law.step(o)
    run_episode(default_scenario(robot), Recorder(), sim=sim)
    return law, obs

def median_us(law, obs, repeat=20):
    for o in obs[:50]:
        law.step(o)
    per = []
    for _ in range(repeat):
        t = time.perf_counter_ns()
        for o in obs:
            law.step(o)
        per.append((time.perf_counter_ns() - t) / len(obs) / 1e3)
    return float(np.median(per))

out = {"puma560": median_us(*samples(Puma560()))}
if sys.argv[1] == "this":
    from annvs_sim.arm import Arm
    panda = Arm.named("panda")
    out["panda"] = median_us(*samples(panda, Simulator(panda, q0=default_scenario(panda).q0)))
print(json.dumps(out))
"""


def run(which: str, pythonpath: Path | None) -> dict:
    """One timing in a fresh interpreter: {arm: median µs per step}."""
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    res = subprocess.run([sys.executable, "-c", TIMER, which], env=env, check=True,
                         capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", default="96f51d8", help="git revision to compare with")
    p.add_argument("--rounds", type=int, default=5)
    add_json_argument(p)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", a.baseline, "src"],
                                 check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        run("baseline", Path(tmp) / "src")  # each compiles its kernels into its cache first
        run("this", None)
        rounds = [(run("baseline", Path(tmp) / "src"), run("this", None))
                  for _ in range(a.rounds)]
    base = np.array([b["puma560"] for b, _ in rounds])
    this = np.array([t["puma560"] for _, t in rounds])
    panda = np.array([t["panda"] for _, t in rounds])
    rep = Report("kernel_numerics")
    rep.note(f"{a.rounds} rounds, {os.cpu_count()} cores, load average "
             f"{os.getloadavg()[0]:.2f}\n")
    rep.table("step", [("JacobianLaw.step, compiled", "s"), ("median µs", ".1f"),
                       ("vs the baseline (median of rounds)", ".2f")],
              [(f"baseline {a.baseline}: hand-written 6x6 eigenvalues, Cholesky, LU; PUMA 560",
                float(np.median(base)), 1.0),
               ("this code: np.linalg (LAPACK), 6 x n; PUMA 560", float(np.median(this)),
                float(np.median(this / base))),
               ("this code: Panda (7 joints: J⁺, null-space task, clamping)",
                float(np.median(panda)), float(np.median(panda / base)))])
    rep.data["extra"]["rounds"] = rounds
    rep.write(a.json)


if __name__ == "__main__":
    main()
