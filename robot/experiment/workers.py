"""Worker processes for the experiment: ``function(state, *task)`` over tasks, results in task order.

The workers are forked, so they inherit ``state`` (testers, circuits, fcl objects) as it is in the parent:
it is never pickled, only the small task tuples and the results are. Each worker runs torch on one thread, so
``workers`` processes use ``workers`` cores. Where fork is unavailable (Windows; macOS, where it is unsafe)
or ``workers <= 1`` the tasks run in this process, with the same results.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import torch

_STATE: Any = None  # what forked workers inherit


def available_cores() -> int:
    """Cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def can_fork() -> bool:
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


def _start_worker() -> None:
    torch.set_num_threads(1)


def _call(job: tuple[Callable[..., Any], tuple]) -> Any:
    function, task = job
    return function(_STATE, *task)


class WorkerPool:
    """``with WorkerPool(workers, state) as pool: for result in pool.map(function, tasks): ...``.

    ``function`` must be a module-level function (workers find it by name); it gets ``state`` first, then
    the task's items. Results come back in task order, each as soon as it and those before it are done. An
    exception in a task is raised by ``map`` in the parent; leaving the ``with`` block stops the workers."""

    def __init__(self, workers: int, state: Any):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers if can_fork() else 1
        self.state = state
        self._pool = None

    def __enter__(self) -> WorkerPool:
        global _STATE
        if self.workers > 1:
            _STATE = self.state  # set while the pool lives: a worker it replaces forks from it too
            self._pool = multiprocessing.get_context("fork").Pool(self.workers, initializer=_start_worker)
        return self

    def __exit__(self, *exc_info) -> None:
        global _STATE
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool, _STATE = None, None

    def map(self, function: Callable[..., Any], tasks: Iterable[tuple]) -> Iterator[Any]:
        if self._pool is None:
            return (function(self.state, *task) for task in tasks)
        return self._pool.imap(_call, ((function, tuple(task)) for task in tasks))
