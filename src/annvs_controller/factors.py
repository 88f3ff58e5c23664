"""Training the ``factored`` ANN (``ann.py``): Δq = A(q)·B(s)·(e + ∂ê/∂t/λ).

The Jacobian law's joint change (Eq. 12 with Eq. 4) factors exactly as
Δq = J_θ(q)⁻¹ · (-λ·dt·L⁺(s, Z)) · (e + ∂ê/∂t/λ), the inverse of the camera-frame Jacobian damped
as the law does (``laws.dls_inverse``), before joint margins and saturation. Each factor has an
exact target at any state (``factor_targets``), so each network is fitted alone by regression
on its own target (normalised MSE, Eq. 16's loss per factor), on the states of the servo runs
(the patterns, DAgger's included) and on ``dataset.synthetic_states`` around the paths of more
scenarios than servo runs could afford. The two fits run in two processes (one thread each,
seeded: reproducible bit for bit).
"""

from __future__ import annotations

import multiprocessing as mp
import time
from types import SimpleNamespace

import numpy as np

from annvs_controller.ann import FACTOR_SHAPES, N_FEATURES, N_INPUTS, joint_features
from annvs_controller.laws import JacobianLaw, dls_inverse
from annvs_msgs_py.defaults import FRAME_DT, GAIN
from annvs_msgs_py.topics import CAMERA_FRAME


def factor_targets(q: np.ndarray, s: np.ndarray, Z: np.ndarray, gain: float = GAIN,
                   frame_dt: float = FRAME_DT) -> tuple[np.ndarray, np.ndarray]:
    """Exact factors of the Jacobian law at states (q (n, 6) rad, s (n, 16) px, Z (n, 8) m):
    A = J_θ(q)⁻¹ (Eq. 12: the DLS inverse of the 6x6 camera-frame Jacobian, rad per unit twist,
    flattened (n, 36)) and B = -λ·dt·L⁺(s, Z) (Eq. 4 with Eq. 14 at the current features and
    depths: camera twist × frame period per px, flattened (n, 96))."""
    from annvs_sim.puma560 import Puma560
    from annvs_vision.camera import CentralCamera

    robot, camera = Puma560(), CentralCamera()
    eps, lam_max = JacobianLaw.eps, JacobianLaw.lam_max
    A = np.array([dls_inverse(robot.jacobe(qi, CAMERA_FRAME), eps, lam_max) for qi in q])
    L = np.array([camera.visjac_p(si.reshape(-1, 2).T, zi) for si, zi in zip(s, Z, strict=True)])
    B = -gain * frame_dt * np.linalg.pinv(L)
    return A.reshape(len(q), -1), B.reshape(len(s), -1)


_EPOCHS = None  # where _fit_one reports each epoch done: a queue (a fork of fit_factors) or None


def _fit_one(args: tuple) -> tuple[dict[str, np.ndarray], dict[str, list[float]]]:
    """One factor: (inputs, targets, validation inputs, targets, cfg, init tensors or None);
    each epoch done is put on ``_EPOCHS`` if set (``fit_factors``'s progress bar)."""
    import torch

    from annvs_controller.ann import torch_mlp

    X, T, Xv, Tv, cfg, init = args
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    if init is None:
        mean, std = X.mean(0), X.std(0)
        std[std < 1e-9] = 1.0
        scale = np.sqrt((T**2).mean(0))
        scale[scale < 1e-12] = 1.0
    else:
        mean, std, scale = init["in_mean"], init["in_std"], init["out_scale"]

    def tensor(a):
        return torch.tensor(a, dtype=torch.float32)

    xt, tt = tensor((X - mean) / std), tensor(T / scale)
    xv, tv = tensor((Xv - mean) / std), tensor(Tv / scale)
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
        if _EPOCHS is not None:
            _EPOCHS.put(1)
    sd = net.state_dict()
    out = {f"{w}{i}": sd[f"{2 * (i - 1)}.{k}"].double().numpy() for i in (1, 2, 3)
           for w, k in (("W", "weight"), ("b", "bias"))}
    return {**out, "in_mean": mean, "in_std": std, "out_scale": scale}, hist


def _run_fits(jobs: list, workers: int, progress: bool, epochs: int) -> list:
    """``_fit_one`` of each job, on two forked processes if ``workers`` > 1, with a bar of the
    epochs they report (the fits' arithmetic is the same with or without it)."""
    global _EPOCHS
    from tqdm import tqdm

    ctx = mp.get_context("fork")
    with tqdm(total=epochs, desc="factored fit (A, B)", unit="epoch", disable=not progress) as bar:
        try:
            if workers <= 1:
                _EPOCHS = SimpleNamespace(put=bar.update) if progress else None
                return [_fit_one(j) for j in jobs]
            _EPOCHS = ctx.SimpleQueue() if progress else None
            with ctx.Pool(2) as pool:  # the workers inherit _EPOCHS
                result = pool.map_async(_fit_one, jobs)
                while not result.ready():
                    result.wait(0.2)  # a worker puts its epochs before it returns: all are in
                    while _EPOCHS is not None and not _EPOCHS.empty():
                        bar.update(_EPOCHS.get())
                return result.get()
        finally:
            _EPOCHS = None


def fit_factors(patterns, synthetic: tuple[np.ndarray, np.ndarray, np.ndarray], cfg,
                is_val: np.ndarray, init: dict[str, np.ndarray] | None = None,
                workers: int = 2, progress: bool = False,
                ) -> tuple[dict[str, np.ndarray], dict[str, list[float]], float]:
    """Fit both factors on the patterns' training states plus ``synthetic`` (q, s, Z), validated
    on the patterns' states where ``is_val``; returns (model tensors ``ann.FACTORED_TENSORS``,
    history: per epoch the mean of the two factors' normalised losses and each one, seconds).
    ``progress``: a bar of both fits' epochs."""
    t0 = time.perf_counter()
    X = patterns.X
    q = np.vstack([X[~is_val, 32:38], synthetic[0]])
    s = np.vstack([X[~is_val, :N_FEATURES], synthetic[1]])
    A, B = factor_targets(q, s, np.vstack([patterns.Z[~is_val], synthetic[2]]))
    Av, Bv = factor_targets(X[is_val, 32:38], X[is_val, :N_FEATURES], patterns.Z[is_val])
    jobs = [(joint_features(q), A, joint_features(X[is_val, 32:38]), Av),
            (s, B, X[is_val, :N_FEATURES], Bv)]
    jobs = [(*j, cfg, None if init is None else {k: init[f"{f}.{k}"] for k in
                                                 ("W1", "b1", "W2", "b2", "W3", "b3", "in_mean",
                                                  "in_std", "out_scale")})
            for f, j in zip(FACTOR_SHAPES, jobs, strict=True)]
    fits = _run_fits(jobs, workers, progress,
                     2 * (cfg.epochs if init is None else cfg.warm_epochs))
    tensors = {f"{f}.{k}": v for f, (t, _) in zip(FACTOR_SHAPES, fits, strict=True)
               for k, v in t.items()}
    box = np.vstack([X, np.hstack([synthetic[1], np.zeros((len(synthetic[1]),
                                                            N_INPUTS - N_FEATURES))])])
    box[len(X):, 32:38] = synthetic[0]
    tensors["x_min"], tensors["x_max"] = box.min(0), box.max(0)
    if init is not None:
        tensors["x_min"] = np.minimum(tensors["x_min"], init["x_min"])
        tensors["x_max"] = np.maximum(tensors["x_max"], init["x_max"])
    (_, ha), (_, hb) = fits
    hist = {k: list((np.array(ha[k]) + np.array(hb[k])) / 2) for k in ("train", "val", "val_init")}
    hist.update({f"{f}_{k}": h[k] for f, (_, h) in zip("ab", fits, strict=True)
                 for k in ("train", "val")})
    return tensors, hist, time.perf_counter() - t0
