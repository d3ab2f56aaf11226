"""The tester's stages: each a ``Stage`` subclass plus one registration in ``STAGES``, whose order is the
order in which a plan's first failing stage is named.

Registered here, in order (the end poses before the path between them, so that a collision at an end pose
is named by its own stage, never by the path's):

1. ``counter_base``: the robot in the carry pose at the counter approach is collision-free;
2. ``grasp``: the plan's arm reaches the side grasp of the object (IK) and that configuration is
   collision-free (world and self);
3. ``table_base``: the robot in the carry pose, holding the object, at the table approach is collision-free;
4. ``path``: a collision-free base path exists from the start to the counter approach and on to the table
   approach (``robot.tester.base_planner``; it leaves the end poses to stages 1 and 3);
5. ``place``: the arm reaches the place pose (object centre ``RELEASE_GAP`` above resting on the target)
   and that configuration is collision-free;
6. ``placed_height``: the object's final height z >= tau (``PlanBatch.z``).

Each stage declares the plan parameters its verdict depends on (``depends_on``; by default its approach's
coordinates and the arm, all five for the path). From the verdicts of all stages, :func:`implicated_columns`
names per plan the parameters a retry has to change; the others are vouched for by a stage that passed (the
tester is deterministic given the plan).

A new stage: subclass :class:`Stage` (``name``, ``approach``, whether it ``reports_clearance``, what it
``depends_on`` where that is not its approach's default, ``check`` of a
:class:`~robot.tester.scene.PlanBatch`), then ``STAGES.register(MyStage())`` (``before="..."`` to put it
earlier). Testers built afterwards run it; their reports get its verdict column, and its clearance
column where it reports one.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch

from robot.errors import RegistryError, StageError
from robot.registry import Registry
from robot.tester.plans import COLUMNS
from robot.tester.scene import PlanBatch

APPROACHES = ("counter", "table")
APPROACH_COLUMNS = {"counter": ("counter_x", "counter_y", "arm"), "table": ("table_x", "table_y", "arm")}


@dataclass(frozen=True)
class StageResult:
    """A stage's verdict on a batch of B plans: ``passed`` [B] bool; for a stage that reports clearance,
    ``clearance`` [B] float64 (signed robot-world clearance, m; negative in contact) and ``closest`` [B]
    ("link/box" of the closest pair), else None for both."""

    passed: torch.Tensor
    clearance: torch.Tensor | None = None
    closest: list[str] | None = None


class Stage(ABC):
    """One check of the tester. Attributes (set on the class, or by the instance for a stage class that
    serves several stages): ``name`` (unique), ``approach`` ("counter" or "table": where the stage is judged;
    the render writes its number there), ``reports_clearance`` (whether ``check`` returns a clearance and
    closest pair per plan), ``judges_outcome`` (True for a stage judged on the delivered object rather
    than on a geometric precondition: a plan failing only there ran to its end) and ``depends_on`` (the
    plan columns, ``robot.tester.plans.COLUMNS`` names, its verdict depends on; default: the approach's
    ``APPROACH_COLUMNS``)."""

    name: str
    approach: str
    reports_clearance: bool = True
    judges_outcome: bool = False

    @property
    def depends_on(self) -> tuple[str, ...]:
        return APPROACH_COLUMNS[self.approach]

    @abstractmethod
    def check(self, batch: PlanBatch) -> StageResult:
        """The verdict on every plan of ``batch`` (B valid plans)."""

    def checked(self, batch: PlanBatch) -> StageResult:
        """:meth:`check`, with the result's shapes and types verified.

        Raises:
            StageError: ``passed`` is not a [B] bool tensor, or the clearance is not a [B] float64 tensor with
                B closest pairs where the stage reports clearance (None where it does not).
        """
        result = self.check(batch)
        n = len(batch.plans)
        problems = []
        if not isinstance(result, StageResult):
            raise StageError(f"stage {self.name!r} returned {type(result).__name__}, not a StageResult")
        if not _is_tensor(result.passed, (n,), torch.bool):
            problems.append(f"passed must be a [{n}] bool tensor, got {_describe(result.passed)}")
        if self.reports_clearance:
            if not _is_tensor(result.clearance, (n,), torch.float64):
                problems.append(f"clearance must be a [{n}] float64 tensor, got {_describe(result.clearance)}")
            if not isinstance(result.closest, list) or len(result.closest) != n:
                problems.append(f"closest must be a list of {n} pair names, got {_describe(result.closest)}")
        elif result.clearance is not None or result.closest is not None:
            problems.append("reports_clearance is False, so clearance and closest must be None")
        if problems:
            raise StageError(f"stage {self.name!r}: " + "; ".join(problems))
        return result


def _is_tensor(value: object, shape: tuple[int, ...], dtype: torch.dtype) -> bool:
    return isinstance(value, torch.Tensor) and tuple(value.shape) == shape and value.dtype == dtype


def _describe(value: object) -> str:
    if isinstance(value, torch.Tensor):
        return f"{value.dtype} tensor of shape {list(value.shape)}"
    return f"{type(value).__name__} of length {len(value)}" if isinstance(value, list) else repr(value)


def _declared(stage: Stage) -> None:
    if not isinstance(stage, Stage):
        raise RegistryError(f"a tester stage must be a Stage instance, got {type(stage).__name__}")
    name = getattr(stage, "name", None)
    if getattr(stage, "approach", None) not in APPROACHES:
        raise RegistryError(f"stage {name!r}: approach must be one of {APPROACHES}")
    depends = stage.depends_on
    if not isinstance(depends, tuple) or not depends or not set(depends) <= set(COLUMNS):
        raise RegistryError(f"stage {name!r}: depends_on must be a non-empty tuple of plan columns {COLUMNS}, "
                            f"got {depends!r}")


STAGES: Registry[Stage] = Registry("tester stage", _declared)


class CarryPoseFree(Stage):
    """The robot in the carry pose at ``approach``, holding the object in the plan's arm, is collision-free
    (world and self; ``PlanBatch.parked``)."""

    def __init__(self, name: str, approach: str):
        self.name, self.approach = name, approach

    def check(self, batch: PlanBatch) -> StageResult:
        rows, parked = batch.rows(self.approach), batch.parked
        return StageResult(~parked.in_collision[rows], parked.clearance[rows], parked.closest[rows])


class ArmReaches(Stage):
    """The plan's arm has a collision-free IK solution for its target at ``approach``: the side grasp of the
    object at the counter approach, the place pose at the table approach."""

    def __init__(self, name: str, approach: str):
        self.name, self.approach = name, approach

    def check(self, batch: PlanBatch) -> StageResult:
        rows, reach = batch.rows(self.approach), batch.reach
        return StageResult(reach.ok[rows], reach.clearance[rows], reach.closest[rows])


class BasePath(Stage):
    """A collision-free base path exists from the start to the counter approach and on to the table approach
    (``PlanBatch.path``); its clearance is the planned path's, or where none exists the straight motion's
    against the blocking object."""

    name, approach, depends_on = "path", "table", COLUMNS

    def check(self, batch: PlanBatch) -> StageResult:
        path = batch.path
        return StageResult(path.found & (path.clearance > 0.0), path.clearance, path.closest)


class PlacedHeight(Stage):
    """The object ends at least ``tau`` high: z >= tau."""

    name, approach = "placed_height", "table"
    reports_clearance, judges_outcome = False, True

    def check(self, batch: PlanBatch) -> StageResult:
        return StageResult(batch.z >= batch.scene.tau)


def implicated_columns(stage_passed: torch.Tensor, stages: tuple[Stage, ...] | list[Stage]) -> torch.Tensor:
    """``[B, len(COLUMNS)]`` bool: per plan, the plan columns a retry has to change (``stage_passed [B, S]``
    the verdicts of ``stages``, in order).

    A passing stage vouches for the columns it depends on where every failing stage depends on some column it
    does not (each failure can be mended without changing what the passing stage checked; a stage that
    depends on all of a failing stage's columns, such as the path, vouches for nothing). The implicated
    columns are those the failing stages depend on that no passing stage vouches for; where a failing stage
    depends only on vouched columns (no part of the plan alone is to blame, e.g. a path that fails between
    two valid end poses), all the failing stages' columns are. All False for a plan that passed."""
    depends = torch.tensor([[column in stage.depends_on for column in COLUMNS] for stage in stages],
                           dtype=torch.bool).reshape(len(stages), len(COLUMNS))  # [S, P]
    # mendable[f, s]: stage f can be mended without changing a column stage s depends on
    mendable = (depends[:, None, :] & ~depends[None, :, :]).any(2)  # [S, S]
    failed = ~stage_passed
    blocked = _through(failed, ~mendable)  # [B, S]: some failure needs a column stage s depends on
    vouched = _through(stage_passed & ~blocked, depends)  # [B, P]
    suspects = _through(failed, depends)
    implicated = suspects & ~vouched
    unmendable = (failed & ~_through(implicated, depends.T)).any(1)  # [B]: a failing stage with none implicated
    return torch.where(unmendable[:, None], suspects, implicated)


def _through(rows: torch.Tensor, relation: torch.Tensor) -> torch.Tensor:
    """``[B, Q]`` bool: row b reaches q through some r with ``rows[b, r]`` (``[B, R]``) and
    ``relation[r, q]`` (``[R, Q]``)."""
    return rows.to(torch.int64) @ relation.to(torch.int64) > 0


STAGES.register(CarryPoseFree("counter_base", "counter"))
STAGES.register(ArmReaches("grasp", "counter"))
STAGES.register(CarryPoseFree("table_base", "table"))
STAGES.register(BasePath())
STAGES.register(ArmReaches("place", "table"))
STAGES.register(PlacedHeight())
