"""Training the ``factored`` ANN (``ann.py``): Δq = A(q)·B(s)·(e + ∂ê/∂t/λ).

The Jacobian law's joint change (Eq. 12 with Eq. 4) factors exactly as
Δq = J_θ(q)⁻¹ · (-λ·dt·L⁺(s, Z)) · (e + ∂ê/∂t/λ), the inverse of the camera-frame Jacobian damped
as the law does (``laws.dls_inverse``), before joint margins and saturation. Each learned part
has an exact target at any state (``factor_targets``): the arm's Jacobian J_θ(q), which the
network learns and inverts (``fit_jacobe``: least squares, exact to rounding); the interaction
matrix L(s, Z), whose per-point layer the network learns likewise (``fit_interaction``); and the
inverse depths 1/Z of the points, an MLP of the features fitted by regression (normalised MSE,
Eq. 16's loss), on the states of the servo runs (the patterns, DAgger's included) and on
``dataset.synthetic_states`` around the paths of more scenarios than servo runs could afford
(seeded, on ``cfg.threads`` torch threads: reproducible bit for bit).
"""

from __future__ import annotations

import time

import numpy as np

from annvs_controller.ann import (
    FACTOR_TENSORS,
    N_FEATURES,
    N_INTERACTION_FEATURES,
    S_SLICE,
    FactoredMLP,
    interaction_features,
    jacobe_features,
    joints_of,
    layout,
    roll_canonical,
)
from annvs_controller.laws import JacobianLaw
from annvs_msgs_py.defaults import FRAME_DT, GAIN
from annvs_msgs_py.topics import CAMERA_FRAME, N_POINTS


def factor_targets(q: np.ndarray, s: np.ndarray, Z: np.ndarray, models: tuple | None = None,
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The Jacobian law's exact models at states (q (n, joints) rad, s (n, 16) px, Z (n, 8) m):
    J_θ(q), whose DLS inverse is A (Eq. 12: the 6 x joints camera-frame Jacobian, rows [v; ω],
    flattened (n, 6·joints)), and L(s, Z) (Eq. 14 at the current features and depths, (n, 16, 6), px
    per unit camera twist; B = ``depth_free_b`` of it), of the arm and camera ``models``
    (default: the nominal ones; ``dataset.law_models``)."""
    from annvs_sim.puma560 import Puma560
    from annvs_vision.camera import CentralCamera

    robot, camera = models or (Puma560(), CentralCamera())
    J = np.array([robot.jacobe(qi, CAMERA_FRAME) for qi in q])
    L = np.array([camera.visjac_p(si.reshape(-1, 2).T, zi) for si, zi in zip(s, Z, strict=True)])
    return J.reshape(len(q), -1), L


def depth_free_b(L: np.ndarray, gain: float = GAIN, frame_dt: float = FRAME_DT) -> np.ndarray:
    """B = -λ·dt·L⁺ (Eq. 4 over one frame: camera twist × frame period per px, (n, 6, 16)) of
    interaction matrices L (n, 16, 6): the factor the network's B stands in for."""
    return -gain * frame_dt * np.linalg.pinv(L)


JACOBE_ROWS = 20_000  # at most this many evenly spaced states for the least squares
JACOBE_TOL = 1e-9  # products whose weights stay below this fraction of the largest are left out


def fit_jacobe(q: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, float]:
    """Ĵ_θ's weights W (6·joints x 3^(joints-1)) by least squares of J (n, 6·joints) on
    ``ann.jacobe_features(q)`` at up to ``JACOBE_ROWS`` evenly spaced states of q (n, joints)
    rad, refitted on the products whose weights reach ``JACOBE_TOL`` of the largest (the others,
    rounding: exactly 0; 81 of 243 for the PUMA 560, 192 of 729 for the Panda), and the
    normalised MSE of the fit on all n (``fit_mlp``'s loss)."""
    F = jacobe_features(q[::max(1, len(q) // JACOBE_ROWS)])
    T = J[::max(1, len(q) // JACOBE_ROWS)]
    W = np.linalg.lstsq(F, T, rcond=None)[0].T
    keep = np.abs(W).max(0) >= JACOBE_TOL * np.abs(W).max()
    W = np.zeros_like(W)
    W[:, keep] = np.linalg.lstsq(F[:, keep], T, rcond=None)[0].T
    return W, normalised_mse(jacobe_features(q) @ W.T, J)


def fit_interaction(s: np.ndarray, Z: np.ndarray, L: np.ndarray) -> tuple[np.ndarray, float]:
    """The interaction layer's W_L (12 x 9) by least squares of each point's 2x6 block of L
    (n, 16, 6) on ``ann.interaction_features(s, 1/Z)`` at up to ``JACOBE_ROWS`` evenly spaced
    states (s (n, 16) px, Z (n, 8) m): exact for a pinhole camera (Eq. 14), whatever its
    intrinsics; and the normalised MSE of the fit on all n."""
    F = interaction_features(s, 1.0 / Z).reshape(-1, N_INTERACTION_FEATURES)
    T = L.reshape(-1, 12)
    rows = (np.arange(0, len(s), max(1, len(s) // JACOBE_ROWS))[:, None] * N_POINTS
            + np.arange(N_POINTS)).ravel()  # every point of the chosen states
    W = np.linalg.lstsq(F[rows], T[rows], rcond=None)[0].T
    return W, normalised_mse(F @ W.T, T)


def rms_scale(T: np.ndarray) -> np.ndarray:
    """Each column's RMS of targets T (n, m), 1 where it is below 1e-12: the loss's scale."""
    scale = np.sqrt((T**2).mean(0))
    scale[scale < 1e-12] = 1.0
    return scale


def normalised_mse(Y: np.ndarray, T: np.ndarray) -> float:
    """Mean squared error of Y against targets T (n, m), each column scaled by ``rms_scale``."""
    return float(np.mean(((Y - T) / rms_scale(T)) ** 2))


def fit_mlp(X: np.ndarray, T: np.ndarray, Xv: np.ndarray, Tv: np.ndarray, cfg,
            init: dict[str, np.ndarray] | None, on_epoch=None,
            ) -> tuple[dict[str, np.ndarray], dict[str, list[float]]]:
    """ρ̂'s MLP (``nets.torch_mlp``, ``cfg.hidden``) fitted to targets T of inputs X (validation
    Xv, Tv), both standardised, by Adam with a one-cycle learning rate, from ``init``'s tensors
    if given (DAgger); ``on_epoch()`` after each epoch. Returns the tensors
    (``ann.FACTOR_TENSORS``) and the per-epoch losses (MSE of the standardised targets)."""
    import torch

    from annvs_learning.nets import torch_mlp

    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    torch.use_deterministic_algorithms(True)
    if init is None:
        mean, std, t_mean, scale = X.mean(0), X.std(0), T.mean(0), T.std(0)
        std[std < 1e-9] = 1.0
        scale[scale < 1e-12] = 1.0
    else:
        mean, std, t_mean, scale = (init[k] for k in ("in_mean", "in_std", "out_mean",
                                                       "out_scale"))

    def tensor(a):
        return torch.tensor(a, dtype=torch.float32)

    xt, tt = tensor((X - mean) / std), tensor((T - t_mean) / scale)
    xv, tv = tensor((Xv - mean) / std), tensor((Tv - t_mean) / scale)
    net = torch_mlp(X.shape[1], cfg.hidden, T.shape[1])
    if init is not None:
        net.load_state_dict({f"{2 * (i - 1)}.{k}": tensor(init[f"{w}{i}"]) for i in (1, 2, 3)
                             for w, k in (("W", "weight"), ("b", "bias"))})
    epochs, lr = (cfg.epochs, cfg.lr) if init is None else (cfg.warm_epochs, cfg.warm_lr)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    batches = (len(xt) + cfg.batch - 1) // cfg.batch
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, lr, total_steps=epochs * batches)
    gen = torch.Generator().manual_seed(cfg.seed)
    with torch.no_grad():
        hist = {"train": [], "val": [], "val_init": [float(torch.mean((net(xv) - tv) ** 2))]}
    for _ in range(epochs):
        perm, total = torch.randperm(len(xt), generator=gen), 0.0
        for i in range(0, len(xt), cfg.batch):
            idx = perm[i:i + cfg.batch]
            loss = torch.mean((net(xt[idx]) - tt[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
        with torch.no_grad():
            hist["val"].append(float(torch.mean((net(xv) - tv) ** 2)))
        hist["train"].append(total / len(xt))
        if on_epoch is not None:
            on_epoch()
    sd = net.state_dict()
    out = {f"{w}{i}": sd[f"{2 * (i - 1)}.{k}"].double().numpy() for i in (1, 2, 3)
           for w, k in (("W", "weight"), ("b", "bias"))}
    return {**out, "in_mean": mean, "in_std": std, "out_mean": t_mean, "out_scale": scale}, hist


def fit_factors(patterns, synthetic: tuple[np.ndarray, np.ndarray, np.ndarray], cfg,
                is_val: np.ndarray, init: dict[str, np.ndarray] | None = None,
                progress: bool = False,
                ) -> tuple[dict[str, np.ndarray], dict[str, list[float]], float]:
    """Fit the learned parts on the patterns' training states plus ``synthetic`` (q, s, Z),
    validated on the patterns' states where ``is_val``, with the patterns' teacher's models
    (``dataset.law_models``); returns (model tensors ``ann.FACTORED_TENSORS``, history: per
    epoch ρ̂'s losses "train", "val" (and "val_init"), the normalised MSE of Ĵ_θ's and W_L's
    least squares "a_train", "a_val", "l_train", "l_val" and B's median relative (Frobenius)
    error at the validation states "b_val" (one value each), seconds). ``progress``: a bar of
    ρ̂'s epochs."""
    from tqdm import tqdm

    from annvs_learning.dataset import law_models

    t0 = time.perf_counter()
    X = patterns.X
    q_cols = layout(joints_of(X.shape[1])).q
    q = np.vstack([X[~is_val, q_cols], synthetic[0]])
    s = np.vstack([X[~is_val, S_SLICE], synthetic[1]])
    Z = np.vstack([patterns.Z[~is_val], synthetic[2]])
    sv, Zv = X[is_val, S_SLICE], patterns.Z[is_val]
    models, _ = law_models(patterns.meta.get("family", "workspace"),
                           patterns.meta.get("true_model", False),
                           patterns.meta.get("robot", "puma560"))  # the patterns' teacher's
    J, L = factor_targets(q, s, Z, models)
    Jv, Lv = factor_targets(X[is_val, q_cols], sv, Zv, models)
    W, a_train = fit_jacobe(q, J)
    W_L, l_train = fit_interaction(s, Z, L)
    b_init = None if init is None else {k: init[f"b.{k}"] for k in FACTOR_TENSORS}
    epochs = cfg.epochs if init is None else cfg.warm_epochs
    roll = np.array(models[1].pp) if cfg.roll else None
    with tqdm(total=epochs, desc="factored fit (depths)", unit="epoch",
              disable=not progress) as bar:
        fit_b, hist = fit_mlp(roll_canonical(s, roll), 1.0 / Z, roll_canonical(sv, roll), 1.0 / Zv,
                              cfg, b_init, bar.update)
    tensors = {"a.W": W, "a.dls": np.array([JacobianLaw.eps, JacobianLaw.lam_max]),
               "b.L": W_L, **{f"b.{k}": v for k, v in fit_b.items()}}
    if roll is not None:
        tensors["b.roll"] = roll
    box = np.vstack([X, np.hstack([synthetic[1], np.zeros((len(synthetic[1]),
                                                            X.shape[1] - N_FEATURES))])])
    box[len(X):, q_cols] = synthetic[0]
    tensors["x_min"], tensors["x_max"] = box.min(0), box.max(0)
    if init is not None:
        tensors["x_min"] = np.minimum(tensors["x_min"], init["x_min"])
        tensors["x_max"] = np.maximum(tensors["x_max"], init["x_max"])
    hist["a_train"] = [a_train]
    hist["a_val"] = [normalised_mse(jacobe_features(X[is_val, q_cols]) @ W.T, Jv)]
    Fv = interaction_features(sv, 1.0 / Zv).reshape(-1, N_INTERACTION_FEATURES)
    hist["l_train"] = [l_train]
    hist["l_val"] = [normalised_mse(Fv @ W_L.T, Lv.reshape(-1, 12))]
    net = FactoredMLP(tensors, FRAME_DT, GAIN)
    Bv = depth_free_b(Lv)
    hist["b_val"] = [float(np.median(np.linalg.norm(net.b(sv) - Bv, axis=(1, 2))
                                     / np.linalg.norm(Bv, axis=(1, 2))))]
    return tensors, hist, time.perf_counter() - t0
