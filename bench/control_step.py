"""Per-step compute of the Jacobian law (Eq. 12) vs the ANN law (Eq. 15), side by side.

Observations are the visual samples of one Jacobian-law run of the default scenario; each law
steps through all of them, repeated, timed one call at a time with ``time.perf_counter_ns``.
Also timed: the same network evaluated by one-sample torch eager (what the numpy path avoids).

    .venv/bin/python bench/control_step.py [--model models/ann.safetensors] [--repeat 20]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from report import Report, add_json_argument

from annvs_controller.ann import SHIPPED_MODEL, ANNLaw, pattern_input, torch_mlp
from annvs_controller.episodes import run_episode
from annvs_controller.laws import JacobianLaw, Observation
from annvs_controller.scenarios import default_scenario
from annvs_sim.puma560 import Puma560
from annvs_vision.camera import CentralCamera


class Recorder:
    """Drives with a law and keeps every observation."""

    name = "recorder"

    def __init__(self, law):
        self.law, self.obs, self.info = law, [], {}

    def step(self, obs: Observation) -> np.ndarray:
        self.obs.append(obs)
        return self.law.step(obs)


def time_calls(fn, items, repeat: int) -> np.ndarray:
    """Wall time (µs) of each call fn(item), items repeated ``repeat`` times."""
    for it in items[:50]:
        fn(it)  # warm-up
    out = []
    for _ in range(repeat):
        for it in items:
            t0 = time.perf_counter_ns()
            fn(it)
            out.append(time.perf_counter_ns() - t0)
    return np.array(out) / 1e3


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--model", type=Path, default=SHIPPED_MODEL)
    p.add_argument("--repeat", type=int, default=20)
    add_json_argument(p)
    a = p.parse_args()
    robot, camera = Puma560(), CentralCamera()
    jac = JacobianLaw(robot, camera, gain=2.0)
    rec = Recorder(jac)
    run_episode(default_scenario(robot), rec)
    ann = ANNLaw.load(a.model, robot, camera, fallback=jac)
    rows = {"Jacobian law (Eq. 12), `JacobianLaw.step`": time_calls(jac.step, rec.obs, a.repeat),
            "ANN law (Eq. 15), numpy, `ANNLaw.step`": time_calls(ann.step, rec.obs, a.repeat),
            "Jacobian law before issue 14, `JacobianLaw.reference_step`":
            time_calls(jac.reference_step, rec.obs, a.repeat),
            "ANN law before issue 14, `ANNLaw.reference_step`":
            time_calls(ann.reference_step, rec.obs, a.repeat)}
    import torch

    torch.set_num_threads(1)
    t = ann.mlp.tensors
    net = torch_mlp(t["W1"].shape[1], (t["W1"].shape[0], t["W2"].shape[0]), t["W3"].shape[0])
    net.load_state_dict({f"{2 * (i - 1)}.{k}": torch.tensor(t[f"{w}{i}"], dtype=torch.float32)
                         for i in (1, 2, 3) for w, k in (("W", "weight"), ("b", "bias"))})
    xs = [torch.tensor((pattern_input(o.uv, o.uv_star, o.q, o.dq_prev) - t["x_mean"])
                       / t["x_std"], dtype=torch.float32) for o in rec.obs]
    with torch.no_grad():
        rows["network only, one-sample torch eager (reference)"] = time_calls(net, xs, a.repeat)
    rows["network only, numpy (`MLP.__call__`)"] = time_calls(
        ann.mlp, [pattern_input(o.uv, o.uv_star, o.q, o.dq_prev) for o in rec.obs], a.repeat)
    base = np.median(rows["Jacobian law (Eq. 12), `JacobianLaw.step`"])
    rep = Report("control_step")
    rep.note(f"{len(rec.obs)} observations x {a.repeat} repeats per row, model {a.model.name}\n")
    rep.table("laws", [("per control step", "s"), ("median µs", ".1f"), ("p99 µs", ".1f"),
                       ("median vs Jacobian law", "s")],
              [(name, np.median(us), np.percentile(us, 99), f"{np.median(us) / base:.2f}x")
               for name, us in rows.items()])
    rep.write(a.json)


if __name__ == "__main__":
    main()
