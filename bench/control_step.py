"""Per-step compute of the Jacobian law (Eq. 12) vs the ANN law (Eq. 15), side by side.

Observations are the visual samples of one Jacobian-law run of the default scenario; each law
steps through all of them, repeated, timed one call at a time with ``time.perf_counter_ns``.
The Jacobian law also on the UR5 (6 joints), the Panda and the xArm7 (7) from their URDFs,
each on its own default scenario's samples, and each arm's shipped network
(``ann.shipped_model``) on them where it has one. Also timed: the same network evaluated by
one-sample torch eager (what the compiled and numpy paths avoid) and by numpy alone
(``MLP.__call__``).

    .venv/bin/python bench/control_step.py [--model models/ann.safetensors] [--repeat 20]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from report import Report, add_json_argument

from annvs_controller.ann import (
    B_DAMPING,
    Q_SLICE,
    S_SLICE,
    SHIPPED_MODEL,
    ANNLaw,
    augmented_error,
    jacobe_features,
    pattern_input,
    shipped_model,
)
from annvs_controller.laws import JacobianLaw, LawStep, Observation
from annvs_learning.nets import torch_mlp
from annvs_scenarios.episodes import run_episode
from annvs_scenarios.scenarios import default_scenario
from annvs_sim.arm import Arm
from annvs_sim.puma560 import Puma560
from annvs_sim.simulator import Simulator
from annvs_vision.camera import CentralCamera

REFINED = 2  # the ANN's row with ann_refine corrections (the node's default is 0: alone)


class Recorder:
    """Drives with a law and keeps every observation."""

    name = "recorder"

    def __init__(self, law):
        self.law, self.obs = law, []
        self.feature_motion = law.feature_motion

    def step(self, obs: Observation) -> LawStep:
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


def time_torch(ann: ANNLaw, xs: list[np.ndarray], repeat: int) -> np.ndarray:
    """``time_calls`` of the ``factored`` network in torch eager (float64, one thread): the
    depths' layers (normalisation folded, as ``MLP.b_layers``), the interaction layer
    (``b.L`` over ``ann.interaction_features``), B = -λ·dt·(L̂ᵀL̂ + μI)⁻¹L̂ᵀ and the learned
    Jacobian Ĵ_θ (``a.W`` over ``jacobe_features``), then Ĵ_θ⁻¹·(B·z), by
    ``torch.linalg.solve``."""
    import torch

    torch.set_num_threads(1)
    W1, b1, W2, b2, W3, b3 = ann.mlp.b_layers
    net = torch_mlp(W1.shape[1], (W1.shape[0], W2.shape[0]), W3.shape[0]).double()
    net.load_state_dict({f"{2 * i}.{k}": torch.from_numpy(v) for i, (w, b) in
                         enumerate(((W1, b1), (W2, b2), (W3, b3)))
                         for k, v in (("weight", w), ("bias", b))})
    gain, lam_dt = ann.mlp.gain, ann.mlp.lam_dt
    W, W_L = (torch.from_numpy(ann.mlp.tensors[k]) for k in ("a.W", "b.L"))
    damping = B_DAMPING * torch.eye(6, dtype=torch.float64)
    items = [(torch.from_numpy(jacobe_features(x[Q_SLICE])), torch.from_numpy(x[S_SLICE]),
              torch.from_numpy(augmented_error(x, gain))) for x in xs]

    def step(item):
        fa, fb, z = item
        u, v, rho = fb[0::2], fb[1::2], net(fb)
        phi = torch.stack((torch.ones_like(u), u, v, u * u, u * v, v * v, rho, rho * u,
                           rho * v), 1)
        L = (phi @ W_L.T).reshape(16, 6)
        B = -lam_dt * torch.linalg.solve(L.T @ L + damping, L.T)
        return torch.linalg.solve((W @ fa).reshape(6, 6), B @ z)

    with torch.no_grad():
        return time_calls(step, items, repeat)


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
    refined = ANNLaw.load(a.model, robot, camera, fallback=jac, refine=REFINED)
    rows = {"Jacobian law (Eq. 12), compiled, `JacobianLaw.step`":
            time_calls(jac.step, rec.obs, a.repeat),
            "ANN law (Eq. 15), compiled, `ANNLaw.step`": time_calls(ann.step, rec.obs, a.repeat),
            f"the same with `ann_refine` {REFINED} (two corrections against the forward model)":
            time_calls(refined.step, rec.obs, a.repeat),
            "Jacobian law before issue 14, `JacobianLaw.reference_step`":
            time_calls(jac.reference_step, rec.obs, a.repeat),
            "ANN law before issue 14, `ANNLaw.reference_step`":
            time_calls(ann.reference_step, rec.obs, a.repeat)}
    for name in ("ur5", "panda", "xarm7"):  # any arm's URDF: 6 and 7 joints
        arm = Arm.named(name)
        law, scenario = JacobianLaw(arm, camera, gain=2.0), default_scenario(arm)
        arm_rec = Recorder(law)
        run_episode(scenario, arm_rec, sim=Simulator(arm, q0=scenario.q0))
        rows[f"Jacobian law, compiled, {name} ({arm.n} joints, URDF)"] = \
            time_calls(law.step, arm_rec.obs, a.repeat)
        if shipped_model(name).is_file():  # the arm's network, alone
            arm_ann = ANNLaw.load(shipped_model(name), arm, camera, fallback=law)
            rows[f"ANN law, compiled, {name} ({arm.n} joints, its network)"] = \
                time_calls(arm_ann.step, arm_rec.obs, a.repeat)
    xs = [pattern_input(o.uv, o.uv_star, o.q, o.dq_prev) for o in rec.obs]
    rows["network only, torch eager, one sample (reference)"] = time_torch(ann, xs, a.repeat)
    rows["network only, numpy (`MLP.__call__`)"] = time_calls(ann.mlp, xs, a.repeat)
    base = np.median(rows["Jacobian law (Eq. 12), compiled, `JacobianLaw.step`"])
    rep = Report("control_step")
    rep.note(f"{len(rec.obs)} observations x {a.repeat} repeats per row (each arm: its own "
             f"default scenario's), model {a.model.name}\n")
    rep.table("laws", [("per control step", "s"), ("median µs", ".1f"), ("p99 µs", ".1f"),
                       ("median vs Jacobian law", "s")],
              [(name, np.median(us), np.percentile(us, 99), f"{np.median(us) / base:.2f}x")
               for name, us in rows.items()])
    ur5 = np.median(rows["Jacobian law, compiled, ur5 (6 joints, URDF)"])
    rep.table("joints", [("7 joints vs 6 (the UR5's URDF)", "s"), ("ratio", ".2f")],
              [(name, np.median(rows[f"Jacobian law, compiled, {name} (7 joints, URDF)"]) / ur5)
               for name in ("panda", "xarm7")])
    rep.write(a.json)


if __name__ == "__main__":
    main()
