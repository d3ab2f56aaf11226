"""Tester: stage logic, bad input, determinism, z rule, world transfer, and the real-mesh cross-check."""

import dataclasses
import math
from pathlib import Path

import pytest
import torch

from robot.model.pr2 import load_robot
from robot.tester.plans import OPEN_PLAN_SPACE, Plans, remap
from robot.tester.tester import Tester
from robot.worlds.loader import load_world

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
REAL_URDF = SHARED / "pr2_description" / "pr2.urdf"


@pytest.fixture(scope="module")
def model():
    return load_robot()


@pytest.fixture(scope="module")
def open_tester(model):
    return Tester("open", model)


@pytest.fixture(scope="module")
def sample():
    # random plans plus hand-picked ones: inside the counter, far from the counter, a well-placed plan
    extra = Plans.from_records(
        [
            {"counter_x": 2.0, "counter_y": 0.0, "table_x": 3.3, "table_y": 0.0, "arm": "left"},
            {"counter_x": 0.5, "counter_y": 0.0, "table_x": 3.3, "table_y": 0.0, "arm": "right"},
            {"counter_x": 1.55, "counter_y": 0.1, "table_x": 3.25, "table_y": 0.0, "arm": "right"},
        ]
    )
    random = OPEN_PLAN_SPACE.sample(7, seed=11)
    return Plans.from_tensor(torch.cat([extra.to_tensor(), random.to_tensor()]))


@pytest.fixture(scope="module")
def report(open_tester, sample):
    return open_tester.test(sample)


def test_stage_bookkeeping(report):
    assert report.passed.tolist() == report.stage_passed.all(1).tolist()
    for i, stage in enumerate(report.first_failing_stage):
        failed = (~report.stage_passed[i]).nonzero().flatten().tolist()
        assert stage == (report.stage_names[failed[0]] if failed else None)
    assert report.stage_names == ("counter_base", "grasp", "table_base", "path", "place", "placed_height")
    assert report.clearance_stages == report.stage_names[:5]  # every stage but placed_height measures one
    assert report.clearance.shape == (len(report), 5) and torch.isfinite(report.clearance).all()
    assert all(r is None for r in report.reason)
    assert report.seconds > 0 and report.seconds_per_plan == pytest.approx(report.seconds / len(report))


def test_geometry_decides_the_obvious_cases(report):
    assert report.first_failing_stage[0] == "counter_base"  # base front at 2.33 m, counter front at 2.1 m
    assert report.clearance[0, 0] < 0
    assert not report.stage_passed[1, 1]  # milk 1.9 m away: beyond the arm
    assert report.ik_position_error[1, 0] > 0.5


def test_placed_object_lands_on_the_table_top(report):
    table_landing = 0.80 + 0.2 / 2
    placed = report.stage_passed[:, 4]
    assert placed.any()
    assert report.z[placed].tolist() == pytest.approx([table_landing] * int(placed.sum()))
    assert set(report.z.round(decimals=6).tolist()) <= {0.1, round(table_landing, 6), 1.01}


def test_without_a_table_everything_lands_on_the_floor(model, sample):
    world = load_world("open")
    bare = dataclasses.replace(world, boxes=tuple(b for b in world.boxes if not b.name.startswith("table")))
    result = Tester(bare, model).test(sample[:2])
    assert result.z.tolist() == pytest.approx([0.1] * 2)
    assert not result.stage_passed[:, 5].any() and not result.passed.any()


def test_tau_is_the_height_threshold(model, sample, report):
    strict = Tester("open", model, tau=1.0).test(sample[2:4])
    assert not strict.stage_passed[:, 5].any()
    assert torch.equal(strict.stage_passed[:, :5], report.stage_passed[2:4, :5])


def test_results_do_not_depend_on_the_batch(open_tester, sample, report):
    rows = torch.tensor([1, 2, 6])  # a small batch (one IK round) holding an out-of-reach plan
    alone = open_tester.test(sample[rows])
    assert torch.equal(alone.stage_passed, report.stage_passed[rows])
    assert torch.equal(alone.z, report.z[rows]) and torch.equal(alone.clearance, report.clearance[rows])


def test_bad_input_is_rejected_with_reasons(open_tester):
    plans = Plans.from_records(
        [
            {"counter_x": math.nan, "counter_y": 0.0, "table_x": 3.3, "table_y": 0.0, "arm": "left"},
            {"counter_x": 1.5, "counter_y": 0.0, "table_x": 50.0, "table_y": 0.0, "arm": "left"},
            {"counter_x": 1.5, "counter_y": 0.0, "table_x": 3.3, "table_y": 0.0, "arm": "middle"},
            {"counter_x": 1.55, "counter_y": 0.1, "table_x": 3.25, "table_y": 0.0, "arm": "right"},
        ]
    )
    result = open_tester.test(plans)
    assert "counter approach" in result.reason[0] and "not finite" in result.reason[0]
    assert "table approach" in result.reason[1] and "outside world 'open'" in result.reason[1]
    assert "arm code -1 is unknown" in result.reason[2]
    assert result.reason[3] is None and torch.isfinite(result.z[3])
    assert not result.passed[:3].any() and torch.isnan(result.z[:3]).all()
    assert result.first_failing_stage[:3] == [None, None, None]
    assert len(open_tester.test(plans[torch.tensor([], dtype=torch.long)])) == 0


def test_transferred_plans_differ_only_where_the_apartment_differs(model, sample, report):
    """The apartment is the open world plus walls: the path (doorway) and, at the table, the alcove, which
    only a robot standing within 0.165 m of its axis fits (table y within that of the target's in the open
    world's frame), and whose walls an arm placing from off the axis can touch."""
    apartment = Tester("apartment", model).test(remap(sample, "open", "apartment"))
    names = list(report.stage_names)
    same = [k for k, name in enumerate(names) if name not in ("path", "table_base", "place")]
    assert torch.equal(apartment.stage_passed[:, same], report.stage_passed[:, same])
    assert torch.equal(apartment.z, report.z)
    docking = names.index("table_base")
    lost = report.stage_passed[:, docking] & ~apartment.stage_passed[:, docking]
    assert bool(lost.any()) and bool((sample.table_xy[lost, 1].abs() > 0.15).all())
    centred = sample.table_xy[:, 1].abs() < 0.15
    assert torch.equal(apartment.stage_passed[centred, docking], report.stage_passed[centred, docking])


@pytest.mark.skipif(not REAL_URDF.is_file(), reason="needs ../shared/pr2_description")
def test_bundled_and_real_mesh_models_agree(model):
    plans = OPEN_PLAN_SPACE.sample(200, seed=2)
    bundled = Tester("open", model).test(plans)
    real = Tester("open", load_robot(REAL_URDF)).test(plans)
    agreement = (bundled.passed == real.passed).double().mean().item()
    stages = sum(a == b for a, b in zip(bundled.first_failing_stage, real.first_failing_stage, strict=True))
    assert agreement >= 0.97, f"verdicts agree on {agreement:.1%} of plans"
    assert stages / len(plans) >= 0.9
