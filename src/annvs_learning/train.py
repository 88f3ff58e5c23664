"""Training the ANN law (paper Sec. 4.1, Eq. 16) and DAgger, and regenerating the shipped model.

``fit``: mean squared error on normalised outputs (Eq. 16), Adam, learning rate halved on a
validation plateau, early stopping on the validation loss (validation episodes held out as a
whole), seeded and single-threaded so that a run is reproducible bit for bit.

``dagger`` (beyond the paper; Ross, Gordon & Bagnell, AISTATS 2011): run the trained ANN in the
loop from new starts, label the states it visits with the Jacobian law, aggregate, retrain, and
report closed-loop success on a fixed set of validation starts before and after.

``regenerate`` does all of it from nothing (patterns, training, DAgger) and writes the model
(safetensors), its JSON card and the training-curve PNG: ``annvs-train --regenerate models/``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from annvs_controller.ann import (
    E_SLICE,
    FORMAT,
    N_FEATURES,
    N_INPUTS,
    N_JOINTS,
    N_OUTPUTS,
    S_SLICE,
    STRUCTURES,
    augmented_error,
    factor_shapes,
    joints_of,
    layout,
    output_size,
    save_model,
)
from annvs_controller.laws import law_refusal
from annvs_learning import dataset, factors, ray_cluster
from annvs_learning.nets import torch_mlp
from annvs_scenarios.scenarios import (
    FAMILIES,
    ROBOT_NAMES,
    CameraError,
    family_refusal,
    robot_named,
)
from annvs_vision import targets

DAGGER_SEED_START = 2_000_000
RUNS_SEED_START = 4_000_000  # the factored fit's extra servo runs (FactorConfig.extra_runs)
VALIDATION_SEED_START = 3_000_000  # closed-loop success before/after DAgger


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of one training run."""

    structure: str = "gain"
    hidden: tuple[int, int] = (64, 64)
    epochs: int = 150
    batch: int = 1024
    lr: float = 3e-3
    warm_lr: float = 1e-3  # DAgger retraining from the previous weights
    warm_epochs: int = 60
    min_lr: float = 1e-5
    patience: int = 12
    val_frac: float = 0.1
    seed: int = 0
    threads: int = 1


@dataclass(frozen=True)
class FactorConfig:
    """Hyper-parameters of the ``factored`` network: the inverse depths' two tanh layers of
    ``hidden``, Adam with a one-cycle learning rate over ``epochs`` (``warm_epochs`` from
    earlier weights, DAgger), on the patterns' states plus ``synthetic`` scenarios ×
    ``per_scenario`` states of ``dataset.synthetic_states`` and ``synthetic_extra``'s
    (family, scenarios), plus the states of ``extra_runs``' (family, episodes) Jacobian-law
    servo runs (Ĵ_θ and W_L are least-squares fits, no epochs)."""

    structure: str = "factored"
    hidden: tuple[int, int] = (128, 128)
    epochs: int = 240
    warm_epochs: int = 60
    batch: int = 1024
    lr: float = 3e-3
    warm_lr: float = 1e-3
    synthetic: int = 1000
    synthetic_extra: tuple[tuple[str, int], ...] = (("large roll", 250),)
    extra_runs: tuple[tuple[str, int], ...] = (("large roll", 250),)
    per_scenario: int = 200
    val_frac: float = 0.1
    seed: int = 0
    roll: bool = True  # the depths' MLP reads ann.roll_canonical features (b.roll)
    threads: int = 1  # torch's, for the depths' fit: 2 give the same weights, faster
    # alone, but ~10x slower beside another busy process (its threads spin-wait)


@dataclass
class TrainResult:
    """Weights and normalisation (``ann.TENSORS``) and the per-epoch history."""

    tensors: dict[str, np.ndarray]
    history: dict[str, list[float]] = field(default_factory=dict)
    best_epoch: int = 0
    seconds: float = 0.0


def normalisation(X: np.ndarray, Y: np.ndarray, structure: str) -> dict[str, np.ndarray]:
    """Input mean/std and range, output mean/std (``gain``: zero mean, RMS scale)."""
    x_std = X.std(0)
    x_std[x_std < 1e-9] = 1.0
    if structure == "gain":
        y_mean, y_std = np.zeros(N_OUTPUTS), np.sqrt((Y**2).mean(0))
    else:
        y_mean, y_std = Y.mean(0), Y.std(0)
    y_std[y_std < 1e-12] = 1.0
    return {"x_mean": X.mean(0), "x_std": x_std, "x_min": X.min(0), "x_max": X.max(0),
            "y_mean": y_mean, "y_std": y_std}


def validation_episodes(seeds: np.ndarray, frac: float) -> np.ndarray:
    """Per episode: held out for validation? Chosen by a hash of the seed, so an episode stays
    on its side when DAgger aggregates new data (at least one episode is held out)."""
    u = (np.asarray(seeds, dtype=np.uint64) * np.uint64(2654435761) % np.uint64(2**32)) / 2**32
    val = u < frac
    if not val.any():
        val[np.argmin(u)] = True
    return val


def _predict(net, xn, en, structure: str):
    out = net(xn)
    if structure == "direct":
        return out
    return (out.view(-1, N_OUTPUTS, N_FEATURES) @ en.unsqueeze(-1)).squeeze(-1)


def fit(patterns: dataset.Patterns, cfg: TrainConfig = TrainConfig(), progress: bool = True,
        init: dict[str, np.ndarray] | None = None) -> TrainResult:
    """Train on ``patterns`` (Eq. 16 MSE, Adam, early stopping); ``init`` warm-starts (DAgger)
    from earlier weights and keeps their normalisation (the range is widened to the new data)."""
    import torch
    from tqdm import tqdm

    t0 = time.perf_counter()
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    torch.use_deterministic_algorithms(True)
    is_val = validation_episodes(patterns.seeds, cfg.val_frac)[patterns.episode]
    X, Y = patterns.X, patterns.Y
    norm = _fit_normalisation(X, Y, is_val, cfg.structure, init)

    def tensors(rows):
        xn = (X[rows] - norm["x_mean"]) / norm["x_std"]
        en = augmented_error(X[rows], dataset.GAIN) / norm["x_std"][E_SLICE]
        yn = (Y[rows] - norm["y_mean"]) / norm["y_std"]
        return [torch.tensor(a, dtype=torch.float32) for a in (xn, en, yn)]

    xt, et, yt = tensors(~is_val)
    xv, ev, yv = tensors(is_val)
    net = torch_mlp(N_INPUTS, cfg.hidden, output_size(cfg.structure))
    if init is not None:
        net.load_state_dict(state_dict(init))
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr if init is None else cfg.warm_lr)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=0.5, patience=4,
                                                       min_lr=cfg.min_lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    with torch.no_grad():
        val0 = float(torch.mean((_predict(net, xv, ev, cfg.structure) - yv) ** 2))
    hist: dict[str, list[float]] = {"train": [], "val": [], "lr": [], "val_init": [val0]}
    best, best_state, best_epoch = np.inf, None, 0
    epochs = cfg.epochs if init is None else cfg.warm_epochs
    bar = tqdm(range(epochs), desc="training", disable=not progress, unit="epoch")
    for epoch in bar:
        train_loss = _epoch(net, opt, (xt, et, yt), torch.randperm(len(xt), generator=gen),
                            cfg.batch, cfg.structure)
        with torch.no_grad():
            val = float(torch.mean((_predict(net, xv, ev, cfg.structure) - yv) ** 2))
        sched.step(val)
        hist["train"].append(train_loss)
        hist["val"].append(val)
        hist["lr"].append(opt.param_groups[0]["lr"])
        bar.set_postfix(train=f"{hist['train'][-1]:.2e}", val=f"{val:.2e}")
        if val < best:
            best, best_epoch = val, epoch
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        elif epoch - best_epoch >= cfg.patience:
            break
    bar.close()
    net.load_state_dict(best_state)
    sd = net.state_dict()
    weights = {f"{w}{i}": sd[f"{2 * (i - 1)}.{k}"].double().numpy()
               for i in (1, 2, 3) for w, k in (("W", "weight"), ("b", "bias"))}
    return TrainResult({**weights, **norm}, hist, best_epoch, time.perf_counter() - t0)


def _fit_normalisation(X: np.ndarray, Y: np.ndarray, is_val: np.ndarray, structure: str,
                       init: dict[str, np.ndarray] | None) -> dict[str, np.ndarray]:
    """The training rows' normalisation, or ``init``'s (a warm start keeps it); the input range
    widened to all of ``X``."""
    norm = normalisation(X[~is_val], Y[~is_val], structure)
    if init is not None:
        norm = {k: init[k] for k in norm}
    norm["x_min"], norm["x_max"] = np.minimum(norm["x_min"], X.min(0)), np.maximum(
        norm["x_max"], X.max(0))
    return norm


def _epoch(net, opt, tensors: tuple, perm, batch: int, structure: str) -> float:
    """One pass over the training rows in the order ``perm``, minibatches of ``batch``: the
    mean Eq. 16 loss; the net left in eval mode."""
    import torch

    xt, et, yt = tensors
    net.train()
    total = 0.0
    for i in range(0, len(xt), batch):
        idx = perm[i:i + batch]
        loss = torch.mean((_predict(net, xt[idx], et[idx], structure) - yt[idx]) ** 2)
        opt.zero_grad()
        loss.backward()
        opt.step()
        total += float(loss.detach()) * len(idx)
    net.eval()
    return total / len(xt)


def train_model(patterns: dataset.Patterns, cfg: TrainConfig | FactorConfig, progress: bool,
                init: dict[str, np.ndarray] | None = None,
                synthetic: tuple | None = None) -> TrainResult:
    """``fit`` (``direct``, ``gain``) or ``factors.fit_factors`` (``factored``, on the patterns'
    states and ``synthetic``)."""
    if cfg.structure != "factored":
        return fit(patterns, cfg, progress, init)
    is_val = validation_episodes(patterns.seeds, cfg.val_frac)[patterns.episode]
    tensors, hist, seconds = factors.fit_factors(patterns, synthetic, cfg, is_val, init,
                                                 progress=progress)
    if progress:
        print(f"factored fit: val loss Ĵ_θ {hist['a_val'][-1]:.3e}, W_L {hist['l_val'][-1]:.3e}, "
              f"depths {hist['val'][-1]:.3e}; B {100 * hist['b_val'][-1]:.3f} % off "
              f"({seconds:.0f} s)")
    return TrainResult(tensors, hist, len(hist["val"]) - 1, seconds)


def state_dict(t: dict[str, np.ndarray]) -> dict:
    import torch

    return {f"{2 * (i - 1)}.{k}": torch.tensor(t[f"{w}{i}"], dtype=torch.float32)
            for i in (1, 2, 3) for w, k in (("W", "weight"), ("b", "bias"))}


def closed_loop(model: Path, seeds, workers: int, progress: bool, max_time: float = 10.0,
                family: str = "workspace", ray_address: str | None = None,
                teacher: str = "jacobian", true_model: bool = False, robot: str = "puma560",
                target: str = "box"):
    """The ANN law alone on ``family``'s scenarios of the arm ``robot`` and the ``target``
    (``targets.named``): success rate
    (static: ‖e‖ < 0.5 px, 3 px with noise; moving: ``dataset.TRACKING_SUCCESS_PX``), median
    steps and final ‖e‖, and the on-policy imitation error (median over starts of the mean
    |Δq_ANN - Δq_teacher| over the first 60 iterations, rad) that DAgger is meant to reduce
    (``true_model``: the teacher's models, ``dataset.law_models``)."""
    cfg = dataset.Config(model=str(model), teacher=teacher, family=family, converge_px=0.5,
                         max_time=max_time, noisy_converge_px=3.0, record=False,
                         true_model=true_model, robot=robot, target=target)
    res = dataset.collect(seeds, cfg, workers, progress, desc="closed loop",
                          ray_address=ray_address)
    return {"success": float(np.mean([r["success"] for r in res])), "starts": len(res),
            "median_steps": float(np.median([r["steps"] for r in res if r["converged"]] or [0])),
            "median_final_px": float(np.median([r["final_error_px"] for r in res])),
            "onpolicy_dq_error": float(np.median([r["dq_diff60_mean"] for r in res]))}


def write_card(path: Path, result: TrainResult, cfg: TrainConfig | FactorConfig,
               patterns: dataset.Patterns, extra: dict, code_version: str) -> None:
    """The JSON model card beside the weights; ``code_version``: ``dataset.code_version()``
    taken before the run wrote anything (a model written into the repository's ``models/``
    would make the tree dirty)."""
    t, robot = result.tensors, patterns.meta.get("robot", "puma560")
    n = joints_of(patterns.X.shape[1])
    shapes = factor_shapes(n)
    card = {
        "model": path.with_suffix(".safetensors").name, "format": f"{FORMAT} (safetensors)",
        "paper": "Al-Junaid 2015, Eq. 15 (inputs/outputs), Eq. 16 (loss)",
        "inputs": list(layout(n).names),
        "input_units": "px (s, s - s*), rad (q, dq_prev), px/s (edot)",
        "outputs": [f"dq{i}" for i in range(1, n + 1)],
        "output_meaning": f"{patterns.teacher.capitalize()}-law joint change over one frame "
                          "before saturation, rad",
        "structure": cfg.structure,
        "robot": {"name": robot, "chain": robot_named(robot).chain_hash},
        "target": patterns.meta.get("target_name", "box"),
        "layers": {"a": list(shapes["a"]), "b": [shapes["b"][0], *cfg.hidden, shapes["b"][1]],
                   "L": list(shapes["L"])}
        if cfg.structure == "factored" else [N_INPUTS, *cfg.hidden, output_size(cfg.structure)],
        "activation": "a: linear over ann.jacobe_features (the learned Jacobian, inverted); "
                      "b: tanh, tanh, linear (the inverse depths); L: linear over "
                      "ann.interaction_features (the learned interaction matrix, "
                      "pseudo-inverted)" if cfg.structure == "factored"
        else "tanh, tanh, linear", "frame_dt": dataset.FRAME_DT,
        "normalisation": {k: t[k].tolist() for k in
                          ("x_mean", "x_std", "x_min", "x_max", "y_mean", "y_std") if k in t},
        "training": {**asdict(cfg), "best_epoch": result.best_epoch,
                     "epochs_run": len(result.history["train"]),
                     "train_loss": result.history["train"][result.best_epoch],
                     "val_loss": result.history["val"][result.best_epoch],
                     "val_loss_at_start_of_this_fit": result.history["val_init"][0],
                     "seconds": round(result.seconds, 1)},
        "dataset": {"sha256": patterns.meta["sha256"], "patterns": int(len(patterns.X)),
                    "episodes": int(len(patterns.seeds)),
                    "seed_ranges": _ranges(patterns.seeds.tolist()),
                    "law": patterns.meta.get("law"), "code_version": code_version},
        **extra,
    }
    path.with_suffix(".json").write_text(json.dumps(card, indent=1) + "\n")


def _ranges(seeds: list[int]) -> list[list[int]]:
    """[[first, last], ...] runs of consecutive seeds."""
    out: list[list[int]] = []
    for s in sorted(seeds):
        if out and s == out[-1][1] + 1:
            out[-1][1] = s
        else:
            out.append([s, s])
    return out


def plot_curve(path: Path, histories: list[dict[str, list[float]]], labels: list[str]) -> None:
    """Training and validation loss per epoch, one segment per training round."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    start = 0
    for i, (h, label) in enumerate(zip(histories, labels, strict=True)):
        x = np.arange(start, start + len(h["train"]))
        ax.semilogy(x, h["train"], color="C0", label="train" if i == 0 else None)
        ax.semilogy(x, h["val"], color="C1", label="validation" if i == 0 else None)
        ax.axvline(start, color="0.8", lw=0.8)
        ax.text(start, max(h["val"]), f" {label}", fontsize=8, va="top")
        start += len(h["train"])
    ax.set_xlabel("epoch (all rounds)")
    ax.set_ylabel("MSE, normalised Δq (Eq. 16)")
    ax.legend()
    ax.set_title("ANN law training (rounds: initial, DAgger)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def dagger(model: Path, patterns: dataset.Patterns, result: TrainResult,
           cfg: TrainConfig | FactorConfig, rounds: int, episodes: int, workers: int,
           progress: bool, val_seeds, family: str = "workspace",
           synthetic: tuple | None = None, ray_address: str | None = None) -> tuple:
    """DAgger rounds from ``model`` (already saved) on ``family``, labelled by the patterns'
    teacher (``Patterns.teacher``, with the patterns' ``true_model``, on their arm): returns
    (patterns, result, history rows, histories)."""
    teacher, true_model = patterns.teacher, patterns.meta.get("true_model", False)
    robot, target = patterns.meta.get("robot", "puma560"), patterns.meta.get("target_name", "box")
    rows = [{"round": 0, "patterns": int(len(patterns.X)),
             **closed_loop(model, val_seeds, workers, progress, family=family,
                           ray_address=ray_address, teacher=teacher, true_model=true_model,
                           robot=robot, target=target)}]
    histories = [result.history]
    for r in range(1, rounds + 1):
        seeds = range(DAGGER_SEED_START + (r - 1) * episodes, DAGGER_SEED_START + r * episodes)
        new, _ = dataset.build(seeds, dataset.Config(model=str(model), teacher=teacher,
                                                     family=family, true_model=true_model,
                                                     robot=robot, target=target),
                               workers, progress, desc=f"DAgger {r}", ray_address=ray_address)
        patterns = patterns + new
        result = train_model(patterns, cfg, progress, result.tensors, synthetic)
        save_model(model, result.tensors, cfg.structure, dataset.FRAME_DT, dataset.GAIN)
        histories.append(result.history)
        rows.append({"round": r, "patterns": int(len(patterns.X)),
                     **closed_loop(model, val_seeds, workers, progress, family=family,
                                   ray_address=ray_address, teacher=teacher,
                                   true_model=true_model, robot=robot, target=target)})
        if progress:
            print(f"DAgger round {r}: {rows[-1]}")
    return patterns, result, rows, histories


def extra_states(cfg: FactorConfig, family: str, workers: int = 2, progress: bool = False,
                 ray_address: str | None = None, robot: str = "puma560", target: str = "box",
                 ) -> tuple[np.ndarray, ...]:
    """The ``factored`` fit's states beyond the patterns of the arm ``robot`` and the
    ``target``, (q, s, Z):
    ``cfg.synthetic`` scenarios of ``family`` (``dataset.synthetic_states``), then
    ``cfg.synthetic_extra``'s (family, scenarios) each from its own seed range
    (5 000 000 + 1 000 000·k),
    ``cfg.per_scenario`` states each; then the states of ``cfg.extra_runs``' (family, episodes)
    Jacobian-law servo runs (``dataset.build``, seeds 4 000 000 + 1 000 000·k: where the servo
    goes, which a segment q0 → q* misses, e.g. a large roll's retreat). An extra family is taken
    only if its camera is ``family``'s (``Family.camera_error``): a network is taught one camera."""
    def same_camera(name: str) -> bool:
        return FAMILIES[name].camera_error == FAMILIES[family].camera_error

    parts = [(family, cfg.synthetic), *cfg.synthetic_extra]
    states = [dataset.synthetic_states(range(dataset.SYNTHETIC_SEED_START + k * 1_000_000,
                                             dataset.SYNTHETIC_SEED_START + k * 1_000_000 + n),
                                       name, cfg.per_scenario, robot=robot, target=target)
              for k, (name, n) in enumerate(parts) if n and same_camera(name)]
    for k, (name, n) in enumerate(cfg.extra_runs):
        if n and same_camera(name):
            start = RUNS_SEED_START + k * 1_000_000
            runs, _ = dataset.build(range(start, start + n),
                                    dataset.Config(family=name, robot=robot, target=target),
                                    workers, progress, desc=f"runs ({name})",
                                    ray_address=ray_address)
            states.append((runs.X[:, layout(joints_of(runs.X.shape[1])).q], runs.X[:, S_SLICE],
                           runs.Z))
    return tuple(np.vstack(a) for a in zip(*states, strict=True))


def regenerate(out: Path, episodes: int = 1000, rounds: int = 2, dagger_episodes: int = 200,
               val_starts: int = 100, cfg: TrainConfig | FactorConfig = FactorConfig(),
               workers: int = 2, progress: bool = True, patterns_out: Path | None = None,
               family: str = "workspace", ray_address: str | None = None,
               teacher: str = "jacobian", true_model: bool = False,
               robot: str = "puma560", target: str = "box") -> dict:
    """The shipped model from nothing on ``family``'s scenarios of the arm ``robot``
    (``scenarios.ROBOT_NAMES``) and the ``target`` (``targets.named``), taught by ``teacher``
    (``dataset.TEACHERS``; with ``true_model`` as it knows the family's true camera and mount,
    ``dataset.law_models``): patterns (and, ``factored``,
    synthetic states), training, DAgger; writes ``out/ann.*`` (and the aggregated patterns to
    ``patterns_out`` if given). ``ray_address``: the episodes run as Ray tasks
    (``dataset.collect``; the same patterns, so the same model)."""
    if teacher != "jacobian" and cfg.structure == "factored":
        raise ValueError(f"--teacher {teacher}: the factored network's factors are the Jacobian "
                         "law's (A = J_θ⁻¹, B = −λ·dt·L⁺, factors.py); give --structure gain or "
                         "direct")
    t0, version = time.perf_counter(), dataset.code_version()
    out.mkdir(parents=True, exist_ok=True)
    model = out / "ann.safetensors"
    seeds = range(dataset.SEED_START, dataset.SEED_START + episodes)
    patterns, _ = dataset.build(seeds, dataset.Config(family=family, teacher=teacher,
                                                      true_model=true_model, robot=robot,
                                                      target=target),
                                workers, progress, ray_address=ray_address)
    synthetic = extra_states(cfg, family, workers, progress, ray_address, robot, target) \
        if cfg.structure == "factored" else None
    result = train_model(patterns, cfg, progress, synthetic=synthetic)
    save_model(model, result.tensors, cfg.structure, dataset.FRAME_DT, dataset.GAIN)
    val_seeds = range(VALIDATION_SEED_START, VALIDATION_SEED_START + val_starts)
    patterns, result, rows, hists = dagger(model, patterns, result, cfg, rounds, dagger_episodes,
                                           workers, progress, val_seeds, family, synthetic,
                                           ray_address)
    plot_curve(out / "training_curve.png", hists, ["initial"] + [f"DAgger {r}" for r in
                                                                 range(1, rounds + 1)])
    extra = {"fits": [{"name": name, "val_loss_start": h["val_init"][0],
                       "val_loss_best": min(h["val"]), "epochs_run": len(h["val"])}
                      for name, h in zip(["initial"] + [f"DAgger {r}" for r in
                                                        range(1, rounds + 1)], hists, strict=True)],
             "dagger": {"rounds": rows, "episodes_per_round": dagger_episodes,
                        "validation_seeds": [val_seeds.start, val_seeds.stop - 1]},
             "regenerate": {"episodes": episodes, "workers": workers, "family": family,
                            "teacher": teacher, "true_model": true_model, "robot": robot,
                            "target": target,
                            "seconds": round(time.perf_counter() - t0, 1)}}
    write_card(model, result, cfg, patterns, extra, version)
    if patterns_out is not None:
        patterns.save(patterns_out)
    return extra


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Train the ANN law (paper Eq. 15-16), with DAgger.")
    p.add_argument("--data", type=Path, help="pattern file from annvs-dataset")
    p.add_argument("--out", type=Path, default=Path("runs/ann.safetensors"), help="model file")
    p.add_argument("--regenerate", type=Path, metavar="DIR",
                   help="build the shipped model from scratch into DIR (patterns, train, DAgger)")
    p.add_argument("--episodes", type=int, default=1000, help="--regenerate: initial episodes")
    p.add_argument("--dagger-rounds", type=int, default=2, help="DAgger rounds")
    p.add_argument("--dagger-episodes", type=int, default=200, help="ANN episodes per round")
    p.add_argument("--save-patterns", type=Path, default=None,
                   help="--regenerate: also write the aggregated patterns here (.npz)")
    p.add_argument("--structure", default="factored", choices=list(STRUCTURES),
                   help="network structure (ann.py); default factored")
    p.add_argument("--robot", default="puma560", choices=ROBOT_NAMES,
                   help="--regenerate: the arm (scenarios.ROBOT_NAMES); with --data the "
                        "patterns' own")
    p.add_argument("--target", default="box",
                   help=f"--regenerate: what the camera sees, {', '.join(targets.TARGET_NAMES)} "
                        "or a target .yaml file (targets.named; the network learns its "
                        "features); with --data the patterns' own")
    p.add_argument("--family", default="workspace", choices=list(FAMILIES),
                   help="scenario family of the servo runs (scenarios.FAMILIES)")
    p.add_argument("--teacher", default="jacobian", choices=list(dataset.TEACHERS),
                   help="--regenerate: the law that labels the patterns (annvs-dataset "
                        "--teacher); with --data the patterns' own")
    p.add_argument("--true-camera", action="store_true",
                   help="--regenerate: the teacher labels with the family's true camera and "
                        "mount (scenarios.CameraError), as data of that camera would")
    p.add_argument("--hidden", type=int, nargs=2, default=None,
                   help="hidden layer sizes (default: 128 128 factored, 64 64 otherwise)")
    p.add_argument("--epochs", type=int, default=None, help="training epochs")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--ray-address", metavar="ADDR", default=None,
                   help="--regenerate: the episodes as Ray tasks (as annvs-dataset --ray-address)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    for name in ("episodes", "dagger_episodes", "epochs", "workers"):
        if getattr(a, name) is not None and getattr(a, name) < 1:
            p.error(f"--{name.replace('_', '-')} {getattr(a, name)}: expected >= 1")
    if a.dagger_rounds < 0 or a.seed < 0 or min(a.hidden or [1]) < 1:
        p.error("--dagger-rounds and --seed must be >= 0, --hidden sizes >= 1")
    if why := dataset.writable(a.out):
        p.error(f"--out {a.out}: {why}")
    if a.ray_address is not None and (why := ray_cluster.address_error(a.ray_address)):
        p.error(f"--ray-address {a.ray_address}: {why}")
    if a.true_camera and not (a.regenerate and FAMILIES[a.family].camera_error != CameraError()):
        p.error(f"--true-camera: only with --regenerate and a family whose camera differs from "
                f"the nominal one (miscalibrated), not {a.family!r}")
    if why := _robot_problem(a):
        p.error(why)
    if a.ray_address is not None and not a.regenerate:
        p.error("--ray-address: only with --regenerate")
    try:
        return _run(p, a)
    except (OSError, ValueError) as err:  # an unreadable pattern file, say
        print(f"error: {err}", file=sys.stderr)
        return 1


def _robot_problem(a: argparse.Namespace) -> str:
    """The error line of ``--robot`` with ``--family`` and ``--structure`` ('' if none)."""
    if why := family_refusal([a.family], a.robot):
        return f"--family: {why}"
    try:
        if why := law_refusal("ann", targets.named(a.target).points()):
            return f"--target {a.target}: {why}"
    except ValueError as err:
        return f"--target: {err}"
    if (n := robot_named(a.robot).n) != N_JOINTS and a.structure != "factored":
        return (f"--robot {a.robot}: {n} joints; the {a.structure} network's inputs are laid "
                f"out for {N_JOINTS} (the factored network takes any arm)")
    return ""


def _run(p: argparse.ArgumentParser, a: argparse.Namespace) -> int:
    base = FactorConfig() if a.structure == "factored" else TrainConfig(structure=a.structure)
    cfg = replace(base, hidden=tuple(a.hidden or base.hidden), epochs=a.epochs or base.epochs,
                  seed=a.seed)
    progress = not a.no_progress
    if a.regenerate:
        with (ray_cluster.session(a.ray_address, a.workers) if a.ray_address
              else contextlib.nullcontext()):  # one Ray session for all the collect calls
            extra = regenerate(a.regenerate, a.episodes, a.dagger_rounds, a.dagger_episodes,
                               cfg=cfg, workers=a.workers, progress=progress,
                               patterns_out=a.save_patterns, family=a.family,
                               ray_address=a.ray_address, teacher=a.teacher,
                               true_model=a.true_camera, robot=a.robot, target=a.target)
        print(json.dumps(extra, indent=1))
        return 0
    if a.data is None:
        p.error("give --data PATTERNS.npz or --regenerate DIR")
    patterns, version = dataset.load(a.data), dataset.code_version()
    synthetic = extra_states(cfg, a.family, a.workers, progress,
                             robot=patterns.meta.get("robot", "puma560"),
                             target=patterns.meta.get("target_name", "box")) \
        if cfg.structure == "factored" else None
    result = train_model(patterns, cfg, progress, synthetic=synthetic)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    save_model(a.out, result.tensors, cfg.structure, dataset.FRAME_DT, dataset.GAIN)
    extra = {}
    if a.dagger_rounds > 0:
        val = range(VALIDATION_SEED_START, VALIDATION_SEED_START + 100)
        patterns, result, rows, hists = dagger(a.out, patterns, result, cfg, a.dagger_rounds,
                                               a.dagger_episodes, a.workers, progress, val,
                                               a.family, synthetic)
        extra = {"dagger": {"rounds": rows}}
    else:
        hists = [result.history]
    plot_curve(a.out.with_name(a.out.stem + "_curve.png"), hists,
               ["initial"] + [f"DAgger {r}" for r in range(1, len(hists))])
    write_card(a.out, result, cfg, patterns, extra, version)
    print(f"{a.out}: val loss {result.history['val'][result.best_epoch]:.3e} "
          f"(epoch {result.best_epoch}), {result.seconds:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
