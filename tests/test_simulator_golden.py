"""The simulator's trajectories are bit-identical to those of the array implementation.

``GOLDEN`` holds, per scenario, the SHA-256 of the full state (q, qd, qdd, tau, q_ref, qd_ref, t)
after every ``step`` call, recorded with the numpy-array ``Simulator.step`` of commit c57552e
(before the list-arithmetic rewrite of issue 14); "saturated" re-recorded with that array step
and ``Simulator.command`` scaling the whole vector to the limits (issue 13) instead of clipping
each joint. The scenarios cover every branch of ``step``:
hold, all joints moving, torque saturation, some joints stopped, command timeout and ramp,
Coulomb regularisation, hard stops, no friction, no servo, single steps.
"""

from __future__ import annotations

import hashlib

import numpy as np

from annvs_sim.simulator import Q_HOME, Simulator

GOLDEN = {
    "hold": "bbe5a951e4ab30a82014f77b6c20f9e0fff5b7e15e8fd8dbd08fd7c6cec3c942",
    "sines": "72d1932874ff935613688f32f328ab77a47ac85d8579b0b2393ca229d12aa794",
    "saturated": "b6e4f9e6c352e9549dc65bbde2aa272945cbe6add9499d3b46a181326c7e31fc",
    "mixed_then_timeout": "3eb5dc914bc2dc86bd122e350f92e0e7278103ebdabcd5e672d408ec4dbe2e45",
    "slow_coulomb": "e196d22af1d464e7c0eceb9d7bf9a5d79e1b7f71d79a15737db5c2c09ff5dba7",
    "hard_stop": "c2b6ee6407ee08bfb07930b19ac1af1447a1d28c5a4d0418a50dd229b74342ff",
    "no_friction": "603b98f08ab8bce3c093ca11725db54850cf8f2f4d6188c7e0898010051e19eb",
    "passive": "fa804648bcd07c2bf244d9a7f719b0dab6cc25c0573e484168060ceccacb7c57",
    "single_steps": "a6b3dfb09ac17f872cc9fbd7955db82c5395c3ef0774c03fac6e24d8c931b8e9",
}


def trajectories() -> dict[str, str]:
    """SHA-256 of the state after every step call, per scenario."""
    rng = np.random.default_rng(7)
    out = {}

    def run(name: str, sim: Simulator, cmds: list, n: int = 20) -> None:
        h = hashlib.sha256()
        for c in cmds:
            if c is not None:
                sim.command(c)
            sim.step(n)
            for a in (sim.q, sim.qd, sim.qdd, sim.tau, sim.q_ref, sim.qd_ref):
                h.update(np.ascontiguousarray(a, np.float64).tobytes())
            h.update(np.float64(sim.t).tobytes())
        out[name] = h.hexdigest()

    sim = Simulator()
    run("hold", sim, [None] * 50)
    sim = Simulator()
    t = np.arange(100)[:, None] / 50
    run("sines", sim, list(0.3 * sim.robot.qd_max * np.sin(np.pi * t + rng.uniform(0, 6, 6))))
    sim = Simulator()
    run("saturated", sim, list(rng.choice([-1.0, 1.0], (50, 6)) * 100.0))
    sim = Simulator()
    c = np.array([0.4, 0.0, -0.3, 0.0, 0.5, 0.0])
    run("mixed_then_timeout", sim, [c] * 10 + [None] * 40)
    sim = Simulator()
    run("slow_coulomb", sim, [np.full(6, 0.01) * rng.uniform(-1, 1, 6) for _ in range(30)])
    q0 = Q_HOME.copy()
    q0[0], q0[4] = sim.robot.qlim[1, 0] - 0.01, sim.robot.qlim[0, 4] + 0.01
    sim = Simulator(q0=q0)
    run("hard_stop", sim, [np.array([1.0, 0.2, 0.2, 0.2, -1.0, 0.2])] * 30, n=7)
    sim = Simulator(friction=False)
    run("no_friction", sim, [np.full(6, 0.2)] * 10 + [None] * 10)
    sim = Simulator(servo=False)
    run("passive", sim, [None] * 10, n=13)
    sim = Simulator()
    cmds = [np.array([0.3, -0.2, 0.1, 0.5, 0.0, 0.2])] * 5 + [np.zeros(6)] * 5 + [None] * 5
    run("single_steps", sim, cmds, n=1)
    return out


def test_trajectories_bit_identical_to_the_array_implementation():
    got = trajectories()
    assert got.keys() == GOLDEN.keys()
    for name, digest in GOLDEN.items():
        assert got[name] == digest, name
