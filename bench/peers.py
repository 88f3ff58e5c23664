"""The control step of annvs vs ViSP 3.5 (C++) and Corke's MVTB core, timed back to back.

    .venv/bin/python bench/peers.py [--rounds 5] [--n-rep 50] [--json out/peers.json]

Builds the ViSP peer (``shared/peers/visp``: ``ibvs_peer.cpp``, ``build.sh``) into
``--build-dir`` when ``libvisp-dev``, ``g++`` and ``pkg-config`` are installed (else prints the
``apt-get`` line and exits 2). Each round runs the peer (its three free-flying-camera scenarios,
both gains, ``n_rep`` timing repetitions) and then times annvs per call on the same states: the
features of annvs's own replay of the peer's servo runs (Eq. 4 and the exponential map, which
reproduces ViSP's iteration counts). The joint-space rows pair those features with PUMA 560 joint
states of the default scenario (ViSP's joint mode uses a fixed 6x6 eJe instead of a robot
Jacobian); the ANN rows use the default scenario's own observations (the peer's scenarios are
outside the network's training range). Ratios are per round; the table shows medians over rounds.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
from control_step import REFINED, Recorder
from report import Report, add_json_argument

from annvs_controller.ann import SHIPPED_MODEL, ANNLaw
from annvs_controller.epipolar_law import EpipolarLaw
from annvs_controller.laws import JacobianLaw, Observation, ibvs_velocity
from annvs_scenarios.episodes import run_episode
from annvs_scenarios.scenarios import default_scenario
from annvs_sim.puma560 import Puma560
from annvs_vision.camera import CentralCamera

ROOT = Path(__file__).resolve().parents[1]
PEER_DIR = ROOT.parent / "shared" / "peers" / "visp"
APT = "apt-get install -y libvisp-dev g++ pkg-config"


def build_peer(peer_dir: Path, build_dir: Path) -> Path:
    """The peer binary, (re)built when missing or older than its source; exits 2 without tools."""
    missing = [t for t in ("g++", "pkg-config") if shutil.which(t) is None]
    if not missing and subprocess.run(["pkg-config", "--exists", "visp"]).returncode != 0:
        missing.append("libvisp-dev (pkg-config finds no visp)")
    if missing:
        print(f"bench/peers.py: the ViSP peer needs {', '.join(missing)}: run `{APT}` "
              "(Debian 12 ships ViSP 3.5.0)", file=sys.stderr)
        sys.exit(2)
    exe = build_dir / "ibvs_peer"
    sources = [peer_dir / "ibvs_peer.cpp", peer_dir / "build.sh"]
    if not exe.exists() or exe.stat().st_mtime < max(s.stat().st_mtime for s in sources):
        subprocess.run(["sh", str(peer_dir / "build.sh"), str(build_dir)], check=True,
                       stdout=subprocess.DEVNULL)
    return exe


def read_scenarios(path: Path) -> list[dict]:
    """The peer's scenario file (format: shared/peers/visp/README.md)."""
    tok = iter(path.read_text().split())
    out = []
    for _ in range(int(next(tok))):
        name, n = next(tok), int(next(tok))
        def take(k: int) -> np.ndarray:
            return np.array([float(next(tok)) for _ in range(k)])
        s = {"name": name, "P": take(3 * n).reshape(3, n), "T_star": take(16).reshape(4, 4),
             "T0": take(16).reshape(4, 4), "uv_star": take(2 * n).reshape(2, n)}
        s["fx"], s["fy"], s["u0"], s["v0"], s["eterm"], s["maxit"] = take(6)
        s["gains"] = take(int(next(tok)))
        out.append(s)
    return out


def replay(s: dict, gain: float) -> tuple[list[tuple], int]:
    """annvs's run of one peer case: v = -λ L⁺ e, T <- T exp(v); states (uv, Z, uv*, Z*) and the
    number of updates, as the peer counts them (stop before an update once ‖e‖ < eterm px)."""
    cam = CentralCamera(f=s["fx"] * 1e-5, rho=1e-5, pp=(s["u0"], s["v0"]))
    _, depth_star, _ = cam.project_point(s["P"], s["T_star"])
    T, states = pin.SE3(s["T0"]), []
    for n in range(int(s["maxit"]) + 1):
        uv, depth, _ = cam.project_point(s["P"], T.homogeneous)
        states.append((uv, depth, s["uv_star"], depth_star))
        if np.linalg.norm(uv - s["uv_star"]) < s["eterm"]:
            return states, n
        T = T * pin.exp6(pin.Motion(ibvs_velocity(uv, s["uv_star"], depth, cam, gain)))
    return states, int(s["maxit"])


def per_call_us(fn, items: list) -> np.ndarray:
    """Wall time (µs) of each call fn(item), after a warm-up pass."""
    for it in items[:50]:
        fn(it)
    out = np.empty(len(items))
    clock = time.perf_counter_ns
    for k, it in enumerate(items):
        t0 = clock()
        fn(it)
        out[k] = clock() - t0
    return out / 1e3


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=5, help="peer run + annvs timing, repeated")
    p.add_argument("--n-rep", type=int, default=50, help="the peer's timing repetitions")
    p.add_argument("--peer-dir", type=Path, default=PEER_DIR)
    p.add_argument("--build-dir", type=Path, default=ROOT / "build" / "visp-peer")
    add_json_argument(p)
    a = p.parse_args()
    exe = build_peer(a.peer_dir, a.build_dir)
    scen_file = a.peer_dir / "scenarios.txt"
    robot, camera = Puma560(), CentralCamera()
    visp0 = json.loads(subprocess.run([str(exe), str(scen_file), "1"], check=True,
                                      capture_output=True, text=True).stdout)
    visp_its = {(r["scenario"], r["lambda"]): r["n_updates"] for r in visp0["runs"]}
    states, cases = [], []
    for s in read_scenarios(scen_file):
        for gain in s["gains"]:
            st, n = replay(s, float(gain))
            states += [(x, float(gain)) for x in st]
            cases.append((s["name"], float(gain), n, visp_its[(s["name"], float(gain))]))
    rec = Recorder(JacobianLaw(robot, camera))
    run_episode(default_scenario(robot), rec)
    qs = [o.q for o in rec.obs]
    joint_obs = [Observation(uv, uvs, z, zs, qs[k % len(qs)], np.zeros(6), 0.02)
                 for k, ((uv, z, uvs, zs), _) in enumerate(states)]
    jac = JacobianLaw(robot, camera)
    ann = ANNLaw.load(SHIPPED_MODEL, robot, camera, refine=0)
    refined = ANNLaw.load(SHIPPED_MODEL, robot, camera, refine=REFINED)
    epi = EpipolarLaw(robot, camera)
    assert all(ann.step(o).source == "ann" for o in rec.obs), \
        "default-scenario observation outside training range"
    rows_annvs = {
        "ibvs_velocity": lambda: per_call_us(
            lambda x: ibvs_velocity(x[0][0], x[0][2], x[0][1], camera, x[1]), states),
        "mvtb": lambda: per_call_us(
            lambda x: -x[1] * np.linalg.pinv(camera.visjac_p(x[0][0], x[0][1]))
            @ (x[0][0] - x[0][2]).T.ravel(), states),
        "jacobian": lambda: per_call_us(jac.step, joint_obs),
        "jacobian_ref": lambda: per_call_us(jac.reference_step, joint_obs),
        "ann": lambda: per_call_us(ann.step, rec.obs),
        "ann_refined": lambda: per_call_us(refined.step, rec.obs),
        "ann_ref": lambda: per_call_us(ann.reference_step, rec.obs),
        "epipolar": lambda: per_call_us(epi.step, rec.obs),
    }
    rounds = []
    for _ in range(a.rounds):
        visp = json.loads(subprocess.run([str(exe), str(scen_file), str(a.n_rep)], check=True,
                                         capture_output=True, text=True).stdout)
        r = {k: float(np.median(f())) for k, f in rows_annvs.items()}
        for mode in ("camera", "joint"):
            r[f"visp_{mode}"] = float(np.median([x["control_step"]["median_us"]
                                                 for x in visp["runs"]
                                                 if x["mode"].startswith(mode)]))
        rounds.append(r)
    med = {k: float(np.median([r[k] for r in rounds])) for k in rounds[0]}

    def ratio(k: str, base: str) -> float:
        return float(np.median([r[k] / r[base] for r in rounds]))

    rep = Report("peers")
    rep.note(f"ViSP {visp0['visp_version']} (LAPACK: {visp0['visp_lapack_backend']}), "
             f"{a.rounds} rounds, {len(states)} feature states, {len(rec.obs)} ANN observations; "
             f"load average {rep.data['load_average_1min']:.2f} on {rep.data['cpu_count']} cores\n")
    rep.table("iterations", [("peer case", "s"), ("λ", "g"), ("annvs updates", "d"),
                             ("ViSP updates", "d")], cases)
    spec = [
        ("camera twist v = −λL⁺e, 8 points: ViSP `EYEINHAND_CAMERA` vs annvs `ibvs_velocity`",
         "visp_camera", "ibvs_velocity"),
        ("the same vs Corke's MVTB core (`visjac_p` + `np.linalg.pinv`), transcribed",
         "visp_camera", "mvtb"),
        ("joint-space law: ViSP `EYEINHAND_L_cVe_eJe` vs `JacobianLaw.step` (compiled)",
         "visp_joint", "jacobian"),
        ("the same vs `JacobianLaw.reference_step` (the step before issue 14)",
         "visp_joint", "jacobian_ref"),
        ("ViSP joint step vs `ANNLaw.step` (compiled, models/ann.safetensors, the network alone)",
         "visp_joint", "ann"),
        (f"the same with `ann_refine` {REFINED} (two corrections against the forward model: "
         "+ L, J_θ)", "visp_joint", "ann_refined"),
        ("the same vs `ANNLaw.reference_step` (the step before issue 14)",
         "visp_joint", "ann_ref"),
        ("ViSP joint step vs `EpipolarLaw.step` (Eq. 13, numpy; the default scenario's states)",
         "visp_joint", "epipolar"),
    ]
    rep.table("control_step", [("per control step (median over rounds)", "s"),
                               ("ViSP µs", ".1f"), ("annvs µs", ".1f"), ("annvs / ViSP", ".2f")],
              [(name, med[v], med[k], ratio(k, v)) for name, v, k in spec])
    rep.data["extra"] = {"rounds": rounds, "visp_microbench": visp0[
        "microbench_planar8_initial_state"]}
    rep.write(a.json)


if __name__ == "__main__":
    main()
