"""ROS-free PUMA 560 simulator: Pinocchio forward dynamics under a joint-velocity servo.

Each physics step (default 1 kHz) does, in this order:

1. reference: the commanded joint velocity ``qd_ref`` (scaled as a whole to ``qd_max``), or,
   once the last command is older than ``command_timeout``, ``qd_ref`` ramped to zero at
   ``halt_decel``. A joint
   whose ``qd_ref`` is zero holds the position ``q_ref`` it had when it stopped (so it never
   drifts); a moving joint is velocity-controlled only (``q_ref = q``, no wind-up);
2. servo (computed torque + PD): ``tau = M(q) qdd* + C(q, qd) qd + g(q) - tau_f(qd)`` with
   ``qdd* = kp e + kd (qd_ref - qd)``, ``e = q_ref - q`` clipped to ``max_lag`` (one RNEA call);
   where a torque would pass ``tau_max``, ``qdd*`` is scaled down as a whole to fit;
3. plant: ``qdd = ABA(q, qd, tau + tau_f(qd))`` with the motor inertia G^2 Jm as armature and the
   friction ``tau_f`` of ``Puma560.friction`` (Coulomb regularised over ``coulomb_velocity``);
4. semi-implicit (symplectic) Euler: ``qd += qdd dt; q += qd dt``;
5. hard stops: a joint past ``qlim`` is put back on the limit and its outward velocity zeroed.

Units: rad, rad/s, rad/s^2, N m, s. Time ``t`` is simulation time.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from annvs_msgs_py.topics import CAMERA_FRAME
from annvs_sim import kernels
from annvs_sim.puma560 import Puma560

Q_HOME = np.array([0.0, 0.0, -2 * np.pi / 3, 0.0, -np.pi / 3, 0.0])
"""Default start: elbow up, camera looking straight down from (0.80, -0.15, 0.44) m in world."""


class Simulator:
    """PUMA 560 dynamics at ``1/dt`` Hz with an inner joint-velocity servo.

    ``servo=False`` applies zero actuator torque and ``friction=False`` removes friction (both
    for checks of the passive dynamics).
    """

    def __init__(
        self,
        robot: Puma560 | None = None,
        q0: np.ndarray | None = None,
        dt: float = 1e-3,
        command_timeout: float = 0.1,
        halt_decel: float = 20.0,
        kp: float = 10000.0,
        kd: float = 200.0,
        max_lag: float = 0.01,
        coulomb_velocity: float = 0.02,
        friction: bool = True,
        servo: bool = True,
    ):
        for name, value in (("dt", dt), ("command_timeout", command_timeout),
                            ("halt_decel", halt_decel), ("kp", kp), ("kd", kd),
                            ("max_lag", max_lag), ("coulomb_velocity", coulomb_velocity)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} = {value!r}: expected a finite value > 0")
        if kd * dt > 0.5 or kp * dt * dt > 0.1:  # explicit servo loop: keep it well damped
            raise ValueError(f"dt = {dt}: too long for the servo (kd dt <= 0.5, kp dt^2 <= 0.1)")
        self.robot = robot or Puma560()
        self.model = self.robot.model
        self.data = self.model.createData()
        self.dt, self.command_timeout = float(dt), float(command_timeout)
        self.kp, self.kd, self.max_lag = float(kp), float(kd), float(max_lag)
        self._dv = halt_decel * dt
        self._lo, self._hi = self.robot.qlim[0].copy(), self.robot.qlim[1].copy()
        self._tau_max, self._qd_max = self.robot.tau_max.copy(), self.robot.qd_max
        self._friction, self._servo = friction, servo
        self.coulomb_velocity = float(coulomb_velocity)
        # the kernels' arguments (annvs_sim.kernels): constants, gains, and the state, of which
        # q, qd, ... are rows (views, updated in place)
        self._c = np.array([self._lo, self._hi, self._tau_max, self.robot.nBv,
                            self.robot.nCm, self.robot.nCd], dtype=float)
        self._par = np.zeros(5)  # kp, kd, max_lag, dt, 1 / coulomb_velocity: set by step
        self.n = self.model.nq
        self._s = np.zeros((9, self.n))
        (self.q, self.qd, self.qdd, self.tau, self.q_ref, self.qd_ref, self._a, self._u,
         self._tau_f) = self._s
        self._zero = np.zeros(self.n)
        self._cam = self.model.getFrameId(CAMERA_FRAME)
        if q0 is None:  # the PUMA's home; another arm: the middle of its joint ranges
            q0 = Q_HOME if isinstance(self.robot, Puma560) else self.robot.qlim.mean(axis=0)
        self.q0 = self._checked_q(q0, "q0")
        self.t = 0.0
        self.q[:] = self.q0
        self.qd_cmd = np.zeros(self.n)
        self.reset()

    def _checked_q(self, q: np.ndarray, name: str) -> np.ndarray:
        q = np.array(q, dtype=float).ravel()
        if q.shape != (self.n,) or not np.all(np.isfinite(q)):
            raise ValueError(f"{name}: expected {self.n} finite joint angles, got {q.tolist()}")
        if np.any(q < self._lo) or np.any(q > self._hi):
            raise ValueError(f"{name} = {q.tolist()} outside qlim {self.robot.qlim.tolist()}")
        return q

    def reset(self, q: np.ndarray | None = None) -> None:
        """At rest at q (default q0), no command (hold). Simulation time keeps running.

        The state arrays (``q``, ``qd``, ...) are updated in place, here and by ``step``.
        """
        self.q[:] = self.q0 if q is None else self._checked_q(q, "q")
        self.q_ref[:] = self.q
        for a in (self.qd, self.qdd, self.tau, self.qd_ref, self.qd_cmd):
            a[:] = 0.0
        self.t_cmd = -np.inf
        self._new = self._ramping = self._moving = False
        self._still = True

    def command(self, qd_cmd: np.ndarray, t: float | None = None) -> None:
        """Set the joint-velocity target (rad/s) issued at sim time t; a vector beyond qd_max
        is scaled down as a whole (its direction kept)."""
        qd = np.array(qd_cmd, dtype=float).ravel()
        if qd.shape != (self.n,):
            raise ValueError(f"qd_cmd: expected {self.n} joint velocities, got {qd.size}")
        if not np.isfinite(qd).all():
            raise ValueError(f"qd_cmd: non-finite value in {qd.tolist()}")
        self.qd_cmd[:] = qd / max(1.0, float(np.max(np.abs(qd) / self._qd_max)))
        self.t_cmd = self.t if t is None else float(t)
        self._new = self._ramping = True

    @property
    def commanded(self) -> bool:
        """True while the last command is fresh (not older than command_timeout)."""
        return self.t - self.t_cmd <= self.command_timeout

    def step(self, n: int = 1) -> None:
        """Advance n physics steps of dt.

        Written for speed: per step the two Pinocchio calls (RNEA, ABA) on reused arrays and,
        after each, one compiled kernel of ``annvs_sim.kernels`` for the six-joint arithmetic
        (numba): the torques after RNEA; after ABA the Euler step, hard-stop test, friction
        and the next step's demand (its reference, which does not depend on q, done first).
        Every operation is the elementwise IEEE one of the array form in the module docstring,
        in the same order, so trajectories are bit-identical to it.
        """
        if n < 1:
            return
        model, data, dt, rnea, aba = self.model, self.data, self.dt, pin.rnea, pin.aba
        q, qd, a, u, zero = self.q, self.qd, self._a, self._u, self._zero
        s, c, par, friction, servo = self._s, self._c, self._par, self._friction, self._servo
        par[:] = self.kp, self.kd, self.max_lag, self.dt, 1.0 / self.coulomb_velocity
        torques, integrate = kernels.torques, kernels.integrate
        self._friction_torque()  # then updated with qd at the end of each step
        t = self.t
        self._reference(t)
        kernels.demand(s, self._moving, self._still, par)
        for k in range(1, n + 1):
            # 2. the servo's torque from one RNEA (its demand done), torque saturation
            if servo:
                if torques(s, rnea(model, data, q, qd, a), c):
                    kernels.saturate(s, rnea(model, data, q, qd, zero), c)
            else:
                self.tau[:] = 0.0
                np.add(self.tau, self._tau_f, out=u)
            # 3. plant; the next step's reference; 4. semi-implicit Euler, 5. hard stops (and
            # the next step's friction and demand)
            qdd = aba(model, data, q, qd, u)
            t_next = t + dt
            more = k < n
            if more and (self._new or self._ramping):
                self._reference(t_next)
            if integrate(s, qdd, c, par, friction, self._moving, self._still, more):
                self.t = t
                self._hard_stop()
                self._friction_torque()
                if more:
                    kernels.demand(s, self._moving, self._still, par)
            t = t_next
        self.t = t

    def _reference(self, t: float) -> None:
        """Step 1 at sim time t: a new fresh command becomes ``qd_ref``; after the timeout
        ``qd_ref`` ramps to zero. Sets the demand's flags (every joint moving; all still)."""
        if t - self.t_cmd <= self.command_timeout:
            if self._new:
                self.qd_ref[:] = self.qd_cmd
                self._new = False
                self._moving, self._still = bool(self.qd_ref.all()), not self.qd_ref.any()
        elif self._ramping:
            self.qd_ref -= np.minimum(np.maximum(self.qd_ref, -self._dv), self._dv)
            self._ramping, self._moving = bool(self.qd_ref.any()), bool(self.qd_ref.all())
            self._still = not self._ramping

    def _friction_torque(self) -> None:
        """``_tau_f`` from qd: nBv qd + nCm c + nCd |c|, c = clip(qd / coulomb_velocity, -1, 1)
        (or zeros without friction): ``Puma560.friction(qd, coulomb_velocity)``."""
        if self._friction:
            kernels.friction_torque(self._s, self._c, self._par)
        else:
            self._tau_f[:] = 0.0

    def _hard_stop(self) -> None:
        q, qd = self.q, self.qd
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise FloatingPointError(f"simulation diverged at t = {self.t:.3f} s: q = {q}")
        low, high = q < self._lo, q > self._hi
        qd[(low & (qd < 0)) | (high & (qd > 0))] = 0.0
        np.clip(q, self._lo, self._hi, out=q)

    def advance(self, duration_s: float) -> None:
        """Advance by duration_s of simulation time (rounded to whole steps)."""
        self.step(int(round(duration_s / self.dt)))

    def camera_pose(self) -> np.ndarray:
        """4x4 pose of camera_optical in world (m) at the current q."""
        pin.forwardKinematics(self.model, self.data, self.q)
        return pin.updateFramePlacement(self.model, self.data, self._cam).homogeneous
