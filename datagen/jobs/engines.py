"""Engines: how the runner's work units are mapped onto workers.

An engine runs one function over a list of tasks and yields each task's outcome as it
completes. It knows nothing of stages, shards or manifests: the runner owns those, and a task
writes its own shards, so an engine only ever moves small records. `LocalEngine` (in-process or
a local process pool) is the embedded default; the Ray engine lives in `workflows.ray_engine`.
"""

from __future__ import annotations

import multiprocessing as mp
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

ENGINES = ("local", "ray")

Progress = Callable[[int], None]
_progress: Any = None


@dataclass(frozen=True)
class Outcome:
    """What became of task `index`: its return value, or the error that lost it (a timeout,
    a worker lost more often than the engine retries)."""

    index: int
    value: Any = None
    error: BaseException | None = None


def report_progress(count: int = 1) -> None:
    """Advance the caller's progress bar by `count` inputs (a no-op where the engine has no
    live progress channel, as on Ray)."""
    if _progress is not None:
        _progress(count)


class Engine(ABC):
    """Maps a picklable function over tasks; yields outcomes in completion order."""

    name: str
    #: whether tasks' `report_progress` calls reach the caller's progress callback
    live_progress: bool = True

    @abstractmethod
    def map(self, fn: Callable[[Any], Any], tasks: Sequence[Any],
            progress: Progress) -> Iterator[Outcome]:
        """Run `fn(task)` for every task; a task's own exception propagates."""

    @abstractmethod
    def close(self) -> None:
        """Release what the engine started (a cluster connection)."""

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LocalEngine(Engine):
    """In-process for one worker, else a pool of `workers` spawned processes."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        if workers < 1:
            raise ValueError(f"--workers must be at least 1, got {workers}")
        self.workers = workers

    def map(self, fn: Callable[[Any], Any], tasks: Sequence[Any],
            progress: Progress) -> Iterator[Outcome]:
        if self.workers == 1:
            yield from _in_process(fn, tasks, progress)
        else:
            yield from _in_pool(fn, tasks, progress, self.workers)

    def close(self) -> None:
        """Nothing to release: a pool lives only as long as one `map`."""


def _in_process(fn: Callable[[Any], Any], tasks: Sequence[Any],
                progress: Progress) -> Iterator[Outcome]:
    global _progress
    for index, task in enumerate(tasks):
        _progress = progress
        try:
            value = fn(task)
        finally:
            _progress = None
        yield Outcome(index, value)


def _init_worker(queue: Any) -> None:
    global _progress
    _progress = queue.put


def _call(fn: Callable[[Any], Any], index: int, task: Any) -> tuple[int, Any]:
    return index, fn(task)


def _in_pool(fn: Callable[[Any], Any], tasks: Sequence[Any], progress: Progress,
             workers: int) -> Iterator[Outcome]:
    context = mp.get_context("spawn")
    queue = context.Manager().Queue()
    drainer = threading.Thread(target=_drain, args=(queue, progress), daemon=True)
    drainer.start()
    try:
        with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker,
                                 initargs=(queue,)) as pool:
            futures = {pool.submit(_call, fn, i, task) for i, task in enumerate(tasks)}
            while futures:
                done, futures = wait(futures, return_when=FIRST_COMPLETED)
                for future in done:
                    index, value = future.result()
                    yield Outcome(index, value)
    except BrokenProcessPool as exc:
        raise RuntimeError(
            "a worker process died (out of memory or a native crash); committed units are "
            "kept: rerun the same command to resume"
        ) from exc
    finally:
        queue.put(None)
        drainer.join(timeout=5)


def _drain(queue: Any, progress: Progress) -> None:
    while (count := queue.get()) is not None:
        progress(count)


def make_engine(name: str, workers: int = 1, address: str | None = None,
                **ray_options: Any) -> Engine:
    """The engine a command line names: `local` with `workers` processes, or `ray` on the
    cluster at `address` (a local cluster of this machine's CPUs when None)."""
    if name == "local":
        if address:
            raise ValueError("--address needs --engine ray")
        return LocalEngine(workers)
    if name == "ray":
        from workflows.ray_engine import RayEngine

        return RayEngine(address=address, **ray_options)
    raise ValueError(f"unknown engine {name!r}; choose one of {', '.join(ENGINES)}")
