"""A real Ray cluster set up as the README says: a token (``ray get-auth-token --generate``),
``ray start --head`` and a second node (``ray start --address``, its own temp dir) in
subprocesses, with their own ports and a HOME of the test's, so the token
(``~/.ray/auth_token``) is the test's own.
annvs-dataset and annvs-bench by HOST:PORT then give the local pool's results, and a wrong or
missing token and a stopped head give one line naming the cause, exit 1, within 15 s."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop_ray(temp_dirs: list[str]) -> None:
    """End the Ray processes of these temp dirs only (``ray stop`` would end every Ray on the
    machine)."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for proc in Path("/proc").iterdir():
            try:
                cmd = (proc / "cmdline").read_bytes().decode(errors="replace")
            except OSError:
                continue
            if proc.name.isdigit() and any(d in cmd for d in temp_dirs):
                with contextlib.suppress(OSError):
                    os.kill(int(proc.name), sig)
        time.sleep(1.0)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """One cluster for the module's tests (each start takes 9-12 s)."""
    tmp_path = tmp_path_factory.mktemp("ray")
    home = tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    env.update(HOME=str(home), RAY_USAGE_STATS_ENABLED="0")
    temp_dirs = [tempfile.mkdtemp(prefix="annvs-ray-", dir="/tmp") for _ in range(2)]
    port = free_port()
    address = f"127.0.0.1:{port}"
    try:  # the README's recipe: a token on the head, then the head (token mode: it has one)
        subprocess.run([BIN / "ray", "get-auth-token", "--generate"], env=env, check=True,
                       capture_output=True, timeout=60)
        subprocess.run([BIN / "ray", "start", "--head", "--port", str(port), "--num-cpus", "1",
                        "--temp-dir", temp_dirs[0], "--include-dashboard", "false"],
                       env=env, check=True, capture_output=True, timeout=120)
        # another node: it needs token mode and the head's token (here the same HOME's file)
        subprocess.run([BIN / "ray", "start", "--address", address, "--num-cpus", "1",
                        "--temp-dir", temp_dirs[1]], env=dict(env, RAY_AUTH_MODE="token"),
                       check=True, capture_output=True, timeout=120)
        yield address, env, tmp_path
    finally:
        stop_ray(temp_dirs)
        for d in temp_dirs:
            shutil.rmtree(d, ignore_errors=True)


def run(args: list, env: dict, timeout: float = 300) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    p = subprocess.run([str(a) for a in args], env=env, capture_output=True, text=True,
                       timeout=timeout)
    return p, time.monotonic() - t0


def test_a_real_cluster_by_host_port_gives_the_local_pools_results(cluster):
    address, env, tmp = cluster
    dataset = [BIN / "annvs-dataset", "--episodes", "12", "--no-progress"]
    local, _ = run([*dataset, "--workers", "2", "--out", tmp / "local.npz"], env)
    remote, _ = run([*dataset, "--ray-address", address, "--out", tmp / "ray.npz"], env)
    assert local.returncode == 0, local.stderr
    assert remote.returncode == 0, remote.stderr
    a, b = np.load(tmp / "local.npz"), np.load(tmp / "ray.npz")
    assert a["X"].shape[0] > 0 and np.array_equal(a["X"], b["X"]) and np.array_equal(a["Y"], b["Y"])
    sha = [line.rsplit("sha256 ", 1)[1] for p in (local, remote)
           for line in p.stdout.splitlines() if "sha256" in line]
    assert len(sha) == 2 and sha[0] == sha[1]
    bench = [BIN / "annvs-bench", "--starts", "4", "--families", "nominal", "--refine", "0",
             "--laws", "jacobian", "--no-progress"]
    local, _ = run([*bench, "--json", tmp / "local.json"], env)
    remote, _ = run([*bench, "--ray-address", address, "--json", tmp / "ray.json"], env)
    assert local.returncode == 0 and remote.returncode == 0, remote.stderr
    assert (tmp / "local.json").read_text() == (tmp / "ray.json").read_text()


def test_a_wrong_or_missing_token_and_a_stopped_head_say_so_in_one_line(cluster):
    address, env, tmp = cluster
    cmd = [BIN / "annvs-dataset", "--episodes", "4", "--no-progress", "--out", tmp / "p.npz",
           "--ray-address", address]
    empty = tmp / "empty_home"
    empty.mkdir()
    cases = [(dict(env, RAY_AUTH_TOKEN="not-the-token"), "refused this machine's Ray token"),
             (dict(env, HOME=str(empty)), "wants its Ray token and this machine has none")]
    for case_env, cause in cases:
        p, seconds = run(cmd, case_env)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 1 and len(lines) == 1, p.stderr
        assert cause in lines[0] and "ray get-auth-token" in lines[0], p.stderr
        assert seconds < 15
    host, port = address.rsplit(":", 1)
    down = f"{host}:{free_port()}"  # nothing listens there
    p, seconds = run([*cmd[:-1], down], env)
    assert p.returncode == 1 and p.stderr.strip().splitlines() == [
        f"error: --ray-address {down}: cannot reach {down} (Connection refused)"], p.stderr
    assert seconds < 15
