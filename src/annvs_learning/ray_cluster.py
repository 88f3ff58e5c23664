"""Ray for the episode pools of ``annvs-dataset``, ``annvs-train`` and ``annvs-bench``
(``--ray-address``): the address, the session, the cluster's token, and a map of seed chunks
onto Ray tasks. Nothing here knows what an episode is: ``map_chunks`` runs a task function the
caller names (``dataset.ray_chunk``).
"""

from __future__ import annotations

import contextlib
import os
import socket
import sys
from collections.abc import Callable


def address_error(address: str) -> str:
    """Why ``address`` is not a Ray address ('' if it is): ``local`` (start a Ray instance
    here), ``auto`` (the cluster ``ray start`` made on this machine), ``HOST:PORT`` or
    ``ray://HOST:PORT`` (Ray Client)."""
    if address in ("local", "auto"):
        return ""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536 or any(
            c.isspace() or c in "/@" for c in host):
        return "expected local, auto, HOST:PORT or ray://HOST:PORT"
    return ""


@contextlib.contextmanager
def session(address: str, workers: int = 2):
    """Ray as a context yielding the ``ray`` module: the session of this process if there is
    one, else one started here with ``workers`` CPUs (``local``) or connected to ``address``,
    shut down on exit. ValueError (one line) for a bad address, no Ray installed, or no cluster
    there."""
    if why := address_error(address):
        raise ValueError(f"--ray-address {address}: {why}")
    try:
        import ray
    except ImportError:
        raise ValueError("--ray-address needs Ray: pip install '.[ray]'") from None
    if ray.is_initialized():
        yield ray
        return
    kw = {"num_cpus": workers} if address == "local" else {"address": address}
    if address not in ("local", "auto"):  # ray.init waits minutes for a head that is not there
        host, _, port = address.removeprefix("ray://").rpartition(":")
        try:
            socket.create_connection((host, int(port)), timeout=10).close()
        except OSError as err:
            raise ValueError(f"--ray-address {address}: cannot reach {host}:{port} "
                             f"({err.strerror or err})") from None
    if address not in ("local", "auto") and not address.startswith("ray://") and (
            why := token_error(address)):
        raise ValueError(f"--ray-address {address}: {why}")
    try:
        ray.init(include_dashboard=False, log_to_driver=False, logging_level="ERROR", **kw)
    except Exception as err:  # noqa: BLE001 (ConnectionError, RuntimeError, ...: say which)
        raise ValueError(f"--ray-address {address}: cannot connect to Ray "
                         f"({type(err).__name__}: {str(err).strip().splitlines()[0]})") from None
    try:
        yield ray
    finally:
        ray.shutdown()


@contextlib.contextmanager
def _quiet_stderr():
    """File descriptor 2 to /dev/null meanwhile (what C++ code writes there too)."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)


def token_error(address: str) -> str:
    """Why the Ray cluster at ``address`` (HOST:PORT of its head) refuses this process ('' if
    it does not), asked of its GCS in about a second (``ray.init`` retries for 20 s).

    Ray 2.60's ``ray start --head`` turns token authentication on and keeps its token in
    ``~/.ray/auth_token`` (``ray get-auth-token`` prints it), but a driver given an address
    sends it only with ``RAY_AUTH_MODE=token``. So, as Ray itself does for a local cluster,
    token mode is turned on here when this machine has a token (``RAY_AUTH_TOKEN``,
    ``RAY_AUTH_TOKEN_PATH`` or ``~/.ray/auth_token``) and ``RAY_AUTH_MODE`` is unset. Ray has
    no public API for either step: the two calls below are its own (ray._private, ray._raylet)."""
    from ray._private.authentication.authentication_token_setup import (
        maybe_enable_token_auth_if_token_available,
    )
    from ray._raylet import AuthenticationTokenLoader, GcsClient
    from ray.exceptions import AuthenticationError

    try:
        with _quiet_stderr():  # Ray logs each attempt itself, to fd 2, from C++ and Python
            maybe_enable_token_auth_if_token_available(warn_if_disabled=False)
            GcsClient(address=address)
    except AuthenticationError:
        if AuthenticationTokenLoader.instance().has_token(ignore_auth_mode=True):
            return ("the cluster refused this machine's Ray token (RAY_AUTH_TOKEN, "
                    "RAY_AUTH_TOKEN_PATH or ~/.ray/auth_token; RAY_AUTH_MODE="
                    f"{os.environ.get('RAY_AUTH_MODE', 'unset')}): use the head's, "
                    "printed there by `ray get-auth-token`")
        return ("the cluster wants its Ray token and this machine has none: put the head's "
                "(`ray get-auth-token` there) in ~/.ray/auth_token or RAY_AUTH_TOKEN")
    return ""


def map_chunks(task: Callable, args: tuple, seeds: list[int], workers: int, address: str,
               bar) -> list:
    """``task(*args, chunk)`` for chunks of ``seeds`` as Ray tasks (one CPU each; ``args`` put
    in the object store once), in a ``session``: the results concatenated in seed order, the
    bar advanced as chunks finish. The workers import ``task``'s module: on a cluster, every
    node needs the same code installed."""
    with session(address, workers) as ray:
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        size = max(1, min(8, len(seeds) // (4 * cpus)))  # ~4 tasks per CPU, at most 8 episodes
        remote = ray.remote(num_cpus=1, max_retries=3)(task)
        refs_args = [ray.put(a) for a in args]
        chunks = [seeds[i:i + size] for i in range(0, len(seeds), size)]
        refs = [remote.remote(*refs_args, c) for c in chunks]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list = [None] * len(refs)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                results[index[ref]] = ray.get(ref)
                bar.update(len(results[index[ref]]))
        return [r for chunk in results for r in chunk]
