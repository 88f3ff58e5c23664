"""annvs-plot: the paper's figures as PNG from a bag of an annvs run.

``annvs-plot BAG --out DIR`` writes, for the topics the bag holds:
``features.png`` (feature trajectories in the image plane, desired positions marked; paper
Fig. 5), ``joint_velocity.png`` (joint velocity commands, waist/shoulder/elbow and the three
wrist joints; paper Fig. 6), ``error.png`` (feature error norm, log scale), ``epipoles.png``
(both epipoles over time), ``phases.png`` (the arm's and the wrist's joint-rate norms and the
camera's rotation and translation errors: the two phases of the paper's Fig. 6),
``scene3d.png`` (the arm at start and end, the camera's path, the target points;
``annvs_bag.scene3d``) and, when the target moved, ``tracking.png`` (the tracking error on a
linear scale over the target's speed and the servo's estimate of the target-induced feature
rate). Times are header stamps (sim time), from the first message.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402

from annvs_bag.bagfile import BagError, BagReader  # noqa: E402
from annvs_bag.scene3d import plot_scene  # noqa: E402
from annvs_msgs_py import topics  # noqa: E402
from annvs_msgs_py.schemas import SchemaError, message_class  # noqa: E402

COMMANDS = tuple(topics.COMMAND_TOPICS.values())  # joint_command and ros2_control's topics
WANTED = (
    topics.FEATURES, topics.FEATURES_DESIRED, *COMMANDS, topics.SERVO_STATUS,
    topics.EPIPOLES, topics.TARGET_POSE, topics.CAMERA_POSE, topics.JOINT_STATES,
)
MOVED_M = 1e-3  # the target "moved" when it went further than this (m)


EPIPOLE_LINEAR_PX = 1000.0  # linear axis within about one image width, logarithmic beyond


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def load(path: str | Path) -> dict[str, list[tuple[float, object]]]:
    """(header time s, decoded message) per plotted topic present in the bag. A message without
    a header (ros2_control's commands) gets its receive time mapped to header time by the line
    fitted to the stamped messages' (receive time, stamp) pairs: the run's clock may be sim
    time at any real-time factor."""
    reader = BagReader(path)
    out: dict[str, list] = {}
    pairs, unstamped = [], []  # (log s, stamp s) of stamped messages; (topic, index, log s)
    names = {}  # bag topic -> annvs topic name, in whatever namespace the run was
    for m in reader.messages():
        if m.topic not in names:
            names[m.topic] = topics.match(m.topic, WANTED)
        if names[m.topic] is None or (names[m.topic] == topics.JOINT_STATES
                                      and topics.JOINT_STATES in out):  # its names only
            continue
        try:
            msg = deserialize_message(m.data, message_class(m.type))
        except (SchemaError, ValueError, TypeError, RuntimeError) as err:
            raise BagError(f"{m.topic}: cannot decode {m.type}: {err}") from None
        rows = out.setdefault(names[m.topic], [])
        if hasattr(msg, "header") and not hasattr(msg, "points"):  # a trajectory's is 0: "now"
            t = _stamp(msg)
            pairs.append((m.log_time * 1e-9, t))
            rows.append((t, msg))
        else:
            unstamped.append((names[m.topic], len(rows), m.log_time * 1e-9))
            rows.append((math.nan, msg))
    if unstamped:
        log, stamp = np.array(pairs).T if len(pairs) > 1 else (np.zeros(2), np.zeros(2))
        slope, offset = np.polyfit(log, stamp, 1) if np.ptp(log) > 0 else (1.0, 0.0)
        for topic, k, t in unstamped:
            out[topic][k] = (slope * t + offset, out[topic][k][1])
    if reader.truncated:
        print(f"warning: {reader.file} is truncated; plotting its readable part", file=sys.stderr)
    return out


def _points(msg) -> np.ndarray:
    """PolygonStamped -> Nx3 (u px, v px, z); not-visible points (z <= 0) as NaN u, v."""
    P = np.array([[p.x, p.y, p.z] for p in msg.polygon.points], dtype=float).reshape(-1, 3)
    P[P[:, 2] <= 0, :2] = np.nan
    return P


def plot_features(data: dict, out: Path) -> Path:
    """Paper Fig. 5: each point's path in the image plane, start o, end ., desired x."""
    F = np.stack([_points(m) for _, m in data[topics.FEATURES]])  # steps x N x 3
    fig, ax = plt.subplots(figsize=(6, 6))
    for i in range(F.shape[1]):
        (line,) = ax.plot(F[:, i, 0], F[:, i, 1], lw=1, label=f"point {i + 1}")
        ax.plot(F[0, i, 0], F[0, i, 1], "o", color=line.get_color(), mfc="none")
        ax.plot(F[-1, i, 0], F[-1, i, 1], ".", color=line.get_color())
    if data.get(topics.FEATURES_DESIRED):
        D = _points(data[topics.FEATURES_DESIRED][-1][1])
        ax.plot(D[:, 0], D[:, 1], "kx", ms=9, label="desired")
    if not np.isfinite(F[..., :2]).any():
        _note(ax, "no point was visible")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.invert_yaxis()
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("Feature trajectories in the image plane")
    ax.legend(fontsize=7, loc="best")
    return _save(fig, out / "features.png")


def joint_names(data: dict) -> tuple[str, ...]:
    """The arm's joints in the URDF's order: the names of the bag's first /joint_states (any
    arm), else the PUMA's."""
    states = data.get(topics.JOINT_STATES)
    return tuple(states[0][1].name) if states else topics.JOINT_NAMES


def plot_joint_velocity(data: dict, out: Path, t0: float) -> Path:
    """Paper Fig. 6: commanded joint velocities, joints 1-3 and the wrist joints (4 on)."""
    t, Q = joint_rates(data)
    t, names = t - t0, joint_names(data)
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    for ax, idx, title in (
        (axes[0], range(0, 3), "waist, shoulder, elbow"),
        (axes[1], range(3, len(names)), "wrist"),
    ):
        for j in idx:
            ax.plot(t, Q[:, j], label=names[j])
        _label(ax, "q̇ [rad/s]", f"Joint velocity commands: {title}")
    axes[1].set_xlabel("t [s]")
    return _save(fig, out / "joint_velocity.png")


def joint_rates(data: dict) -> tuple[np.ndarray, np.ndarray]:
    """(t, commanded joint velocities K x n, rad/s, NaN where a joint is missing; the joints of
    ``joint_names``) from whichever command topic the bag has: joint_command's and a
    trajectory's point by joint name, a forward
    command's values in the URDF's joint order (the controller's default ``joints``: the message
    names none)."""
    topic = next((c for c in COMMANDS if data.get(c)), topics.JOINT_COMMAND)
    msgs, arm = data.get(topic, []), joint_names(data)
    Q = np.full((len(msgs), len(arm)), np.nan)
    for k, (_, m) in enumerate(msgs):
        if hasattr(m, "points"):  # trajectory_msgs/JointTrajectory
            names, values = m.joint_names, m.points[0].velocities if m.points else []
        elif hasattr(m, "data"):  # std_msgs/Float64MultiArray
            names, values = arm, m.data
        else:
            names, values = m.name, m.velocity
        for name, v in zip(names, values, strict=False):
            if name in arm:
                Q[k, arm.index(name)] = v
    return np.array([s for s, _ in msgs]), Q


def pose_errors(data: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, rotation error deg, translation error mm) of /camera/pose to the last camera pose of
    the bag (the goal, when the run converged); from the bag alone, whatever the law."""
    msgs = data.get(topics.CAMERA_POSE, [])
    if not msgs:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    p = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in msgs])
    q = np.array([[m.pose.orientation.w, m.pose.orientation.x, m.pose.orientation.y,
                   m.pose.orientation.z] for _, m in msgs])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    cos_half = np.clip(np.abs(q @ q[-1]), 0.0, 1.0)  # the angle between unit quaternions
    return (np.array([s for s, _ in msgs]), np.degrees(2 * np.arccos(cos_half)),
            1e3 * np.linalg.norm(p - p[-1], axis=1))


def plot_phases(data: dict, out: Path, t0: float) -> Path:
    """The servo's two phases (paper Fig. 6): the joint-rate norms of joints 1-3 and of the
    wrist (4-6), and the camera's rotation and translation errors to its final pose."""
    t, Q = joint_rates(data)
    tp, rot, trans = pose_errors(data)
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    axes[0].plot(t - t0, np.linalg.norm(np.nan_to_num(Q[:, :3]), axis=1),
                 label="waist, shoulder, elbow")
    axes[0].plot(t - t0, np.linalg.norm(np.nan_to_num(Q[:, 3:]), axis=1), label="wrist")
    _label(axes[0], "|q̇| [rad/s]", "Joint rates: the arm and the wrist")
    axes[1].plot(tp - t0, rot, label="rotation [deg]")
    axes[1].plot(tp - t0, trans, label="translation [mm]")
    _label(axes[1], "error", "Camera pose to its final pose")
    axes[1].set_xlabel("t [s]")
    return _save(fig, out / "phases.png")


def error_series(data: dict) -> tuple[np.ndarray, np.ndarray]:
    """(t, |e| px): ``error_px`` of /servo/status, else |s - s*| from the features."""
    t, e = status_value(data, "error_px")
    if e.size:
        return t, e
    t, e = [], []
    if data.get(topics.FEATURES) and data.get(topics.FEATURES_DESIRED):
        D = _points(data[topics.FEATURES_DESIRED][-1][1])[:, :2]
        for s, m in data[topics.FEATURES]:
            t.append(s)
            e.append(float(np.linalg.norm(_points(m)[:, :2] - D)))
    return np.array(t), np.array(e)


def plot_error(t: np.ndarray, e: np.ndarray, out: Path, t0: float) -> Path:
    """Feature error norm |s - s*| over time, log scale."""
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(t - t0, np.where(e > 0, e, np.nan))
    if not np.isfinite(e).any():
        _note(ax, "no finite error: the features were never all visible")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|e| [px]")
    ax.set_title("Feature error norm")
    ax.grid(True, which="both", alpha=0.3)
    return _save(fig, out / "error.png")


def status_value(data: dict, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(t, value) of a numeric value of /servo/status (steps where it is a number)."""
    t, v = [], []
    for s, m in data.get(topics.SERVO_STATUS, []):
        for kv in m.status[0].values if m.status else []:
            if kv.key == key:
                try:
                    v.append(float(kv.value))
                    t.append(s)
                except ValueError:
                    pass
    return np.array(t), np.array(v)


def target_track(data: dict) -> tuple[np.ndarray, np.ndarray]:
    """(t, target position in world, m, K x 3) from /target/pose."""
    msgs = data.get(topics.TARGET_POSE, [])
    p = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in msgs])
    return np.array([s for s, _ in msgs]), p.reshape(-1, 3)


def plot_tracking(data: dict, out: Path, t0: float) -> Path:
    """A moving target: ‖e‖ (px, linear) above the target's speed (mm/s) and the servo's
    estimate of the target-induced feature rate ‖∂ê/∂t‖ (px/s)."""
    t, e = error_series(data)
    tp, p = target_track(data)
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    axes[0].plot(t - t0, e)
    axes[0].set_ylim(0, max(5.0, float(np.nanpercentile(e, 95))) if e.size else 5.0)
    axes[0].set_ylabel("|e| [px]")
    axes[0].set_title("Tracking error (transient clipped at its 95th percentile)")
    axes[0].grid(True, alpha=0.3)
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.maximum(np.diff(tp), 1e-9) * 1e3
    axes[1].plot(tp[1:] - t0, speed, label="target speed [mm/s]")
    tr, rate = status_value(data, "target_rate_px_s")
    if rate.size:
        axes[1].plot(tr - t0, rate, label="servo estimate |de/dt| [px/s]")
    _label(axes[1], "mm/s, px/s", "Target motion")
    axes[1].set_xlabel("t [s]")
    return _save(fig, out / "tracking.png")


def plot_epipoles(data: dict, out: Path, t0: float) -> Path:
    """Epipoles in the current (e1) and desired (e2) image over time; z=0 (at infinity) gaps."""
    msgs = data[topics.EPIPOLES]
    t = np.array([s for s, _ in msgs]) - t0
    E = np.stack([_points(m)[:2] for _, m in msgs])  # steps x 2 x 3
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    for ax, k, name in ((axes[0], 0, "e1 (current image)"), (axes[1], 1, "e2 (desired image)")):
        ax.plot(t, E[:, k, 0], label="u")
        ax.plot(t, E[:, k, 1], label="v")
        ax.set_yscale("symlog", linthresh=EPIPOLE_LINEAR_PX)  # epipoles run off to infinity
        _label(ax, "px", f"Epipole {name}")
    axes[1].set_xlabel("t [s]")
    return _save(fig, out / "epipoles.png")


def _label(ax, ylabel: str, title: str) -> None:
    """Y label, title, grid and legend of one panel of lines."""
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)


def _note(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.3")


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_bag(path: str | Path, out: str | Path) -> list[Path]:
    """Every figure the bag's topics allow, written into ``out``; the files written."""
    data = load(path)
    if not data:
        raise BagError(f"{path}: none of the topics {', '.join(WANTED)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = min(msgs[0][0] for msgs in data.values())
    written = []
    if data.get(topics.FEATURES):
        written.append(plot_features(data, out))
    if any(data.get(c) for c in COMMANDS):
        written.append(plot_joint_velocity(data, out, t0))
        written.append(plot_phases(data, out, t0))
    t, e = error_series(data)
    if e.size:
        written.append(plot_error(t, e, out, t0))
    if data.get(topics.EPIPOLES):
        written.append(plot_epipoles(data, out, t0))
    _, p = target_track(data)
    if len(p) > 1 and np.max(np.linalg.norm(p - p[0], axis=1)) > MOVED_M:
        written.append(plot_tracking(data, out, t0))
    if scene := plot_scene(path, out):
        written.append(scene)
    return written


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="annvs-plot", description=__doc__.split("\n")[0])
    parser.add_argument("bag", help="rosbag2 directory or .mcap file")
    parser.add_argument("--out", default=None, help="directory for the PNGs (default: BAG_plots)")
    args = parser.parse_args(argv)
    bag = Path(args.bag)
    out = Path(args.out or bag.with_name(f"{bag.stem}_plots"))
    if out.exists() and not out.is_dir():
        parser.error(f"--out {out} is a file, not a directory")
    try:
        for p in plot_bag(args.bag, out):
            print(p)
    except BagError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(1)
    except OSError as err:  # --out not writable
        print(f"error: --out {out}: {err.strerror or err}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
