"""The ANN law (paper Sec. 4, Eq. 15): a four-layer MLP maps features and joint state to Δq_k.

Network input (paper Eq. 15 and one block beyond it, in this order; ``layout(n)`` for an arm of
n joints: 3·16 + 2n, ``N_INPUTS`` = 60 for the PUMA's 6): the stacked features
``s_k = [u1, v1, ..., u8, v8]`` (16, px), the feature error ``e_k = s_k - s*`` (16, px), the
joint positions ``q_k`` (n, rad), the previous joint change ``Δq_{k-1} = q_k - q_{k-1}`` (n, rad)
and the servo's target-motion term ``∂ê/∂t`` (16, px/s; ``annvs_controller.tracking``, zero for a
static target), so that the network can track a moving target as the compensated Jacobian law
does.
Output: the Jacobian law's joint change over one visual sample, ``Δq_k = q̇_k · dt`` (n, rad),
before saturation (saturation and joint margins stay explicit, outside the network, in both
laws). The ``direct`` and ``gain`` networks take 6 joints; the ``factored`` one any n >= 6.

Layers: input, two tanh hidden layers, linear output (four layers). Three output structures:

- ``direct`` (paper Eq. 15): ``Δq = N(x)``;
- ``gain`` (beyond the paper): the output layer holds a 6x16 matrix ``M(x)`` and
  ``Δq = M(x)·(e + ∂ê/∂t / λ)`` (``augmented_error``, λ the teacher's gain, kept in the model
  file): the network stands in for the time-varying ``λ·dt·J_θ⁻¹·L⁺`` of Eq. 12, which the
  compensated law applies to exactly that vector, so that Δq is exactly zero at e = 0 for a
  static target, the loop has its equilibrium exactly at the goal, and the feed-forward is as
  accurate as the gain;
- ``factored`` (beyond the paper, the shipped one): one factor per inverse of Eq. 12,
  ``Δq = A(q)·B(s)·(e + ∂ê/∂t / λ)``. ``B`` (6x16) stands in for ``-λ·dt·L⁺`` of Eq. 4 from
  the features s alone: an MLP as above infers the points' inverse depths ρ̂(s) (8; the depths
  are implicit in s: the target's shape is known), a learned interaction layer makes
  ``L̂(s) = W_L·interaction_features(s, ρ̂)`` (each point's 2x6 block is exactly linear in
  (1, u, v, u², uv, v², ρ, ρu, ρv) for any pinhole camera, Eq. 14; W_L by least squares,
  ``factors.fit_interaction``), and ``B = -λ·dt·(L̂ᵀL̂ + μI)⁻¹L̂ᵀ`` (``B_DAMPING`` μ keeps it
  defined; against L̂'s σ_min² it is rounding). Why the depths and not L⁺ itself: ρ̂ is a
  smoother map with 8 outputs (docs/benchmarks.md compares the two).
  ``A`` (n x 6) = the DLS inverse (the Jacobian law's damping, ``laws.dls_inverse``) of a
  learned camera-frame arm Jacobian ``Ĵ_θ(q) = W·jacobe_features(q)`` (6 x n): a functional-link
  network, one linear layer over the 3^(n-1) products of (1, sin q_i, cos q_i) of q2..qn, in
  which the Jacobian of any revolute arm is exactly linear (each joint's rotation is linear in
  its cosine and sine; the camera-frame Jacobian does not depend on q1), fitted by least
  squares (``factors.fit_jacobe``), which leaves exactly zero weight on the products the chain
  never forms: the step evaluates the others only (81 of 243 for the PUMA, 85 for the UR5,
  192 of 729 for the Panda, 445 for the xArm7). So A is exact to rounding, and the step solves
  a 6x6 system, no 16x6 pseudo-inverse. On a redundant arm (n > 6) the network's twist
  B(s)·z/dt goes through the Jacobian law's joint rules with Ĵ_θ (its least-norm Ĵ⁺, the
  null-space joint-limit task, clamping: ``laws.JacobianLaw.joint_command``), as the
  teacher's twist does with J_θ.
  Each factor is a function of 5 or 6 degrees of freedom instead of their product's 11, and
  has an exact target that needs no servo run (``factors.factor_targets``), so that it can be
  trained on the states of every scenario in the workspace distribution.

Model file: safetensors (no pickle), tensors ``W1 b1 W2 b2 W3 b3`` (torch ``nn.Linear`` layout,
W of shape (out, in)) and ``x_mean x_std x_min x_max y_mean y_std`` (``factored``: ``a.W``
(6n x 3^(n-1): 36 x 243 for 6 joints, whose shape gives the arm's n) and ``a.dls`` (ε, λ_max
of the damping), ``b.L`` (12 x 9, W_L), ``b.*`` ρ̂'s weights, ``in_mean in_std out_mean
out_scale``, then ``x_min x_max`` of the 3·16 + 2n inputs, ``FACTORED_TENSORS``); the safetensors
metadata holds ``structure``, ``frame_dt``, ``gain`` (the teacher's λ) and ``format``
(``FORMAT``). A JSON model card sits beside it (``<stem>.json``).

Inference is numpy (normalisation folded into the first and last layers at load time), and the
``factored`` network's whole step is compiled (``kernels.factored_step``, numba): the runtime
never imports torch (the training network is ``annvs_learning.nets.torch_mlp``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, NamedTuple

import numpy as np

from annvs_controller import kernels
from annvs_controller.kernels import NONE, contiguous
from annvs_controller.laws import (
    LAW_POINTS,
    JacobianLaw,
    Law,
    LawStep,
    ModelFeatureMotion,
    Observation,
    dls_inverse,
    rows_map,
)
from annvs_controller.limits import JointLimits, saturate
from annvs_msgs_py.defaults import JOINT_MARGIN, MAX_JOINT_VELOCITY
from annvs_msgs_py.status import StatusCode
from annvs_msgs_py.topics import CAMERA_FRAME, N_POINTS

N_JOINTS = 6  # the PUMA 560's: the constants below are its layout (``layout`` for n joints)
N_FEATURES = 2 * N_POINTS
STRUCTURES = ("direct", "gain", "factored")


class Layout(NamedTuple):
    """The pattern input of an arm of n joints (Eq. 15 and ∂ê/∂t): ``names`` of its
    ``size`` = 3·16 + 2n inputs, and the slices of its joint blocks ``q`` and ``dq_prev``."""

    names: tuple[str, ...]
    size: int
    q: slice
    dq_prev: slice


def layout(n: int) -> Layout:
    """The ``Layout`` of an arm of ``n`` joints: s, e (16 each, px), q, Δq_{k-1} (n each,
    rad), ∂ê/∂t (16, px/s)."""
    f = [f"{c}{i}" for i in range(1, N_POINTS + 1) for c in "uv"]
    names = (*f, *(f"e_{k}" for k in f), *(f"q{i}" for i in range(1, n + 1)),
             *(f"dq_prev{i}" for i in range(1, n + 1)), *(f"edot_{k}" for k in f))
    return Layout(names, len(names), slice(2 * N_FEATURES, 2 * N_FEATURES + n),
                  slice(2 * N_FEATURES + n, 2 * N_FEATURES + 2 * n))


def joints_of(size: int) -> int:
    """The arm's joint count n of a pattern input of ``size`` = 3·16 + 2n values."""
    return (size - 3 * N_FEATURES) // 2


INPUT_NAMES, N_INPUTS, Q_SLICE, DQ_PREV_SLICE = layout(N_JOINTS)
N_OUTPUTS = N_JOINTS
S_SLICE = slice(0, N_FEATURES)  # the blocks of an input x, in INPUT_NAMES's order
E_SLICE = slice(N_FEATURES, 2 * N_FEATURES)
EDOT_SLICE = slice(-N_FEATURES, None)  # the last block, for any n
TENSORS = ("W1", "b1", "W2", "b2", "W3", "b3", "x_mean", "x_std", "x_min", "x_max",
           "y_mean", "y_std")
FACTOR_TENSORS = ("W1", "b1", "W2", "b2", "W3", "b3", "in_mean", "in_std", "out_mean",
                  "out_scale")
N_INTERACTION_FEATURES = 9
FACTORED_TENSORS = ("a.W", "a.dls", "b.L", *(f"b.{k}" for k in FACTOR_TENSORS), "x_min",
                    "x_max")


def factor_shapes(n: int = N_JOINTS) -> dict[str, tuple[int, int]]:
    """Inputs and outputs of the learned parts for an arm of ``n`` joints: Ĵ_θ from
    ``jacobe_features`` (3^(n-1): 243 for 6 joints) to 6 x n, ρ̂ from s to the 8 inverse
    depths, L̂'s blocks from ``interaction_features`` (9) to 2x6."""
    return {"a": (3 ** (n - 1), 6 * n), "b": (N_FEATURES, N_POINTS),
            "L": (N_INTERACTION_FEATURES, 12)}


B_DAMPING = 1e-6
"""μ of B = -λ·dt·(L̂ᵀL̂ + μI)⁻¹L̂ᵀ, (px per unit twist)²: L̂ᵀL̂'s eigenvalues are ~1e3 to 1e7."""
FORMAT = "annvs-mlp-4"
"""The model files' format (metadata ``format``): 3 since the learned Jacobian (``a.W``), 4
since B from the learned depths and interaction layer (``b.L``)."""
MODELS = Path(__file__).resolve().parents[2] / "models"


def shipped_model(robot: str = "puma560", target: str = "box") -> Path:
    """The trained model shipped for the arm ``robot`` (``scenarios.ROBOT_NAMES``) and the
    ``target`` (``targets.named``'s name): ``models/ann.safetensors`` for the PUMA 560 and the
    box, ``models/<robot>/`` for another arm, ``.../<target>/`` for another target
    (``make model ROBOT=<robot> TARGET=<target>`` regenerates it); it need not exist."""
    folder = MODELS / ("" if robot == "puma560" else robot) / ("" if target == "box" else target)
    return folder / "ann.safetensors"


SHIPPED_MODEL = shipped_model()
"""The PUMA 560's trained model, shipped with the repository (``make model`` regenerates it)."""
RANGE_MARGIN = 0.25
"""An input is far outside the training range when it leaves [min, max] of the training set by
more than this fraction of the range (max - min) on either side."""
EDOT_RANGE = 25.0
"""px/s: the training range of each ∂ê/∂t input reaches at least ± this, four times the spread
of a still target's estimate with σ = 0.5 px pixel noise (≈ 6 px/s a coordinate with the
default filter, ``tracking``): a network taught on still targets alone, whose ∂ê/∂t is ~0,
does not refuse a still target's."""
MAX_REFINE = 3  # ANNLaw.refine: at most this many corrections
NO_J = np.zeros((6, 6))  # the compiled step's J without corrections (unused)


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


def jacobe_features(q: np.ndarray) -> np.ndarray:
    """Input of the ``factored`` network's learned Jacobian: the products
    (1, sin q2, cos q2) ⊗ ... ⊗ (1, sin qn, cos qn), (3^(n-1),) or (K, 3^(n-1)): 243 for 6
    joints, of joint angles q (n,) or (K, n), rad; qn's factor varies fastest
    (``kernels.jacobe_features``)."""
    q = np.asarray(q, float)
    f = np.ones((*q.shape[:-1], 1))
    for i in range(1, q.shape[-1]):
        g = np.stack((np.ones_like(q[..., i]), np.sin(q[..., i]), np.cos(q[..., i])), axis=-1)
        f = (f[..., :, None] * g[..., None, :]).reshape(*q.shape[:-1], -1)
    return f


def interaction_features(s: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Input of the ``factored`` network's interaction layer: per point (1, u, v, u², uv, v², ρ,
    ρu, ρv), (N, 9) or (K, N, 9), of stacked features s (2N,) or (K, 2N), px, and inverse
    depths ρ (N,) or (K, N), 1/m (``kernels.interaction``)."""
    u, v = s[..., 0::2], s[..., 1::2]
    one = np.ones_like(u)
    return np.stack((one, u, v, u * u, u * v, v * v, rho, rho * u, rho * v), axis=-1)


def roll_canonical(s: np.ndarray, axis: np.ndarray | None) -> np.ndarray:
    """Stacked features s (2N,) or (K, 2N), px, turned in the image about ``axis`` (u0, v0), px,
    the principal point, until point 1 lies level with the points' centroid on its +u side:
    what the same camera rolled about its optical axis would see, at the same depths (a roll
    moves no point along the axis). The depths' MLP reads these (``b.roll``, the camera's
    principal point), so it need not learn the roll. Smooth but where point 1 sits on the
    centroid (s as it is there; no state of the training data comes within 53 px of it), and s
    as it is with ``axis`` None (a model without ``b.roll``). ``kernels.roll_canonical``."""
    s = np.asarray(s, float)
    if axis is None:
        return s
    p = s.reshape(*s.shape[:-1], -1, 2) - axis
    d = p[..., 0, :] - p.mean(-2)
    r = np.linalg.norm(d, axis=-1, keepdims=True)
    c, sn = np.moveaxis(np.where(r > 0, d / np.where(r > 0, r, 1.0), [1.0, 0.0]), -1, 0)
    u, v = p[..., 0], p[..., 1]
    c, sn = c[..., None], sn[..., None]
    return (np.stack((c * u + sn * v, c * v - sn * u), -1) + axis).reshape(s.shape)


def output_size(structure: str, n: int = N_JOINTS) -> int:
    """Network output width for ``n`` joints: n (``direct``) or n x 16 (``gain``)."""
    if structure not in STRUCTURES:
        raise ValueError(f"structure {structure!r}: expected one of {STRUCTURES}")
    return n if structure == "direct" else n * N_FEATURES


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


def model_arm(path: str | Path) -> dict | None:
    """The arm the model file ``path`` was trained for, from its model card (``<stem>.json``):
    its ``name`` and ``chain`` (``annvs_sim.arm.Kinematics.chain_hash``); None without one."""
    card = Path(path).with_suffix(".json")
    return json.loads(card.read_text()).get("robot") if card.is_file() else None


def target_refusal(path: str | Path, target: str) -> str:
    """'' unless the model ``path``'s card names another target than ``target`` (a card
    without one is the box's): then the line that says so. A network learns one target's
    features: the box's network on the AprilTag roof converged in 0 of 20 nominal starts."""
    card = Path(path).with_suffix(".json")
    trained = json.loads(card.read_text()).get("target", "box") if card.is_file() else None
    if trained is None or trained == target:
        return ""
    return (f"{path} is the network of the target {trained}, not {target} "
            f"(`make model TARGET={target}` trains one)")


def chain_refusal(path: str | Path, chain: str | None) -> str:
    """'' unless the model ``path``'s card names another kinematic chain than ``chain`` (an
    arm's ``chain_hash``; None: not known): then the line that says so, naming both."""
    arm = model_arm(path) if path else None
    if not (arm and chain and arm["chain"] != chain):
        return ""
    return f"{path} is the network of {arm['name']} (chain {arm['chain']}), this arm's is {chain}"


def save_model(path: str | Path, tensors: dict[str, np.ndarray], structure: str,
               frame_dt: float, gain: float) -> None:
    """Write the weights and normalisation (the structure's ``MLP.names``, and those of its
    ``optional`` given: ``factored``'s ``b.roll``) as safetensors, byte for byte the same for
    the same tensors (``canonical_header``)."""
    from safetensors.numpy import save

    output_size(structure)  # ValueError for a structure that is none of STRUCTURES
    kind = _CLASSES[structure]
    missing = set(kind.names) - set(tensors)
    if missing:
        raise ValueError(f"save_model: missing tensors {sorted(missing)}")
    names = kind.names + tuple(k for k in kind.optional if k in tensors)
    data = save({k: np.ascontiguousarray(tensors[k], dtype=np.float64) for k in names},
                metadata={"structure": structure, "frame_dt": repr(float(frame_dt)),
                          "gain": repr(float(gain)), "format": FORMAT})
    Path(path).write_bytes(canonical_header(data))


def canonical_header(data: bytes) -> bytes:
    """A safetensors file with its ``__metadata__`` keys sorted: safetensors writes them in a
    random order (a Rust HashMap; safetensors issue #584, open), so two saves of the same model
    differed in their header. The header keeps its length (the same keys and values), the
    tensors' entries their order, the data its bytes."""
    import json

    n = int.from_bytes(data[:8], "little")
    header = json.loads(data[8:8 + n])
    header["__metadata__"] = dict(sorted(header["__metadata__"].items()))
    text = json.dumps(header, separators=(",", ":")).encode()
    if len(text) > n:
        raise ValueError("canonical_header: the sorted header is longer than the original")
    return data[:8] + text.ljust(n) + data[8 + n:]


def forward(layers: tuple[np.ndarray, ...], x: np.ndarray) -> np.ndarray:
    """The four layers of Eq. 15, y = W3·tanh(W2·tanh(W1·x + b1) + b2) + b3, for one input x
    (n,) or a batch (K, n); ``layers`` = (W1, b1, W2, b2, W3, b3), W of shape (out, in)."""
    W1, b1, W2, b2, W3, b3 = layers
    if x.ndim == 1:
        return W3 @ np.tanh(W2 @ np.tanh(W1 @ x + b1) + b2) + b3
    h = np.tanh(x @ W1.T + b1)
    return np.tanh(h @ W2.T + b2) @ W3.T + b3


@dataclass
class MLP:
    """Numpy inference of a saved network, one subclass per structure (``STRUCTURES``:
    ``DirectMLP``, ``GainMLP``, ``FactoredMLP``): ``MLP.load(path)`` reads a file into its
    structure's class; ``mlp(x)`` -> Δq (rad), ``apply(x, w)`` the network's matrix M(x) on any
    16-vector w (the ``gain`` and ``factored`` structures). ``mid`` ± ``half`` is the training
    range of the inputs (``RANGE_MARGIN``), ``outside`` its test."""

    tensors: dict[str, np.ndarray]
    frame_dt: float
    gain: float
    path: str = ""
    structure: ClassVar[str] = ""
    names: ClassVar[tuple[str, ...]] = TENSORS  # the tensors a model file of it holds
    optional: ClassVar[tuple[str, ...]] = ()  # and those it may hold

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
        lo, hi = t["x_min"] - RANGE_MARGIN * span, t["x_max"] + RANGE_MARGIN * span
        lo[EDOT_SLICE], hi[EDOT_SLICE] = (np.minimum(lo[EDOT_SLICE], -EDOT_RANGE),
                                          np.maximum(hi[EDOT_SLICE], EDOT_RANGE))
        self.mid, self.half = (lo + hi) / 2, (hi - lo) / 2

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Δq (6,) rad for one input x (60,), or (K, 6) for a batch (K, 60)."""
        raise NotImplementedError

    def apply(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """M(x)·w (6,) for one input x (60,) and any 16-vector w (px): the network's matrix,
        which ``__call__`` applies to ``augmented_error(x)``, applied to w."""
        raise ValueError(f"{self.path}: the {self.structure!r} network has no matrix M(x)")

    def outside(self, x: np.ndarray) -> np.ndarray:
        """Per input of x (60,): not finite, or far outside the training range
        (``RANGE_MARGIN``): not |x - mid| <= half (``kernels.factored_step`` tests the same)."""
        return ~(np.abs(x - self.mid) <= self.half)

    def arm(self) -> dict | None:
        """The arm the network was trained for (``model_arm``)."""
        return model_arm(self.path) if self.path else None

    @staticmethod
    def of(tensors: dict[str, np.ndarray], structure: str, frame_dt: float, gain: float,
           path: str = "") -> MLP:
        """The network of ``structure`` with these tensors (ValueError if they do not fit)."""
        output_size(structure)
        return _CLASSES[structure](tensors, frame_dt, gain, path)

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
        kind = _CLASSES.get(meta.get("structure", ""), DirectMLP)
        missing = [k for k in kind.names if k not in tensors]
        if missing or not {"structure", "frame_dt", "gain"} <= set(meta):
            old = " (a factored model of an older format, whose A or B was an MLP of an " \
                  "inverse: make it again, `make model`)" if "a.W1" in tensors or (
                      "a.W" in tensors and "b.L" not in tensors) else ""
            raise ValueError(f"ANN model file {path}: missing {missing or 'metadata'}{old}")
        try:
            frame_dt, gain = float(meta["frame_dt"]), float(meta["gain"])
        except ValueError as exc:
            raise ValueError(f"ANN model file {path}: bad frame_dt {meta['frame_dt']!r} or gain "
                             f"{meta['gain']!r}") from exc
        if meta["structure"] not in STRUCTURES or not (frame_dt > 0 and 0 < gain < np.inf):
            raise ValueError(f"ANN model file {path}: bad structure {meta['structure']!r}, "
                             f"frame_dt {frame_dt} or gain {gain}")
        return cls.of(tensors, meta["structure"], frame_dt, gain, str(path))


@dataclass
class _LayeredMLP(MLP):
    """The four layers of Eq. 15 on the 60 inputs (``TENSORS``), the normalisation folded into
    the first and last layers: ``layers`` for ``forward``. Subclasses fold their output."""

    def __post_init__(self):
        t = self.tensors
        hidden, n_out = t["W1"].shape[0], output_size(self.structure)
        shapes = {"W1": (hidden, N_INPUTS), "b1": (hidden,), "W2": (t["W2"].shape[0], hidden),
                  "b2": (t["W2"].shape[0],), "W3": (n_out, t["W2"].shape[0]), "b3": (n_out,)}
        shapes.update({k: (N_INPUTS,) for k in ("x_mean", "x_std", "x_min", "x_max")})
        shapes.update({k: (N_OUTPUTS,) for k in ("y_mean", "y_std")})
        self._check(t, shapes, "", f" (the ANN law takes {N_INPUTS} inputs, Eq. 15)")
        self.n, self.layout = N_JOINTS, layout(N_JOINTS)  # the direct and gain nets: 6 joints
        if np.any(t["x_std"] <= 0) or np.any(t["y_std"] <= 0):
            raise ValueError(f"{self.path}: x_std and y_std must be > 0")
        W1 = t["W1"] / t["x_std"]  # x_n = (x - m)/σ_x
        self.layers = (W1, t["b1"] - W1 @ t["x_mean"], t["W2"], t["b2"], *self._output())
        self._range()

    def _output(self) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


class DirectMLP(_LayeredMLP):
    """The paper's structure (Eq. 15): Δq = N(x)."""

    structure = "direct"

    def _output(self) -> tuple[np.ndarray, np.ndarray]:
        t = self.tensors  # Δq = μ_y + σ_y ⊙ N(x_n)
        return t["W3"] * t["y_std"][:, None], t["b3"] * t["y_std"] + t["y_mean"]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return forward(self.layers, x)


class GainMLP(_LayeredMLP):
    """Δq = M(x)·(e + ∂ê/∂t / λ), the output layer a 6x16 matrix M(x)."""

    structure = "gain"

    def _output(self) -> tuple[np.ndarray, np.ndarray]:
        t = self.tensors  # Δq = diag(σ_y) M(x_n) diag(1/σ_e) z, z = augmented_error(x)
        H = t["W2"].shape[0]
        scale = (t["y_std"][:, None] / t["x_std"][E_SLICE])[..., None]
        return ((t["W3"].reshape(N_OUTPUTS, N_FEATURES, H) * scale).reshape(-1, H),
                (t["b3"].reshape(N_OUTPUTS, N_FEATURES) * scale[..., 0]).ravel())

    def apply(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        return forward(self.layers, x).reshape(N_OUTPUTS, N_FEATURES) @ w

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if x.ndim == 1:
            return self.apply(x, augmented_error(x, self.gain))
        return np.einsum("kij,kj->ki", forward(self.layers, x).reshape(-1, N_OUTPUTS, N_FEATURES),
                         augmented_error(x, self.gain))


@dataclass
class FactoredMLP(MLP):
    """Δq = A(q)·B(s)·(e + ∂ê/∂t / λ) (module docstring), ``FACTORED_TENSORS``: ``b_layers``
    ρ̂'s layers for ``forward`` with its normalisation folded in, Ĵ_θ's ``a.W`` and ``a.dls``
    (ε > 0, λ_max >= 0), and ``b.L``, as they are."""

    structure = "factored"
    names = FACTORED_TENSORS
    optional = ("b.roll",)

    def __post_init__(self):
        t = self.tensors
        self.n = t["a.W"].shape[0] // 6 if t["a.W"].ndim == 2 else 0  # the arm's joints
        if self.n < N_JOINTS:
            raise ValueError(f"{self.path}: tensor a.W has shape {t['a.W'].shape}, expected "
                             f"(6n, 3^(n-1)) for an arm of n >= {N_JOINTS} joints")
        shapes = factor_shapes(self.n)
        self._check(t, {"a.W": shapes["a"][::-1], "a.dls": (2,), "b.L": shapes["L"][::-1]}, "")
        if not (t["a.dls"][0] > 0 and t["a.dls"][1] >= 0):
            raise ValueError(f"{self.path}: tensor a.dls must be (eps > 0, lam_max >= 0)")
        self.dls = (float(t["a.dls"][0]), float(t["a.dls"][1]))
        self.kept = np.flatnonzero(np.any(t["a.W"] != 0, axis=0))  # the products Ĵ_θ uses
        n_in, n_out = shapes["b"]
        g = {k: t[f"b.{k}"] for k in FACTOR_TENSORS}
        h1, h2 = g["W1"].shape[0], g["W2"].shape[0]
        self._check(g, {"W1": (h1, n_in), "b1": (h1,), "W2": (h2, h1), "b2": (h2,),
                        "W3": (n_out, h2), "b3": (n_out,), "in_mean": (n_in,),
                        "in_std": (n_in,), "out_mean": (n_out,), "out_scale": (n_out,)}, "b.")
        if np.any(g["in_std"] <= 0):
            raise ValueError(f"{self.path}: b.in_std must be > 0")
        W1 = g["W1"] / g["in_std"]
        self.b_layers = (W1, g["b1"] - W1 @ g["in_mean"], g["W2"], g["b2"],
                         g["W3"] * g["out_scale"][:, None],
                         g["b3"] * g["out_scale"] + g["out_mean"])
        self.roll = None
        if "b.roll" in t:
            self._check(t, {"b.roll": (2,)}, "")
            self.roll = t["b.roll"]
        self.lam_dt = self.gain * self.frame_dt
        self.layout = layout(self.n)
        for k in ("x_min", "x_max"):
            if t[k].shape != (self.layout.size,) or not np.all(np.isfinite(t[k])):
                raise ValueError(f"{self.path}: tensor {k} must be {self.layout.size} finite "
                                 f"values (Eq. 15's inputs for {self.n} joints)")
        self._range()

    def net(self) -> kernels.Net:
        """The factors for the compiled steps, by name (``kernels.Net``; weights transposed, for
        ``kernels._layer``): Ĵ_θ's ``a.W`` on the products it uses and their indices in
        ``jacobe_features``, ``a.dls``, ρ̂'s layers, ``b.L``, ``b.roll`` as (u0, v0, 1) or
        zeros for none (``roll_canonical``), -λ·dt and μ (``B_DAMPING``)."""
        t = self.tensors
        roll = np.zeros(3) if self.roll is None else np.append(self.roll, 1.0)
        W1, b1, W2, b2, W3, b3 = (np.ascontiguousarray(w.T) for w in self.b_layers)
        return kernels.Net(np.ascontiguousarray(t["a.W"][:, self.kept].T), self.kept,
                           t["a.dls"].copy(), W1, b1, W2, b2, W3, b3,
                           np.ascontiguousarray(t["b.L"].T), roll, -self.lam_dt, B_DAMPING)

    def depths(self, s: np.ndarray) -> np.ndarray:
        """ρ̂(s): the points' inverse depths (N, or (K, N), 1/m) the network reads in stacked
        features s (2N,) or (K, 2N), px (through ``roll_canonical`` with ``b.roll``)."""
        return forward(self.b_layers, roll_canonical(s, self.roll))

    def interaction(self, s: np.ndarray) -> np.ndarray:
        """The learned interaction matrix L̂(s) (2N x 6, or (K, 2N, 6); rows u1, v1, ...,
        columns the camera twist [v; ω], px per m/s and per rad/s; Eq. 14 with ρ̂(s))."""
        L = interaction_features(s, self.depths(s)) @ self.tensors["b.L"].T
        return L.reshape(*L.shape[:-2], -1, 6)

    def b(self, s: np.ndarray) -> np.ndarray:
        """B(s) = -λ·dt·(L̂ᵀL̂ + μI)⁻¹L̂ᵀ (6 x 2N, or (K, 6, 2N); Eq. 4's depth-free L⁺, camera
        twist × frame period per px) of stacked features s (2N,) or (K, 2N), px."""
        L = self.interaction(s)
        Lt = np.swapaxes(L, -1, -2)
        return -self.lam_dt * np.linalg.solve(Lt @ L + B_DAMPING * np.eye(6), Lt)

    def jacobe(self, q: np.ndarray) -> np.ndarray:
        """The learned camera-frame arm Jacobian Ĵ_θ(q) (6 x n or (K, 6, n), rows [v; ω], m and
        rad per rad) at joint angles q (n,) or (K, n), rad."""
        J = jacobe_features(q)[..., self.kept] @ self.tensors["a.W"][:, self.kept].T
        return J.reshape(*J.shape[:-1], 6, self.n)

    def factors_at(self, q: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ``factored`` network's A(q) = Ĵ_θ(q)⁺ (n x 6, damped as ``laws.dls_inverse``:
        the inverse for 6 joints, the least-norm pseudo-inverse for more) and B(s) (6 x 2N) at
        joint angles q (n, rad) and stacked features s (2N, px), or stacks of them for (K, n)
        and (K, 2N): ``kernels.factors``'s readable twin."""
        return dls_inverse(self.jacobe(q), *self.dls), self.b(s)

    def apply(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        A, B = self.factors_at(x[self.layout.q], x[S_SLICE])  # A(q)·(B(s)·w)
        return A @ (B @ w)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if x.ndim == 1:
            return self.apply(x, augmented_error(x, self.gain))
        A, B = self.factors_at(x[..., self.layout.q], x[..., S_SLICE])
        Bz = np.einsum("...ij,...j->...i", B, augmented_error(x, self.gain))
        return np.einsum("...ij,...j->...i", A, Bz)


_CLASSES: dict[str, type[MLP]] = {c.structure: c for c in (DirectMLP, GainMLP, FactoredMLP)}


class NetworkFeatureMotion:
    """Eq. 2 over one frame as the ``factored`` network models it, with neither depths nor the
    robot's Jacobian: the network's matrix M(x) = A(q)·B(s) stands in for -λ·dt·(L·J_θ)⁺ of
    Eq. 12, so L·J_θ = -λ·dt·M⁺ (the pseudo-inverse of a pseudo-inverse) and a joint change δq
    (6, rad) moves the features by δe = -λ·dt·M⁺·δq (2N, px; λ, dt the network's). The law's
    ``feature_motion``: with it the servo's target-motion estimate (``tracking``) explains the
    camera's motion by the same model that commands it, so a tracked target leaves no steady
    error from the network's own error (M's row space is where the loop closes). A call is
    ``kernels.factored_motion``; ``reference`` its readable twin."""

    MIN_RATIO = 1e-10  # of MMᵀ's eigenvalues (cond(M) <= 1e5): below, no estimate (None)

    def __init__(self, mlp: MLP):
        if mlp.structure != "factored":
            raise ValueError(f"NetworkFeatureMotion: needs a factored network, not "
                             f"{mlp.structure!r}")
        self.mlp, self.lam_dt = mlp, mlp.gain * mlp.frame_dt
        self._net = mlp.net()
        self._out = np.empty(N_FEATURES)

    def __call__(self, uv: np.ndarray, depth: np.ndarray, q: np.ndarray,
                 dq: np.ndarray) -> np.ndarray | None:
        """δe (2N,) px of ``dq`` at features uv (2xN px) and q (rad); ``depth`` unused."""
        ok = kernels.factored_motion(contiguous(uv), q, dq, self._net, self.lam_dt,
                                     self.MIN_RATIO, self._out)
        return self._out.copy() if ok else None

    def reference(self, uv: np.ndarray, depth: np.ndarray, q: np.ndarray,
                  dq: np.ndarray) -> np.ndarray | None:
        """``__call__`` in numpy: -λ·dt·pinv(A(q)·B(s))·δq, None where MMᵀ is near singular."""
        A, B = self.mlp.factors_at(q, np.asarray(uv, float).T.ravel())
        M = A @ B
        w = np.linalg.eigvalsh(M @ M.T)
        if not w[0] > self.MIN_RATIO * w[-1]:
            return None
        return -self.lam_dt * np.linalg.pinv(M) @ dq


@dataclass
class ANNLaw:
    """Paper Eq. 15 in the loop: q̇ = Δq / dt_train with Δq = MLP(x_k), without torch.

    The network's Δq is a joint change over its training frame period ``mlp.frame_dt``, so the
    command is q̇ = Δq / frame_dt whatever the actual frame rate, then the same joint rules as
    the Jacobian law (``limits.JointLimits``: never beyond ``max_joint_velocity``). Inputs not
    finite, or outside the training range (``MLP.outside``), hand the step to ``fallback`` (its
    command saturated likewise; ``source`` "fallback", ``reason`` why) or, without one (and
    always for non-finite ones), refuse it (``LAW_REFUSED``: the servo holds).
    ``refine`` > 0 (``gain`` and ``factored`` networks, needs ``camera``) corrects the network's
    Δq that many times against the forward model, Δq += M(x)·``model_residual`` (L from the
    observed features and depths, J_θ from the robot): k steps leave ε^(k+1) of the network's
    relative error ε (a Richardson iteration preconditioned by the network).
    ``feature_motion`` (``laws.Law``): the network's own Eq. 2 (``NetworkFeatureMotion``) for a
    6-joint ``factored`` network alone, else the models' (``laws.ModelFeatureMotion``; None
    without a camera; on a redundant arm M = A·B has rank 6 in n joints, no M⁺ to invert).
    A redundant arm's network (n > 6) takes the Jacobian law's joint rules with its learned
    Ĵ_θ (``joint_limit_avoidance`` as that law's), needs a camera and no ``refine``.
    """

    mlp: MLP
    robot: object
    camera: object = None
    fallback: Law | None = None
    max_joint_velocity: float | np.ndarray = MAX_JOINT_VELOCITY
    joint_margin: float = JOINT_MARGIN
    refine: int = 0
    name: str = "ann"
    joint_limit_avoidance: bool = True
    points: ClassVar[int | None] = LAW_POINTS["ann"]

    def __post_init__(self):
        n = self.robot.qlim.shape[1]
        if n != self.mlp.n:
            raise ValueError(f"law ann: the network takes {self.mlp.n} joints (Eq. 15's inputs), "
                             f"the arm has {n}: no network for this arm")
        if why := chain_refusal(self.mlp.path, getattr(self.robot, "chain_hash", None)):
            raise ValueError(f"law ann: {why}")
        self.limits = JointLimits.of(self.robot.qlim, self.joint_margin, self.max_joint_velocity)
        self._rate = 1.0 / self.mlp.frame_dt
        m = self.mlp
        if not (isinstance(self.refine, int) and 0 <= self.refine <= MAX_REFINE):
            raise ValueError(f"refine {self.refine!r}: expected an integer 0..{MAX_REFINE}")
        if self.refine and (m.structure == "direct" or self.camera is None):
            raise ValueError(f"refine {self.refine}: needs a camera and a gain or factored "
                             f"network (this one is {m.structure!r})")
        self._rules = None  # a redundant arm's: the Jacobian law's joint rules with Ĵ_θ
        if m.n > N_JOINTS:
            if self.refine or self.camera is None:
                raise ValueError(f"law ann on {m.n} joints: needs a camera, and refine 0 (the "
                                 f"corrections are a 6-joint network's), not {self.refine}")
            self._rules = JacobianLaw(
                self.robot, self.camera, max_joint_velocity=self.max_joint_velocity,
                joint_margin=self.joint_margin, joint_limit_avoidance=self.joint_limit_avoidance,
                eps=m.dls[0], lam_max=m.dls[1])
        self.camera_jacobian = None  # the servo conditions the robot's J_c, or the network's:
        if m.structure == "factored" and not self.refine and m.n == N_JOINTS:
            self.feature_motion = NetworkFeatureMotion(m)
        else:
            self.feature_motion = None if self.camera is None else \
                ModelFeatureMotion(self.robot, self.camera)
        if m.structure == "factored":  # the constants of the compiled step
            self._net = m.net()
            self.camera_jacobian = self._learned_jacobe  # learned, compiled
            self._bounds = np.array([m.mid, m.half])
            self._limits = self.limits.packed
            self._C = rows_map(self.camera) if self.refine else np.zeros((14, 14))
            self._x = np.zeros(m.layout.size)

    def _learned_jacobe(self, q: np.ndarray) -> np.ndarray:
        """The factored network's Ĵ_θ(q), 6 x n (``kernels.learned_jacobe``)."""
        return kernels.learned_jacobe(q, self._net).reshape(6, -1)

    @classmethod
    def load(cls, path: str | Path, robot, camera=None, fallback: Law | None = None,
             **kwargs) -> ANNLaw:
        """The law from a model file (FileNotFoundError / ValueError naming the path)."""
        return cls(MLP.load(path), robot, camera, fallback, **kwargs)

    def step(self, obs: Observation) -> LawStep:
        """``reference_step``; for the ``factored`` network compiled in one call
        (``kernels.factored_step``, equal to it to rounding)."""
        m = self.mlp
        if m.structure != "factored":
            return self.reference_step(obs)
        lam = self.step_gain(obs)
        if self._rules is not None:
            return self._redundant_step(obs, lam)
        J = self.robot.jacobe(obs.q, CAMERA_FRAME) if self.refine else NO_J
        qd = np.empty(6)
        ok, e_norm = kernels.factored_step(
            contiguous(obs.uv), contiguous(obs.uv_star), obs.depth, obs.q, obs.dq_prev,
            NONE if obs.e_dot is None else obs.e_dot, self._bounds, self._net, lam, lam / m.gain,
            self._rate, self.refine, lam * m.frame_dt, self._C, J, self._limits, self._x, qd)
        if not ok:
            return self._outside(self._x, e_norm, obs)
        return LawStep(qd, self.name, {"error_px": e_norm})

    def _redundant_step(self, obs: Observation, lam: float) -> LawStep:
        """A redundant arm's step (n > 6), compiled: the camera twist v_c = (λ/λ_net)·B(s)·z/dt
        (``kernels.factored_twist``), then the Jacobian law's joint rules with the learned
        Ĵ_θ(q) (``kernels.joint_step``: Ĵ⁺v_c, the null-space joint-limit task, clamping;
        ``JacobianLaw.joint_command`` where σ_min(Ĵ) < ε)."""
        m, v_c = self.mlp, np.empty(6)
        ok, e_norm = kernels.factored_twist(
            contiguous(obs.uv), contiguous(obs.uv_star), obs.q, obs.dq_prev,
            NONE if obs.e_dot is None else obs.e_dot, self._bounds, self._net, lam,
            lam / m.gain, self._rate, self._x, v_c)
        if not ok:
            return self._outside(self._x, e_norm, obs)
        J, qd = self._learned_jacobe(obs.q), np.empty(m.n)
        cond, _ = kernels.joint_step(J, v_c, obs.q, qd, *self._rules.joint_consts)
        if not cond > 0:
            qd = self._rules.joint_command(J, obs.q, v_c)[0]
        return LawStep(qd, self.name, {"error_px": e_norm})

    def step_gain(self, obs: Observation) -> float:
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

    def reference_step(self, obs: Observation) -> LawStep:
        """Eq. 15 as ``pattern_input``, ``MLP.__call__`` (M(x) at this step's gain), the
        ``refine`` corrections (``model_residual``), then ``JointLimits.apply``."""
        x = pattern_input(obs.uv, obs.uv_star, obs.q, obs.dq_prev, obs.e_dot)
        e = x[E_SLICE]
        e_norm = math.sqrt(e @ e)
        if self.mlp.outside(x).any():
            return self._outside(x, e_norm, obs)
        lam = self.step_gain(obs)
        g = lam / self.mlp.gain
        if self._rules is not None:  # a redundant arm: v_c = g·B(s)·z/dt, the joint rules
            v_c = g * self.mlp.b(x[S_SLICE]) @ augmented_error(x, lam) * self._rate
            qd = self._rules.joint_command(self.mlp.jacobe(obs.q), obs.q, v_c)[0]
            return LawStep(qd, self.name, {"error_px": e_norm})
        # Finite and bounded inputs, finite weights and tanh: the output is finite.
        dq = self.mlp(x) if g == 1.0 else g * self.mlp.apply(x, augmented_error(x, lam))
        if self.refine:
            J = self.robot.jacobe(obs.q, frame=CAMERA_FRAME)
            L = self.camera.visjac_p(obs.uv, obs.depth)
            z, lam_dt = augmented_error(x, lam), lam * self.mlp.frame_dt
            for _ in range(self.refine):
                step = self.mlp.apply(x, model_residual(dq, L, J, z, lam_dt))
                dq = dq + (step if g == 1.0 else g * step)
        return LawStep(self.limits.apply(obs.q, dq * self._rate), self.name,
                       {"error_px": e_norm})

    def _outside(self, x: np.ndarray, e_norm: float, obs: Observation) -> LawStep:
        """Inputs outside the training range (or not finite): the fallback law, or a refusal."""
        values, hold = {"error_px": e_norm}, np.zeros(self.mlp.n)
        if not np.isfinite(x).all():
            return LawStep(hold, self.name, values, StatusCode.LAW_REFUSED, "non-finite input")
        k = int(self.mlp.outside(x).argmax())
        reason = f"input {self.mlp.layout.names[k]} = {x[k]:.4g} outside training range"
        if self.fallback is None:
            return LawStep(hold, self.name, values, StatusCode.LAW_REFUSED, reason)
        fb = self.fallback.step(obs)
        return LawStep(saturate(fb.qd, self.limits.qd_max), "fallback", {**fb.values, **values},
                       fb.code, reason)
