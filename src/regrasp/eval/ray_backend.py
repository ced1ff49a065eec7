"""The Ray backend: each trial a Ray task, on a running cluster (``address``) or on a local Ray.

Ray retries a task whose worker process died (``max_retries``); a trial that still loses its worker
is recorded as failure reason "error", like one that raised. A Ray session that was already
initialised in this process (a notebook, a test) is used as it is and left running; one started
here is shut down at the end. Cluster nodes need regrasp installed, and the run folder on a shared
file system for the trials' pictures to reach it.
"""

from __future__ import annotations

import logging
import socket
from collections.abc import Generator, Sequence
from typing import Any

from regrasp.episode.outcome import TrialOutcome
from regrasp.errors import ConfigError, OptionalDependencyError
from regrasp.eval.job import Job
from regrasp.eval.trialfn import error_outcome, run_one

__all__ = ["run_ray", "check_ray_address"]

_log = logging.getLogger(__name__)
#: Seconds to wait for a TCP connection to the head node before calling the address unreachable.
CONNECT_TIMEOUT_S = 5.0
_DEFAULT_PORT = 6379


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise OptionalDependencyError("the ray backend", expected="the ray package installed",
                                      hint="pip install 'regrasp[ray]'") from None
    return ray


def check_ray_address(address: str, *, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Raise ConfigError unless the head node at ``address`` ("host:port" or "ray://host:port") accepts connections.

    Ray itself keeps retrying an unreachable address for minutes; this answers in ``timeout_s``.
    "auto" (the cluster this machine belongs to) is left to Ray.
    """
    if address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, sep, port_text = hostport.rpartition(":")
    if not sep:
        host, port_text = hostport, str(_DEFAULT_PORT)
    if not host or not port_text.isdigit():
        raise ConfigError(f"--ray-address {address!r}", expected="host:port, ray://host:port or auto")
    try:
        with socket.create_connection((host, int(port_text)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise ConfigError(f"--ray-address {address!r}", expected="a reachable Ray head node",
                          got=f"{type(exc).__name__}: {exc}",
                          hint="start one with `ray start --head`, or leave out --ray-address for a local Ray",
                          ) from None


def _init(ray: Any, address: str | None, workers: int) -> bool:
    """Initialise Ray unless it already is; return whether this call started it."""
    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.WARNING}
    if address:
        check_ray_address(address)
        try:
            ray.init(address=address, **kwargs)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise ConfigError(f"--ray-address {address!r}", expected="a Ray cluster to connect to",
                              got=f"{type(exc).__name__}: {exc}") from None
    else:
        ray.init(num_cpus=workers, include_dashboard=False, **kwargs)
    return True


def run_ray(
    jobs: Sequence[Job], *, fn_path: str, workers: int, max_retries: int, address: str | None = None
) -> Generator[TrialOutcome, None, None]:
    """Yield the outcome of every job as its Ray task finishes (in completion order)."""
    ray = _import_ray()
    started = _init(ray, address, workers)
    try:
        remote = ray.remote(num_cpus=1, max_retries=max_retries)(run_one)
        refs = {remote.remote(fn_path, job.spec.to_json(), job.out_dir): job for job in jobs}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    job = refs[ref]
                    try:
                        result = ray.get(ref)
                    except ray.exceptions.RayError as exc:  # worker lost after every retry, node died...
                        _log.warning("trial %s: %s", job.spec.key, exc)
                        yield error_outcome(job.spec, f"{type(exc).__name__}: {(str(exc).splitlines() or [''])[0]}")
                        continue
                    yield TrialOutcome.from_json(result)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
    finally:
        if started:
            ray.shutdown()
