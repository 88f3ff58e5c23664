"""Fixtures for tests that run real ROS 2 processes in an isolated graph.

The test process sets its ROS environment at start (``environment.setup``). Each ``ros``
fixture gets its own ROS_DOMAIN_ID (reserved: ``launch.reserved_domain_id``),
localhost-only discovery and annvs's Fast DDS profile (fastdds.xml), an rclpy node in the test
process on that domain, and a launcher
whose children are stopped (SIGINT, SIGTERM, SIGKILL) when the test ends.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from annvs_rclpy import environment, launch

environment.setup()  # the test process's ROS environment, as every annvs process sets it


class RosGraph:
    def __init__(self, tmp_path: Path):
        import rclpy

        self.tmp_path = tmp_path
        self._domain = launch.reserved_domain_id()
        self.env = launch.ros_env(self._domain.__enter__())
        self._saved = {k: os.environ.get(k) for k in self.env}
        os.environ.update(self.env)
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("annvs_test", context=self.context)
        from rclpy.executors import SingleThreadedExecutor

        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.procs: list = []

    def spawn(self, script: str, params: dict | None = None, args: list[str] | None = None):
        """Start an entry script of this venv as a child process (log in tmp_path)."""
        cmd = launch.node_command(script, params)
        if args:
            cmd += args
        log = self.tmp_path / f"{script}-{len(self.procs)}.log"
        proc = launch.start(cmd, self.env, log)
        self.procs.append(proc)
        return proc

    def spawn_python(self, code: str, *args: str):
        """Run ``python -c code args`` as a child process (log in tmp_path)."""
        log = self.tmp_path / f"python-{len(self.procs)}.log"
        proc = launch.start([sys.executable, "-c", code, *args], self.env, log)
        self.procs.append(proc)
        return proc

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, cond: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return cond()

    def set_params(self, node: str, **values) -> list:
        """The SetParametersResult of each value, set one at a time on ``node``."""
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(self.node, node)
        assert client.wait_for_services(timeout_sec=20.0)
        results = []
        for name, value in values.items():
            for _ in range(3):  # a request sent as the reply path is still matching can be lost
                future = client.set_parameters([Parameter(name, value=value)])
                if self.spin_until(future.done, 5.0):
                    break
            assert future.done(), f"{node}: no reply to set_parameters {name}"
            results.append(future.result().results[0])
        return results

    def collect(self, msg_type, topic: str, qos=None) -> list:
        """Subscribe and return the list the messages are appended to."""
        from annvs_msgs_py import qos as q

        box: list = []
        self.node.create_subscription(msg_type, topic, box.append, qos or q.STREAM)
        return box

    def close(self) -> None:
        import rclpy

        for p in self.procs:
            launch.stop(p)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._domain.__exit__(None, None, None)
        for k, v in self._saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.fixture(scope="module")
def robot():
    from annvs_sim.puma560 import Puma560

    return Puma560()


@pytest.fixture(scope="module")
def camera():
    from annvs_vision.camera import CentralCamera

    return CentralCamera()


@pytest.fixture
def ros(tmp_path):
    graph = RosGraph(tmp_path)
    yield graph
    graph.close()


@pytest.fixture
def narrow_model(tmp_path) -> Path:
    """The shipped network with its input range narrowed to the middle half, where inputs
    leave it often (the shipped ranges reach the joint limits: its large-roll runs go there)."""
    from annvs_controller.ann import MLP, SHIPPED_MODEL, save_model

    shipped = MLP.load(SHIPPED_MODEL)
    t = dict(shipped.tensors)
    span = t["x_max"] - t["x_min"]
    t["x_min"], t["x_max"] = t["x_min"] + span / 4, t["x_max"] - span / 4
    path = tmp_path / "narrow.safetensors"
    save_model(path, t, "factored", shipped.frame_dt, shipped.gain)
    return path
