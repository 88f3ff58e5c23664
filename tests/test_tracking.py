"""Moving targets: the target-motion estimate, the feed-forward in the servo, and tracking."""

import numpy as np
import pytest

from annvs_controller import kernels
from annvs_controller.ann import SHIPPED_MODEL, ANNLaw, NetworkFeatureMotion
from annvs_controller.laws import JacobianLaw, ModelFeatureMotion
from annvs_controller.params import ServoParams
from annvs_controller.servo import Servo
from annvs_controller.tracking import TargetRateEstimator
from annvs_scenarios.episodes import run_episode, scenario_scene
from annvs_scenarios.scenarios import random_scenario
from annvs_sim.simulator import Simulator
from annvs_vision.target import TargetMotion

DT = 0.02


def test_estimator_recovers_a_constant_target_rate_through_own_motion():
    rng = np.random.default_rng(0)
    rate = rng.normal(0, 50, 16)  # px/s the target makes
    f = TargetRateEstimator()
    e = np.zeros(16)
    for _ in range(200):
        own = rng.normal(0, 2, 16)  # px the camera's own motion makes this frame (known)
        e = e + own + rate * DT
        est = f.update(e, own, DT)
    np.testing.assert_allclose(est, rate, atol=1e-6)


def test_estimator_noise_matches_the_alpha_beta_formula():
    rng = np.random.default_rng(1)
    f = TargetRateEstimator(0.2, 0.02, 0.0)
    sigma, out = 0.5, []
    for k in range(20000):
        out.append(f.update(rng.normal(0, sigma, 16), None if k == 0 else np.zeros(16), DT))
    std = np.std(np.array(out[1000:]))
    a, b = 0.2, 0.02
    expected = sigma * np.sqrt(2 * b * b / (DT * DT * a * (4 - 2 * a - b)))  # 0.84 px/s
    assert std == pytest.approx(expected, rel=0.1)


def test_estimator_rejects_bad_gains_and_resets():
    with pytest.raises(ValueError, match="0 <= gamma < beta < alpha <= 1"):
        TargetRateEstimator(0.1, 0.2)
    f = TargetRateEstimator()
    f.update(np.ones(16), None, DT)
    f.update(2 * np.ones(16), np.zeros(16), DT)
    assert np.any(f.rate)
    rate = f.update(3 * np.ones(16), None, DT).copy()  # own motion unknown: the rate is kept
    assert np.array_equal(rate, f.rate) and np.any(rate)
    f.reset()
    assert not np.any(f.update(np.ones(16), np.zeros(16), DT))  # first frame again


def test_compiled_filter_step_is_the_numpy_step_bit_for_bit():
    """``kernels.alpha_beta`` does the filter's numpy operations in their order."""
    rng = np.random.default_rng(5)
    e_hat, rate, accel, e, own = (rng.normal(0, 10, 16) for _ in range(5))
    a, b, g, dt = 0.3, 0.05, 0.01, 0.013
    e_pred = e_hat + own + dt * rate + 0.5 * dt * dt * accel
    new = kernels.alpha_beta(e, own, dt, e_hat, rate, accel, a, b, g)
    for got, want in zip(new, (e_pred + a * (e - e_pred),
                               rate + dt * accel + (b / dt) * (e - e_pred),
                               accel + (2 * g / (dt * dt)) * (e - e_pred)), strict=True):
        np.testing.assert_array_equal(got, want)


def _run(robot, camera, motion_args, compensation=True, noise=0.0, seed=2, max_time=8.0):
    s = random_scenario(seed, robot, camera)
    motion = TargetMotion(s.target_pose, *motion_args)
    return run_episode(s, JacobianLaw(robot, camera), scenario_scene(s, motion=motion,
                       noise_px=noise, seed=seed), max_time=max_time,
                       params=ServoParams(target_compensation=compensation))


def test_compensation_tracks_a_linear_target_the_proportional_law_lags(robot, camera):
    on = _run(robot, camera, ("linear", 0.05, (0, 1, 0)), max_time=5.0)
    off = _run(robot, camera, ("linear", 0.05, (0, 1, 0)), compensation=False, max_time=5.0)
    steady = on.times >= 3.0
    assert on.reason == off.reason == "timeout"  # a moving target: no end at "converged"
    assert np.mean(on.errors[steady]) < 1.0 and np.mean(on.pose_errors_mm[steady]) < 1.0
    assert np.mean(off.errors[steady]) > 50.0  # λ-proportional lag (≈ 115 px)


def test_circular_target_is_tracked_within_2_px(robot, camera):
    r = _run(robot, camera, ("circular", 0.05, (1, 0, 0), 0.1), max_time=6.0)
    assert np.mean(r.errors[r.times >= 3.0]) < 2.0


def test_after_the_target_stops_the_error_is_below_half_a_pixel_within_1_s(robot, camera):
    r = _run(robot, camera, ("linear", 0.05, (0, 1, 0), 0.1, 0.0, 4.0), max_time=6.0)
    assert np.max(r.errors[(r.times > 3.0) & (r.times < 4.0)]) < 1.0  # tracked while moving
    assert r.converged and 4.0 < r.time <= 5.0  # converged (still, < 0.5 px) within 1 s


@pytest.mark.parametrize("seed", [7, 9])
def test_a_still_target_is_never_read_as_moving_by_either_law(robot, camera, seed):
    """The own-motion change over a frame by Eq. 2 at the frames' mean q (as at their mean
    features and depths): on a still target the estimate stays near 0 through the transient, so
    the servo keeps ``gain`` (at the frame's end q both laws read 16-17 px/s here, above
    ``tracking_rate``, and ran 17-19 frames at ``tracking_gain``)."""
    s = random_scenario(seed, robot, camera)
    for law in (JacobianLaw(robot, camera), ANNLaw.load(SHIPPED_MODEL, robot, camera)):
        r = run_episode(s, law, scenario_scene(s, seed=seed), max_time=6.0)
        assert r.converged and r.moving_steps == 0
        assert r.target_rates.max() < 0.1 * ServoParams().tracking_rate, law


@pytest.mark.parametrize("seed", [0, 2])
def test_a_model_gap_is_not_a_moving_target_and_a_moving_target_is(robot, camera, seed):
    """A camera 5 % off its assumed focal length: the estimate reads the model's error as
    target motion in the transient, a fraction of the camera's own feature rate; with
    ``tracking_gap_share`` 0 the servo ran at ``tracking_gain`` there, with the default it
    keeps ``gain``. A target moving at 5 cm/s is still read as moving within 1 s, and from then
    on."""
    s = random_scenario(seed, robot, camera)
    scene = scenario_scene(s, focal_scale=1.05, seed=seed)
    runs = [run_episode(s, JacobianLaw(robot, camera), scene, max_time=6.0,
                        params=ServoParams(tracking_gap_share=share))
            for share in (0.0, ServoParams().tracking_gap_share)]
    assert all(r.converged for r in runs)
    assert runs[0].moving_steps > 10 and runs[1].moving_steps == 0
    motion = TargetMotion(s.target_pose, "linear", 0.05, (0, 1, 0))
    r = run_episode(s, JacobianLaw(robot, camera), scenario_scene(s, motion=motion, seed=seed),
                    max_time=3.0)
    assert r.moving[r.times >= 1.0].all()


def _moving(robot, camera, seed=2):
    s = random_scenario(seed, robot, camera)
    return s, scenario_scene(s, motion=TargetMotion(s.target_pose, "linear", 0.05, (0, 1, 0)),
                             seed=seed)


def test_the_networks_feature_motion_is_its_numpy_twin_and_near_the_models(robot, camera):
    """Eq. 2 by the network, -λ·dt·(A·B)⁺·δq: compiled = numpy; within the network's error of
    L·J_θ·δq (the models, with the true depths)."""
    law = ANNLaw.load(SHIPPED_MODEL, robot, camera)
    net, model = law.feature_motion, ModelFeatureMotion(robot, camera)
    assert isinstance(net, NetworkFeatureMotion)
    rng, rel = np.random.default_rng(4), []
    for seed in range(12):
        s = random_scenario(seed, robot, camera)
        f = scenario_scene(s).observe(robot.fkine(s.q0, "camera_optical"), 0.0)
        dq = rng.normal(0, 0.01, 6)
        got = net(f.uv, f.depth * np.nan, s.q0, dq)
        np.testing.assert_allclose(got, net.reference(f.uv, None, s.q0, dq), rtol=1e-9,
                                   atol=1e-9 * np.abs(got).max())
        want = model(f.uv, f.depth, s.q0, dq)
        rel.append(np.linalg.norm(got - want) / np.linalg.norm(want))
    assert np.median(rel) < 0.1, rel


def test_the_network_alone_tracks_with_its_own_motion_model(robot, camera):
    """ann_refine 0 at 5 cm/s: its own Eq. 2 in the target-motion estimate leaves no steady
    error from the network's error (with the exact L·J_θ the network's ~3 % made ~1.5 px)."""
    s, scene = _moving(robot, camera)
    r = run_episode(s, ANNLaw.load(SHIPPED_MODEL, robot, camera), scene, max_time=6.0,
                    until_converged=False)
    jac = run_episode(s, JacobianLaw(robot, camera), scene, max_time=6.0,
                      until_converged=False)
    steady = r.times >= 3.0
    assert np.mean(r.errors[steady]) < 1.5 * np.mean(jac.errors[steady]) + 0.02


class _NoModel:
    """A robot without Pinocchio: joint limits and the camera mount, no Jacobian."""

    def __init__(self, robot):
        self.qlim, self.camera_mount = robot.qlim, robot.camera_mount

    def jacobe(self, *_args, **_kw):
        raise AssertionError("the network alone asked for the robot's Jacobian")


def test_the_network_alone_needs_neither_depths_nor_the_robot_model(robot, camera):
    """The same commands, frame by frame on a moving target, from a servo that sees NaN depths
    and has no robot model; the Jacobian law, given NaN depths, holds (never a NaN command)."""
    s, scene = _moving(robot, camera)
    mlp = ANNLaw.load(SHIPPED_MODEL, robot, camera).mlp
    servos = []
    for r in (robot, _NoModel(robot)):
        servo = Servo(ServoParams(), lambda r_, c_: ANNLaw(mlp, r_, c_))
        servo.set_robot(r)
        servo.set_camera(camera.K, camera.imagesize)
        servos.append(servo)
    star = scene.desired_features()
    servos[0].set_desired(star)
    servos[1].set_desired(star._replace(depth=star.depth * np.nan))
    sim = Simulator(robot, q0=s.q0)
    for _ in range(150):
        t = sim.t
        f = scene.observe(sim.camera_pose(), t)
        cmds = []
        for servo, frame in zip(servos, (f, f._replace(depth=f.depth * np.nan)), strict=True):
            servo.set_joints(sim.q.copy(), t)
            cmds.append(servo.step(frame, t, t))
        assert not cmds[0].status.holding
        np.testing.assert_array_equal(cmds[1].qd, cmds[0].qd)
        sim.command(cmds[0].qd)
        sim.advance(DT)
    assert cmds[0].status.value("target_rate_px_s") > 10  # it was tracking a moving target
    jac = Servo(ServoParams())
    jac.set_robot(robot)
    jac.set_camera(camera.K, camera.imagesize)
    jac.set_desired(star)
    jac.set_joints(sim.q.copy(), sim.t)
    f = scene.observe(sim.camera_pose(), sim.t)
    held = jac.step(f._replace(depth=f.depth * np.nan), sim.t, sim.t)
    assert held.status.holding and not held.qd.any()
