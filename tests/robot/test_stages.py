"""The stage registry: every registered stage keeps the contract of a stage, the tester runs them in the
registry's order, and registrations are checked and reversible."""

import pytest
import torch

from robot.errors import RegistryError, StageError
from robot.model.pr2 import load_robot
from robot.tester.plans import COLUMNS, OPEN_PLAN_SPACE, Plans
from robot.tester.scene import PlanBatch
from robot.tester.stages import APPROACH_COLUMNS, APPROACHES, STAGES, Stage, StageResult, implicated_columns
from robot.tester.tester import Tester

BUILT_IN = ("counter_base", "grasp", "table_base", "path", "place", "placed_height")


@pytest.fixture(scope="module")
def tester():
    return Tester("open", load_robot())


@pytest.fixture(scope="module")
def batch(tester):
    handpicked = Plans.from_records(
        [
            {"counter_x": 2.0, "counter_y": 0.0, "table_x": 3.3, "table_y": 0.0, "arm": "left"},
            {"counter_x": 1.55, "counter_y": 0.1, "table_x": 3.25, "table_y": 0.0, "arm": "right"},
        ]
    )
    plans = torch.cat([handpicked.to_tensor(), OPEN_PLAN_SPACE.sample(6, seed=5).to_tensor()])
    return PlanBatch(Plans.from_tensor(plans), tester.scene)


@pytest.mark.parametrize("stage", list(STAGES), ids=lambda stage: stage.name)
def test_every_registered_stage_keeps_the_stage_contract(stage, batch):
    n = len(batch.plans)
    result = stage.checked(batch)  # raises StageError on a malformed result
    assert isinstance(result, StageResult) and stage.approach in APPROACHES
    assert stage.depends_on and set(stage.depends_on) <= set(COLUMNS)
    # the verdict depends on the declared columns only: changing the others changes nothing
    others = [k for k, column in enumerate(COLUMNS) if column not in stage.depends_on]
    if others:
        moved = batch.plans.to_tensor().clone()
        moved[:, others] = moved.flip(0)[:, others]
        assert torch.equal(stage.checked(PlanBatch(Plans.from_tensor(moved), batch.scene)).passed, result.passed)
    assert result.passed.dtype == torch.bool and result.passed.shape == (n,)
    if stage.reports_clearance:
        assert result.clearance.dtype == torch.float64 and result.clearance.shape == (n,)
        assert torch.isfinite(result.clearance).all()
        assert len(result.closest) == n and all(isinstance(pair, str) and "/" in pair for pair in result.closest)
    else:
        assert result.clearance is None and result.closest is None
    # a stage's verdict on a plan does not depend on the other plans of the batch
    alone = stage.checked(PlanBatch(batch.plans[torch.tensor([1, 4])], batch.scene))
    assert torch.equal(alone.passed, result.passed[torch.tensor([1, 4])])


def test_the_tester_runs_the_registered_stages_in_order(tester, batch):
    assert STAGES.names() == BUILT_IN and tester.stages == tuple(STAGES)
    report = tester.test(batch.plans)
    assert report.stage_names == BUILT_IN
    assert report.clearance_stages == tuple(stage.name for stage in STAGES if stage.reports_clearance)
    assert [stage.name for stage in STAGES if stage.judges_outcome] == ["placed_height"]


class Never(Stage):
    """Rejects every plan; reports a clearance of -1 m."""

    name, approach = "never", "table"

    def check(self, batch):
        n = len(batch.plans)
        return StageResult(torch.zeros(n, dtype=torch.bool), torch.full((n,), -1.0, dtype=torch.float64), ["x/y"] * n)


class Malformed(Stage):
    name, approach, reports_clearance = "malformed", "counter", False

    def check(self, batch):
        return StageResult(torch.zeros(len(batch.plans), 1))


def test_registration_is_checked_and_reversible(tester, batch):
    with STAGES.registered(Never(), before="grasp"):
        assert STAGES.names() == ("counter_base", "never", *BUILT_IN[1:])
        with pytest.raises(RegistryError, match="'never' is already registered"):
            STAGES.register(Never())
        report = Tester(tester.world, tester.model).test(batch.plans)
        assert report.stage_names[1] == "never" and report.clearance_stages[1] == "never"
        assert report.clearance.shape == (len(batch.plans), 6) and (report.clearance[:, 1] == -1.0).all()
        first = [stage for stage in report.first_failing_stage]
        assert all(stage in ("counter_base", "never") for stage in first)
    assert STAGES.names() == BUILT_IN
    assert tester.test(batch.plans).stage_names == BUILT_IN  # a tester keeps the stages it was built with
    with pytest.raises(RegistryError, match="'nowhere' is not registered"):
        STAGES.register(Never(), before="nowhere")
    with pytest.raises(RegistryError, match="must be a Stage"):
        STAGES.register(Plans)
    with pytest.raises(RegistryError, match="approach must be one of"):
        STAGES.register(type("Sideways", (Never,), {"name": "sideways", "approach": "up"})())
    with pytest.raises(RegistryError, match="'vague': depends_on must be a non-empty tuple of plan columns"):
        STAGES.register(type("Vague", (Never,), {"name": "vague", "depends_on": ("torso",)})())
    assert STAGES.names() == BUILT_IN


def test_a_malformed_stage_result_names_the_stage(tester, batch):
    with pytest.raises(StageError, match=r"stage 'malformed': passed must be a \[8\] bool tensor"):
        Tester(tester.world, tester.model, stages=[Malformed()]).test(batch.plans)


def test_the_built_in_stages_depend_on_their_approach_and_the_path_on_everything():
    assert {stage.name: stage.depends_on for stage in STAGES} == {
        "counter_base": APPROACH_COLUMNS["counter"], "grasp": APPROACH_COLUMNS["counter"],
        "table_base": APPROACH_COLUMNS["table"], "path": COLUMNS, "place": APPROACH_COLUMNS["table"],
        "placed_height": APPROACH_COLUMNS["table"],
    }


def test_implicated_columns_are_those_no_passing_stage_vouches_for():
    stages = tuple(STAGES)
    verdicts = {  # counter_base, grasp, table_base, path, place, placed_height
        "passed": [1, 1, 1, 1, 1, 1],
        "table only": [1, 1, 0, 1, 1, 1],
        "counter only": [1, 0, 1, 1, 1, 1],
        "both ends": [0, 1, 0, 1, 1, 1],
        "path only": [1, 1, 1, 0, 1, 1],
        "path and table": [1, 1, 1, 0, 0, 1],
        "height only": [1, 1, 1, 1, 1, 0],  # table_base and place depend on all its columns: no vouching
        "rejected input": [0, 0, 0, 0, 0, 0],
    }
    got = implicated_columns(torch.tensor(list(verdicts.values()), dtype=torch.bool), stages)
    named = {case: {c for c, hit in zip(COLUMNS, row.tolist(), strict=True) if hit}
             for case, row in zip(verdicts, got, strict=True)}
    assert named == {
        "passed": set(), "table only": {"table_x", "table_y"}, "counter only": {"counter_x", "counter_y"},
        "both ends": set(COLUMNS), "path only": set(COLUMNS), "path and table": {"table_x", "table_y"},
        "height only": {"table_x", "table_y"}, "rejected input": set(COLUMNS),
    }
    assert implicated_columns(torch.zeros(0, len(stages), dtype=torch.bool), stages).shape == (0, len(COLUMNS))


def test_a_plan_failing_at_one_end_implicates_that_end_in_the_real_tester(tester):
    good = {"counter_x": 1.55, "counter_y": 0.1, "table_x": 3.25, "table_y": 0.0, "arm": "right"}
    into_the_table = {**good, "table_x": 3.9}  # the base drives into the table
    report = tester.test(Plans.from_records([good, into_the_table]))
    assert report.passed.tolist() == [True, False] and report.first_failing_stage[1] == "table_base"
    implicated = implicated_columns(report.stage_passed, report.stages)
    assert not implicated[0].any()
    assert [c for c, hit in zip(COLUMNS, implicated[1].tolist(), strict=True) if hit] == ["table_x", "table_y"]
