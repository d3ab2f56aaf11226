"""The marginal-table path for box probabilities answers what the general path answers, and hands back the
boxes it cannot answer to REL_TOL (more than two variables, point columns, cancellation)."""

from __future__ import annotations

import math

import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import Tensor

from benchmarks.models import ModelSpec, jpt_circuit, random_boxes
from torch_causal_pc import CategoricalLeaf, Event, IntervalLeaf, ProductUnit, SumUnit
from torch_causal_pc.accel.marginal_tables import REL_TOL
from torch_causal_pc.queries.inference import _dense_event

from .circuits import ARM, X, Y, random_tree, two_leaf_tree

interval = st.tuples(st.floats(-1.5, 1.5), st.floats(0.01, 2.0)).map(lambda t: (t[0], t[0] + t[1]))


def _agree(table, event: Event) -> Tensor:
    """Checks the table path against the general path on ``event``; returns which boxes it answered."""
    probability, done = table.marginal_tables().box_probability(event)
    for e in range(event.num_events):
        if bool(done[e].all()):
            reference = _dense_event(table, event[e]).exp()
            assert torch.allclose(probability[e].sum(), reference, rtol=REL_TOL, atol=1e-15)
    return done


@settings(max_examples=40, deadline=None)
@given(random_tree(), interval, interval, st.sampled_from([set(), {"left"}, {"right"}, {"left", "right"}]))
def test_boxes_on_up_to_two_variables_match_the_general_path(circuit, bx, by, arm):
    table = circuit.table
    boxes = [{}, {X: bx}, {Y: by}, {X: bx, Y: by}, {X: bx, ARM: arm or {"left"}}, {Y: by, ARM: {"right"}},
             {ARM: arm or {"left", "right"}}]
    event = Event.from_boxes(circuit.variables, [[box] for box in boxes])
    done = _agree(table, event)
    assert bool(done[0]) and bool(done[-1])  # no restriction / a value set only: never any cancellation
    # three variables: always the general path
    three = Event.from_boxes(circuit.variables, [[{X: bx, Y: by, ARM: {"left"}}]])
    assert not bool(table.marginal_tables().box_probability(three)[1].any())


@settings(max_examples=25, deadline=None)
@given(random_tree(), interval, interval)
def test_truncated_tables_and_unions(circuit, bx, by):
    if float(circuit.probability({X: bx})) == 0:
        return
    conditioned, _ = circuit.conditional({X: bx})
    event = Event.from_boxes(circuit.variables, [[{X: (bx[0] - 1, bx[0] + 0.1)}, {X: (bx[0] + 0.1, bx[1] + 1)}],
                                                 [{Y: by}], [{X: bx, Y: by}]])
    _agree(conditioned.table, event)


def test_point_columns_and_tiny_boxes_go_to_the_general_path():
    circuit = two_leaf_tree()
    at_point, _ = circuit.conditional({X: 0.25})
    tables = at_point.marginal_tables()
    event = Event.from_boxes(circuit.variables, [[{X: (0.0, 1.0)}], [{Y: (0.5, 1.0)}]])
    _, done = tables.box_probability(event)
    assert done.tolist() == [[False], [True]]
    # a box of width ~1e-12 inside a cell: four-term differences of O(0.1) cannot resolve P ~ 2e-13 to REL_TOL
    tables = circuit.table.marginal_tables()
    width = (0.25 + 1e-12) - 0.25
    tiny = Event.from_boxes(circuit.variables, [[{X: (0.25, 0.25 + 1e-12)}], [{X: (0.0, 1e-200)}]])
    _, done = tables.box_probability(tiny)
    assert done.tolist() == [[False], [True]]  # the second starts where every cdf is exactly 0: no cancellation
    circuit.table.count_uses("event boxes", 1 << 20)  # the table path is on from here
    got = circuit.log_probability(tiny)
    density = 0.4 * 0.3 / 0.5  # weight x cell mass / cell width
    assert math.isclose(float(got[0]), math.log(density * width), rel_tol=1e-12)
    assert math.isclose(float(got[1]), math.log(density * 1e-200), rel_tol=1e-12)


def test_benchmark_boxes_are_answered_by_tables():
    spec = ModelSpec(80)
    circuit = jpt_circuit(spec)
    low, high = random_boxes(spec, 2000, 3)
    event = Event.from_bounds(circuit.variables, torch.from_numpy(low), torch.from_numpy(high))
    done = _agree(circuit.table, event)
    assert float(done.double().mean()) > 0.95
    circuit.table.count_uses("event boxes", 1 << 20)
    assert torch.allclose(circuit.probability(event), _dense_event(circuit.table, event).exp(), rtol=1e-9,
                          atol=1e-15)


def test_pairs_beyond_the_total_budget_go_to_the_general_path(monkeypatch):
    import torch_causal_pc.accel.marginal_tables as module

    spec = ModelSpec(80)
    circuit = jpt_circuit(spec)
    monkeypatch.setattr(module, "PAIR_BUDGET", 2_000)  # the one-column tables fit, no continuous pair does
    tables = module.MarginalTables(circuit.table)
    for restrict, answered in ((1, True), (2, False)):
        low, high = random_boxes(spec, 300, 4, restrict=restrict)
        event = Event.from_bounds(circuit.variables, torch.from_numpy(low), torch.from_numpy(high))
        probability, done = tables.box_probability(event)
        assert bool(done.all()) if answered else not bool(done.any())
        if answered:
            reference = _dense_event(circuit.table, event).exp()
            assert torch.allclose(probability.squeeze(1), reference, rtol=REL_TOL, atol=1e-15)


def test_a_symbolic_column_before_an_interval_column_is_answered_by_the_tables():
    def leaf(lo: float) -> ProductUnit:
        return ProductUnit([CategoricalLeaf(ARM, [0.2, 0.8]), IntervalLeaf(X, [lo, lo + 0.5, lo + 1.0], [0.3, 0.7])])

    circuit = SumUnit([leaf(0.0), leaf(1.0)], [0.4, 0.6])
    assert circuit.variables == (ARM, X)  # the pair (arm, x) runs against the tables' column order (x, arm)
    event = Event.from_boxes(circuit.variables, [[{ARM: {"left"}, X: (0.25, 1.5)}], [{X: (0.25, 1.5)}]])
    probability, done = circuit.table.marginal_tables().box_probability(event)
    assert bool(done.all())
    # left: 0.2 x (0.4 x (0.3 / 2 + 0.7) + 0.6 x 0.3); any arm: the same without the 0.2
    torch.testing.assert_close(probability[:, 0], torch.tensor([0.104, 0.52], dtype=torch.float64), rtol=1e-14,
                               atol=0)
