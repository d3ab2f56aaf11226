"""WorkerPool: forked workers that inherit their state, results in task order, errors raised in the parent."""

import os

import pytest

from robot.experiment.workers import WorkerPool, can_fork


def _scaled(state, value):
    return state["factor"] * value, os.getpid()


def _fails_on_three(state, value):
    if value == 3:
        raise ValueError(f"task {value} failed")
    return value


@pytest.mark.parametrize("workers", [1, 2])
def test_results_come_back_in_task_order_from_inherited_state(workers):
    with WorkerPool(workers, {"factor": 10}) as pool:
        results = list(pool.map(_scaled, [(v,) for v in range(12)]))
    assert [value for value, _ in results] == [10 * v for v in range(12)]
    processes = {pid for _, pid in results}
    if workers == 1 or not can_fork():
        assert processes == {os.getpid()}
    else:
        assert os.getpid() not in processes


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_task_raises_in_the_parent(workers):
    with pytest.raises(ValueError, match="task 3 failed"), WorkerPool(workers, None) as pool:
        list(pool.map(_fails_on_three, [(v,) for v in range(6)]))


def test_workers_must_be_positive():
    with pytest.raises(ValueError, match="workers must be >= 1"):
        WorkerPool(0, None)
