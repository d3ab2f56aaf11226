"""The geometric safety test of pick-and-place plans: the registered stages (``robot.tester.stages``), in
order, batched over plans.

Every stage is evaluated for every valid plan; a plan passes iff all stages pass, and its first failing
stage is the first in the stage order that does not. At the approaches the base heading is the world's
``counter_yaw`` / ``table_yaw`` (facing the object). Plans with a non-finite coordinate, a coordinate outside
the world's bounds or an unknown arm are rejected with a ``reason``. Besides the verdicts, every valid plan
gets its final object height z (the effect variable: the height of the object's centre after it is released
from the place configuration, best-effort IK when the pose is out of reach; it lands on the highest box top
below it whose top face contains the release point, else on the floor, z = object height / 2) and the IK
position errors of grasp and place.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from robot.model.pr2 import RobotModel, load_robot
from robot.tester.plans import Plans
from robot.tester.scene import PlanBatch, Scene
from robot.tester.stages import STAGES, Stage
from robot.worlds.loader import World, as_world

DTYPE = torch.float64
DEFAULT_TAU = 0.7  # m: above any floor landing (0.10), below the table landing (0.90)


@dataclass(frozen=True)
class TestReport:
    """The verdicts on B plans, with S = len(stages) and C = the stages that report clearance.

    Per plan [B]: ``passed``; ``first_failing_stage`` (name or None); ``stage_passed`` [B, S] in ``stages``
    order; ``clearance`` [B, C] signed robot-world clearance (m) of the ``clearance_stages``; ``closest``
    [B][C] "link/box"; ``ik_position_error`` [B, 2] (grasp, place; m); ``z`` final object height (m);
    ``reason`` why the input was rejected (None if valid). Rejected plans have NaN clearances, errors and z.
    ``seconds``: wall time of the whole batch; ``seconds_per_plan`` = seconds / B; ``stages``: the stages
    that judged, in order."""

    __test__ = False  # not a pytest test class

    passed: torch.Tensor
    first_failing_stage: list[str | None]
    stage_passed: torch.Tensor
    clearance: torch.Tensor
    closest: list[list[str]]
    ik_position_error: torch.Tensor
    z: torch.Tensor
    reason: list[str | None]
    seconds: float
    seconds_per_plan: float
    stages: tuple[Stage, ...]

    def __len__(self) -> int:
        return self.passed.shape[0]

    @property
    def stage_names(self) -> tuple[str, ...]:
        """The names of the ``stage_passed`` columns."""
        return tuple(stage.name for stage in self.stages)

    @property
    def clearance_stages(self) -> tuple[str, ...]:
        """The names of the ``clearance`` columns: the stages that report clearance, in order."""
        return tuple(stage.name for stage in self.stages if stage.reports_clearance)

    def to_records(self) -> list[dict]:
        """One flat dict per plan (for episode stores and tables)."""
        records = []
        for i in range(len(self)):
            row = {
                "passed": bool(self.passed[i]),
                "first_failing_stage": self.first_failing_stage[i],
                "z": float(self.z[i]),
                "reason": self.reason[i],
                "seconds": self.seconds_per_plan,
            }
            row.update({f"clearance_{s}": float(self.clearance[i, k]) for k, s in enumerate(self.clearance_stages)})
            records.append(row)
        return records


class Tester:
    """The tester of one world: ``Tester(world).test(plans) -> TestReport``.

    Args:
        world: a :class:`World`, a bundled world's name or a world file's path.
        model: the robot (default: the bundled PR2, ``load_robot()``); its ``default_configuration()`` is
            the carry pose.
        tau: success threshold (m) on the final height z.
        seed: seed of the IK starts after the first (the same for every plan).
        margin: collision margin (m): pairs closer than it get exact distances.
        ik_seeds: IK starts per arm stage.
        torso_ik: solve the torso lift with the arm; False (default) keeps it at the carry height (see
            docs/robot.md for why).
        stages: the stages to run, in order (default: the registered ones, ``STAGES``, as they are now).

    Raises:
        ValueError: tau is not finite or ik_seeds < 1.
        WorldFileError: the world cannot be loaded (``WorldGeometryError``: the robot's start in it overlaps
            a box).
        RobotModelError: the bundled model cannot be loaded.
    """

    __test__ = False  # not a pytest test class

    def __init__(
        self,
        world: World | str | Path,
        model: RobotModel | None = None,
        tau: float = DEFAULT_TAU,
        *,
        seed: int = 0,
        margin: float = 0.05,
        ik_seeds: int = 8,
        torso_ik: bool = False,
        stages: Sequence[Stage] | None = None,
    ):
        if not math.isfinite(tau):
            raise ValueError(f"tau must be a finite height in m, got {tau}")
        if ik_seeds < 1:
            raise ValueError(f"ik_seeds must be >= 1, got {ik_seeds}")
        model = load_robot() if model is None else model
        self.world = as_world(world)
        self.model, self.tau, self.seed, self.ik_seeds = model, float(tau), seed, ik_seeds
        self.stages = tuple(STAGES if stages is None else stages)
        self.scene = Scene.build(self.world, model, tau, seed=seed, margin=margin, ik_seeds=ik_seeds,
                                 torso_ik=torso_ik)

    def test(self, plans: Plans) -> TestReport:
        """Run every stage on a batch of plans.

        Args:
            plans: B plans in this tester's world (``counter_xy`` [B, 2], ``table_xy`` [B, 2], ``arm`` [B]).

        Returns:
            The :class:`TestReport` of the batch; invalid plans are rejected with a reason, not raised.

        Raises:
            StageError: a stage returned a malformed result (names the stage).
        """
        started = time.perf_counter()
        n = len(plans)
        reason = self.rejections(plans)
        valid = torch.tensor([r is None for r in reason], dtype=torch.bool)
        measuring = [k for k, stage in enumerate(self.stages) if stage.reports_clearance]
        stage_passed = torch.zeros(n, len(self.stages), dtype=torch.bool)
        clearance = torch.full((n, len(measuring)), math.nan, dtype=DTYPE)
        ik_error = torch.full((n, 2), math.nan, dtype=DTYPE)
        z = torch.full((n,), math.nan, dtype=DTYPE)
        closest = [[""] * len(measuring) for _ in range(n)]
        if valid.any():
            index = valid.nonzero().squeeze(1)
            batch = PlanBatch(plans[index], self.scene)
            results = [stage.checked(batch) for stage in self.stages]
            stage_passed[index] = torch.stack([result.passed for result in results], 1)
            if measuring:
                clearance[index] = torch.stack([results[k].clearance for k in measuring], 1)
                for row, names in zip(index.tolist(), zip(*(results[k].closest for k in measuring)), strict=True):
                    closest[row] = list(names)
            ik_error[index] = batch.reach.position_error.reshape(2, len(index)).T
            z[index] = batch.z
        passed = stage_passed.all(1)
        names = [stage.name for stage in self.stages]
        first = [None if passed[i] or not valid[i] else names[int((~stage_passed[i]).nonzero()[0])] for i in range(n)]
        seconds = time.perf_counter() - started
        return TestReport(
            passed, first, stage_passed, clearance, closest, ik_error, z, reason, seconds, seconds / max(n, 1),
            self.stages,
        )

    def rejections(self, plans: Plans) -> list[str | None]:
        """Per plan the reason it cannot be tested (None: valid): NaN/inf, outside the world, unknown arm."""
        (x0, x1), (y0, y1) = self.world.bounds
        points = {"counter approach": plans.counter_xy.numpy(), "table approach": plans.table_xy.numpy()}
        inside = {name: self.world.in_bounds(xy) for name, xy in points.items()}
        out = []
        for i, arm in enumerate(plans.arm.tolist()):
            problems = []
            for name, xy in points.items():
                x, y = xy[i]
                if not (math.isfinite(x) and math.isfinite(y)):
                    problems.append(f"{name} ({x}, {y}) is not finite")
                elif not inside[name][i]:
                    problems.append(
                        f"{name} ({x:.3f}, {y:.3f}) m lies outside world '{self.world.name}' "
                        f"bounds x [{x0}, {x1}], y [{y0}, {y1}]"
                    )
            if arm not in (0, 1):
                problems.append(f"arm code {arm} is unknown (expected 0 = left, 1 = right)")
            out.append("; ".join(problems) or None)
        return out
