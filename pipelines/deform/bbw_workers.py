"""The handles' BBW solves, in this process or spread over worker processes.

Handles are independent, so each worker solves some of them. Workers come from a
"forkserver" (where the platform has one, else "spawn"), never a fork of the caller: the
caller may already run torch or OpenMP threads, whose locks a fork copies in whatever state
they are. CHOLMOD's analyses cannot be pickled, so each worker rebuilds the shared problem
from A_FF and the coupling. Threads would not help: cvxopt's CHOLMOD calls hold the GIL.
"""

from __future__ import annotations

import multiprocessing
import sys
import types
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np
import scipy.sparse as sp

from pipelines.deform.bbw_settings import BBWSettings
from pipelines.deform.bbw_support import HandleProblem, handle_problem, solve_handle
from pipelines.deform.interior_point import Solved

_worker_problem: HandleProblem | None = None
UNGUARDED_MAIN = (
    "a BBW worker process died before it finished: out of memory, killed, or most often started "
    "from a script whose call is not under `if __name__ == \"__main__\":` (each worker runs the "
    "caller's main script again). Guard the call, or solve with one worker (workers=1, "
    "--bbw-workers 1)")


def solve_handles(A_ff: sp.csr_matrix, coupling: np.ndarray, tol: float, max_iter: int,
                  workers: int, settings: BBWSettings) -> tuple[np.ndarray, ...]:
    """Interior-point solves of all handles, warm-started from the unconstrained solution.

    Returns per handle (rows of the first array): the free weights, steps taken, the weights'
    change in the last step and whether it converged. The results do not depend on `workers`.
    """
    # Built here even when workers solve, so that a singular A_FF is this call's ValueError
    # rather than a broken pool.
    problem = handle_problem(A_ff, coupling, tol, max_iter, settings)
    columns = range(coupling.shape[1])
    if workers > 1:
        try:
            with ProcessPoolExecutor(workers, mp_context=worker_context(),
                                     initializer=_set_worker_problem,
                                     initargs=(A_ff, coupling, tol, max_iter, settings)) as pool:
                solved = list(pool.map(_solve_worker_handle, columns))
        except BrokenProcessPool as exc:
            raise BrokenProcessPool(UNGUARDED_MAIN) from exc
    else:
        solved = [solve_handle(problem, col) for col in columns]
    weights, steps, change, converged = zip(*solved, strict=True)
    return np.array(weights), np.array(steps), np.array(change), np.array(converged)


def worker_context() -> multiprocessing.context.BaseContext:
    """The multiprocessing context workers start from: a forkserver that has the modules in
    `_preloaded()` imported, or spawn where there is no forkserver.

    A forkserver is a fresh interpreter started once per process; each worker is a fork of it,
    so it starts with those modules imported instead of importing them again.
    """
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(_preloaded())
    return context


def _preloaded() -> list[str]:
    """This module and the ones the caller's main script imported.

    A forkserver or spawn worker runs the main script again (as `__mp_main__`) when the caller
    was started from a file; with its imports preloaded that costs nothing (for the `popout`
    console script the import of `pipelines.cli`, torch included, is seconds per worker).
    """
    main = sys.modules.get("__main__")
    names = {__name__}
    for value in vars(main).values() if main is not None else ():
        if isinstance(value, types.ModuleType):
            names.add(value.__name__)
        elif isinstance(value, type | types.FunctionType):
            names.add(value.__module__)
    return sorted(names - {"__main__", "__mp_main__"})


def _set_worker_problem(A_ff: sp.csr_matrix, coupling: np.ndarray, tol: float,
                        max_iter: int, settings: BBWSettings) -> None:
    """Worker-process initializer: build the shared problem for `_solve_worker_handle`."""
    global _worker_problem
    _worker_problem = handle_problem(A_ff, coupling, tol, max_iter, settings)


def _solve_worker_handle(col: int) -> Solved:
    """One handle's solve in a worker process."""
    return solve_handle(_worker_problem, col)
