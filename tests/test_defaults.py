"""One source of defaults: the nodes started by hand, no parameters, servo the default scenario."""

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray

from annvs_msgs_py import convert, defaults, topics
from annvs_msgs_py.status import StatusCode
from annvs_scenarios.scenarios import default_scenario


def test_the_sim_default_start_is_the_default_scenario_start(robot):
    np.testing.assert_allclose(default_scenario(robot).q0, defaults.INITIAL_Q, atol=1e-9)


def test_three_nodes_with_their_defaults_converge(ros):
    status = ros.collect(DiagnosticArray, topics.SERVO_STATUS)
    for script in ("annvs-sim", "annvs-camera", "annvs-controller"):
        ros.spawn(script)

    def code(m):
        try:
            return convert.from_status(m).code
        except ValueError:
            return None

    ok = ros.spin_until(lambda: any(code(m) == StatusCode.CONVERGED for m in status), 60)
    assert ok, [m.status[0].message for m in status[-3:]] or [p.log.read_text()
                                                              for p in ros.procs]
    converged = next(convert.from_status(m) for m in status if code(m) == StatusCode.CONVERGED)
    assert converged.values["law"] == "jacobian" and converged.value("gain") == defaults.GAIN
    # 3.4 s without ROS; 4.5-5 s through ROS on 2 idle cores; a starved loop holds on stale
    # input now and then, which costs sim time
    print(f"converged after {converged.value('servo_time_s'):.2f} s of sim time")
    assert 2.0 < converged.value("servo_time_s") < 10.0
