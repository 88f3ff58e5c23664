"""The ROS-free servo core: every hold reason and fault, each on its own."""

import numpy as np
import pytest

from annvs_controller.laws import JacobianLaw, LawStep, Observation
from annvs_controller.params import ServoParams
from annvs_controller.servo import RAMP_DT_MAX, Servo
from annvs_msgs_py.features import Features
from annvs_msgs_py.status import StatusCode
from annvs_scenarios.scenarios import default_scenario
from annvs_sim.puma560 import Puma560
from annvs_vision.scene import Scene
from annvs_vision.target import TargetMotion

DT = 0.02


@pytest.fixture(scope="module")
def world(robot, camera):
    sc = default_scenario(robot)
    scene = Scene(camera, TargetMotion(sc.target_pose), sc.points, sc.desired_pose)
    return sc, scene


def ready_servo(robot, camera, world, log=None, **params) -> Servo:
    """A servo with every input; no acceleration limit unless given (the tests of the holds
    compare commands with the law's)."""
    sc, scene = world
    params.setdefault("max_joint_acceleration", (0.0,))
    servo = Servo(ServoParams(**params), log=log if log is not None else (lambda _line: None))
    servo.set_robot(robot)
    servo.set_camera(camera.K, camera.imagesize)
    servo.set_desired(scene.desired_features())
    servo.set_joints(sc.q0, 0.0)
    return servo


def frame_at(robot, world, q=None, t=0.0) -> Features:
    sc, scene = world
    return scene.observe(robot.fkine(sc.q0 if q is None else q, "camera_optical"), t)


def test_command_equals_the_law_on_the_same_observation(robot, camera, world):
    servo = ready_servo(robot, camera, world)
    f, star = frame_at(robot, world), world[1].desired_features()
    cmd = servo.step(f, 0.0, 0.0)
    expected = JacobianLaw(robot, camera).step(Observation(f.uv, star.uv, f.depth, star.depth,
                                                           world[0].q0, np.zeros(6), 0.0)).qd
    np.testing.assert_allclose(cmd.qd, expected, atol=1e-12)
    assert cmd.status.code == StatusCode.SERVOING and cmd.stamp == 0.0
    assert cmd.status.value("iteration") == 1 and cmd.status.value("error_px") > 10
    assert cmd.status.values["law"] == "jacobian" and "cond" in cmd.status.values


def test_the_subscriber_wait_holds_until_the_first_frame_is_served(robot, camera, world):
    """The node reports what its start-up wait misses; the servo decides: each frame holds with
    that reason until none is missing, a pause comes first, and once servoing the wait is
    over."""
    servo = ready_servo(robot, camera, world)
    f = frame_at(robot, world)
    servo.set_subscribers("waiting for 1 live subscribers on /joint_command")
    held = servo.step(f, 0.0, 0.0)
    assert held.status.code == StatusCode.WAITING_FOR_SUBSCRIBERS and not held.qd.any()
    assert held.status.reason == "waiting for 1 live subscribers on /joint_command"
    servo.pause(True)
    assert servo.step(f, 0.01, 0.01).status.code == StatusCode.PAUSED
    servo.pause(False)
    servo.set_subscribers("")
    assert servo.step(f, 0.02, 0.02).status.code == StatusCode.SERVOING
    servo.set_subscribers("waiting for 2 live subscribers on /servo/status")  # too late
    assert servo.step(f, 0.04, 0.04).status.code == StatusCode.SERVOING


def test_previous_joint_change_is_tracked_and_reset_by_a_hold(robot, camera, world):
    seen = []

    def law(_r, _c):
        class Spy:
            name = "spy"

            def step(self, obs):
                seen.append((obs.dq_prev.copy(), obs.dt))
                return LawStep(np.zeros(6), "spy", {})
        return Spy()

    sc = world[0]
    servo = Servo(ServoParams(), law)
    servo.set_robot(robot)
    servo.set_camera(camera.K, camera.imagesize)
    servo.set_desired(world[1].desired_features())
    f = frame_at(robot, world)
    q1 = sc.q0 + 0.01
    for k, q in enumerate([sc.q0, q1, q1 + 0.02]):
        servo.set_joints(q, k * DT)
        servo.step(f, k * DT, k * DT)
    np.testing.assert_allclose(seen[1][0], 0.01)
    np.testing.assert_allclose(seen[2][0], 0.02)
    assert seen[0] == (pytest.approx(np.zeros(6)), 0.0) and seen[2][1] == pytest.approx(DT)
    servo.hold(StatusCode.STALE_FEATURES, 3 * DT)
    servo.set_joints(q1 + 0.05, 4 * DT)
    servo.step(f, 4 * DT, 4 * DT)
    np.testing.assert_array_equal(seen[3][0], np.zeros(6))  # afresh after a hold


def test_waits_for_every_missing_input(robot, camera, world):
    servo = Servo(ServoParams())
    cmd = servo.step(frame_at(robot, world), 0.0, 0.0)
    assert cmd.status.code == StatusCode.WAITING and not cmd.qd.any()
    assert cmd.status.message == ("holding: waiting for robot_description, camera_info, "
                                  "desired features, joint states")


def test_old_features_and_stale_joint_states_hold(robot, camera, world):
    servo = ready_servo(robot, camera, world)
    f = frame_at(robot, world)
    assert servo.step(f, 0.0, 0.5).status.code == StatusCode.OLD_FEATURES
    servo = ready_servo(robot, camera, world)
    assert servo.step(f, 0.5, 0.5).status.code == StatusCode.STALE_JOINT_STATES


def test_points_outside_the_image_are_not_visible_even_with_positive_depth(robot, camera, world):
    servo = ready_servo(robot, camera, world)
    f = frame_at(robot, world)
    uv = f.uv.copy()
    uv[0, 5] = 3e38  # z > 0 but far outside the image
    cmd = servo.step(Features(uv, f.depth, f.visible), 0.0, 0.0)
    assert cmd.status.code == StatusCode.NOT_VISIBLE and not cmd.qd.any()
    assert cmd.status.message == "holding: points [5] not visible"
    hidden = f.visible.copy()
    hidden[2] = False
    assert servo.step(Features(f.uv, f.depth, hidden), 0.02, 0.02).status.reason == \
        "points [2] not visible"


def test_a_frame_from_the_future_is_rejected_and_never_stored(robot, camera, world):
    lines: list[str] = []
    servo = ready_servo(robot, camera, world, log=lines.append)
    f = frame_at(robot, world)
    assert servo.step(f, 1000.0, 0.0) is None
    assert "ahead of the clock: rejected" in lines[-1] and servo.rejected == 1
    servo.set_joints(world[0].q0, 0.02)
    cmd = servo.step(f, 0.02, 0.02)  # the next real frame is served
    assert cmd.status.code == StatusCode.SERVOING
    assert servo.step(f, 0.01, 0.03) is None  # older than the one served: ignored
    assert "not newer" in lines[-1]


def test_a_clock_that_jumps_back_resets_the_stamps_and_serves_the_next_frame(robot, camera,
                                                                             world):
    lines: list[str] = []
    servo = ready_servo(robot, camera, world, log=lines.append)
    f = frame_at(robot, world)
    for k in range(5):
        servo.set_joints(world[0].q0, 300.0 + k * DT)
        servo.step(f, 300.0 + k * DT, 300.0 + k * DT)
    assert servo.iteration == 5
    servo.set_joints(world[0].q0, 0.01)  # the sim restarted: its clock is back near 0
    assert "clock jumped back" in lines[-1]
    cmd = servo.step(f, 0.02, 0.02)
    assert cmd.status.code == StatusCode.SERVOING and servo.iteration == 1
    assert cmd.status.value("servo_time_s") == 0.0


def test_watchdog_holds_without_frames_and_without_clock(robot, camera, world, monkeypatch):
    import annvs_controller.servo as servo_module

    wall = [100.0]
    monkeypatch.setattr(servo_module.time, "monotonic", lambda: wall[0])
    servo = ready_servo(robot, camera, world, clock_timeout=0.5)
    assert servo.watchdog(1.0).status.code == StatusCode.NO_FEATURES
    servo.step(frame_at(robot, world), 1.0, 1.0)
    assert servo.watchdog(1.1) is None  # fresh frame, clock moving
    assert servo.watchdog(1.3).status.code == StatusCode.STALE_FEATURES
    wall[0] += 0.6  # sim time stands still for 0.6 s of wall time
    cmd = servo.watchdog(1.3)
    assert cmd.status.code == StatusCode.NO_CLOCK and not cmd.qd.any()
    assert cmd.status.message == "holding: no clock (time stands at 1.300 s)"
    wall[0] += 0.01
    assert servo.watchdog(1.31).status.code == StatusCode.STALE_FEATURES  # clock moves again


class Failing:
    name = "failing"

    def __init__(self, result):
        self.result = result

    def step(self, obs):
        if isinstance(self.result, Exception):
            raise self.result
        return LawStep(self.result, "failing", {})


@pytest.mark.parametrize("result, reason", [
    (np.linalg.LinAlgError("SVD did not converge"), "law error: LinAlgError: SVD did not converge"),
    (np.full(6, np.nan), "law error: non-finite command"),
    (np.zeros(3), "law error: non-finite command"),
])
def test_a_failing_law_becomes_a_hold_with_the_reason(robot, camera, world, result, reason):
    servo = Servo(ServoParams(), lambda _r, _c: Failing(result))
    servo.set_robot(robot)
    servo.set_camera(camera.K, camera.imagesize)
    servo.set_desired(world[1].desired_features())
    servo.set_joints(world[0].q0, 0.0)
    cmd = servo.step(frame_at(robot, world), 0.0, 0.0)
    assert cmd.status.code == StatusCode.LAW_ERROR and cmd.status.reason == reason
    assert not cmd.qd.any()


def test_the_ann_refusing_its_inputs_holds(robot, camera, world, narrow_model):
    from annvs_controller.ann import MLP

    servo = Servo(ServoParams(law="ann", fallback="hold"), mlp=MLP.load(narrow_model))
    servo.set_robot(robot)
    servo.set_camera(camera.K, camera.imagesize)
    servo.set_desired(world[1].desired_features())
    servo.set_joints(np.array([0.0, 1.85, 0.0, 0.0, 0.5, 0.0]), 0.0)  # q2 far from training
    cmd = servo.step(frame_at(robot, world), 0.0, 0.0)
    assert cmd.status.code == StatusCode.LAW_REFUSED
    assert "outside training range" in cmd.status.reason


@pytest.mark.parametrize("fx, cx, match", [
    (1e-300, 500.0, "fx=1e-300"), (1e7, 500.0, "outside \\[1, 1e\\+06\\]"),
    (800.0, 1e300, "principal point"), (800.0, -1001.0, "principal point"),
])
def test_implausible_camera_info_is_rejected(robot, camera, world, fx, cx, match):
    servo = ready_servo(robot, camera, world)
    K = np.array([[fx, 0, cx], [0, 800.0, 500.0], [0, 0, 1.0]])
    with pytest.raises(ValueError, match=match):
        servo.set_camera(K, (1000, 1000))
    assert servo.step(frame_at(robot, world), 0.0, 0.0).status.code == StatusCode.SERVOING


def test_desired_features_behind_or_outside_the_image_are_rejected(robot, camera, world):
    servo = ready_servo(robot, camera, world)
    d = world[1].desired_features()
    behind = Features(d.uv, np.where(np.arange(8) == 1, -0.5, d.depth), d.visible & (
        np.arange(8) != 1))
    with pytest.raises(ValueError, match=r"desired points \[1\] not visible"):
        servo.set_desired(behind)
    far = d.uv.copy()
    far[1, 4] = 3e38
    with pytest.raises(ValueError, match=r"desired points \[4\] outside"):
        servo.set_desired(Features(far, d.depth, d.visible))
    assert servo.desired is d  # the good one is kept


def test_a_camera_mount_that_changes_while_servoing_holds(robot, camera, world):
    lines: list[str] = []
    servo = ready_servo(robot, camera, world, log=lines.append)
    f = frame_at(robot, world)
    assert servo.step(f, 0.0, 0.0).status.code == StatusCode.SERVOING
    moved = np.eye(4)
    moved[:3, 3] = [100.0, 0, 0]
    servo.set_robot(Puma560(camera_mount=moved))
    assert "camera mount changed while servoing" in lines[-1]
    servo.set_joints(world[0].q0, DT)
    cmd = servo.step(f, DT, DT)
    assert cmd.status.code == StatusCode.MOUNT_CHANGED and not cmd.qd.any()
    servo.set_robot(Puma560())  # the original mount is back
    servo.set_joints(world[0].q0, 2 * DT)
    assert servo.step(f, 2 * DT, 2 * DT).status.code == StatusCode.SERVOING


def test_converged_below_the_threshold(robot, camera, world):
    sc = world[0]
    servo = ready_servo(robot, camera, world)
    servo.set_joints(sc.q_star, 0.0)
    cmd = servo.step(frame_at(robot, world, sc.q_star), 0.0, 0.0)
    assert cmd.status.code == StatusCode.CONVERGED and cmd.status.value("error_px") < 0.5


def test_below_the_threshold_a_moving_target_is_tracking_a_still_one_converged(robot, camera,
                                                                              world):
    sc = world[0]
    servo = ready_servo(robot, camera, world)
    star = world[1].desired_features()
    codes = []
    for k in range(30):  # the features drift at 20 px/s in u, through zero error at t = 0.5 s
        t = k * DT
        uv = star.uv + np.array([[20.0 * (t - 0.5)], [0.0]])
        servo.set_joints(sc.q_star, t)  # the arm stands still: all motion is the target's
        codes.append(servo.step(Features(uv, star.depth, star.visible), t, t).status)
    assert codes[25].code == StatusCode.TRACKING, codes[25]
    assert np.linalg.norm(servo.estimator.rate) == pytest.approx(20 * np.sqrt(8), rel=0.01)
    assert 10.0 < codes[29].value("target_rate_px_s") < 20 * np.sqrt(8)  # averaged, 0.25 s
    assert [c.code for c in codes[:4]] == [StatusCode.SERVOING] * 4
    servo = ready_servo(robot, camera, world)
    servo.set_joints(sc.q_star, 0.0)
    assert servo.step(star, 0.0, 0.0).status.code == StatusCode.CONVERGED


@pytest.mark.parametrize("tracking_gain", [4.0, 0.0])
def test_the_gain_is_the_tracking_gain_while_the_target_moves(robot, camera, world,
                                                              tracking_gain):
    sc = world[0]
    servo = ready_servo(robot, camera, world, tracking_gain=tracking_gain)
    star = world[1].desired_features()
    gains, rates = [], []
    for k in range(30):  # as above: the target drifts at 20 px/s in u, the arm stands still
        t = k * DT
        uv = star.uv + np.array([[20.0 * (t - 0.5)], [0.0]])
        servo.set_joints(sc.q_star, t)
        status = servo.step(Features(uv, star.depth, star.visible), t, t).status
        gains.append(status.value("gain"))
        rates.append(status.value("target_rate_px_s"))
    moving = np.array(rates) > servo.params.tracking_rate
    assert moving[:3].sum() == 0 and moving[-5:].all()
    expect = np.where(moving, tracking_gain or servo.params.gain, servo.params.gain)
    np.testing.assert_array_equal(gains, expect)


def test_q_at_a_frame_stamp_is_interpolated_in_the_joint_history():
    servo = Servo()
    for k in range(5):
        servo.set_joints(np.full(6, float(k)), 10.0 + k, stamp=k * 0.004)
    np.testing.assert_allclose(servo.q_at(0.006), 1.5)
    np.testing.assert_allclose(servo.q_at(-0.003), 0.0)  # held at the ends, a little
    np.testing.assert_allclose(servo.q_at(0.019), 4.0)
    assert servo.q_at(-1.0) is None and servo.q_at(1.0) is None  # outside: unknown
    servo.set_joints(np.full(6, 9.0), 15.0, stamp=0.016)  # same stamp again: the newest counts
    np.testing.assert_allclose(servo.q_at(0.016), 9.0)


def test_set_params_swaps_the_law_live_and_refuses_another_law(robot, camera, world):
    servo = ready_servo(robot, camera, world)
    f = frame_at(robot, world)
    slow = servo.step(f, 0.0, 0.0)
    servo.set_params(ServoParams(gain=0.5, max_joint_acceleration=(0.0,)))
    fast = servo.step(f, DT, DT)
    assert fast.status.value("gain") == 0.5 and slow.status.value("gain") == 2.0
    np.testing.assert_allclose(fast.qd, slow.qd * 0.25, rtol=1e-6)  # same frame, same q
    with pytest.raises(ValueError, match="law cannot change"):
        servo.set_params(ServoParams(law="ann"))
    assert servo.params.gain == 0.5


def test_pause_stop_and_start(robot, camera, world):
    servo = ready_servo(robot, camera, world)
    f, q = frame_at(robot, world), world[0].q0

    def step(t):
        servo.set_joints(q, t)
        return servo.step(f, t, t)

    assert step(0.0).status.code == StatusCode.SERVOING
    servo.pause(True)
    held = step(DT)
    assert held.status.code == StatusCode.PAUSED and not held.qd.any()
    assert servo.watchdog(0.5).status.code == StatusCode.PAUSED  # no frames: still paused
    servo.pause(False)
    cmd = step(0.6)
    assert cmd.status.code == StatusCode.SERVOING and cmd.status.value("iteration") == 2
    servo.stop()
    servo.pause(False)  # resuming a pause does not start a stopped servo
    assert step(0.62).status.code == StatusCode.STOPPED
    servo.start()  # a new run from iteration 1
    assert step(0.64).status.value("iteration") == 1


def test_every_command_is_within_the_acceleration_limit_and_a_hold_ramps_to_zero(
        robot, camera, world):
    """From rest the command rises at most a·dt a frame; on a hold it falls monotonically to
    zero within |q̇|/a + one frame period, every joint together, then stays zero."""
    a = 10.0
    servo = ready_servo(robot, camera, world, max_joint_acceleration=(a,))
    f, q = frame_at(robot, world), world[0].q0
    sent = [np.zeros(6)]
    for k in range(40):
        servo.set_joints(q, k * DT)
        sent.append(servo.step(f, k * DT, k * DT).qd)
    steps = np.abs(np.diff(sent, axis=0)).max(axis=1)
    assert steps[0] <= a * RAMP_DT_MAX + 1e-12  # the first: no time since a last one
    assert steps[1:].max() <= a * DT + 1e-12
    speed = np.abs(sent[-1]).max()
    assert speed > 0.5  # the law's own command, reached
    servo.pause(True)
    t0 = 40 * DT
    ramp = [servo.step(f, t0 + k * DT, t0 + k * DT).qd for k in range(30)]
    norms = np.abs(ramp).max(axis=1)
    assert np.all(np.diff(norms) <= 0) and norms[0] < speed
    stopped = int(np.argmax(norms == 0))
    assert norms[stopped] == 0 and not np.any(norms[stopped:])
    assert stopped * DT <= speed / a + DT
    direction = sent[-1] / np.linalg.norm(sent[-1])
    np.testing.assert_allclose(ramp[0] / np.linalg.norm(ramp[0]), direction, atol=1e-12)
    with pytest.raises(ValueError, match="max_joint_acceleration"):
        servo.set_params(ServoParams(max_joint_acceleration=(1.0, 0.0, 1.0, 1.0, 1.0, 1.0)))


def test_a_still_target_seen_with_pixel_noise_converges_not_tracking(robot, camera, world):
    sc = world[0]
    rng = np.random.default_rng(3)
    servo = ready_servo(robot, camera, world, converge_threshold=3.0)
    star = world[1].desired_features()
    codes = []
    for k in range(150):  # 3 s at the goal, 0.5 px noise: the frame-to-frame rate is ~25 px/s
        t = k * DT
        servo.set_joints(sc.q_star, t)
        uv = star.uv + rng.normal(0, 0.5, star.uv.shape)
        codes.append(servo.step(Features(uv, star.depth, star.visible), t, t).status.code)
    assert codes[-50:].count(StatusCode.CONVERGED) >= 45, codes[-50:]


def test_the_integral_term_starts_at_zero_and_stays_finite(robot, camera, world):
    servo = ready_servo(robot, camera, world, integral_gain=1.0)
    f = frame_at(robot, world)
    for k in range(3):
        servo.set_joints(world[0].q0, k * DT)
        cmd = servo.step(f, k * DT, k * DT)
        assert cmd.status.code == StatusCode.SERVOING, cmd.status
    e = f.uv.T.ravel() - world[1].desired_features().uv.T.ravel()
    np.testing.assert_allclose(servo.integral, 2 * DT * e)  # the first frame adds nothing
