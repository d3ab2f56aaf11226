"""The verdicts the experiment's loop works with, and who gives them.

A :class:`Judge` answers ``test(plans [B, D]) -> Verdicts``: the PR2 tester behind its adapter
(``robot.experiment.tester_judge``) or a fake in tests. :func:`safe_test` calls one so that a fault of the
judge fails only the plans it concerns (stage ``tester_error``) and never propagates.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import torch
from torch import Tensor

TESTER_ERROR = "tester_error"


@dataclass
class Verdicts:
    """A judge's answer for a batch of B plans. ``z`` / ``end_xy``: NaN where unknown. ``implicated``
    (optional, None where the judge does not say): ``[B, D]`` bool, the plan columns that only failing checks
    depend on (``robot.tester.stages.implicated_columns``); the others are vouched for by a passing one."""

    passed: Tensor  # [B] bool
    stage: list[str | None]  # first failing stage, None where passed
    z: Tensor  # [B] float64 final height of the object
    end_xy: Tensor  # [B, 2] float64 final xy of the object
    time_s: Tensor  # [B] float64 tester's time per plan (relative weights of the batch time)
    reason: list[str]
    implicated: Tensor | None = None  # [B, D] bool

    def rows(self, start: int, stop: int) -> Verdicts:
        """The verdicts of plans ``start`` .. ``stop - 1``."""
        return Verdicts(
            self.passed[start:stop],
            self.stage[start:stop],
            self.z[start:stop],
            self.end_xy[start:stop],
            self.time_s[start:stop],
            self.reason[start:stop],
            None if self.implicated is None else self.implicated[start:stop],
        )

    def outcome(self, j: int) -> dict[str, Any]:
        """Plan ``j``'s verdict as the matching :class:`Attempt` fields."""
        return {
            "passed": bool(self.passed[j]),
            "stage": self.stage[j],
            "z": float(self.z[j]),
            "end_xy": (float(self.end_xy[j, 0]), float(self.end_xy[j, 1])),
            "reason": self.reason[j],
        }


class Judge(Protocol):
    """What gives the loop its verdicts: the PR2 tester (``robot.experiment.tester_judge``) or a test's fake."""

    def test(self, plans: Tensor) -> Verdicts:
        """Verdicts for plans ``[B, D]`` in world coordinates."""


def vouched_columns(implicated: Tensor) -> list[int] | None:
    """The plan columns a verdict vouches for, from what it implicates (``implicated [D]`` bool), where it
    implicates some columns but not all; None where it implicates none or all of them (nothing to keep)."""
    if bool(implicated.all()) or not bool(implicated.any()):
        return None
    return (~implicated).nonzero().flatten().tolist()


def safe_test(judge: Judge, plans: Tensor) -> tuple[Verdicts, float]:
    """``(verdicts, wall seconds)`` of ``judge`` on ``plans`` [B, D]. An exception of the judge fails the
    plans it concerns (found by retesting one by one) with stage ``tester_error`` and the exception as
    reason; it never propagates."""
    start = time.perf_counter()
    try:
        verdicts = judge.test(plans)
        _check_length(verdicts, len(plans))
    except Exception:  # noqa: BLE001 - any fault of the judge becomes a failed attempt
        verdicts = _concat([_test_one(judge, plan) for plan in plans])
    return verdicts, time.perf_counter() - start


def _test_one(judge: Judge, plan: Tensor) -> Verdicts:
    try:
        verdicts = judge.test(plan[None])
        _check_length(verdicts, 1)
        return verdicts
    except Exception as error:  # noqa: BLE001
        nan = torch.tensor([float("nan")], dtype=torch.float64)
        return Verdicts(
            torch.tensor([False]),
            [TESTER_ERROR],
            nan,
            nan.repeat(1, 2),
            torch.zeros(1, dtype=torch.float64),
            [f"{type(error).__name__}: {error}"],
        )


def _check_length(verdicts: Verdicts, n: int) -> None:
    sizes = {
        len(verdicts.passed),
        len(verdicts.stage),
        len(verdicts.z),
        len(verdicts.end_xy),
        len(verdicts.time_s),
        len(verdicts.reason),
    }
    if sizes != {n}:
        raise ValueError(f"judge returned verdicts of sizes {sorted(sizes)} for {n} plans")


def _concat(parts: Sequence[Verdicts]) -> Verdicts:
    """One batch of ``parts``; where only some parts say what is implicated, the others implicate every
    column (nothing is vouched for)."""
    said = [p.implicated for p in parts if p.implicated is not None]
    implicated = None
    if said:
        width = said[0].shape[1]
        implicated = torch.cat([p.implicated if p.implicated is not None
                                else torch.ones(len(p.passed), width, dtype=torch.bool) for p in parts])
    return Verdicts(
        torch.cat([p.passed for p in parts]),
        [s for p in parts for s in p.stage],
        torch.cat([p.z for p in parts]),
        torch.cat([p.end_xy for p in parts]),
        torch.cat([p.time_s for p in parts]),
        [r for p in parts for r in p.reason],
        implicated,
    )
