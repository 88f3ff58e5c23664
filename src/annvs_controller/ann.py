"""The ANN law (paper Sec. 4, Eq. 15): a four-layer MLP maps features and joint state to Δq_k.

Network input (paper Eq. 15 and one block beyond it, ``N_INPUTS`` = 60, in this order): the
stacked features ``s_k = [u1, v1, ..., u8, v8]`` (16, px), the feature error ``e_k = s_k - s*``
(16, px), the joint positions ``q_k`` (6, rad), the previous joint change
``Δq_{k-1} = q_k - q_{k-1}`` (6, rad) and the servo's target-motion term ``∂ê/∂t`` (16, px/s;
``annvs_controller.tracking``, zero for a static target), so that the network can track a
moving target as the compensated Jacobian law does.
Output: the Jacobian law's joint change over one visual sample, ``Δq_k = q̇_k · dt`` (6, rad), before
saturation (saturation and joint margins stay explicit, outside the network, in both laws).

Layers: input, two tanh hidden layers, linear output (four layers). Three output structures:

- ``direct`` (paper Eq. 15): ``Δq = N(x)``;
- ``gain`` (beyond the paper): the output layer holds a 6x16 matrix ``M(x)`` and
  ``Δq = M(x)·(e + ∂ê/∂t / λ)`` (``augmented_error``, λ the teacher's gain, kept in the model
  file): the network stands in for the time-varying ``λ·dt·J_θ⁻¹·L⁺`` of Eq. 12, which the
  compensated law applies to exactly that vector, so that Δq is exactly zero at e = 0 for a
  static target, the loop has its equilibrium exactly at the goal, and the feed-forward is as
  accurate as the gain;
- ``factored`` (beyond the paper, the shipped one): two such networks, one per inverse of
  Eq. 12, ``Δq = A(q)·B(s)·(e + ∂ê/∂t / λ)``: ``A`` (6x6) stands in for the robot's
  ``J_θ(θ)⁻¹`` (damped as the Jacobian law's DLS) from ``joint_features(q)`` = sin, cos of
  q2..q6 (the camera-frame Jacobian does not depend on q1), ``B`` (6x16) for ``-λ·dt·L⁺`` of
  Eq. 4 from the features s alone (the depths are implicit in s: the target's shape is known).
  Each factor is a function of 5 or 6 degrees of freedom instead of their product's 11, and
  has an exact target that needs no servo run (``train.factor_targets``), so that it can be
  trained on the states of every scenario in the workspace distribution.

Model file: safetensors (no pickle), tensors ``W1 b1 W2 b2 W3 b3`` (torch ``nn.Linear`` layout,
W of shape (out, in)) and ``x_mean x_std x_min x_max y_mean y_std`` (``factored``: per factor
``a.*`` and ``b.*``, the weights, ``in_mean in_std`` and ``out_scale``, then ``x_min x_max`` of
the 60 inputs, ``FACTORED_TENSORS``); the safetensors metadata
holds ``structure``, ``frame_dt`` and ``gain`` (the teacher's λ). A JSON model card sits beside
it (``<stem>.json``).

Inference is numpy (normalisation folded into the first and last layers at load time), and the
``factored`` network's whole step is compiled (``kernels.factored_step``, numba): this module
never imports torch except in ``torch_mlp``, the training network.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from operator import le, mul
from pathlib import Path

import numpy as np
import pinocchio as pin

from annvs_controller import kernels
from annvs_controller.kernels import contiguous
from annvs_controller.laws import JacobianLaw, Law, Observation, saturate
from annvs_msgs_py.defaults import JOINT_MARGIN, MAX_JOINT_VELOCITY
from annvs_msgs_py.topics import CAMERA_FRAME, N_POINTS

N_FEATURES = 2 * N_POINTS
N_INPUTS = 3 * N_FEATURES + 12
N_OUTPUTS = 6
STRUCTURES = ("direct", "gain", "factored")
INPUT_NAMES = tuple(
    [f"{c}{i}" for i in range(1, N_POINTS + 1) for c in "uv"]
    + [f"e_{c}{i}" for i in range(1, N_POINTS + 1) for c in "uv"]
    + [f"q{i}" for i in range(1, 7)] + [f"dq_prev{i}" for i in range(1, 7)]
    + [f"edot_{c}{i}" for i in range(1, N_POINTS + 1) for c in "uv"])
E_SLICE = slice(N_FEATURES, 2 * N_FEATURES)
EDOT_SLICE = slice(2 * N_FEATURES + 12, N_INPUTS)
TENSORS = ("W1", "b1", "W2", "b2", "W3", "b3", "x_mean", "x_std", "x_min", "x_max",
           "y_mean", "y_std")
FACTOR_TENSORS = ("W1", "b1", "W2", "b2", "W3", "b3", "in_mean", "in_std", "out_scale")
FACTORED_TENSORS = tuple(f"{f}.{k}" for f in "ab" for k in FACTOR_TENSORS) + ("x_min", "x_max")
FACTOR_SHAPES = {"a": (10, 36), "b": (N_FEATURES, N_OUTPUTS * N_FEATURES)}
"""Inputs and outputs of the factors: A from ``joint_features`` (10) to 6x6, B from s to 6x16."""
SHIPPED_MODEL = Path(__file__).resolve().parents[2] / "models" / "ann.safetensors"
"""The trained model shipped with the repository (``make model`` regenerates it)."""
RANGE_MARGIN = 0.25
"""An input is far outside the training range when it leaves [min, max] of the training set by
more than this fraction of the range (max - min) on either side."""
MAX_REFINE = 3  # ANNLaw.refine: at most this many corrections


def pattern_input(uv: np.ndarray, uv_star: np.ndarray, q: np.ndarray,
                  dq_prev: np.ndarray, e_dot: np.ndarray | None = None) -> np.ndarray:
    """Eq. 15 input x_k = [s_k, s_k - s*, q_k, Δq_{k-1}] and ∂ê/∂t (60,): px, px, rad, rad, px/s.

    ``uv``/``uv_star`` are 2x8 (or K x 2 x 8 for a batch, then q, dq_prev, e_dot are K x 6,
    K x 6, K x 16); ``e_dot`` None is zeros (no target-motion term)."""
    uv, uv_star = np.asarray(uv, float), np.asarray(uv_star, float)
    if uv.ndim == 2:
        s = uv.T.ravel()
        return np.concatenate((s, s - uv_star.T.ravel(), q, dq_prev,
                               np.zeros(N_FEATURES) if e_dot is None else e_dot))
    s = uv.transpose(0, 2, 1).reshape(len(uv), -1)
    return np.hstack((s, s - uv_star.T.ravel(), q, dq_prev,
                      np.zeros((len(uv), N_FEATURES)) if e_dot is None else e_dot))


def joint_features(q: np.ndarray) -> np.ndarray:
    """Input of the ``factored`` A network: [sin q2..q6, cos q2..q6] (10,) or (K, 10) of joint
    angles q (6,) or (K, 6), rad."""
    q = np.asarray(q, float)[..., 1:]
    return np.concatenate((np.sin(q), np.cos(q)), axis=-1)


def torch_mlp(n_in: int, hidden: tuple[int, int], n_out: int):
    """The training network (torch): Linear-tanh-Linear-tanh-Linear, the four layers of Eq. 15."""
    from torch import nn

    return nn.Sequential(nn.Linear(n_in, hidden[0]), nn.Tanh(), nn.Linear(hidden[0], hidden[1]),
                         nn.Tanh(), nn.Linear(hidden[1], n_out))


def output_size(structure: str) -> int:
    """Network output width: 6 (``direct``) or 6x16 (``gain``; ``factored``: its B factor)."""
    if structure not in STRUCTURES:
        raise ValueError(f"structure {structure!r}: expected one of {STRUCTURES}")
    return N_OUTPUTS if structure == "direct" else N_OUTPUTS * N_FEATURES


def augmented_error(x: np.ndarray, gain: float) -> np.ndarray:
    """e + ∂ê/∂t / λ (px) of inputs x (60,) or (K, 60): what the compensated Jacobian law
    (Eq. 12 with the target-motion term) and the ``gain`` network multiply."""
    return x[..., E_SLICE] + x[..., EDOT_SLICE] / gain


def model_residual(dq: np.ndarray, L: np.ndarray, J: np.ndarray, z: np.ndarray,
                   lam_dt: float) -> np.ndarray:
    """Eq. 2 (ṡ = L·J_θ·θ̇) as a check of a joint change: w = z + L·J_θ·Δq / (λ·dt) (16,), px.

    The law asks for the feature change -λ·dt·z over one visual sample (Eq. 12 with Eq. 4,
    z = e + ∂ê/∂t/λ, px); Δq (6, rad) makes L·J_θ·Δq, with L (16x6) Eq. 14 at the current
    features and depths (px per unit camera twist) and J_θ (6x6) the camera-frame Jacobian
    (twist per rad). w is the part left undone, in the units of z, so that the network's own
    matrix corrects it: Δq + M(x)·w. If M = -λ·dt·(I + E)·(L·J_θ)⁺, the relative error E of
    Δq becomes -E² (a Newton–Schulz step towards (L·J_θ)⁺; nothing is inverted), and E^(k+1)
    after k such corrections.
    """
    return z + (L @ (J @ dq)) / lam_dt


def save_model(path: str | Path, tensors: dict[str, np.ndarray], structure: str,
               frame_dt: float, gain: float) -> None:
    """Write the weights and normalisation (``TENSORS``) as safetensors."""
    from safetensors.numpy import save_file

    missing = set(FACTORED_TENSORS if structure == "factored" else TENSORS) - set(tensors)
    if missing:
        raise ValueError(f"save_model: missing tensors {sorted(missing)}")
    output_size(structure)
    names = FACTORED_TENSORS if structure == "factored" else TENSORS
    save_file({k: np.ascontiguousarray(tensors[k], dtype=np.float64) for k in names},
              str(path), metadata={"structure": structure, "frame_dt": repr(float(frame_dt)),
                                   "gain": repr(float(gain)),
                                   "format": "annvs-mlp-2"})


@dataclass
class MLP:
    """Numpy inference of the saved network: ``MLP.load(path)``, ``mlp(x)`` -> Δq (rad)."""

    tensors: dict[str, np.ndarray]
    structure: str
    frame_dt: float
    gain: float
    path: str = ""

    def __post_init__(self):
        if self.structure == "factored":
            self._fold_factors()
            return
        t = self.tensors
        hidden = t["W1"].shape[0]
        shapes = {"W1": (hidden, N_INPUTS), "b1": (hidden,), "W2": (t["W2"].shape[0], hidden),
                  "b2": (t["W2"].shape[0],), "W3": (output_size(self.structure), t["W2"].shape[0]),
                  "b3": (output_size(self.structure),)}
        shapes.update({k: (N_INPUTS,) for k in ("x_mean", "x_std", "x_min", "x_max")})
        shapes.update({k: (N_OUTPUTS,) for k in ("y_mean", "y_std")})
        self._check(t, shapes, "", f" (the ANN law takes {N_INPUTS} inputs, Eq. 15)")
        if np.any(t["x_std"] <= 0) or np.any(t["y_std"] <= 0):
            raise ValueError(f"{self.path}: x_std and y_std must be > 0")
        # Fold the normalisation into the first and last layers: x_n = (x - m)/σ_x.
        self._W1 = t["W1"] / t["x_std"]
        self._b1 = t["b1"] - self._W1 @ t["x_mean"]
        self._W2, self._b2 = t["W2"], t["b2"]
        if self.structure == "direct":  # Δq = μ_y + σ_y ⊙ N(x_n)
            self._W3 = t["W3"] * t["y_std"][:, None]
            self._b3 = t["b3"] * t["y_std"] + t["y_mean"]
        else:  # Δq = diag(σ_y) M(x_n) diag(1/σ_e) z, z = augmented_error(x)
            H = self._W2.shape[0]
            scale = (t["y_std"][:, None] / t["x_std"][E_SLICE])[..., None]
            self._W3 = (t["W3"].reshape(N_OUTPUTS, N_FEATURES, H) * scale).reshape(-1, H)
            self._b3 = (t["b3"].reshape(N_OUTPUTS, N_FEATURES) * scale[..., 0]).ravel()
        self._range()

    def _check(self, tensors: dict, shapes: dict, prefix: str, hint: str = "") -> None:
        """ValueError naming the file and tensor ``prefix + k`` unless every tensor has its shape
        and is finite."""
        for k, shape in shapes.items():
            if tensors[k].shape != shape:
                raise ValueError(f"{self.path}: tensor {prefix}{k} has shape {tensors[k].shape}, "
                                 f"expected {shape}{hint}")
            if not np.all(np.isfinite(tensors[k])):
                raise ValueError(f"{self.path}: tensor {prefix}{k} is not finite")

    def _range(self) -> None:
        t = self.tensors
        span = t["x_max"] - t["x_min"]
        self.lo = t["x_min"] - RANGE_MARGIN * span
        self.hi = t["x_max"] + RANGE_MARGIN * span
        self._mid, self._half = (self.lo + self.hi) / 2, (self.hi - self.lo) / 2

    def _fold_factors(self) -> None:
        """Check the ``factored`` tensors and fold each factor's normalisation into its first and
        last layers: ``self.factors`` = {"a": (W1, b1, W2, b2, W3, b3), "b": (...)}."""
        t = self.tensors
        self.factors = {}
        for f, (n_in, n_out) in FACTOR_SHAPES.items():
            g = {k: t[f"{f}.{k}"] for k in FACTOR_TENSORS}
            h1, h2 = g["W1"].shape[0], g["W2"].shape[0]
            shapes = {"W1": (h1, n_in), "b1": (h1,), "W2": (h2, h1), "b2": (h2,),
                      "W3": (n_out, h2), "b3": (n_out,), "in_mean": (n_in,), "in_std": (n_in,),
                      "out_scale": (n_out,)}
            self._check(g, shapes, f"{f}.")
            if np.any(g["in_std"] <= 0):
                raise ValueError(f"{self.path}: {f}.in_std must be > 0")
            W1 = g["W1"] / g["in_std"]
            self.factors[f] = (W1, g["b1"] - W1 @ g["in_mean"], g["W2"], g["b2"],
                               g["W3"] * g["out_scale"][:, None], g["b3"] * g["out_scale"])
        for k in ("x_min", "x_max"):
            if t[k].shape != (N_INPUTS,) or not np.all(np.isfinite(t[k])):
                raise ValueError(f"{self.path}: tensor {k} must be {N_INPUTS} finite values")
        self._range()

    def factor(self, name: str, inputs: np.ndarray) -> np.ndarray:
        """Output of factor ``name`` ("a": A (6x6) of ``joint_features``; "b": B (6x16) of s) for
        one input (flat) or a batch (K, n)."""
        W1, b1, W2, b2, W3, b3 = self.factors[name]
        if inputs.ndim == 1:
            return W3 @ np.tanh(W2 @ np.tanh(W1 @ inputs + b1) + b2) + b3
        h = np.tanh(inputs @ W1.T + b1)
        return np.tanh(h @ W2.T + b2) @ W3.T + b3

    @classmethod
    def load(cls, path: str | Path) -> MLP:
        """Read a model file; FileNotFoundError / ValueError naming ``path`` when it is unusable."""
        from safetensors import SafetensorError
        from safetensors.numpy import safe_open

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"ANN model file {path}: no such file")
        try:
            with safe_open(str(path), framework="numpy") as f:
                meta = f.metadata() or {}
                tensors = {k: f.get_tensor(k).astype(np.float64) for k in f.keys()}  # noqa: SIM118
        except (SafetensorError, OSError, ValueError) as exc:
            raise ValueError(f"ANN model file {path}: not a readable safetensors file ({exc})") \
                from exc
        names = FACTORED_TENSORS if meta.get("structure") == "factored" else TENSORS
        missing = [k for k in names if k not in tensors]
        if missing or not {"structure", "frame_dt", "gain"} <= set(meta):
            raise ValueError(f"ANN model file {path}: missing {missing or 'metadata'}")
        try:
            frame_dt, gain = float(meta["frame_dt"]), float(meta["gain"])
        except ValueError as exc:
            raise ValueError(f"ANN model file {path}: bad frame_dt {meta['frame_dt']!r} or gain "
                             f"{meta['gain']!r}") from exc
        if meta["structure"] not in STRUCTURES or not (frame_dt > 0 and 0 < gain < np.inf):
            raise ValueError(f"ANN model file {path}: bad structure {meta['structure']!r}, "
                             f"frame_dt {frame_dt} or gain {gain}")
        return cls(tensors, meta["structure"], frame_dt, gain, str(path))

    def apply(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """M(x)·w (6,) of the ``gain`` and ``factored`` networks for one input x (60,) and any
        16-vector w (px): the network's matrix, which ``__call__`` applies to
        ``augmented_error(x)``, applied to w (``factored``: A(q)·(B(s)·w))."""
        if self.structure == "factored":
            A = self.factor("a", joint_features(x[32:38])).reshape(6, 6)
            B = self.factor("b", x[:N_FEATURES]).reshape(N_OUTPUTS, N_FEATURES)
            return A @ (B @ w)
        if self.structure != "gain":
            raise ValueError(f"{self.path}: the {self.structure!r} network has no matrix M(x)")
        h = np.tanh(self._W1 @ x + self._b1)
        h = np.tanh(self._W2 @ h + self._b2)
        return (self._W3 @ h + self._b3).reshape(N_OUTPUTS, N_FEATURES) @ w

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Δq (6,) rad for one input x (60,), or (K, 6) for a batch (K, 60)."""
        if self.structure == "factored" and x.ndim == 1:  # Δq = A(q)·B(s)·augmented_error(x)
            return self.apply(x, augmented_error(x, self.gain))
        if self.structure == "factored":
            A = self.factor("a", joint_features(x[..., 32:38]))
            B = self.factor("b", x[..., :N_FEATURES])
            Bz = np.einsum("...ij,...j->...i", B.reshape(*B.shape[:-1], N_OUTPUTS, N_FEATURES),
                           augmented_error(x, self.gain))
            return np.einsum("...ij,...j->...i", A.reshape(*A.shape[:-1], 6, 6), Bz)
        h = np.tanh(self._W1 @ x.T + (self._b1 if x.ndim == 1 else self._b1[:, None]))
        h = np.tanh(self._W2 @ h + (self._b2 if x.ndim == 1 else self._b2[:, None]))
        y = self._W3 @ h + (self._b3 if x.ndim == 1 else self._b3[:, None])
        if self.structure == "direct":
            return y.T
        z = augmented_error(x, self.gain)
        if x.ndim == 1:
            return y.reshape(N_OUTPUTS, N_FEATURES) @ z
        return np.einsum("ijk,kj->ki", y.reshape(N_OUTPUTS, N_FEATURES, -1), z)

    def in_range(self, x: np.ndarray) -> bool:
        """True if every input is finite and within the training range (``RANGE_MARGIN``)."""
        # NaN compares False; count_nonzero is ~1 µs cheaper than .all() on 44 values
        return bool(np.count_nonzero(np.abs(x - self._mid) <= self._half) == x.size)

    def out_of_range(self, x: np.ndarray) -> int:
        """Index of the first input far outside the training range (``RANGE_MARGIN``), or -1."""
        bad = (x < self.lo) | (x > self.hi)
        return int(bad.argmax()) if bad.any() else -1


@dataclass
class ANNLaw:
    """Paper Eq. 15 in the loop: q̇ = sat(limit(MLP(x_k) / dt_train)), without torch.

    The network's Δq is a joint change over its training frame period ``mlp.frame_dt``, so the
    command is q̇ = Δq / frame_dt whatever the actual frame rate. The command then gets the same
    joint margins and whole-vector saturation as the Jacobian law (never beyond
    ``max_joint_velocity``). Bad input: a non-finite input makes the arm hold
    (q̇ = 0, ``source`` "hold"); an input far outside the training range (``RANGE_MARGIN``) hands
    the step to ``fallback`` (``source`` "fallback", its command saturated likewise) or, without
    one, holds. ``info["reason"]`` says why. Joint margins and saturation are
    ``laws.limit_margin`` and ``laws.saturate`` (whole vector scaled), inlined for speed.
    ``refine`` > 0 (``gain`` and ``factored`` networks, needs ``camera``) corrects the network's
    Δq that many times against the forward model, Δq += M(x)·``model_residual`` (L from the
    observed features and depths, J_θ from the robot): k steps leave ε^(k+1) of the network's
    relative error ε (a Richardson iteration preconditioned by the network).
    """

    mlp: MLP
    robot: object
    camera: object = None
    fallback: Law | None = None
    max_joint_velocity: float | np.ndarray = MAX_JOINT_VELOCITY
    joint_margin: float = JOINT_MARGIN
    refine: int = 0
    name: str = "ann"
    info: dict[str, float | str] = field(default_factory=dict)

    def __post_init__(self):
        self.qd_max = np.broadcast_to(np.asarray(self.max_joint_velocity, dtype=float), (6,))
        if not np.all(self.qd_max > 0):
            raise ValueError(f"max_joint_velocity {self.max_joint_velocity}: must be > 0")
        self._lo = self.robot.qlim[0] + self.joint_margin
        self._hi = self.robot.qlim[1] - self.joint_margin
        self._rate = 1.0 / self.mlp.frame_dt
        self._inv_qd_max = 1.0 / self.qd_max
        # The fused step: MLP.__call__'s chain on preallocated buffers, limits on Python floats;
        # the factored network's step compiled (kernels.factored_step).
        m = self.mlp
        self._x = np.zeros(N_INPUTS)
        self._s = self._x[:N_FEATURES].reshape(N_POINTS, 2)
        self._e2 = self._x[N_FEATURES:2 * N_FEATURES].reshape(N_POINTS, 2)
        self._e = self._x[E_SLICE]
        self._edot, self._z = self._x[EDOT_SLICE], np.zeros(N_FEATURES)
        self._factored = m.structure == "factored"
        if not self._factored:
            self._h1, self._h2 = np.zeros(m._W1.shape[0]), np.zeros(m._W2.shape[0])
            self._y = np.zeros(m._W3.shape[0])
            self._M = self._y.reshape(N_OUTPUTS, N_FEATURES) if m.structure == "gain" else None
        else:  # the factors' layers (W stored inputs x outputs) for kernels.mlp
            self._net, self._shapes = kernels.pack([w.T if w.ndim == 2 else w
                                                    for f in "ab" for w in m.factors[f]])
            self._bounds = np.array([m._mid, m._half])
            self._limits = np.array([self._lo, self._hi, self.qd_max])
            self._none, self._no_J = np.zeros(0), np.zeros((6, 6))
        self._lo_l, self._hi_l = self._lo.tolist(), self._hi.tolist()
        self._inv_qd_max_l = self._inv_qd_max.tolist()
        if not (isinstance(self.refine, int) and 0 <= self.refine <= MAX_REFINE):
            raise ValueError(f"refine {self.refine!r}: expected an integer 0..{MAX_REFINE}")
        if self.refine and (m.structure == "direct" or self.camera is None):
            raise ValueError(f"refine {self.refine}: needs a camera and a gain or factored "
                             f"network (this one is {m.structure!r})")
        if self.refine:
            self._forward = JacobianLaw(self.robot, self.camera)  # its fused Eq. 14 and J_θ
        self._C = self._forward._C if self.refine else np.zeros((14, 14))

    @classmethod
    def load(cls, path: str | Path, robot, camera=None, fallback: Law | None = None,
             **kwargs) -> ANNLaw:
        """The law from a model file (FileNotFoundError / ValueError naming the path)."""
        return cls(MLP.load(path), robot, camera, fallback, **kwargs)

    def step(self, obs: Observation) -> np.ndarray:
        """Eq. 15 in the loop, fused: ``pattern_input`` then ``MLP.__call__`` and
        ``laws.limit_margin`` / ``laws.saturate`` as ``reference_step``: for the ``factored``
        network compiled (``kernels.factored_step``, equal to rounding), for the others the same
        numpy operations on reused buffers (bit-identical)."""
        if self._factored:
            return self._compiled(obs)
        m, x = self.mlp, self._x
        np.copyto(self._s, obs.uv.T)  # x = [s, s - s*, q, Δq_{k-1}, ∂ê/∂t] (pattern_input)
        np.subtract(self._s, obs.uv_star.T, out=self._e2)
        x[32:38], x[38:44] = obs.q, obs.dq_prev
        if obs.e_dot is None:
            self._edot[:] = 0.0
        else:
            self._edot[:] = obs.e_dot
        e = self._e
        e_norm = math.sqrt(e @ e)
        if np.count_nonzero(np.abs(x - m._mid) <= m._half) != N_INPUTS:  # not MLP.in_range
            return self._outside(x, e_norm, obs)
        lam = self._gain(obs)
        g = lam / m.gain
        # Finite and bounded inputs, finite weights and tanh: the output is finite.
        dq = self._single(x, lam)
        if g != 1.0:
            dq = dq * g
        if self.refine:
            dq = self._refined(dq, obs, lam, g)
        qd = dq * self._rate
        q = obs.q.tolist()
        if not (all(map(le, self._lo_l, q)) and all(map(le, q, self._hi_l))):  # near a limit
            for i, (lo, hi, q_i, d) in enumerate(zip(self._lo_l, self._hi_l, q, qd.tolist(),
                                                     strict=True)):
                if (q_i < lo and d < 0) or (q_i > hi and d > 0):  # laws.limit_margin
                    qd[i] = 0.0
        self.info = {"error_px": e_norm, "source": "ann", "reason": ""}
        ratio = max(map(mul, map(abs, qd.tolist()), self._inv_qd_max_l))
        return qd / ratio if ratio > 1.0 else qd

    def _gain(self, obs: Observation) -> float:
        """λ of this step: the network's own, or the observation's (``Observation.gain``), which
        a ``gain`` or ``factored`` network meets exactly: its M(x) is -λ·dt·J_θ⁻¹L⁺ at its own
        λ, so at λ' the joint change is (λ'/λ)·M(x)·(e + ∂ê/∂t/λ'). A ``direct`` network has no
        such form: ValueError."""
        if obs.gain is None or obs.gain == self.mlp.gain:
            return self.mlp.gain
        if self.mlp.structure == "direct":
            raise ValueError(f"a direct network runs at its trained gain {self.mlp.gain:g}, "
                             f"not {obs.gain:g}")
        return obs.gain

    def _single(self, x: np.ndarray, lam: float) -> np.ndarray:
        """Δq of the ``direct`` network, M(x)·(e + ∂ê/∂t/``lam``) of the ``gain`` one:
        ``MLP.__call__`` on the buffers (``step`` scales M to ``lam``)."""
        m, h1, h2, y = self.mlp, self._h1, self._h2, self._y
        np.matmul(m._W1, x, out=h1)
        h1 += m._b1
        np.tanh(h1, out=h1)
        np.matmul(m._W2, h1, out=h2)
        h2 += m._b2
        np.tanh(h2, out=h2)
        np.matmul(m._W3, h2, out=y)
        y += m._b3
        if self._M is None:
            return y.copy()
        z = self._z  # Δq = M(x)·augmented_error(x), the same operations
        np.divide(self._edot, lam, out=z)
        np.add(self._e, z, out=z)
        return self._M @ z

    def _compiled(self, obs: Observation) -> np.ndarray:
        """``step`` of the ``factored`` network: one call of ``kernels.factored_step``."""
        m = self.mlp
        lam = self._gain(obs)
        if self.refine:
            f = self._forward
            J = pin.computeFrameJacobian(f._model, f._data, obs.q, f._fid, pin.LOCAL)
        else:
            J = self._no_J
        out = np.empty(7)
        ok = kernels.factored_step(
            contiguous(obs.uv), contiguous(obs.uv_star), obs.depth, obs.q, obs.dq_prev,
            self._none if obs.e_dot is None else obs.e_dot, self._bounds, self._net,
            self._shapes, lam, lam / m.gain, self._rate, self.refine, lam * m.frame_dt, self._C,
            J, self._limits, self._x, out)
        e_norm = out.item(6)
        if not ok:
            return self._outside(self._x, e_norm, obs)
        self.info = {"error_px": e_norm, "source": "ann", "reason": ""}
        return out[:6]

    def _refined(self, dq: np.ndarray, obs: Observation, lam: float, g: float) -> np.ndarray:
        """``refine`` corrections of Δq (``model_residual``) with the buffers' M(x) and z, at
        gain ``lam`` (M scaled by g = ``lam`` / the trained gain)."""
        f = self._forward
        J = pin.computeFrameJacobian(f._model, f._data, obs.q, f._fid, pin.LOCAL)
        L = f.stacked(obs.uv, obs.uv_star, obs.depth)[:, :6]
        lam_dt = lam * self.mlp.frame_dt
        for _ in range(self.refine):
            w = model_residual(dq, L, J, self._z, lam_dt)
            step = self._M @ w
            dq = dq + (step if g == 1.0 else g * step)
        return dq

    def reference_step(self, obs: Observation) -> np.ndarray:
        """Eq. 15 as ``pattern_input``, ``MLP.__call__``, then the limits (``step`` equals it)."""
        x = pattern_input(obs.uv, obs.uv_star, obs.q, obs.dq_prev, obs.e_dot)
        e = x[N_FEATURES:2 * N_FEATURES]
        e_norm = math.sqrt(e @ e)
        if not self.mlp.in_range(x):
            return self._outside(x, e_norm, obs)
        lam = self._gain(obs)
        g = lam / self.mlp.gain
        # Finite and bounded inputs, finite weights and tanh: the output is finite.
        dq = self.mlp(x) if g == 1.0 else g * self.mlp.apply(x, augmented_error(x, lam))
        if self.refine:
            J = self.robot.jacobe(obs.q, frame=CAMERA_FRAME)
            L = self.camera.visjac_p(obs.uv, obs.depth)
            z, lam_dt = augmented_error(x, lam), lam * self.mlp.frame_dt
            for _ in range(self.refine):
                step = self.mlp.apply(x, model_residual(dq, L, J, z, lam_dt))
                dq = dq + (step if g == 1.0 else g * step)
        qd = dq * self._rate
        q = obs.q
        if ((q < self._lo) | (q > self._hi)).any():  # near a joint limit (laws.limit_margin)
            qd[((q < self._lo) & (qd < 0)) | ((q > self._hi) & (qd > 0))] = 0.0
        self.info = {"error_px": e_norm, "source": "ann", "reason": ""}
        ratio = (np.abs(qd) * self._inv_qd_max).max()
        return qd / ratio if ratio > 1.0 else qd

    def _outside(self, x: np.ndarray, e_norm: float, obs: Observation) -> np.ndarray:
        """Inputs outside the training range (or not finite): hold, or the fallback law."""
        if not np.isfinite(x).all():
            return self._hold(e_norm, "non-finite input")
        k = self.mlp.out_of_range(x)
        reason = f"input {INPUT_NAMES[k]} = {x[k]:.4g} outside training range"
        if self.fallback is None:
            return self._hold(e_norm, reason)
        qd = saturate(self.fallback.step(obs), self.qd_max)
        self.info = {**self.fallback.info, "error_px": e_norm, "source": "fallback",
                     "reason": reason}
        return qd

    def _hold(self, e_norm: float, reason: str) -> np.ndarray:
        self.info = {"error_px": e_norm, "source": "hold", "reason": reason}
        return np.zeros(6)

