"""Training patterns are the Jacobian law's inputs and targets; the pattern file round-trips."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from annvs_controller.ann import pattern_input
from annvs_controller.laws import JacobianLaw, Observation
from annvs_controller.limits import saturate
from annvs_controller.params import ServoParams
from annvs_learning import dataset, ray_cluster
from annvs_msgs_py.topics import CAMERA_FRAME
from annvs_scenarios.episodes import run_episode
from annvs_scenarios.scenarios import FAMILIES, episode_conditions, sample_scenario
from annvs_sim.puma560 import Puma560
from annvs_vision.camera import CentralCamera

CFG = dataset.Config(family="nominal", converge_px=0.5)
NOMINAL = FAMILIES["nominal"].space
MODEL = str(Path(__file__).resolve().parents[1] / "models" / "ann.safetensors")
ANN_CFG = dataset.Config(model=MODEL, family="nominal", converge_px=0.5, max_time=2.0)
RAY_SEEDS = [1000, 1001, 1002, 1003]  # moving targets among them (workspace family)


@pytest.fixture(scope="module")
def small():
    return dataset.build([1000, 1001, 1002], CFG, workers=1, progress=False)


def test_patterns_are_the_jacobian_law_inputs_and_its_unsaturated_targets(small):
    patterns, summaries = small
    robot, camera = Puma560(), CentralCamera()
    res = run_episode(sample_scenario(1001, NOMINAL, robot, camera),
                      JacobianLaw(robot, camera, gain=2.0), params=ServoParams(
                          max_joint_acceleration=(0.0,), check_singularities=False))  # Config's
    rows = patterns.episode == 1
    assert summaries[1]["converged"] and rows.sum() == res.steps
    uv_star = patterns.X[rows][0, :16] - patterns.X[rows][0, 16:32]
    np.testing.assert_allclose(patterns.X[rows][:, :44], pattern_input(
        res.features, uv_star.reshape(8, 2).T, res.q, res.dq_prev)[:, :44], atol=1e-9)
    assert np.abs(patterns.X[rows][:, 44:]).max() < 50  # de/dt: a static target, own motion out
    qd = np.array([saturate(y / dataset.FRAME_DT, np.ones(6)) for y in patterns.Y[rows]])
    np.testing.assert_allclose(qd, res.qd_cmd, atol=1e-12)  # the law drove the arm
    np.testing.assert_array_equal(patterns.step[rows], np.arange(res.steps))
    assert patterns.Z.shape == (len(patterns.X), 8) and np.all(patterns.Z[rows] > 0.2)


def test_pattern_file_round_trips_with_metadata(small, tmp_path):
    patterns, _ = small
    patterns.save(tmp_path / "p.npz")
    back = dataset.load(tmp_path / "p.npz")
    np.testing.assert_array_equal(back.X, patterns.X)
    np.testing.assert_array_equal(back.kinds, patterns.kinds)
    assert back.meta["seeds"] == [1000, 1001, 1002]
    assert back.meta["law"]["gain"] == 2.0 and back.meta["sha256"] == patterns.sha256()


def test_tampered_or_missing_pattern_file_is_rejected(small, tmp_path):
    patterns = dataclasses.replace(small[0], Y=small[0].Y.copy())
    patterns.Y[0, 0] += 1e-9  # after the hash was taken
    patterns.save(tmp_path / "p.npz")
    with pytest.raises(ValueError, match="SHA-256"):
        dataset.load(tmp_path / "p.npz")
    with pytest.raises(FileNotFoundError, match="nope.npz"):
        dataset.load(tmp_path / "nope.npz")


def test_parallel_collection_equals_serial_with_moving_targets():
    seeds = list(range(1000, 1009))  # three chunks of 4 over 2 workers, moving targets among
    kinds = [episode_conditions(s, FAMILIES["workspace"], sample_scenario(s)).kind for s in seeds]
    assert kinds.count("static") < 9
    ser, _ = dataset.build(seeds, dataset.Config(), workers=1, progress=False)
    par, _ = dataset.build(seeds, dataset.Config(), workers=2, progress=False)
    np.testing.assert_array_equal(par.X, ser.X)
    np.testing.assert_array_equal(par.Y, ser.Y)
    assert np.abs(ser.Y).max() > dataset.FRAME_DT  # targets are kept unsaturated
    moving = next(i for i, k in enumerate(kinds) if k != "static")
    alone, _ = dataset.build([seeds[moving]], dataset.Config(), workers=1, progress=False)
    np.testing.assert_array_equal(alone.X, ser.X[ser.episode == moving])


def test_training_mix_has_moving_targets_noise_and_focal_errors():
    base = sample_scenario(1000)
    setups = [episode_conditions(s, FAMILIES["workspace"], base) for s in range(1000, 1100)]
    kinds = [c.kind for c in setups]
    assert 55 <= kinds.count("static") <= 85 and kinds.count("linear") > 5
    assert kinds.count("circular") > 5
    assert 10 <= sum(c.noise_px > 0 for c in setups) <= 40
    focal = np.array([c.focal_scale for c in setups])
    assert np.all(np.abs(focal - 1) <= 0.05) and focal.std() > 0.02
    moving = [c.motion for c in setups if c.kind != "static"][0]
    assert not np.allclose(moving.pose(1.0), moving.pose(0.0))
    extremes = [episode_conditions(s, FAMILIES["focal ±5 %"], base).focal_scale
                for s in range(20)]
    assert set(np.round(extremes, 12)) == {0.95, 1.05}


def test_the_miscalibrated_family_is_seen_by_the_true_camera_and_the_laws_keep_the_nominal():
    (robot, camera), (true_robot, true_camera) = dataset.law_models("miscalibrated")
    models, world = dataset.law_models("miscalibrated", true_model=True)
    assert models == world
    _, (same_robot, same_camera) = dataset.law_models("workspace")
    assert same_robot.camera_mount.tolist() == np.eye(4).tolist()
    assert same_camera.K.tolist() == CentralCamera().K.tolist() == camera.K.tolist()
    np.testing.assert_allclose(true_camera.K[[0, 1], [0, 1]], 0.9 * camera.K[[0, 1], [0, 1]])
    np.testing.assert_allclose(true_camera.K[:2, 2], camera.K[:2, 2] + 20.0)
    q = sample_scenario(0).q0
    # the mount turned 3° about the camera's x axis
    dR = robot.fkine(q, CAMERA_FRAME)[:3, :3].T @ true_robot.fkine(q, CAMERA_FRAME)[:3, :3]
    np.testing.assert_allclose(pin.log3(dR), [np.radians(3.0), 0, 0], atol=1e-12)
    family = FAMILIES["miscalibrated"]
    seed = next(s for s in range(20) if (c := episode_conditions(
        s, family, sample_scenario(s, family.space, true_robot, true_camera), true_robot)
    ).kind == "static" and c.noise_px == 0)
    p, _ = dataset.build([seed], dataset.Config(family="miscalibrated", max_time=0.1), 1, False)
    assert p.meta["family"] == "miscalibrated" and p.meta["true_model"] is False
    s = sample_scenario(seed, family.space, true_robot, true_camera)
    P = s.target_pose[:3, :3] @ s.points + s.target_pose[:3, 3:]
    uv, depth, _ = true_camera.project_point(P, true_robot.fkine(s.q0, CAMERA_FRAME))
    np.testing.assert_allclose(p.X[0, :16], uv.T.ravel(), atol=1e-6)  # the true camera's image
    np.testing.assert_allclose(p.Z[0], depth, atol=1e-9)
    nominal_uv, _, _ = camera.project_point(P, robot.fkine(s.q0, CAMERA_FRAME))
    assert np.abs(p.X[0, :16] - nominal_uv.T.ravel()).max() > 10.0
    # labelled by the nominal law, and by the true one with true_model
    s_star = (p.X[0, :16] - p.X[0, 16:32]).reshape(8, 2).T
    obs = Observation(p.X[0, :16].reshape(8, 2).T, s_star, p.Z[0], p.Z[0], p.X[0, 32:38],
                      np.zeros(6), dataset.FRAME_DT)
    taught = JacobianLaw(robot, camera, max_joint_velocity=np.inf)
    truth = JacobianLaw(true_robot, true_camera, max_joint_velocity=np.inf)
    np.testing.assert_allclose(p.Y[0], taught.reference_step(obs).qd * dataset.FRAME_DT,
                               atol=1e-12)
    q_true, _ = dataset.build([seed], dataset.Config(family="miscalibrated", max_time=0.1,
                                                     true_model=True), 1, False)
    np.testing.assert_allclose(q_true.Y[0], truth.reference_step(obs).qd * dataset.FRAME_DT,
                               atol=1e-12)
    assert np.abs(q_true.Y[0] - p.Y[0]).max() > 1e-3 * np.abs(p.Y[0]).max()


def test_aggregation_keeps_episodes_apart(small):
    patterns, _ = small
    both = patterns + patterns
    assert len(both.seeds) == 6 and both.episode.max() == 5
    np.testing.assert_array_equal(both.X[both.episode >= 3], patterns.X)


def test_ray_tasks_give_the_local_pools_patterns_bit_for_bit(tmp_path):
    """``ray.init(num_cpus=2)`` and ``--ray-address local`` in a child process (a Ray session in
    the test process would leave its threads behind for the fork pools of later tests)."""
    pytest.importorskip("ray", reason="the ray extra: pip install '.[ray]'")
    out = tmp_path / "ray.npz"
    code = f"""
import json, ray
from annvs_learning import dataset
ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
mixed, _ = dataset.build({RAY_SEEDS}, dataset.Config(), 2, False, ray_address="local")
ann, _ = dataset.build({RAY_SEEDS[:2]}, dataset.{ANN_CFG!r}, 2, False, ray_address="local")
code = dataset.main(["--episodes", "4", "--ray-address", "local", "--out", {str(out)!r},
                     "--no-progress"])
print(json.dumps({{"mixed": mixed.sha256(), "ann": ann.sha256(), "cli": code,
                   "kinds": mixed.kinds.tolist(), "cpus": ray.cluster_resources()["CPU"]}}))
"""
    child = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=240)
    assert child.returncode == 0, child.stderr
    got = json.loads(child.stdout.splitlines()[-1])
    local, _ = dataset.build(RAY_SEEDS, dataset.Config(), workers=2, progress=False)
    ann, _ = dataset.build(RAY_SEEDS[:2], ANN_CFG, workers=2, progress=False)
    assert got["cpus"] == 2 and got["kinds"] == local.kinds.tolist()
    assert got["mixed"] == local.sha256()
    assert got["ann"] == ann.sha256()  # the model file travelled to the workers as bytes
    assert got["cli"] == 0 and dataset.load(out).sha256() == local.sha256()
    assert "Ray local" in child.stdout


def test_ray_address_is_checked_and_ray_missing_is_one_line(monkeypatch):
    for good in ("local", "auto", "head:6379", "10.0.0.2:6379", "ray://head:10001"):
        assert ray_cluster.address_error(good) == "", good
    for bad in ("", "head", "head:", ":6379", "head:0", "head:99999", "head:port", "a b:1",
                "http://head:6379"):
        assert ray_cluster.address_error(bad), bad
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray: ImportError
    with pytest.raises(ValueError, match=r"pip install '\.\[ray\]'"):
        dataset.collect([1000], CFG, progress=False, ray_address="local")


def test_the_paired_path_ratio_takes_only_the_starts_every_law_solved():
    from annvs_learning.evaluate import common_path_ratios

    runs = {"a": [{"seed": 0, "success": True, "path_ratio": 1.0},
                  {"seed": 1, "success": True, "path_ratio": 9.0}],
            "b": [{"seed": 0, "success": True, "path_ratio": 2.0},
                  {"seed": 1, "success": False, "path_ratio": 5.0}]}
    assert common_path_ratios(runs) == {"a": {"common_starts": 1, "path_ratio_common": 1.0},
                                        "b": {"common_starts": 1, "path_ratio_common": 2.0}}
    runs["b"][0]["success"] = False
    assert common_path_ratios(runs)["a"]["common_starts"] == 0


def test_the_bench_without_a_fallback_holds_where_the_network_leaves_its_range(narrow_model):
    """annvs-bench --fallback hold: no step by the Jacobian law; where the network's inputs
    leave its range (large rolls, with the range narrowed to its middle half) the servo holds
    instead."""
    from annvs_learning.evaluate import evaluate

    rows = {fb: evaluate(narrow_model, 4, 2, families=["large roll"], progress=False,
                         refine=(0,), teachers=(), fallback=fb)[("large roll", "ann r0")]
            for fb in (True, False)}
    assert rows[True]["fallback_share"] > 0 and rows[False]["fallback_share"] == 0
    assert rows[False]["reasons"]["hold"] > 0 == rows[True]["reasons"]["hold"]


def test_collect_with_a_missing_model_fails_at_once(tmp_path):
    """Before the pool starts: a pool's initializer that raises respawns its workers forever."""
    cfg = dataset.Config(model=str(tmp_path / "none.safetensors"))
    with pytest.raises(FileNotFoundError, match="none.safetensors"):
        dataset.collect(range(4), cfg, workers=2, progress=False)
