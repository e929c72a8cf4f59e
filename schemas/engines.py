"""Engines: how work units (the runner's, the benchmark's shapes) are mapped onto workers.

An engine runs one function over a list of tasks and yields each task's outcome as it
completes. It knows nothing of stages, shards or manifests: the runner owns those, and a task
writes its own shards, so an engine only ever moves small records. The interface lives here, in
`schemas`, because producers (`datagen`) and consumers (`pipelines`) both run on engines.
`LocalEngine` (in-process or a local process pool) is the embedded default; any other engine is
found by name in ENGINE_CLASSES and imported only when chosen, so this module imports neither
Ray nor the package that holds its engine (`workflows.ray_engine`).
"""

from __future__ import annotations

import argparse
import importlib
import multiprocessing as mp
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

# Engines by name: "module:class" of each engine's class, imported when a command chooses it.
ENGINE_CLASSES = {"local": "schemas.engines:LocalEngine", "ray": "workflows.ray_engine:RayEngine"}
ENGINES = tuple(ENGINE_CLASSES)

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


def engine_class(name: str) -> type[Engine]:
    """The engine class registered as `name` in ENGINE_CLASSES, imported on first use."""
    if name not in ENGINE_CLASSES:
        raise ValueError(f"unknown engine {name!r}; choose one of {', '.join(ENGINES)}")
    module, _, attribute = ENGINE_CLASSES[name].partition(":")
    return getattr(importlib.import_module(module), attribute)


def make_engine(name: str, workers: int = 1, address: str | None = None,
                **options: Any) -> Engine:
    """The engine a command line names: `local` with `workers` processes, or another
    registered engine (`ray`) on the cluster at `address` (its own local cluster when None),
    with its engine-specific `options`."""
    if name == "local":
        if address:
            raise ValueError("--address needs --engine ray")
        return LocalEngine(workers)
    return engine_class(name)(address=address, **options)


def add_engine_options(parser: argparse.ArgumentParser) -> None:
    """Add --engine, --address and --workers."""
    parser.add_argument("--engine", choices=ENGINES, default="local",
                        help="local: this machine's processes (--workers); ray: one Ray task "
                        "per work unit, a batch of inputs or a shape (default: %(default)s)")
    parser.add_argument("--address", default=None,
                        help="Ray cluster address (with --engine ray; default: start a local "
                        "cluster of this machine's CPUs)")
    parser.add_argument("--workers", type=int, default=1,
                        help="local worker processes (with --engine local)")


def engine_from_args(args: argparse.Namespace) -> Engine:
    """The engine that --engine, --address and --workers name."""
    return make_engine(args.engine, workers=args.workers, address=args.address)


@contextmanager
def command_engine(args: argparse.Namespace, engine: Engine | None = None) -> Iterator[Engine]:
    """The engine a command runs on: the caller's (a workflow shares one across its stages),
    else the one its flags name, closed when the command ends."""
    if engine is not None:
        yield engine
        return
    with engine_from_args(args) as own:
        yield own
