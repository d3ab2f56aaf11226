"""The PR2 tester (``robot.tester``) behind the loop's small :class:`robot.loop.PlanTester` interface, and
the open -> apartment transfer of plan tensors (``robot.plans`` remapping)."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from robot.experiment.loop import Verdicts
from robot.tester.plans import Plans, remap

INVALID_PLAN = "invalid_plan"


class RobotTester:
    """``test(plans [B, 5]) -> Verdicts`` with the PR2 tester of world ``world`` (name or path)."""

    def __init__(self, world: str, tau: float):
        from robot.tester.tester import Tester

        self.tester = Tester(world, tau=tau)

    def test(self, plans: Tensor) -> Verdicts:
        report = self.tester.test(Plans.from_tensor(plans))
        n = len(report)
        stages = [
            stage if stage is not None or passed else INVALID_PLAN
            for stage, passed in zip(report.first_failing_stage, report.passed.tolist(), strict=True)
        ]
        reasons = [
            reason or ("passed" if stage is None else f"failed at {stage}")
            for reason, stage in zip(report.reason, stages, strict=True)
        ]
        return Verdicts(
            passed=report.passed.clone(),
            stage=stages,
            z=report.z.to(torch.float64),
            end_xy=torch.full((n, 2), math.nan, dtype=torch.float64),
            time_s=torch.full((n,), report.seconds_per_plan, dtype=torch.float64),
            reason=reasons,
        )


def to_apartment(plans: Tensor) -> Tensor:
    """Open-world plans ``[B, 5]`` in apartment coordinates (counter y + 2.5, table x + 0.9, y + 4.0)."""
    return remap(Plans.from_tensor(plans), "open", "apartment").to_tensor()


def from_apartment(plans: Tensor) -> Tensor:
    """The inverse of :func:`to_apartment`."""
    return remap(Plans.from_tensor(plans), "apartment", "open").to_tensor()
