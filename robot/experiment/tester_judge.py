"""The PR2 tester (``robot.tester``) behind the loop's small :class:`robot.loop.PlanTester` interface."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from robot.experiment.loop import Verdicts
from robot.tester.plans import Plans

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
