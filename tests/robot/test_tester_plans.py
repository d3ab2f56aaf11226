"""Plans batch type: conversions, permissive values (judged by the tester), sampling, world remapping."""

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from robot.errors import PlanError, WorldFileError
from robot.tester.plans import COLUMNS, OPEN_PLAN_SPACE, UNKNOWN_ARM, Plans, remap, transfer

finite = st.floats(-10, 10, allow_nan=False)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(finite, finite, finite, finite, st.sampled_from(["left", "right"])), min_size=1, max_size=8))
def test_records_tensor_columns_round_trip(rows):
    records = [dict(zip(COLUMNS, row, strict=True)) for row in rows]
    plans = Plans.from_records(records)
    assert plans.to_records() == records
    again = Plans.from_tensor(plans.to_tensor())
    assert torch.equal(again.to_tensor(), plans.to_tensor())
    assert Plans.from_columns(plans.to_columns()).to_records() == records


def test_bad_values_are_kept_for_the_tester():
    plans = Plans.from_records(
        [
            {"counter_x": math.nan, "counter_y": 0, "table_x": 3.5, "table_y": 0, "arm": "left"},
            {"counter_x": 1.5, "counter_y": 0, "table_x": 3.5, "table_y": 0, "arm": "middle"},
            {"counter_x": 1.5, "counter_y": 0, "table_x": 3.5, "table_y": 0, "arm": 1},
        ]
    )
    assert math.isnan(plans.counter_xy[0, 0]) and plans.arm.tolist() == [0, UNKNOWN_ARM, 1]
    assert plans.arm_labels() == ["left", "unknown", "right"]
    assert Plans.from_tensor(torch.tensor([[1.0, 0, 3, 0, 0.5]])).arm.tolist() == [UNKNOWN_ARM]


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: Plans.from_tensor(torch.zeros(3, 4)), r"\[B, 5\]"),
        (lambda: Plans.from_columns({"counter_x": [1.0]}), "missing"),
        (lambda: Plans.from_columns({c: [1.0] if c != "table_y" else [1.0, 2.0] for c in COLUMNS}), "differ"),
        (
            lambda: Plans.from_records([{"counter_x": "a", "counter_y": 0, "table_x": 0, "table_y": 0, "arm": 0}]),
            "counter_x",
        ),
        (lambda: Plans(torch.zeros(2, 2), torch.zeros(3, 2), torch.zeros(2, dtype=torch.int64)), "shapes"),
    ],
)
def test_structural_errors_are_typed(build, message):
    with pytest.raises(PlanError, match=message):
        build()


def test_sampling_is_deterministic_and_inside_the_space():
    a, b = OPEN_PLAN_SPACE.sample(500, seed=4), OPEN_PLAN_SPACE.sample(500, seed=4)
    assert torch.equal(a.to_tensor(), b.to_tensor())
    assert not torch.equal(a.to_tensor(), OPEN_PLAN_SPACE.sample(500, seed=5).to_tensor())
    x, y = a.counter_xy.T
    assert (x >= 1.2).all() and (x <= 1.8).all() and (y >= -0.4).all() and (y <= 0.4).all()
    x, y = a.table_xy.T
    assert (x >= 3.2).all() and (x <= 3.8).all() and (y >= -0.4).all() and (y <= 0.4).all()
    assert 0.4 < a.arm.float().mean() < 0.6


def test_remap_offsets_and_inverse():
    plans = OPEN_PLAN_SPACE.sample(20, seed=0)
    moved = remap(plans, "open", "apartment")
    assert torch.allclose(moved.counter_xy - plans.counter_xy, torch.tensor([0.0, 2.5], dtype=torch.float64))
    assert torch.allclose(moved.table_xy - plans.table_xy, torch.tensor([0.9, 4.0], dtype=torch.float64))
    assert torch.equal(moved.arm, plans.arm)
    assert torch.allclose(remap(moved, "apartment", "open").to_tensor(), plans.to_tensor())
    assert remap(plans, "open", "open") is plans
    assert torch.equal(transfer("open", "apartment")(plans.to_tensor()), moved.to_tensor())
    with pytest.raises(WorldFileError, match="moon.json: no such world file"):
        remap(plans, "open", "moon")


def test_indexing_keeps_batches():
    plans = OPEN_PLAN_SPACE.sample(5, seed=0)
    assert len(plans[1]) == 1 and len(plans[1:3]) == 2 and len(plans[torch.tensor([0, 4])]) == 2
