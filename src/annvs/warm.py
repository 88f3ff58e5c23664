"""Compile and cache the numba kernels (``annvs_sim.kernels``, ``annvs_controller.kernels``)
for the argument types the nodes use, by servoing the default scenario briefly with each law
as the nodes run them: ``python -m annvs.warm`` (``make`` runs it after installing).

Why: a kernel compiles on its first call (~15 s for the Jacobian law's and the ANN's steps),
which in a fresh install would be a controller's first camera frame; compiled here once, every
process loads them from numba's cache beside the modules.
"""

from __future__ import annotations

import time

from annvs_controller.params import ServoParams
from annvs_controller.servo import make_law
from annvs_scenarios.episodes import run_episode
from annvs_scenarios.scenarios import default_scenario
from annvs_sim.arm import Arm
from annvs_sim.puma560 import Puma560
from annvs_sim.simulator import Simulator
from annvs_vision.camera import CentralCamera


def warm() -> float:
    """Servo 0.2 s of the default scenario with the Jacobian law and the shipped ANN (alone, the
    node's default, and with corrections against the forward model), and the Panda's (7
    joints) with the Jacobian law and its network, and drive the simulator at full speed (its
    torque saturation); the wall time it took (s)."""
    from annvs_controller.ann import MLP, SHIPPED_MODEL, shipped_model

    start = time.perf_counter()
    robot, camera = Puma560(), CentralCamera()
    mlp = MLP.load(SHIPPED_MODEL)
    for params in (ServoParams(law="jacobian"), ServoParams(law="ann"),  # alone: its own Eq. 2
                   ServoParams(law="ann", ann_refine=2)):  # corrected by the forward model
        run_episode(default_scenario(robot), make_law(params, robot, camera, mlp),
                    max_time=0.2, params=params, until_converged=False)
    panda = Arm.named("panda")  # a redundant arm: the 6 x 7 kernels
    scenario = default_scenario(panda)
    panda_mlp = MLP.load(shipped_model("panda"))
    for params in (ServoParams(), ServoParams(law="ann")):
        law = make_law(params, panda, camera, panda_mlp)
        run_episode(scenario, law, max_time=0.2, params=params,
                    sim=Simulator(panda, q0=scenario.q0), until_converged=False)
    sim = Simulator(robot)
    sim.command(robot.qd_max)
    sim.step(20)
    return time.perf_counter() - start


def main() -> None:
    print(f"annvs: numba kernels compiled and cached in {warm():.1f} s")


if __name__ == "__main__":
    main()
