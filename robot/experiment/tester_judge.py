"""The PR2 tester (``robot.tester.tester``) as the experiment's judge: plan tensors in, the loop's ``Verdicts`` out."""

from __future__ import annotations

import math
from pathlib import Path

import torch
from torch import Tensor

from robot.experiment.verdicts import Verdicts
from robot.tester.plans import Plans
from robot.tester.stages import implicated_columns
from robot.tester.tester import Tester
from robot.worlds.loader import World

INVALID_PLAN = "invalid_plan"  # the stage of a plan the tester rejected as input (its reason says why)


class TesterJudge:
    """``test(plans [B, 5]) -> Verdicts`` with the PR2 tester of ``world`` (a World, a bundled world's name or
    a world file's path) at success threshold ``tau`` (m); the verdicts say which plan columns only failing
    stages depend on (``Verdicts.implicated``)."""

    def __init__(self, world: World | str | Path, tau: float):
        self.tester = Tester(world, tau=tau)

    def carry_pose_free(self, xy: Tensor, approach: str) -> Tensor:
        """``[N]`` bool: the robot in its carry pose at base positions ``xy [N, 2]`` facing ``approach``'s
        heading ("counter" or "table") collides with nothing (the ``counter_base`` / ``table_base`` test)."""
        scene = self.tester.scene
        yaw = scene.world.counter_yaw if approach == "counter" else scene.world.table_yaw
        bases = torch.cat([xy.to(torch.float64), torch.full((len(xy), 1), yaw, dtype=torch.float64)], 1)
        return ~scene.checker.check_rigid(scene.carry, bases).in_collision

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
            implicated=implicated_columns(report.stage_passed, report.stages),
        )
