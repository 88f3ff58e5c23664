"""The controller on ros2_control's command interfaces, against the sim's models of those
controllers (no watchdog, not more kindly): every hold is the controller's own controlled stop,
and nothing else stops the arm."""

import json
import signal

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from test_citizen import call

from annvs_msgs_py import convert, defaults, topics
from annvs_msgs_py.status import StatusCode

A = defaults.MAX_JOINT_ACCELERATION
FORWARD = topics.COMMAND_TOPICS["forward_velocity"]


class Commands:
    """The forward commands and the statuses as they arrive, each with the sim time of its
    arrival (a hold's status is published right after its command)."""

    def __init__(self, ros):
        self.t, self.rows, self.holds = None, [], []
        ros.node.create_subscription(Clock, topics.CLOCK, self._clock, 100)
        ros.node.create_subscription(Float64MultiArray, FORWARD, self._command, 100)
        ros.node.create_subscription(DiagnosticArray, topics.SERVO_STATUS, self._status, 100)

    def _clock(self, msg: Clock) -> None:
        self.t = convert.from_stamp(msg.clock)

    def _command(self, msg: Float64MultiArray) -> None:
        if self.t is not None:
            self.rows.append((self.t, np.abs(np.asarray(msg.data)).max()))

    def _status(self, msg: DiagnosticArray) -> None:
        status = convert.from_status(msg)
        if self.t is not None and status.holding:
            self.holds.append((len(self.rows) - 1, status.code))


def start_loop(ros, **controller) -> None:
    """Sim on the forward-velocity interface (half real time: 4 processes on 2 cores), camera,
    controller."""
    ros.spawn("annvs-sim", {"command_interface": "forward_velocity", "real_time_factor": 0.5})
    ros.spawn("annvs-camera")
    return ros.spawn("annvs-controller", {"command_interface": "forward_velocity",
                                          "wait_for_status_subscribers": 1, **controller})


def moving(ros, commands: Commands, joints: list, speed: float = 0.3) -> int:
    """Wait until the commands and the arm move at ``speed`` rad/s; the next command's index."""
    fast = lambda: (commands.rows and commands.rows[-1][1] > speed and joints  # noqa: E731
                    and np.abs(convert.from_joint_state(joints[-1], "velocity")).max() > speed)
    assert ros.spin_until(fast, 60)
    return len(commands.rows)


def check_stop(ros, commands: Commands, joints: list, start: int, code: StatusCode | None,
               what: str) -> None:
    """After ``start`` a hold with ``code`` (None: any) begins; from its first command the
    commands fall monotonically to zero within |q̇|/a + a frame period of sim time (their
    arrival), stay zero, and the arm comes to rest."""
    assert ros.spin_until(lambda: len(commands.rows) > start and commands.rows[-1][1] == 0
                          and any(k >= start for k, _ in commands.holds), 10), what
    first, held = next((k, c) for k, c in commands.holds if k >= start)
    assert code is None or held == code, (what, held)
    t, v = np.array(commands.rows[first - 1:]).T  # the last command before the hold, the ramp
    zero = int(np.argmax(v == 0))
    assert zero > 0 and np.all(np.diff(v) <= 1e-12), (what, v[:zero + 2])
    assert t[zero] - t[1] <= v[0] / A + defaults.FRAME_DT + 0.01, (what, t[:zero + 1], v[0])
    t_zero = t[zero]
    assert ros.spin_until(lambda: convert.from_stamp(joints[-1].header.stamp) > t_zero + 0.5, 20)
    rest = [np.abs(convert.from_joint_state(m, "velocity")).max() for m in joints
            if convert.from_stamp(m.header.stamp) > t_zero + 0.3]
    assert max(rest) < 1e-2, (what, max(rest))


@pytest.mark.timeout(240)
def test_every_hold_ramps_the_forward_commands_to_zero_and_the_arm_rests(ros):
    """A pause, the camera killed, a deactivation and SIGINT: each time the controller's own
    commands stop the arm (the sim's forward mode applies the last command for ever)."""
    commands, joints = Commands(ros), ros.collect(JointState, topics.JOINT_STATES)
    start_loop(ros)
    pause = lambda on: call(ros, SetBool, "/annvs_controller/pause_servo",  # noqa: E731
                            SetBool.Request(data=on)).success
    reset = lambda: call(ros, Trigger, "/annvs_sim/reset", Trigger.Request())  # noqa: E731
    start = moving(ros, commands, joints)
    assert pause(True)
    check_stop(ros, commands, joints, start, StatusCode.PAUSED, "pause")
    assert pause(False) and reset().success  # back to the start: far from the goal again

    start = moving(ros, commands, joints)
    [camera] = [p for p in ros.procs if "annvs-camera" in " ".join(p.args)]
    camera.send_signal(signal.SIGKILL)
    # stale features; or, where the kill stalls the loaded machine's clock for 0.5 s, no clock
    check_stop(ros, commands, joints, start, None, "camera killed")

    ros.spawn("annvs-camera")
    assert reset().success
    start = moving(ros, commands, joints)
    transition = lambda t: call(ros, ChangeState, "/annvs_controller/change_state",  # noqa: E731
                                ChangeState.Request(transition=Transition(id=t))).success
    assert transition(Transition.TRANSITION_DEACTIVATE)
    check_stop(ros, commands, joints, start, StatusCode.STOPPED, "deactivated")
    assert transition(Transition.TRANSITION_ACTIVATE) and reset().success  # a new run

    start = moving(ros, commands, joints)
    [controller] = [p for p in ros.procs if "annvs-controller" in " ".join(p.args)]
    controller.send_signal(signal.SIGINT)
    check_stop(ros, commands, joints, start, StatusCode.STOPPED, "SIGINT")
    assert controller.wait(10) == 0


def test_run_all_on_the_trajectory_interface_converges_and_plots_its_commands(ros, tmp_path):
    """annvs-run --command-interface joint_trajectory: the sim follows the stream of one-point
    trajectories as Jazzy's joint_trajectory_controller would (allowed to end in motion), the
    run converges, and annvs-plot reads the velocities back from the recorded trajectories."""
    from test_run_all import run_all

    from annvs_bag.plot import joint_rates, load

    proc = run_all(ros, tmp_path / "run", "--command-interface", "joint_trajectory",
                   "--image-rate", "0", "--real-time-factor", "0.5")
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["converged"] and summary["final_error_px"] < 0.5
    trajectory = topics.resolve(topics.COMMAND_TOPICS["joint_trajectory"])
    assert summary["message_counts"][trajectory] > 50
    t, Q = joint_rates(load(summary["bag"]))
    assert len(t) == summary["message_counts"][trajectory] and np.all(np.diff(t) >= -1e-3)
    assert np.nanmax(np.abs(Q)) > 0.3 and not np.isnan(Q).any()
