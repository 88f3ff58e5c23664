"""The acceleration limit's price: time to converge on the default scenario (ROS-free, the
node's code path) and the peak commanded joint acceleration, per law, for several
``max_joint_acceleration`` values (0: no limit), the singularity check off.

    .venv/bin/python bench/acceleration.py --json out/acceleration.json
"""

from __future__ import annotations

import argparse

import numpy as np
from report import Report, add_json_argument

from annvs_controller.ann import MLP, SHIPPED_MODEL
from annvs_controller.params import LAWS, ServoParams
from annvs_controller.servo import make_law
from annvs_msgs_py.defaults import FRAME_DT
from annvs_scenarios.episodes import run_episode
from annvs_scenarios.scenarios import default_scenario
from annvs_sim.puma560 import Puma560
from annvs_vision.camera import CentralCamera


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--limits", type=float, nargs="+", default=[0.0, 20.0, 10.0, 5.0, 2.0])
    add_json_argument(p)
    a = p.parse_args()
    robot, camera, mlp = Puma560(), CentralCamera(), MLP.load(SHIPPED_MODEL)
    scenario = default_scenario(robot)
    rows = []
    for law in LAWS:
        for limit in a.limits:
            params = ServoParams(law=law, max_joint_acceleration=(limit,),
                                 check_singularities=False)
            r = run_episode(scenario, make_law(params, robot, camera, mlp), params=params)
            qd = np.vstack([np.zeros(6), r.qd_cmd])  # from rest
            peak = np.abs(np.diff(qd, axis=0)).max() / FRAME_DT
            rows.append((law, "none" if limit == 0 else f"{limit:g}", "yes" if r.converged
                         else "no", r.time, peak, np.abs(r.qd_cmd).max()))
    rep = Report("acceleration")
    rep.table("convergence", [("law", "s"), ("max_joint_acceleration (rad/s²)", "s"),
                              ("converged", "s"), ("time (s)", ".2f"),
                              ("peak commanded acceleration (rad/s²)", ".1f"),
                              ("peak joint rate (rad/s)", ".3f")], rows)
    rep.write(a.json)


if __name__ == "__main__":
    main()
