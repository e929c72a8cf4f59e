"""The Ray engine: every work unit is one Ray task.

`ray.init(address=...)` joins a running cluster, or with no address starts a local one of this
machine's CPUs. Tasks are retried when their worker or node dies (`max_retries`); an
application exception is not retried (it is the stage's, and the runner records it). No more
units are in flight than the cluster has CPU slots for them, so results (small records: a task
writes its own shards) never pile up in the object store. A unit that runs past `unit_timeout`
seconds is cancelled and reported lost; a rerun of the command retries it.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import ray
from ray.exceptions import RayError, RayTaskError

from schemas.engines import Engine, Outcome, Progress

# Environment a worker on another node needs for the stages to behave as on the driver.
FORWARDED_ENV = ("ANNY_CACHE_DIR", "WARP_CACHE_PATH", "PYOPENGL_PLATFORM")
POLL_SECONDS = 1.0
CONNECT_SECONDS = 5.0


class UnitTimeoutError(TimeoutError):
    """A unit ran longer than the engine's per-unit timeout and was cancelled."""


def _run(fn: Callable[[Any], Any], task: Any) -> Any:
    return fn(task)


def _check_reachable(address: str) -> None:
    """Fail in seconds on a HOST:PORT nobody answers on (Ray itself retries for minutes)."""
    host, _, port = address.rpartition(":")
    if "://" in address or not port.isdigit():
        return  # "auto" or a ray:// client address: Ray resolves those itself
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_SECONDS).close()
    except OSError as exc:
        raise ValueError(f"cannot reach a Ray cluster at {address}: nothing answers there "
                         f"within {CONNECT_SECONDS:g} s ({exc.strerror or exc})") from exc


class RayEngine(Engine):
    """Ray tasks with retries on lost workers, a per-unit timeout and bounded in-flight work.

    Parameters
    ----------
    address
        A cluster's address (`ray start --head` prints it; "auto" finds a local one); None
        starts a local cluster.
    num_cpus
        CPUs of a local cluster (default: all); ignored with an address.
    cpus_per_unit
        CPUs Ray reserves per task.
    max_retries
        How often a unit whose worker or node died is run again.
    unit_timeout
        Seconds from a unit's submission (retries included) before it is cancelled.
    in_flight
        Most units submitted at once (default: the cluster's CPUs / `cpus_per_unit`).
    """

    name = "ray"
    live_progress = False

    def __init__(self, address: str | None = None, num_cpus: int | None = None,
                 cpus_per_unit: float = 1.0, max_retries: int = 3,
                 unit_timeout: float | None = None, in_flight: int | None = None) -> None:
        if cpus_per_unit <= 0 or max_retries < 0 or (in_flight is not None and in_flight < 1):
            raise ValueError("cpus_per_unit must be positive, max_retries non-negative and "
                             "in_flight at least 1")
        self.address, self.num_cpus = address or None, num_cpus
        self.cpus_per_unit, self.max_retries = cpus_per_unit, max_retries
        self.unit_timeout, self.in_flight = unit_timeout, in_flight
        self._started = False

    def connect(self) -> None:
        """Join or start the cluster, unless this process is connected already."""
        if ray.is_initialized():
            return
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if self.address is None:
            options["num_cpus"] = self.num_cpus
        else:
            env = {k: os.environ[k] for k in FORWARDED_ENV if k in os.environ}
            options["runtime_env"] = {"env_vars": env}
            _check_reachable(self.address)
        try:
            ray.init(address=self.address, **options)
        except (ConnectionError, RuntimeError) as exc:
            raise ValueError(f"cannot reach a Ray cluster at {self.address}: {exc}") from exc
        self._started = True

    def slots(self) -> int:
        """How many units the cluster can run at once."""
        if self.in_flight is not None:
            return self.in_flight
        cpus = ray.cluster_resources().get("CPU", 1.0)
        return max(1, int(cpus // self.cpus_per_unit))

    def map(self, fn: Callable[[Any], Any], tasks: Sequence[Any],
            progress: Progress) -> Iterator[Outcome]:
        self.connect()
        remote = ray.remote(_run).options(num_cpus=self.cpus_per_unit,
                                          max_retries=self.max_retries, retry_exceptions=False)
        fn_ref = ray.put(fn)
        queue = list(enumerate(tasks))[::-1]
        running: dict[ray.ObjectRef, tuple[int, float]] = {}
        limit = self.slots()
        try:
            while queue or running:
                while queue and len(running) < limit:
                    index, task = queue.pop()
                    running[remote.remote(fn_ref, task)] = (index, time.monotonic())
                ready, _ = ray.wait(list(running), num_returns=1, timeout=POLL_SECONDS)
                for ref in ready:
                    index, _ = running.pop(ref)
                    yield self._outcome(index, ref)
                yield from self._expire(running)
        finally:  # interrupted or failed: stop what is still running (nothing of it commits)
            for ref in running:
                ray.cancel(ref, force=True)

    def _outcome(self, index: int, ref: ray.ObjectRef) -> Outcome:
        try:
            return Outcome(index, ray.get(ref))
        except RayTaskError as exc:
            raise exc.as_instanceof_cause() from None
        except RayError as exc:  # lost more often than max_retries, or cancelled
            return Outcome(index, error=exc)

    def _expire(self, running: dict[ray.ObjectRef, tuple[int, float]]) -> Iterator[Outcome]:
        if self.unit_timeout is None:
            return
        now = time.monotonic()
        for ref, (index, since) in list(running.items()):
            if now - since > self.unit_timeout:
                ray.cancel(ref, force=True)
                del running[ref]
                yield Outcome(index, error=UnitTimeoutError(
                    f"unit ran past the {self.unit_timeout:g} s timeout and was cancelled"))

    def close(self) -> None:
        if self._started:
            ray.shutdown()
            self._started = False
