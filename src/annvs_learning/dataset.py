"""Training patterns (paper Sec. 5.1, Eq. 15): servo runs of the Jacobian law, labelled per step.

Each pattern is the law's input at visual sample k,
``x_k = [s_k, s_k - s*, q_k, Δq_{k-1}, ∂ê/∂t]`` (``ann.pattern_input``; ∂ê/∂t is the servo's
target-motion estimate), and the target ``Δq_k = q̇_k · dt``: the joint change the Jacobian law
(Eq. 12 with target-motion compensation, the default gain, current-depth interaction) commands
over the frame, *before* its
whole-vector saturation (saturation stays outside the network, in both laws). Episodes run the full
PUMA 560 dynamics (or another arm's, ``--robot``: ``scenarios.ROBOT_NAMES``;
``episodes.run_episode``) on seeded scenarios of one family of the workspace distribution
(``scenarios.FAMILIES``, default ``workspace``: target moved and turned, desired pose nearer,
farther, off-axis, rolled, envelope and wide starts, a moving target on 30 % of the seeds,
σ = 0.5 px noise on 25 %, focal length within ±5 %; ``scenarios.episode_conditions``). Static runs
go on to ‖e‖ < ``TRAIN_CONVERGE_PX`` (finer than the servo's 0.5 px, so the final approach is in
the data), moving ones for ``MAX_TIME_MOVING``.

``collect`` runs the episodes on a process pool, or as Ray tasks on a cluster (``ray_address``,
``annvs-dataset --ray-address``; the same patterns bit for bit); with a model file the ANN drives
the arm and the Jacobian law only labels the visited states (DAgger, ``train.py``).

File format (``.npz``, read with ``load``, no pickle): ``X`` (n, 60) float64 inputs (order
``ann.INPUT_NAMES``); ``Y`` (n, joints) float64 targets Δq_k (rad); ``episode`` (n,) int32 index
into the per-episode arrays ``seeds`` (E,) int64, ``kinds`` (E,) str (static | linear | circular),
``converged`` (E,) bool; ``step`` (n,) int32 visual sample index k; ``Z`` (n, 8) float64 the
points' depths (m: what the teacher's interaction matrix used; not a network input); ``meta`` a
JSON string (law parameters, frame period, arm, family, seeds, code version, creation time, SHA-256
of X, Y and Z).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from annvs_controller.ann import INPUT_NAMES, MLP, ANNLaw, layout, pattern_input
from annvs_controller.epipolar_law import EpipolarLaw
from annvs_controller.laws import JacobianLaw, Law, LawStep, Observation
from annvs_controller.limits import saturate
from annvs_controller.params import ServoParams
from annvs_learning import ray_cluster
from annvs_msgs_py.defaults import FRAME_DT, GAIN, JOINT_MARGIN, MAX_JOINT_VELOCITY
from annvs_msgs_py.topics import CAMERA_FRAME, N_POINTS
from annvs_scenarios.episodes import run_episode, scenario_scene
from annvs_scenarios.scenarios import (
    FAMILIES,
    MOVING_HORIZON,
    ROBOT_NAMES,
    ann_refusal,
    episode_conditions,
    family_refusal,
    robot_named,
    sample_scenario,
)
from annvs_sim.simulator import Simulator
from annvs_vision import targets
from annvs_vision.camera import CentralCamera

TRAIN_CONVERGE_PX = 0.1
MAX_TIME_STATIC = 8.0
MAX_TIME_MOVING = MOVING_HORIZON
TAIL_S = 1.0  # tail_error_px: mean ‖e‖ over the last second of an episode (moving targets)
TRACKING_SUCCESS_PX = 3.0  # a moving-target episode succeeds if it ends with tail_error_px below
SEED_START = 1000  # training seeds start here; evaluation uses seeds below (evaluate.py)
SYNTHETIC_SEED_START = 5_000_000  # scenarios of synthetic_states
FORMAT = "annvs-patterns-3"


@dataclass
class Labeller:
    """A law wrapper: ``actor`` drives the arm (None: the saturated teacher itself) while the
    teacher (the Jacobian law or the epipolar law, unsaturated) labels every observation with
    its Δq_k."""

    teacher: Law
    actor: Law | None = None
    qd_max: float = MAX_JOINT_VELOCITY
    name: str = "labeller"
    X: list = field(default_factory=list)
    Y: list = field(default_factory=list)
    Z: list = field(default_factory=list)  # point depths, m
    A: list = field(default_factory=list)  # actor's command, rad/s
    T: list = field(default_factory=list)  # teacher's saturated command, rad/s
    sources: list = field(default_factory=list)

    def step(self, obs: Observation) -> LawStep:
        taught = self.teacher.reference_step(obs)  # the composed Eq. 12: labels bit for bit
        qd_t = taught.qd
        qd_sat = saturate(qd_t, np.full(len(qd_t), self.qd_max))
        out = taught._replace(qd=qd_sat) if self.actor is None else self.actor.step(obs)
        self.X.append(pattern_input(obs.uv, obs.uv_star, obs.q, obs.dq_prev, obs.e_dot))
        self.Y.append(qd_t * FRAME_DT)  # Δq over the frame period the network is trained for
        self.Z.append(obs.depth)
        self.A.append(out.qd)
        self.T.append(qd_sat)
        self.sources.append(out.source)
        return out

    @property
    def feature_motion(self):
        """The driving law's model of Eq. 2 (``laws.Law``): the servo's target-motion estimate
        is the one that law sees when it runs alone."""
        return (self.actor or self.teacher).feature_motion


@dataclass(frozen=True)
class Config:
    """What every episode of one ``collect`` call shares."""

    model: str | None = None  # ANN model file: the ANN drives (DAgger / evaluation)
    teacher: str = "jacobian"  # TEACHERS: the law that labels (and drives without a model)
    family: str = "workspace"  # scenarios.FAMILIES: the scenarios and episode conditions
    converge_px: float = TRAIN_CONVERGE_PX
    noisy_converge_px: float = 0.0  # with pixel noise (0: run to max_time)
    max_time: float = MAX_TIME_STATIC
    gain: float = GAIN
    fallback: bool = False  # ANN falls back to the Jacobian law outside its training range
    refine: int = 0  # ANNLaw.refine: 0 = the network alone (training, DAgger)
    tracking_gain: float = 0.0  # the servo's; 0 for patterns: labels, M(x) at the teacher's gain
    max_joint_acceleration: float = 0.0  # the servo's; 0 for patterns: the teacher's own path
    check_singularities: bool = False  # the servo's; off for patterns, as above
    record: bool = True  # return the patterns (else only the per-episode summary)
    true_model: bool = False  # the laws get the family's true camera and mount (``law_models``)
    robot: str = "puma560"  # scenarios.ROBOT_NAMES: the arm
    joint_limit_avoidance: bool = True  # the laws' (a redundant arm's null-space task)
    features: str = "projected"  # Scene.feature_source: projected, or image (rendered, detected)
    target: str = "box"  # targets.named: the box's dots, or a fiducial target


TEACHERS = {"jacobian": JacobianLaw, "epipolar": EpipolarLaw}


def law_models(family: str, true_model: bool = False, robot: str = "puma560"
               ) -> tuple[tuple, tuple]:
    """The (arm, camera) the laws assume in ``family``'s world (``scenarios.CameraError``) for
    the arm ``robot`` (``scenarios.ROBOT_NAMES``): the nominal ones, or with ``true_model`` the
    true ones, as the labels of a network trained on data of the true camera; and the true
    (arm, camera): the simulated arm, the image."""
    robot, camera = robot_named(robot), CentralCamera()
    world = FAMILIES[family].camera_error.world(robot, camera)
    return (world if true_model else (robot, camera)), world


@dataclass
class Worker:
    """What one process of a ``collect`` pool holds for its episodes: the ``Config``, the laws'
    (arm, camera) and the true world (``law_models``), the ANN if ``cfg.model``; ``key`` tells
    a Ray worker process (reused across calls) which ``ray_chunk`` set it up; the target
    (``targets.named(cfg.target)``)."""

    cfg: Config
    key: tuple = ()

    def __post_init__(self):
        (self.robot, self.camera), self.world = law_models(self.cfg.family, self.cfg.true_model,
                                                           self.cfg.robot)
        self.mlp = MLP.load(self.cfg.model) if self.cfg.model else None
        self.target = targets.named(self.cfg.target)  # once: a target file is read here

    def episode(self, seed: int) -> dict:
        """One labelled episode: summary, and the patterns if ``cfg.record``. The scenario, the
        simulated arm and the image are the family's true world; the laws get
        ``law_models``'s."""
        cfg, robot, camera, (world, world_camera) = self.cfg, self.robot, self.camera, self.world
        family = FAMILIES[cfg.family]
        scenario = sample_scenario(int(seed), family.space, world, world_camera, self.target)
        c = episode_conditions(int(seed), family, scenario, world)
        max_time = cfg.max_time if c.kind == "static" else min(cfg.max_time, MAX_TIME_MOVING)
        teacher = TEACHERS[cfg.teacher](robot, camera, gain=cfg.gain, max_joint_velocity=np.inf,
                                        joint_limit_avoidance=cfg.joint_limit_avoidance)
        actor = None
        if self.mlp is not None:
            fallback = JacobianLaw(robot, camera, gain=cfg.gain) if cfg.fallback else None
            actor = ANNLaw(self.mlp, robot, camera, fallback, refine=cfg.refine)
        lab = Labeller(teacher, actor)
        scene = scenario_scene(scenario, CentralCamera(), c.motion, c.noise_px, c.focal_scale,
                               c.pp_offset, cfg.features, seed=int(seed))
        converge_px = cfg.converge_px if c.noise_px == 0 else cfg.noisy_converge_px
        # fresh sim: its clock starts at 0 whichever worker
        res = run_episode(scenario, lab, scene, max_time, FRAME_DT, converge_px,
                          sim=Simulator(world), params=ServoParams(
                              tracking_gain=cfg.tracking_gain,
                              max_joint_acceleration=(cfg.max_joint_acceleration,),
                              check_singularities=cfg.check_singularities))
        tail = res.errors[res.times >= res.time - TAIL_S] if res.steps else np.array([np.inf])
        out = {"seed": int(seed), "kind": c.kind, "reason": res.reason,
               "converged": res.converged, "tail_error_px": float(tail.mean()),
               "noise_px": c.noise_px,
               "success": res.converged if c.kind == "static" else
               res.reason == "timeout" and float(tail.mean()) < TRACKING_SUCCESS_PX,
               "steps": res.steps, "time": res.time, "final_error_px": res.final_error_px,
               "pose_error_mm": res.pose_error_mm, "pose_error_deg": res.pose_error_deg,
               "path_ratio": path_ratio(world, res.q),
               "not_ann_steps": sum(s != "ann" for s in lab.sources) if actor else 0,
               "moving_steps": res.moving_steps, "limit_steps": res.limit_steps}
        d = np.abs(np.array(lab.A[:60]) - np.array(lab.T[:60])).reshape(-1, robot.n) * FRAME_DT
        out["dq_diff60_max"] = float(d.max()) if d.size else float("nan")
        out["dq_diff60_mean"] = float(d.mean()) if d.size else float("nan")
        if cfg.record:
            out["X"] = np.array(lab.X).reshape(-1, layout(robot.n).size)
            out["Y"] = np.array(lab.Y).reshape(-1, robot.n)
            out["Z"] = np.array(lab.Z).reshape(-1, N_POINTS)
        return out


_worker: Worker | None = None  # this process's, in a pool (``_init_worker``) or a Ray task


def _init_worker(cfg: Config, key: tuple = ()) -> None:
    global _worker
    _worker = Worker(cfg, key)


def _episode(seed: int) -> dict:
    return _worker.episode(seed)


def path_ratio(robot, q: np.ndarray) -> float:
    """The camera centre's path length over the straight line from its first to its last
    position (1 = straight), from the joint positions q (K x joints) of an episode's law steps; NaN
    for a path shorter than 1 mm."""
    if len(q) < 2:
        return float("nan")
    p = np.array([robot.fkine(qk, CAMERA_FRAME)[:3, 3] for qk in q])
    chord = float(np.linalg.norm(p[-1] - p[0]))
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) / chord) \
        if chord > 1e-3 else float("nan")


def collect(seeds, cfg: Config = Config(), workers: int = 2, progress: bool = True,
            desc: str = "episodes", ray_address: str | None = None) -> list[dict]:
    """Run one episode per seed (in seed order, deterministic) on ``workers`` processes, or
    as Ray tasks with ``ray_address`` (``ray_chunk``: the same results, bit for bit)."""
    from tqdm import tqdm

    seeds = [int(s) for s in seeds]
    if cfg.model:  # here, not only in each worker: a pool respawns a worker that fails forever
        MLP.load(cfg.model)
    bar = tqdm(total=len(seeds), desc=desc, disable=not progress, unit="ep", smoothing=0.1)
    out = []
    if ray_address is not None:
        try:
            model = Path(cfg.model).read_bytes() if cfg.model else None  # travels as bytes
            out = ray_cluster.map_chunks(ray_chunk, (cfg, model), seeds, workers, ray_address,
                                         bar)
        finally:
            bar.close()
        return out
    if workers <= 1:
        _init_worker(cfg)
        for s in seeds:
            out.append(_episode(s))
            bar.update()
    else:
        with mp.get_context("fork").Pool(workers, _init_worker, (cfg,)) as pool:
            for r in pool.imap(_episode, seeds, chunksize=4):
                out.append(r)
                bar.update()
    bar.close()
    return out


def synthetic_states(seeds, family: str = "workspace", per_scenario: int = 200,
                     jitter: float = 0.05, robot: str = "puma560", target: str = "box",
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arm states around the servo paths of ``family``'s scenarios, without a servo run (what the
    ``factored`` network's exact targets need, ``factors.factor_targets``): per seed, joint angles
    on the segment from q0 to q* plus N(0, ``jitter``²) rad per joint, and the features (px) and
    depths (m) the camera sees there (the family's true camera and the arm ``robot``,
    ``law_models``; the ``target``'s points, ``targets.named``); states with a point outside
    the image are redrawn.
    Returns q (n, joints), s (n, 16, ``ann.pattern_input`` order), Z (n, 8)."""
    _, (robot, camera) = law_models(family, robot=robot)
    w, h = camera.imagesize
    Q, S, Z, seen = [], [], [], targets.named(target)
    for seed in seeds:
        sc = sample_scenario(int(seed), FAMILIES[family].space, robot, camera, seen)
        rng = np.random.default_rng([int(seed), 7])
        P = sc.target_pose[:3, :3] @ sc.points + sc.target_pose[:3, 3:]
        k = 0
        while k < per_scenario:
            q = sc.q_star + rng.uniform() * (sc.q0 - sc.q_star) + rng.normal(0.0, jitter,
                                                                             robot.n)
            uv, depth, _ = camera.project_point(P, robot.fkine(q, CAMERA_FRAME))
            if np.all(depth > 0) and np.all((uv >= 0) & (uv < [[w], [h]])):
                Q.append(q)
                S.append(uv.T.ravel())
                Z.append(depth)
                k += 1
    return np.array(Q).reshape(-1, robot.n), np.array(S).reshape(-1, 2 * N_POINTS), \
        np.array(Z).reshape(-1, N_POINTS)


def ray_chunk(cfg: Config, model: bytes | None, seeds: list[int]) -> list[dict]:
    """One Ray task (``ray_cluster.map_chunks``): the episode of each seed, on a worker process
    set up once per process and ``cfg`` (Ray reuses its worker processes). ``model``: the bytes
    of ``cfg.model``, written to this node's temp folder (a cluster node may not have the
    file)."""
    key = (cfg, hashlib.sha256(model).hexdigest() if model else None)
    if _worker is None or _worker.key != key:
        if model:
            path = Path(tempfile.gettempdir()) / f"annvs-model-{key[1][:16]}.safetensors"
            if not path.is_file() or path.read_bytes() != model:  # atomic: workers share it
                tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
                tmp.write_bytes(model)
                os.replace(tmp, path)
            _init_worker(replace(cfg, model=str(path)), key)
        else:
            _init_worker(cfg, key)
    return [_worker.episode(s) for s in seeds]


@dataclass
class Patterns:
    """A training set (module docstring: the file format)."""

    X: np.ndarray
    Y: np.ndarray
    episode: np.ndarray
    step: np.ndarray
    seeds: np.ndarray
    kinds: np.ndarray
    converged: np.ndarray
    meta: dict
    Z: np.ndarray  # (n, 8) point depths at each pattern, m (the teacher's, not a network input)

    @property
    def teacher(self) -> str:
        """The law that labelled the patterns (``TEACHERS``; files before it was recorded:
        the Jacobian law)."""
        return self.meta.get("law", {}).get("name", "jacobian")

    @classmethod
    def from_episodes(cls, results: list[dict], meta: dict) -> Patterns:
        lens = [len(r["X"]) for r in results]
        n_in = len(INPUT_NAMES)
        X = np.concatenate([r["X"] for r in results]) if results else np.zeros((0, n_in))
        Y = np.concatenate([r["Y"] for r in results]) if results else np.zeros((0, 6))
        Z = np.concatenate([r["Z"] for r in results]) if results else np.zeros((0, N_POINTS))
        steps = [np.arange(n, dtype=np.int32) for n in lens]
        p = cls(X, Y, np.repeat(np.arange(len(results), dtype=np.int32), lens),
                np.concatenate(steps) if steps else np.zeros(0, np.int32),
                np.array([r["seed"] for r in results], dtype=np.int64),
                np.array([r["kind"] for r in results], dtype=str),
                np.array([r["converged"] for r in results], dtype=bool), dict(meta), Z)
        p.meta["sha256"] = p.sha256()
        return p

    def __add__(self, other: Patterns) -> Patterns:
        """Aggregate two sets (DAgger): episodes of ``other`` come after these."""
        meta = dict(self.meta, seeds=list(self.meta.get("seeds", []))
                    + list(other.meta.get("seeds", [])), parts=[self.meta, other.meta])
        p = Patterns(np.vstack([self.X, other.X]), np.vstack([self.Y, other.Y]),
                     np.concatenate([self.episode, other.episode + len(self.seeds)]),
                     np.concatenate([self.step, other.step]),
                     np.concatenate([self.seeds, other.seeds]),
                     np.concatenate([self.kinds, other.kinds]),
                     np.concatenate([self.converged, other.converged]), meta,
                     np.vstack([self.Z, other.Z]))
        p.meta["sha256"] = p.sha256()
        return p

    def sha256(self) -> str:
        """SHA-256 of the float64 bytes of X, Y then Z."""
        h = hashlib.sha256(np.ascontiguousarray(self.X, np.float64).tobytes())
        h.update(np.ascontiguousarray(self.Y, np.float64).tobytes())
        h.update(np.ascontiguousarray(self.Z, np.float64).tobytes())
        return h.hexdigest()

    def save(self, path: str | Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as f:
            np.savez(f, X=self.X, Y=self.Y, Z=self.Z, episode=self.episode, step=self.step,
                     seeds=self.seeds, kinds=self.kinds, converged=self.converged,
                     meta=np.array(json.dumps(self.meta)))


def load(path: str | Path) -> Patterns:
    """Read a pattern file written by ``Patterns.save`` (no pickle); checks its SHA-256."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"pattern file {path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as z:
            p = Patterns(z["X"], z["Y"], z["episode"], z["step"], z["seeds"], z["kinds"],
                         z["converged"], json.loads(str(z["meta"])), z["Z"])
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
        raise ValueError(f"pattern file {path}: not a pattern file ({type(err).__name__})"
                         ) from None
    if p.meta.get("format") != FORMAT or p.sha256() != p.meta.get("sha256"):
        raise ValueError(f"pattern file {path}: wrong format or SHA-256 mismatch")
    return p


def code_version() -> str:
    """``git describe --always --dirty`` of the source tree, or "unknown"."""
    try:
        return subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True,
                              text=True, cwd=Path(__file__).parent, timeout=5,
                              check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def make_meta(seeds, cfg: Config) -> dict:
    """File metadata: law parameters, frame period, seeds, code version, time."""
    return {"format": FORMAT, "inputs": list(layout(robot_named(cfg.robot).n).names),
            "target": f"{cfg.teacher} law's joint change over one frame, before saturation (rad)",
            "law": {"name": cfg.teacher, "gain": cfg.gain, "interaction": "current",
                    "max_joint_velocity": MAX_JOINT_VELOCITY, "joint_margin": JOINT_MARGIN},
            "actor": cfg.teacher if cfg.model is None else f"ann:{Path(cfg.model).name}",
            "frame_dt": FRAME_DT, "converge_px": cfg.converge_px, "robot": cfg.robot,
            "family": cfg.family, "true_model": cfg.true_model, "target_name": cfg.target,
            "seeds": [int(s) for s in seeds],
            "code_version": code_version(), "created": datetime.now(UTC).isoformat()}


def build(seeds, cfg: Config = Config(), workers: int = 2, progress: bool = True,
          desc: str = "patterns", ray_address: str | None = None
          ) -> tuple[Patterns, list[dict]]:
    """Collect labelled episodes for ``seeds`` into a ``Patterns`` set (and the summaries)."""
    results = collect(seeds, cfg, workers, progress, desc, ray_address)
    summaries = [{k: v for k, v in r.items() if k not in ("X", "Y", "Z")} for r in results]
    return Patterns.from_episodes(results, make_meta(seeds, cfg)), summaries


def writable(path: Path) -> str:
    """Why a file cannot be written at ``path`` ('' if it can; makes the parent folder)."""
    if path.is_dir():
        return "is a directory, expected a file"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path.parent):
            pass
    except OSError as err:
        return err.strerror or str(err)
    return ""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Generate ANN training patterns (paper Sec. 5.1).")
    p.add_argument("--episodes", type=int, default=1000, help="number of servo runs")
    p.add_argument("--seed-start", type=int, default=SEED_START, help="first scenario seed")
    p.add_argument("--out", type=Path, default=Path("runs/patterns.npz"), help="output .npz")
    p.add_argument("--workers", type=int, default=mp.cpu_count(), help="processes")
    p.add_argument("--model", type=Path, default=None,
                   help="ANN model: the ANN drives, the Jacobian law labels (DAgger)")
    p.add_argument("--family", default="workspace", choices=list(FAMILIES),
                   help="scenario family (scenarios.FAMILIES; default: the whole distribution)")
    p.add_argument("--robot", default="puma560", choices=ROBOT_NAMES,
                   help="the arm (the PUMA 560 or one of example-robot-data's)")
    p.add_argument("--teacher", default="jacobian", choices=list(TEACHERS),
                   help="the law that labels the patterns (and drives without --model): the "
                        "Jacobian law (Eq. 12) or the paper's epipolar law (Eq. 13)")
    p.add_argument("--ray-address", metavar="ADDR", default=None,
                   help="run the episodes as Ray tasks: local (a Ray instance here, --workers "
                        "CPUs), auto, or HOST:PORT of a cluster (`ray start --head`)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    _check_args(p, args)
    if args.seed_start < SEED_START:
        print(f"warning: seeds below {SEED_START} are the evaluation set (evaluate.py)")
    try:
        return _run(args)
    except (OSError, ValueError) as err:  # an unusable model, an unwritable --out
        print(f"error: {err}", file=sys.stderr)
        return 1


def _check_args(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``p.error`` (exit 2, one line) for arguments ``annvs-dataset`` cannot run with."""
    if args.episodes < 1 or args.workers < 1:
        p.error("--episodes and --workers must be >= 1")
    if args.ray_address is not None and (why := ray_cluster.address_error(args.ray_address)):
        p.error(f"--ray-address {args.ray_address}: {why}")
    if args.seed_start < 0:
        p.error(f"--seed-start {args.seed_start}: expected >= 0")
    if why := writable(args.out):
        p.error(f"--out {args.out}: {why}")
    if why := family_refusal([args.family], args.robot):
        p.error(f"--family: {why}")
    if args.model is not None and (why := ann_refusal(args.robot, args.model)):
        p.error(f"--model: {why}")
    if args.model is not None:
        try:
            MLP.load(args.model)
        except (OSError, ValueError) as err:
            p.error(f"--model: {err}")


def _run(args: argparse.Namespace) -> int:
    seeds = range(args.seed_start, args.seed_start + args.episodes)
    cfg = Config(model=str(args.model) if args.model else None, family=args.family,
                 teacher=args.teacher, robot=args.robot)
    t0 = time.perf_counter()
    patterns, summaries = build(seeds, cfg, args.workers, not args.no_progress,
                                ray_address=args.ray_address)
    wall = time.perf_counter() - t0
    patterns.save(args.out)
    ok = sum(s["converged"] for s in summaries)
    where = f"{args.workers} workers" if args.ray_address is None else \
        f"Ray {args.ray_address}"
    print(f"{args.out}: {len(patterns.X)} patterns from {len(seeds)} episodes "
          f"({ok} converged) in {wall:.1f} s = {60 * len(seeds) / wall:.0f} episodes/min "
          f"on {where}; sha256 {patterns.meta['sha256'][:16]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
