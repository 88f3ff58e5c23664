"""The servo core (MoveIt Servo's ``Servo``): inputs with their stamps in, a command with a typed
status out. ROS-free: the ``annvs-controller`` node and the ROS-free loop
(``episodes.run_episode``) both drive it, so datasets, evaluation and benches run the node's code.

``Servo`` owns every decision between the messages and the law: which inputs are missing, stale,
out of order, from the future or implausible; visibility; time jumps; the previous joint change
Δq_{k-1}; convergence; and the reason for each hold (``annvs_msgs_py.status.StatusCode``); and
what is sent: the command slowed near a singularity, within ``max_joint_acceleration`` of the
last one, so that a hold is a controlled stop (a ramp to zero velocity). All times are seconds
of the node's clock (sim time in the loop).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from annvs_controller import kernels
from annvs_controller.laws import (
    MIN_POINTS,
    JacobianLaw,
    Law,
    LawStep,
    Observation,
    feature_error,
)
from annvs_controller.limits import limit_acceleration
from annvs_controller.params import ServoParams
from annvs_controller.singularity import condition_gradient, singularity_command
from annvs_controller.tracking import TargetRateEstimator
from annvs_msgs_py.defaults import FRAME_DT
from annvs_msgs_py.features import Features
from annvs_msgs_py.status import Status, StatusCode
from annvs_msgs_py.topics import CAMERA_FRAME
from annvs_vision.camera import CentralCamera

INTEGRAL_LIMIT = 500.0
"""px/s: the integral term λ_i·∫e dt is clamped to this norm (anti-windup)."""
TRACKING_WINDOW = 0.25  # s: time constant of the average that tells a moving target
MAX_GAP = 1.0  # s between two frames served beyond which the target-motion estimate restarts
JOINT_HISTORY = 128  # joint states kept (at 100 Hz: 1.3 s) to interpolate q at a frame stamp
JOINT_SLACK = 0.005  # s: q at a stamp this far beyond the history's ends is its end value
LOG_PERIOD = 1.0  # s of wall time between two log lines of one kind
RAMP_DT_MAX = FRAME_DT
"""s: a command after a longer gap (or the first) changes as much as after this long: an arm's
controller applies a new command at once, however long the last one ran, and the clock a step
reads is quantised (sim time: the sim's 100 Hz /clock), so a frame's time since the last can read
longer than the frames' own spacing. A camera slower than 50 Hz ramps at less than the limit."""
FOCAL_RANGE = (1.0, 1e6)
"""Plausible focal lengths fx, fy in pixels (CameraInfo is rejected outside)."""


def make_law(params: ServoParams, robot, camera: CentralCamera, mlp=None) -> Law:
    """The law ``params.law`` for this robot and assumed camera (``mlp`` for the ANN law)."""
    adaptive = params.adaptive_gain if len(params.adaptive_gain) == 3 else None
    jacobian = JacobianLaw(robot, camera, params.gain, params.interaction,
                           params.max_joint_velocity, adaptive, params.joint_margin,
                           params.joint_limit_avoidance)
    if params.law == "jacobian":
        return jacobian
    if params.law == "epipolar":
        from annvs_controller.epipolar_law import EpipolarLaw

        return EpipolarLaw(robot, camera, params.gain, params.max_joint_velocity,
                           params.joint_margin, params.joint_limit_avoidance)
    from annvs_controller.ann import ANNLaw

    if params.tracking_gain and getattr(mlp, "structure", "") == "direct":
        raise ValueError(f"tracking_gain {params.tracking_gain:g}: a direct network runs at its "
                         "trained gain only (set tracking_gain 0)")
    return ANNLaw(mlp, robot, camera, jacobian if params.fallback == "jacobian" else None,
                  params.max_joint_velocity, params.joint_margin, params.ann_refine,
                  joint_limit_avoidance=params.joint_limit_avoidance)


def check_params(params: ServoParams) -> None:
    """ValueError for parameters valid one by one but not together."""
    a = params.max_joint_acceleration
    if any(a) and not all(x > 0 for x in a):
        raise ValueError(f"max_joint_acceleration {list(a)}: [0.0] (no limit) or every value > 0")
    if params.hard_stop_singularity_threshold <= params.lower_singularity_threshold:
        raise ValueError(f"hard_stop_singularity_threshold "
                         f"{params.hard_stop_singularity_threshold:g} must exceed "
                         f"lower_singularity_threshold {params.lower_singularity_threshold:g}")


def check_arm(params: ServoParams, robot) -> None:
    """ValueError for per-joint parameters that do not fit ``robot``'s joint count."""
    n = robot.qlim.shape[1]
    if len(params.max_joint_acceleration) not in (1, n):
        raise ValueError(f"parameter 'max_joint_acceleration': "
                         f"{len(params.max_joint_acceleration)} values for a {n}-joint arm "
                         "(one, or one per joint)")


def check_camera(K: np.ndarray, imagesize: tuple[int, int]) -> None:
    """ValueError unless fx, fy are in ``FOCAL_RANGE`` px and the principal point lies within the
    image ± its size."""
    (w, h), (fx, fy, cx, cy) = imagesize, (K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    lo, hi = FOCAL_RANGE
    if not (lo <= fx <= hi and lo <= fy <= hi):
        raise ValueError(f"fx={fx:.6g}, fy={fy:.6g} px outside [{lo:g}, {hi:g}]")
    if not (-w <= cx <= 2 * w and -h <= cy <= 2 * h):
        raise ValueError(f"principal point ({cx:.6g}, {cy:.6g}) px outside the image "
                         f"{w}x{h} ± its size")


def in_image(f: Features, imagesize: tuple[int, int]) -> np.ndarray:
    """Per point: visible, not behind (a NaN depth is unknown, not behind) and inside the image
    ``imagesize`` (w, h), NaN pixels: False (``kernels.in_image``)."""
    seen = np.empty(f.depth.shape[0], dtype=bool)
    kernels.in_image(f.uv, f.depth, f.visible, *imagesize, seen)
    return seen


@dataclass
class Command:
    """Joint velocity ``qd`` (n,) rad/s computed at ``q`` (None before any joint state), its
    ``status`` and ``stamp`` (the camera frame it answers; the clock time for holds)."""

    qd: np.ndarray
    q: np.ndarray | None
    status: Status
    stamp: float


@dataclass
class Servo:
    """The servo core. Feed it ``set_robot``, ``set_camera``, ``set_desired``, ``set_joints`` as
    those inputs arrive and ``step`` on every feature frame; call ``watchdog`` on a wall-clock
    timer. ``law_factory(robot, camera)`` builds the law (default ``make_law`` with ``mlp``);
    ``log`` receives a line per rejected input or fault, at most one a second of each kind
    (``LOG_PERIOD``)."""

    params: ServoParams = field(default_factory=ServoParams)
    law_factory: Callable[[object, CentralCamera], Law] | None = None
    mlp: object = None
    log: Callable[[str], None] = lambda _line: None

    def __post_init__(self):
        self.robot = self.camera = self.law = None
        self.desired: Features | None = None
        self.q: np.ndarray | None = None
        self._joints: deque[tuple[float, np.ndarray]] = deque(maxlen=JOINT_HISTORY)
        self.mount_fault = ""
        self.rejected = 0  # frames rejected for their stamps
        self._clock_value, self._clock_wall = math.nan, time.monotonic()
        self._logged: dict[str, float] = {}
        self.estimator = TargetRateEstimator(self.params.tracking_alpha,
                                             self.params.tracking_beta, self.params.tracking_gamma)
        self.halted: StatusCode | None = None  # PAUSED or STOPPED: every step holds
        self.subscribers_missing = ""  # set_subscribers: the start-up wait's shortfall
        self.qd_sent = np.zeros(0)  # the last command sent (n joints), and when (clock, wall)
        self._t_sent, self._wall_sent = -math.inf, -math.inf
        check_params(self.params)
        self.reset()

    # --- inputs --------------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget every stamp and the Δq bookkeeping: a new servo run (after a clock jump)."""
        self.t_prev = self.t_frame = self.t_q = self.t_last = -math.inf
        self._joints.clear()
        self._forget()
        self.iteration = 0
        self.t_servo: float | None = None

    def _warn(self, kind: str, line: str) -> None:
        wall = time.monotonic()
        if wall - self._logged.get(kind, -math.inf) >= LOG_PERIOD:
            self._logged[kind] = wall
            self.log(line)

    def clock_jumped(self, now: float) -> None:
        """The clock went back (a restarted sim): reset and serve the next frame."""
        self._warn("clock", f"clock jumped back to t={now:.3f} s: servo stamps reset")
        self.reset()

    def set_params(self, params: ServoParams) -> None:
        """New parameters for the running servo; the law is rebuilt with them. ValueError (and
        nothing changes) for another law, or parameters the law refuses."""
        if params.law != self.params.law:
            raise ValueError(f"law {params.law!r}: the law cannot change while running")
        check_params(params)
        old, law = self.params, self.law
        self.params = params
        try:
            self._make_law()
        except ValueError:
            self.params, self.law = old, law
            raise

    def pause(self, paused: bool) -> None:
        """Hold the arm (PAUSED) until ``pause(False)``; a stopped servo stays stopped."""
        if self.halted != StatusCode.STOPPED:
            self.halted = StatusCode.PAUSED if paused else None

    def stop(self) -> None:
        """Hold the arm (STOPPED) until ``start``, which begins a new servo run."""
        self.halted = StatusCode.STOPPED

    def start(self) -> None:
        """Servo (again): after ``stop`` a new run from iteration 0; also ends a pause."""
        if self.halted == StatusCode.STOPPED:
            self.reset()
        self.halted = None

    def set_robot(self, robot) -> None:
        """The robot model (``jacobe``, ``qlim``, ``camera_mount``). A different camera mount
        while servoing is refused: the servo holds until the original mount is back."""
        if self.robot is not None and self.iteration > 0:
            if not np.allclose(robot.camera_mount, self.robot.camera_mount, atol=1e-9):
                if not self.mount_fault:
                    self._warn("mount", "robot_description: camera mount changed while "
                               "servoing, holding (restart the controller to servo with the new "
                               "mount)")
                self.mount_fault = "camera mount changed while servoing"
                return
            self.mount_fault = ""
            return
        check_arm(self.params, robot)
        self.robot, self.qd_sent = robot, np.zeros(robot.qlim.shape[1])
        self._make_law()

    def set_camera(self, K: np.ndarray, imagesize: tuple[int, int]) -> None:
        """The assumed intrinsics (CameraInfo); ValueError if implausible (``check_camera``)."""
        if self.camera is not None and self.camera.imagesize == tuple(imagesize) and \
                np.array_equal(self.camera.K, K):
            return
        check_camera(K, imagesize)
        self.camera = CentralCamera.from_K(K, imagesize)
        if self.desired is not None and not in_image(self.desired, imagesize).all():
            self.desired = None
            self._warn("desired", "desired features outside the image of the new camera_info: "
                       "dropped")
        self._make_law()

    def set_desired(self, f: Features) -> None:
        """The desired features s*; ValueError unless they are as many points as the law takes
        (``Law.points``; any from ``MIN_POINTS`` for the Jacobian law), every one in front of the
        camera (z > 0, or NaN: depth unknown) and, once the camera is known, inside its image."""
        if why := self._points_refusal(f):
            raise ValueError(why)
        if not np.all(f.visible & ~(f.depth <= 0)):
            raise ValueError(f"desired points {np.flatnonzero(~f.visible).tolist()} not visible "
                             "(z <= 0)")
        if self.camera is not None and not (seen := in_image(f, self.camera.imagesize)).all():
            raise ValueError(f"desired points {np.flatnonzero(~seen).tolist()} outside the "
                             f"{self.camera.imagesize} image")
        self.desired = f

    def set_subscribers(self, missing: str) -> None:
        """What the start-up wait for subscribers still misses, in words ('' once every
        subscriber the node waits for listens): until the first frame is served, each frame
        holds with WAITING_FOR_SUBSCRIBERS and this reason (a pause or stop comes first)."""
        self.subscribers_missing = missing

    def set_joints(self, q: np.ndarray, now: float, stamp: float | None = None) -> None:
        """Joint positions (n,) rad received at clock time ``now``, measured at ``stamp``
        (default ``now``): the last ``JOINT_HISTORY`` are kept to know q at a frame's stamp."""
        self._tick(now)
        self.q, self.t_q = q, now
        self._joints.append((now if stamp is None else stamp, q))

    def q_at(self, t: float) -> np.ndarray | None:
        """q at time t, linearly interpolated in the joint-state history (held at its ends, for
        ``JOINT_SLACK`` s); None when t lies outside it (too old, or not received yet)."""
        js = self._joints
        if not js or t < js[0][0] - JOINT_SLACK or t > js[-1][0] + JOINT_SLACK:
            return None
        i = len(js)  # the newest sample at or before t is i - 1: from the newest end, where a
        while i > 0 and js[i - 1][0] > t:  # frame's stamp usually falls
            i -= 1
        if i == 0 or i == len(js):
            return js[max(i - 1, 0)][1]
        (t0, q0), (t1, q1) = js[i - 1], js[i]
        w = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        return q0 + w * (q1 - q0)

    def _make_law(self) -> None:
        if self.robot is not None and self.camera is not None:
            factory = self.law_factory or (lambda r, c: make_law(self.params, r, c, self.mlp))
            self.law = factory(self.robot, self.camera)
            if self.desired is not None and (why := self._points_refusal(self.desired)):
                self.desired = None
                self._warn("desired", f"desired features dropped: {why}")

    def _points_refusal(self, f: Features) -> str:
        """Why the law cannot servo on the points of ``f`` (``Law.points``), '' if it can."""
        n, need = f.uv.shape[1], getattr(self.law, "points", None)
        if n >= MIN_POINTS and (need is None or n == need):
            return ""
        law = f"the {self.law.name} law" if self.law is not None else "a law"
        return f"{n} points: {law} servos on " + (
            f"{need} (use the jacobian law)" if need and n >= MIN_POINTS
            else f"{MIN_POINTS} or more")

    def _tick(self, now: float) -> None:
        """Track the clock: a step back resets the stamps (``clock_jumped``)."""
        if now < self.t_last:
            self.clock_jumped(now)
        self.t_last = now

    # --- outputs -------------------------------------------------------------------------------

    def step(self, frame: Features, stamp: float, now: float) -> Command | None:
        """The command for a feature frame of camera time ``stamp`` received at ``now``; None
        when the frame is rejected for its stamp (not newer than the last one served, or more
        than ``input_timeout`` ahead of the clock: never stored)."""
        start = time.perf_counter()
        self._tick(now)
        if self.halted is not None:
            self.t_frame = now
            return self.hold(self.halted, now)
        if self.iteration == 0 and self.subscribers_missing:
            return self.hold(StatusCode.WAITING_FOR_SUBSCRIBERS, now, self.subscribers_missing)
        if self._rejected(stamp, now):
            return None
        self.t_frame = now
        code, reason = self._not_ready(frame, stamp, now)
        if code is not None:
            return self.hold(code, now, reason)
        star = self.desired
        dt = stamp - self.t_prev if math.isfinite(self.t_prev) else 0.0
        q = self.q.copy()
        dq_prev = np.zeros_like(q) if self.q_prev is None else q - self.q_prev
        e = feature_error(frame.uv, star.uv)
        q_frame = self.q_at(stamp)
        e_dot = self._target_term(frame, e, q_frame, dt)
        rate, moving = self._moving(dt)
        p = self.params
        gain = p.tracking_gain if p.tracking_gain and moving else None
        obs = Observation(frame.uv, star.uv, frame.depth, star.depth, q, dq_prev, dt, e_dot,
                          gain)
        result = self._law_step(obs, now)
        if isinstance(result, Command):
            return result
        qd, code, info = self._singularity(q, result.qd)
        if code == StatusCode.HALT_FOR_SINGULARITY:
            return self.hold(code, now, f"cond(J_c) {info['cond_jc']:.1f} above the hard stop "
                             f"{p.hard_stop_singularity_threshold:g}, the command towards it")
        self.t_prev, self.q_prev, self.frame_prev, self.q_frame_prev = stamp, q, frame, q_frame
        self.iteration += 1
        if self.t_servo is None:
            self.t_servo = stamp
        e_norm = math.sqrt(e @ e)
        if e_norm < p.converge_threshold:
            code = StatusCode.TRACKING if moving else StatusCode.CONVERGED
        info.update(result.values, source=result.source, target_rate_px_s=rate,
                    target_moving=float(moving), **({"reason": result.reason} if result.reason
                                                    else {}), **({"gain": gain} if gain else {}))
        values = self._values(e_norm, stamp, (time.perf_counter() - start) * 1e6, info)
        return Command(self._send(qd, now, dt), q, Status(code, "", values), stamp)

    def _singularity(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, StatusCode, dict]:
        """The law's command near a singularity (``check_singularities``): by the condition
        number of the camera Jacobian J_c(q), its linear rows over ``singularity_length``, and
        its gradient above the lower threshold, the part of the command that raises it slowed
        to a halt at the hard stop, the rest slowed less (``singularity.singularity_command``,
        MoveIt Servo's scales); J_c is the law's own model of it
        (``Law.camera_jacobian``: the network's learned Ĵ_θ, so the network alone still needs no
        robot model), else the robot model's. Returns (q̇, code, values)."""
        p = self.params
        if not p.check_singularities:
            return qd, StatusCode.SERVOING, {}
        jacobian = getattr(self.law, "camera_jacobian", None) or (
            lambda x: self.robot.jacobe(x, CAMERA_FRAME))
        cond_at = lambda x: kernels.scaled_condition(jacobian(x), p.singularity_length)  # noqa: E731
        cond = cond_at(q)
        if cond <= p.lower_singularity_threshold:  # (NaN goes on: singularity_command halts)
            return qd, StatusCode.SERVOING, {"cond_jc": cond, "singularity_scale": 1.0}
        qd, scale, code = singularity_command(
            qd, condition_gradient(cond_at, q, cond), cond, p.lower_singularity_threshold,
            p.hard_stop_singularity_threshold, p.leaving_singularity_threshold_multiplier)
        return qd, code, {"cond_jc": cond, "singularity_scale": scale}

    def _rejected(self, stamp: float, now: float) -> bool:
        """Whether a frame's stamp is refused (counted and logged): more than ``input_timeout``
        ahead of the clock, or not newer than the last frame served."""
        if stamp > now + self.params.input_timeout:
            self.rejected += 1
            self._warn("future", f"features stamped t={stamp:.3f} s, {stamp - now:.3f} s ahead "
                       "of the clock: rejected")
            return True
        if stamp <= self.t_prev:
            self.rejected += 1
            self._warn("order", f"features at t={stamp:.3f} s not newer than the last, ignored")
            return True
        return False

    def _law_step(self, obs: Observation, now: float) -> LawStep | Command:
        """The law's step, or the hold it comes to: the law refused its inputs (LAW_REFUSED),
        raised or returned a non-finite command (LAW_ERROR)."""
        try:
            result = self.law.step(obs)
            qd = np.asarray(result.qd, dtype=float)
        except Exception as err:  # noqa: BLE001 (any failure of a law holds the arm, node stays up)
            self._warn("law", f"law {self.params.law} failed: {type(err).__name__}: {err}")
            return self.hold(StatusCode.LAW_ERROR, now, f"law error: {type(err).__name__}: {err}")
        if result.code != StatusCode.SERVOING:
            return self.hold(result.code, now, result.reason)
        if qd.shape != self.qd_sent.shape or not np.isfinite(qd).all():
            return self.hold(StatusCode.LAW_ERROR, now, "law error: non-finite command")
        return result if qd is result.qd else result._replace(qd=qd)

    def _target_term(self, frame: Features, e: np.ndarray, q: np.ndarray | None,
                     dt: float) -> np.ndarray | None:
        """∂ê/∂t (``tracking``) plus the integral term, px/s, or None when both are off; ``q``
        is the arm's q at the frame's stamp, ``dt`` the time since the last frame served (0 for
        the first). The own-motion change since the last frame is the law's Eq. 2 at the two
        frames' mean features, depths and q (the midpoint rule: at the frame's end q its error
        grows with the joint change and reads as a moving target in a still target's
        transient)."""
        p = self.params
        if not p.target_compensation and p.integral_gain == 0:
            return None
        out = np.zeros_like(e)
        if p.target_compensation:
            de_own = None
            if dt > MAX_GAP:
                self.estimator.reset()
                self._rate_avg = self._own_avg = None
            elif self.frame_prev is not None and q is not None and \
                    self.q_frame_prev is not None:  # the camera's own motion since the last frame
                motion = getattr(self.law, "feature_motion", None)  # its model of Eq. 2
                if motion is not None:
                    de_own = motion(0.5 * (frame.uv + self.frame_prev.uv),
                                    0.5 * (frame.depth + self.frame_prev.depth),
                                    0.5 * (q + self.q_frame_prev), q - self.q_frame_prev)
            out += self.estimator.update(e, de_own, dt)
            self._own_rate = de_own / dt if de_own is not None and dt > 0 else np.zeros_like(e)
        if p.integral_gain > 0:
            self.integral += e * dt
            term = p.integral_gain * self.integral
            norm = float(np.linalg.norm(term))
            if norm > INTEGRAL_LIMIT:
                self.integral *= INTEGRAL_LIMIT / norm
                term *= INTEGRAL_LIMIT / norm
            out += term
        return out

    def _moving(self, dt: float) -> tuple[float, bool]:
        """‖∂ê/∂t‖ averaged over ``TRACKING_WINDOW`` (px/s), and whether the target moves: that
        average above ``tracking_rate`` (the noise of the frame-to-frame estimate: σ = 0.5 px
        gives ~25 px/s unaveraged, ~5 px/s averaged) plus ``tracking_gap_share`` of the
        camera's own feature rate averaged alike. A model gap (a miscalibrated camera, the
        network's error) reads as target motion that follows the arm's own motion and is a
        fraction of it; a target the camera follows moves the features as fast as the camera's
        motion moves them back."""
        if not self.estimator.rate.size:
            return 0.0, False
        if self._rate_avg is None or not dt > 0:
            self._rate_avg, self._own_avg = self.estimator.rate.copy(), self._own_rate.copy()
        else:
            w = dt / (TRACKING_WINDOW + dt)
            self._rate_avg += w * (self.estimator.rate - self._rate_avg)
            self._own_avg += w * (self._own_rate - self._own_avg)
        rate, own = math.sqrt(self._rate_avg @ self._rate_avg), math.sqrt(
            self._own_avg @ self._own_avg)
        p = self.params
        return rate, rate > p.tracking_rate + p.tracking_gap_share * own

    def _forget(self) -> None:
        """Drop Δq_{k-1}, the target-motion estimate and the integral (a reset)."""
        self.q_prev = self.frame_prev = self.q_frame_prev = None
        self.estimator.reset()
        self.integral = 0.0
        self._rate_avg: np.ndarray | None = None
        self._own_avg: np.ndarray | None = None
        self._own_rate = np.zeros(0)  # the own-motion feature rate of the last frame, px/s

    def hold(self, code: StatusCode, now: float, reason: str = "") -> Command:
        """A controlled stop with the reason: the command ramps to zero at
        ``max_joint_acceleration`` (``_send``), then stays zero; the next step starts Δq_{k-1}
        afresh (the target-motion estimate goes on: the target does not stop because the arm
        does)."""
        self.q_prev = None
        return Command(self._send(np.zeros_like(self.qd_sent), now), self.q,
                       Status(code, reason, self._values(math.nan, now, 0.0, {})), now)

    def _send(self, qd: np.ndarray, now: float, frames_dt: float = 0.0) -> np.ndarray:
        """``qd`` as sent: within ``max_joint_acceleration`` times the time since the last command
        sent (``limits.limit_acceleration``), the clock's time, or the wall clock's while the
        clock stands still (a stop must ramp down without a clock too), at most
        ``RAMP_DT_MAX`` and at most ``frames_dt`` (> 0: a step's time between its frame's
        stamp and the last one's, the spacing the commands are meant at)."""
        wall, a = time.monotonic(), self.params.max_joint_acceleration
        if any(a) and qd.size:  # no robot yet: no joints
            dt = min(now - self._t_sent if now > self._t_sent else wall - self._wall_sent,
                     RAMP_DT_MAX, frames_dt if frames_dt > 0 else math.inf)
            a_max = np.broadcast_to(np.asarray(a, dtype=float), qd.shape)
            qd = limit_acceleration(qd, self.qd_sent, a_max, dt)
        self.qd_sent, self._t_sent, self._wall_sent = qd, now, wall
        return qd

    def watchdog(self, now: float) -> Command | None:
        """Called on a wall-clock timer: a hold while the clock stands still (``clock_timeout``
        of wall time) or no frame came for ``input_timeout``; else None."""
        wall = time.monotonic()
        if now != self._clock_value:
            self._clock_value, self._clock_wall = now, wall
            self._tick(now)
        if wall - self._clock_wall > self.params.clock_timeout:
            return self.hold(StatusCode.NO_CLOCK, now, f"no clock (time stands at {now:.3f} s)")
        if now - self.t_frame > self.params.input_timeout:
            code = StatusCode.NO_FEATURES if self.t_frame == -math.inf else \
                StatusCode.STALE_FEATURES
            return self.hold(self.halted or code, now)
        return None

    def _not_ready(self, f: Features, stamp: float, now: float) -> tuple[StatusCode | None, str]:
        missing = [name for name, v in (("robot_description", self.robot), ("camera_info",
                   self.camera), ("desired features", self.desired), ("joint states", self.q))
                   if v is None]
        if missing:
            return StatusCode.WAITING, "waiting for " + ", ".join(missing)
        if self.mount_fault:
            return StatusCode.MOUNT_CHANGED, self.mount_fault
        if now - stamp > self.params.input_timeout:
            return StatusCode.OLD_FEATURES, f"old features ({now - stamp:.2f} s)"
        if now - self.t_q > self.params.input_timeout:
            return StatusCode.STALE_JOINT_STATES, ""
        seen = np.empty(f.depth.shape[0], dtype=bool)
        if not kernels.in_image(f.uv, f.depth, f.visible, *self.camera.imagesize, seen):
            return StatusCode.NOT_VISIBLE, f"points {np.flatnonzero(~seen).tolist()} not visible"
        return None, ""

    def _values(self, e: float, stamp: float, compute_us: float, info: dict) -> dict:
        return {"law": self.params.law, "error_px": e, "iteration": self.iteration,
                "compute_us": compute_us, "rejected_frames": self.rejected,
                "servo_time_s": stamp - self.t_servo if self.t_servo is not None else 0.0,
                **info}
