"""The ANN law: a small model learns and servos; the shipped model; the model file; bad input."""

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

from annvs_controller.ann import (
    B_DAMPING,
    DQ_PREV_SLICE,
    E_SLICE,
    EDOT_SLICE,
    MLP,
    N_INPUTS,
    Q_SLICE,
    S_SLICE,
    SHIPPED_MODEL,
    ANNLaw,
    interaction_features,
    pattern_input,
    roll_canonical,
    save_model,
)
from annvs_controller.laws import JacobianLaw, Observation, dls_inverse
from annvs_controller.params import ServoParams
from annvs_controller.servo import make_law
from annvs_learning import dataset, factors, train
from annvs_learning.nets import torch_mlp
from annvs_msgs_py.status import StatusCode
from annvs_msgs_py.topics import CAMERA_FRAME
from annvs_scenarios.episodes import run_episode
from annvs_scenarios.scenarios import default_scenario
from annvs_vision.camera import CentralCamera

SMALL = train.TrainConfig(hidden=(32, 32), epochs=60, batch=256, patience=20, seed=0)


@pytest.fixture(scope="module")
def patterns():
    """100 Jacobian-law runs from envelope starts (static target) on 2 workers."""
    return dataset.build(range(1000, 1100), dataset.Config(family="nominal", converge_px=0.5),
                         workers=2, progress=False)[0]


@pytest.fixture(scope="module")
def small_model(patterns, tmp_path_factory):
    result = train.fit(patterns, SMALL, progress=False)
    path = tmp_path_factory.mktemp("ann") / "small.safetensors"
    save_model(path, result.tensors, SMALL.structure, dataset.FRAME_DT, dataset.GAIN)
    return path, result


@pytest.fixture(scope="module")
def default_obs(robot, camera):
    """The first observation of the default scenario."""
    s = default_scenario(robot)
    uv, depth, _ = camera.project_point(s.target_pose[:3, :3] @ s.points + s.target_pose[:3, 3:],
                                        robot.fkine(s.q0, "camera_optical"))
    uv_star, depth_star, _ = camera.project_point(s.points, s.desired_pose)
    return Observation(uv, uv_star, depth, depth_star, s.q0.copy(), np.zeros(6), 0.02)


def test_small_model_validation_loss_falls_tenfold(small_model):
    _, result = small_model
    assert min(result.history["val"]) < 0.1 * result.history["val_init"][0]


def test_small_model_converges_on_default_scenario(small_model, robot, camera):
    law = ANNLaw.load(small_model[0], robot, camera)
    res = run_episode(default_scenario(robot), law, max_time=20.0)
    assert res.converged and res.final_error_px < 0.5, res
    assert np.all(np.abs(res.qd_cmd) <= 1.0 + 1e-12)


class Sources:
    """A law that notes the ``source`` of every step of the law it wraps."""

    def __init__(self, law):
        self.law, self.name, self.seen = law, law.name, set()

    def step(self, obs: Observation):
        out = self.law.step(obs)
        self.seen.add(out.source)
        return out


def test_shipped_model_converges_on_default_scenario(robot, camera):
    law = Sources(ANNLaw.load(SHIPPED_MODEL, robot, camera))
    res = run_episode(default_scenario(robot), law)
    assert res.converged and res.final_error_px < 0.5, res
    assert res.pose_error_mm < 2.0 and law.seen == {"ann"}


def test_training_is_reproducible(patterns):
    cfg = train.TrainConfig(hidden=(8, 8), epochs=3, seed=5)
    a, b = train.fit(patterns, cfg, progress=False), train.fit(patterns, cfg, progress=False)
    for k in a.tensors:
        np.testing.assert_array_equal(a.tensors[k], b.tensors[k])


def test_model_file_round_trips_and_numpy_matches_torch(small_model, patterns):
    import torch

    path, result = small_model
    mlp = MLP.load(path)
    for k, v in load_file(str(path)).items():
        np.testing.assert_array_equal(v, result.tensors[k])
    t = result.tensors
    net = torch_mlp(N_INPUTS, SMALL.hidden, t["W3"].shape[0]).double()
    net.load_state_dict(train.state_dict(t))
    net.double()
    x = patterns.X[::97]
    with torch.no_grad():
        M = net(torch.tensor((x - t["x_mean"]) / t["x_std"])).numpy().reshape(-1, 6, 16)
    z = x[:, E_SLICE] + x[:, EDOT_SLICE] / dataset.GAIN  # e + de/dt / λ, what M(x) multiplies
    ref = t["y_std"] * np.einsum("kij,kj->ki", M, z / t["x_std"][E_SLICE])
    np.testing.assert_allclose(mlp(x), ref, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(mlp(x[3]), ref[3], rtol=1e-5, atol=1e-9)


def test_missing_or_corrupt_model_file_names_the_path(tmp_path, robot, camera):
    with pytest.raises(FileNotFoundError, match="absent.safetensors"):
        ANNLaw.load(tmp_path / "absent.safetensors", robot, camera)
    bad = tmp_path / "corrupt.safetensors"
    bad.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json at all}")
    with pytest.raises(ValueError, match="corrupt.safetensors"):
        ANNLaw.load(bad, robot, camera)


def test_model_with_wrong_input_size_is_rejected(small_model, tmp_path, robot, camera):
    t = load_file(str(small_model[0]))
    t["W1"] = t["W1"][:, :40].copy()
    path = tmp_path / "narrow.safetensors"
    save_file(t, str(path), metadata={"structure": "gain", "frame_dt": "0.02", "gain": "2.0"})
    with pytest.raises(ValueError, match=r"narrow.safetensors.*W1.*60 inputs"):
        ANNLaw.load(path, robot, camera)


def test_factored_model_of_the_older_format_says_so(factored, tmp_path, robot, camera):
    """A factored file whose A is an MLP (format annvs-mlp-2, before the learned Jacobian) or
    whose B is (annvs-mlp-3, before the learned depths) is refused with what to do; a bad
    damping too."""
    t = load_file(str(factored[0]))
    meta = {"structure": "factored", "frame_dt": "0.02", "gain": "2.0"}
    old = {k: v for k, v in t.items() if not k.startswith("a.")}
    old.update({f"a.{k}": t["b.W1"] for k in ("W1", "b1", "W2", "b2", "W3", "b3")})
    save_file(old, str(tmp_path / "old.safetensors"), metadata=meta)
    with pytest.raises(ValueError, match=r"old.safetensors: missing .*'a.W'.*make model"):
        ANNLaw.load(tmp_path / "old.safetensors", robot, camera)
    three = {k: v for k, v in t.items() if k not in ("b.L", "b.out_mean")}  # B an MLP of L⁺
    save_file(three, str(tmp_path / "three.safetensors"), metadata=meta)
    with pytest.raises(ValueError, match=r"three.safetensors: missing .*'b.L'.*make model"):
        ANNLaw.load(tmp_path / "three.safetensors", robot, camera)
    t["a.dls"] = np.array([0.0, 0.1])
    save_file(t, str(tmp_path / "dls.safetensors"), metadata=meta)
    with pytest.raises(ValueError, match="a.dls must be"):
        ANNLaw.load(tmp_path / "dls.safetensors", robot, camera)


def test_far_outside_training_range_falls_back_or_holds(small_model, robot, camera, default_obs):
    jac = JacobianLaw(robot, camera, gain=2.0)
    far = Observation(default_obs.uv, default_obs.uv_star, default_obs.depth,
                      default_obs.depth_star, default_obs.q, np.full(6, 0.5), 0.02)
    with_fb = ANNLaw.load(small_model[0], robot, camera, fallback=jac)
    fb = with_fb.step(far)
    np.testing.assert_array_equal(fb.qd, jac.step(far).qd)
    assert (fb.source, fb.code) == ("fallback", StatusCode.SERVOING) and "dq_prev1" in fb.reason
    alone = ANNLaw.load(small_model[0], robot, camera)
    held = alone.step(far)
    np.testing.assert_array_equal(held.qd, np.zeros(6))
    assert held.code == StatusCode.LAW_REFUSED and "dq_prev1" in held.reason
    ok = alone.step(default_obs)
    assert (ok.source, ok.code) == ("ann", StatusCode.SERVOING) and ok.values["error_px"] > 100


def test_non_finite_input_holds(small_model, robot, camera, default_obs):
    law = ANNLaw.load(small_model[0], robot, camera, fallback=JacobianLaw(robot, camera))
    uv = default_obs.uv.copy()
    uv[0, 3] = np.nan
    obs = Observation(uv, default_obs.uv_star, default_obs.depth, default_obs.depth_star,
                      default_obs.q, default_obs.dq_prev, 0.02)
    out = law.step(obs)
    np.testing.assert_array_equal(out.qd, np.zeros(6))
    assert (out.code, out.reason) == (StatusCode.LAW_REFUSED, "non-finite input")
    assert out.values == {"error_px": pytest.approx(np.nan, nan_ok=True)}


def test_command_never_exceeds_saturation(small_model, robot, camera, patterns):
    law = ANNLaw.load(small_model[0], robot, camera, max_joint_velocity=0.05)
    for x in patterns.X[::50]:
        obs = Observation(x[S_SLICE].reshape(8, 2).T, (x[S_SLICE] - x[E_SLICE]).reshape(8, 2).T,
                          np.ones(8), np.ones(8), x[Q_SLICE], x[DQ_PREV_SLICE], 0.02, x[EDOT_SLICE])
        qd = law.step(obs).qd
        assert np.all(np.isfinite(qd)) and np.all(np.abs(qd) <= 0.05 + 1e-12)


def test_ann_law_runs_without_torch():
    code = ("import sys; from annvs_controller.ann import ANNLaw; from annvs_sim.puma560 import "
            f"Puma560; ANNLaw.load({str(SHIPPED_MODEL)!r}, Puma560()); "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_pattern_input_is_eq15_order(default_obs):
    x = pattern_input(default_obs.uv, default_obs.uv_star, default_obs.q, np.arange(6.0),
                      np.arange(16.0) + 100)
    assert x.shape == (N_INPUTS,) == (60,)
    assert x[0] == default_obs.uv[0, 0] and x[1] == default_obs.uv[1, 0]
    assert x[16] == default_obs.uv[0, 0] - default_obs.uv_star[0, 0]
    np.testing.assert_array_equal(x[Q_SLICE], default_obs.q)
    np.testing.assert_array_equal(x[DQ_PREV_SLICE], np.arange(6.0))
    np.testing.assert_array_equal(x[EDOT_SLICE], np.arange(16.0) + 100)  # the target-motion term
    zero = pattern_input(default_obs.uv, default_obs.uv_star, default_obs.q, np.arange(6.0))
    assert not zero[44:].any()


def test_jacobian_law_factors_exactly_into_the_two_targets(patterns):
    """Δq_J = J_θ⁻¹ · (-λ·dt·L⁺) · (e + ∂ê/∂t/λ) at every state where no joint margin acted
    (J_θ⁻¹ damped as the law's DLS)."""
    rows = slice(0, None, 13)
    X, Z = patterns.X[rows], patterns.Z[rows]
    J, L = factors.factor_targets(X[:, Q_SLICE], X[:, S_SLICE], Z)
    A = dls_inverse(J.reshape(-1, 6, 6), JacobianLaw.eps, JacobianLaw.lam_max)
    z = X[:, E_SLICE] + X[:, EDOT_SLICE] / dataset.GAIN
    dq = np.einsum("nij,njk,nk->ni", A, factors.depth_free_b(L), z)
    np.testing.assert_allclose(dq, patterns.Y[rows], rtol=1e-9, atol=1e-13)


def test_extra_states_are_the_familys_then_the_extra_families_from_their_own_seeds():
    cfg = train.FactorConfig(synthetic=3, synthetic_extra=(("large roll", 2),), per_scenario=4,
                             extra_runs=(("large roll", 2),))
    q, s, Z = train.extra_states(cfg, "nominal", workers=1)
    own = dataset.synthetic_states(range(5_000_000, 5_000_003), "nominal", 4)
    roll = dataset.synthetic_states(range(6_000_000, 6_000_002), "large roll", 4)
    runs, _ = dataset.build(range(4_000_000, 4_000_002), dataset.Config(family="large roll"), 1,
                            False)
    assert len(runs.X) > 20
    for got, a, b, c in zip((q, s, Z), own, roll, (runs.X[:, Q_SLICE], runs.X[:, S_SLICE], runs.Z),
                            strict=True):
        np.testing.assert_array_equal(got, np.vstack([a, b, c]))
    # a family through another camera takes none of them: its network is taught one camera
    q, s, Z = train.extra_states(cfg, "miscalibrated", workers=1)
    np.testing.assert_array_equal(s, dataset.synthetic_states(range(5_000_000, 5_000_003),
                                                              "miscalibrated", 4)[1])


@pytest.fixture(scope="module")
def factored(patterns, tmp_path_factory):
    """A small ``factored`` model: 2 epochs on the patterns' states and 20 synthetic scenarios,
    its depths read from ``roll_canonical`` features (``b.roll``), as the shipped model's."""
    cfg = train.FactorConfig(hidden=(16, 16), epochs=2, warm_epochs=1, roll=True)
    synthetic = dataset.synthetic_states(range(5_000_000, 5_000_020), "nominal", 50)
    result = train.train_model(patterns, cfg, False, synthetic=synthetic)
    path = tmp_path_factory.mktemp("ann") / "factored.safetensors"
    save_model(path, result.tensors, "factored", dataset.FRAME_DT, dataset.GAIN)
    return path, result, cfg, synthetic


def test_a_network_taught_with_the_true_camera_learns_the_true_arm(tmp_path):
    """Patterns labelled with the miscalibrated family's true camera and mount
    (``Config.true_model``): the factored fit takes its targets from the same models, so its
    Ĵ_θ is the camera-frame Jacobian of the arm with the turned mount, not of the nominal."""
    cfg = dataset.Config(family="miscalibrated", true_model=True, max_time=0.5)
    p, _ = dataset.build([1000, 1001], cfg, workers=1, progress=False)
    synthetic = dataset.synthetic_states(range(5_000_000, 5_000_010), "miscalibrated", 50)
    fit = train.train_model(p, train.FactorConfig(hidden=(8, 8), epochs=1), False,
                            synthetic=synthetic)
    path = tmp_path / "true.safetensors"
    save_model(path, fit.tensors, "factored", dataset.FRAME_DT, dataset.GAIN)
    (nominal, _), (true_robot, _) = dataset.law_models("miscalibrated")
    q = synthetic[0][::37]
    J = np.array([true_robot.jacobe(qi, CAMERA_FRAME) for qi in q])
    J0 = np.array([nominal.jacobe(qi, CAMERA_FRAME) for qi in q])
    np.testing.assert_allclose(MLP.load(path).jacobe(q), J, atol=1e-9 * np.abs(J).max())
    assert np.abs(J - J0).max() > 1e-3 * np.abs(J).max()


def test_factored_model_matches_torch_and_is_reproducible(factored, patterns, robot, capsys):
    import torch

    path, result, cfg, synthetic = factored
    t = result.tensors
    x = patterns.X[::211]
    net = torch_mlp(16, cfg.hidden, t["b.W3"].shape[0]).double()
    net.load_state_dict({f"{2 * (i - 1)}.{k}": torch.tensor(t[f"b.{w}{i}"])
                         for i in (1, 2, 3) for w, k in (("W", "weight"), ("b", "bias"))})
    with torch.no_grad():
        s = roll_canonical(x[:, S_SLICE], np.array(CentralCamera().pp))
        rho = net(torch.tensor((s - t["b.in_mean"]) / t["b.in_std"])).numpy()
    rho = rho * t["b.out_scale"] + t["b.out_mean"]  # the inverse depths, then Eq. 14's L̂
    L = (interaction_features(x[:, S_SLICE], rho) @ t["b.L"].T).reshape(-1, 16, 6)
    Lt = np.swapaxes(L, 1, 2)
    B = -dataset.GAIN * dataset.FRAME_DT * np.linalg.solve(Lt @ L + B_DAMPING * np.eye(6), Lt)
    J = np.array([robot.jacobe(qi, CAMERA_FRAME) for qi in x[:, Q_SLICE]])
    assert np.linalg.svd(J, compute_uv=False).min() > t["a.dls"][0]  # the undamped inverse
    z = x[:, E_SLICE] + x[:, EDOT_SLICE] / dataset.GAIN
    ref = np.linalg.solve(J, np.einsum("njk,nk->nj", B, z)[..., None])[..., 0]
    mlp = MLP.load(path)
    np.testing.assert_allclose(mlp(x), ref, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(mlp(x[2]), ref[2], rtol=1e-9, atol=1e-15)
    again = train.train_model(patterns, cfg, True, synthetic=synthetic)  # with the progress bar
    for k in result.tensors:
        np.testing.assert_array_equal(again.tensors[k], result.tensors[k])
    bar = capsys.readouterr().err
    assert "factored fit (depths)" in bar and f"{cfg.epochs}/{cfg.epochs}" in bar, bar
    copies = {path.with_name(f"again{i}.safetensors") for i in range(4)}
    for c in copies:  # the same tensors: the same bytes (safetensors orders metadata randomly)
        save_model(c, again.tensors, "factored", dataset.FRAME_DT, dataset.GAIN)
    assert {c.read_bytes() for c in copies} == {path.read_bytes()}
    assert path.read_bytes()[8:].startswith(b'{"__metadata__":{"format":"annvs-mlp-4","frame_dt"')


def pattern_obs(patterns, rows) -> list[Observation]:
    """The observations the patterns' inputs and depths were made of."""
    out = []
    for x, z in zip(patterns.X[rows], patterns.Z[rows], strict=True):
        s = x[S_SLICE].reshape(8, 2).T
        out.append(Observation(s, s - x[E_SLICE].reshape(8, 2).T, z, z, x[Q_SLICE],
                               x[DQ_PREV_SLICE], 0.02, x[EDOT_SLICE]))
    return out


@pytest.mark.parametrize("gain", [None, 4.0])
@pytest.mark.parametrize("refine", [0, 1])
@pytest.mark.parametrize("model", ["small", "factored"])
def test_fused_step_equals_reference_step(model, refine, gain, small_model, factored, patterns,
                                          robot, camera):
    """Bit for bit for a numpy network alone; to rounding with the corrections (the fused step
    builds L from monomials, the reference by ``visjac_p``) and for the ``factored`` network,
    whose step is compiled (``kernels.factored_step``); at the trained gain and at another one
    (``Observation.gain``)."""
    path = (small_model if model == "small" else factored)[0]
    fast = ANNLaw.load(path, robot, camera, refine=refine)
    ref = ANNLaw.load(path, robot, camera, refine=refine)
    for obs in pattern_obs(patterns, slice(0, None, 97)):
        obs.gain = gain
        a, b = fast.step(obs), ref.reference_step(obs)
        assert (a.source, a.code, a.reason) == (b.source, b.code, b.reason)
        if refine or model == "factored":
            if model == "factored":  # B's normal equations: rounding ~cond(L̂)²·eps of |q̇|
                np.testing.assert_allclose(a.qd, b.qd, rtol=0, atol=1e-10 * np.abs(b.qd).max())
            else:
                np.testing.assert_allclose(a.qd, b.qd, rtol=1e-12, atol=1e-15)
            assert a.values.keys() == b.values.keys() and all(
                v == pytest.approx(b.values[k], rel=1e-12) for k, v in a.values.items())
        else:
            np.testing.assert_array_equal(a.qd, b.qd)
            assert a.values == b.values


FLOOR = 1e-5  # relative Δq error: M(x)'s error on z outside the range of L·J_θ stays


def test_each_correction_shrinks_the_error_to_the_jacobian_law(patterns, robot, camera):
    """The shipped network alone is a few tenths of a % off the Jacobian law's Δq; each
    correction against the forward model (``model_residual``) cuts that error (at least 10x for
    the first: it squares the relative error) down to a floor no correction reaches: the part
    of z = e + ∂ê/∂t/λ outside the range of L·J_θ, which M(x) maps with its own error (the
    fixed point is Δq = −λ·dt·(M·L·J_θ)⁻¹·M·z; ~2e-6 with the shipped model, reached after one
    correction), so the law follows Eq. 12 closely at any state the network knows."""
    rows = slice(0, None, 7)
    teacher = patterns.Y[rows]
    err = []
    for r in range(3):
        law = ANNLaw.load(SHIPPED_MODEL, robot, camera, max_joint_velocity=np.inf,
                          joint_margin=0.0, refine=r)
        dq, sources = [], set()
        for o in pattern_obs(patterns, rows):
            out = law.step(o)
            dq.append(out.qd * 0.02)
            sources.add(out.source)
        assert sources == {"ann"}
        err.append(np.median(np.linalg.norm(np.array(dq) - teacher, axis=1)
                             / np.linalg.norm(teacher, axis=1)))
    assert 1e-4 < err[0] < 0.05, err  # the network alone: a few tenths of a %
    assert err[1] < 0.1 * err[0] and err[2] < max(err[1], FLOOR), err


def test_at_another_gain_the_network_follows_the_jacobian_law_at_that_gain(patterns, robot,
                                                                           camera):
    """M(x) is -λ·dt·J⁻¹L⁺ at the trained λ; at λ' the law scales it (``ANNLaw.step_gain``): the
    network alone stays within its error of the Jacobian law at λ', the corrections bring it
    close."""
    jac = JacobianLaw(robot, camera, max_joint_velocity=np.inf, joint_margin=0.0)
    err = []
    for r in (0, 2):
        law = ANNLaw.load(SHIPPED_MODEL, robot, camera, max_joint_velocity=np.inf,
                          joint_margin=0.0, refine=r)
        rel = []
        for o in pattern_obs(patterns, slice(0, None, 7)):
            o.gain = 2.0 * law.mlp.gain
            out, qd_j = law.step(o), jac.step(o).qd
            assert out.source == "ann"
            qd = out.qd
            rel.append(np.linalg.norm(qd - qd_j) / np.linalg.norm(qd_j))
        err.append(np.median(rel))
    # the corrections' fixed point is the least squares in L̂'s range, not L's (M's null space
    # is B's): a floor, the network's error times the part of z no twist can make
    assert err[0] < 0.2 and err[1] < 0.03 * err[0], err
    o = pattern_obs(patterns, slice(0, 1))[0]
    at_own = ANNLaw.load(SHIPPED_MODEL, robot, camera, max_joint_velocity=np.inf)
    a = at_own.step(o).qd
    o.gain = at_own.mlp.gain
    np.testing.assert_array_equal(at_own.step(o).qd, a)  # its own gain: the same bits


def test_a_direct_network_refuses_another_gain(robot, camera, patterns):
    direct = SimpleNamespace(structure="direct", gain=2.0)
    with pytest.raises(ValueError, match="tracking_gain 4: a direct network"):
        make_law(ServoParams(law="ann", tracking_gain=4.0), robot, camera, direct)
    o = pattern_obs(patterns, slice(0, 1))[0]
    assert ANNLaw.step_gain(SimpleNamespace(mlp=direct), o) == 2.0  # no gain asked: its own
    o.gain = 4.0
    with pytest.raises(ValueError, match="trained gain 2, not 4"):
        ANNLaw.step_gain(SimpleNamespace(mlp=direct), o)
    factored = make_law(ServoParams(law="ann"), robot, camera, MLP.load(SHIPPED_MODEL))
    assert factored.step_gain(o) == 4.0


def test_refine_is_checked(robot, camera, small_model):
    for bad in (-1, 4, 1.5):
        with pytest.raises(ValueError, match="refine"):
            ANNLaw.load(SHIPPED_MODEL, robot, camera, refine=bad)
    with pytest.raises(ValueError, match="needs a camera"):
        ANNLaw.load(SHIPPED_MODEL, robot, None, refine=1)
    assert ANNLaw.load(SHIPPED_MODEL, robot, None).refine == 0
