"""Target-motion compensation: the estimate of ∂e/∂t, the part of the feature rate that the
camera's own motion does not explain (Chaumette & Hutchinson 2006, Part I, Sec. on moving
targets: v = −λ L̂⁺ e − L̂⁺ ∂ê/∂t; ViSP's eye-in-hand tracking).

Between two frames k-1 and k the features change by the camera's own motion, predicted from the
measured joint change (Eq. 2: ḟ = J(q) q̇ with J = L·J_c), and by the target's motion. An α-β
filter (a steady-state Kalman filter of a constant-rate model) tracks e with that prediction as
its known input, so its rate state is the target-induced ∂e/∂t, in px/s, in the stacked order
[u1, v1, ..., u8, v8]. It differentiates the pixel measurements optimally for its bandwidth:
with σ = 0.5 px noise, 50 Hz frames, α = 0.2, β = 0.02 its rate estimate has σ ≈ 0.84 px/s per
coordinate, 2β² / (T² α (4 − 2α − β)) times σ² (Kalata 1984).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from annvs_controller import kernels


def own_motion_change(L: np.ndarray, J_c: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Eq. 2, over one frame: the feature change δe = L·J_c·δq (px, 2N) that the camera's own
    motion makes; ``L`` 2N x 6 (px per camera twist [m/s, rad/s], camera frame), ``J_c`` 6x6
    camera Jacobian in the camera frame, ``dq`` (6,) joint change (rad)."""
    return L @ (J_c @ dq)


@dataclass
class TargetRateEstimator:
    """α-β filter of e with the own-motion change as known input (module docstring).

    ``alpha`` weighs the innovation into e, ``beta`` into the rate (both in (0, 1], β < α);
    ``rate`` is the estimate of the target-induced ∂e/∂t (px/s), zero until two frames in a row
    were seen. ``reset`` forgets everything (after a hold)."""

    alpha: float = 0.2
    beta: float = 0.02
    gamma: float = 0.0
    rate: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        if not (0 < self.beta < self.alpha <= 1 and 0 <= self.gamma < self.beta):
            raise ValueError(f"tracking filter: need 0 <= gamma < beta < alpha <= 1, got alpha="
                             f"{self.alpha}, beta={self.beta}, gamma={self.gamma}")
        self.reset()

    def reset(self) -> None:
        self.e_hat: np.ndarray | None = None
        self.rate = self.accel = np.zeros(0)

    def update(self, e: np.ndarray, de_own: np.ndarray | None, dt: float) -> np.ndarray:
        """Fold in the error ``e`` (px) measured ``dt`` s after the last one, ``de_own`` the
        own-motion change since then; the rate estimate (px/s). The first frame starts the
        filter at rest; a frame whose own motion is unknown (None) re-anchors e and keeps the
        rate (the target goes on moving)."""
        if self.e_hat is None:
            self.e_hat, self.rate, self.accel = e.copy(), np.zeros_like(e), np.zeros_like(e)
            return self.rate
        if de_own is None or not dt > 0:
            self.e_hat = e.copy()
            return self.rate
        # e_pred = ê + δe_own + dt·rate + dt²/2·accel; ê, rate, accel += (α, β/dt, 2γ/dt²)·(e -
        # e_pred), rate also + dt·accel: compiled, element by element (kernels.alpha_beta)
        self.e_hat, self.rate, self.accel = kernels.alpha_beta(
            e, de_own, dt, self.e_hat, self.rate, self.accel, self.alpha, self.beta, self.gamma)
        return self.rate
