"""The component-sum path for box probabilities answers what the general path answers, on any number of
restricted variables, and hands back what it cannot certify to REL_TOL (point columns)."""

from __future__ import annotations

import math

import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmarks.models import ModelSpec, jpt_circuit, random_boxes
from torch_causal_pc import Event
from torch_causal_pc.accel.component_sums import ComponentSums
from torch_causal_pc.accel.marginal_tables import REL_TOL
from torch_causal_pc.queries.inference import _dense_event

from .circuits import ARM, X, Y, random_tree, two_leaf_tree

interval = st.tuples(st.floats(-1.5, 1.5), st.floats(0.001, 2.0)).map(lambda t: (t[0], t[0] + t[1]))


def _agree(table, event: Event) -> torch.Tensor:
    """Checks the component sums against the general path on every event they answer; returns ``done``."""
    probability, done = ComponentSums(table).box_probability(event, torch.ones_like(event.active))
    for e in range(event.num_events):
        if bool(done[e].all()):
            reference = _dense_event(table, event[e]).exp()
            assert torch.allclose(probability[e].sum(), reference, rtol=REL_TOL, atol=1e-300)
    return done


@settings(max_examples=40, deadline=None)
@given(random_tree(), interval, interval, st.sampled_from([{"left"}, {"right"}, {"left", "right"}]))
def test_boxes_on_every_variable_match_the_general_path(circuit, bx, by, arm):
    events = [[{X: bx, Y: by, ARM: arm}], [{X: bx, Y: by}], [{}], [{X: bx}, {X: (bx[1], bx[1] + 1), Y: by}]]
    done = _agree(circuit.table, Event.from_boxes(circuit.variables, events))
    assert bool(done[2].all())  # no restriction: a plain sum of weights


@settings(max_examples=25, deadline=None)
@given(random_tree(), interval, interval)
def test_truncated_tables(circuit, bx, by):
    if float(circuit.probability({X: bx, ARM: {"left"}})) == 0:
        return
    conditioned, _ = circuit.conditional({X: bx, ARM: {"left"}})
    event = Event.from_boxes(circuit.variables, [[{X: (bx[0] - 1, bx[0] + 0.3 * (bx[1] - bx[0])), Y: by,
                                                    ARM: {"left"}}], [{Y: by, ARM: {"right"}}]])
    done = _agree(conditioned.table, event)
    assert bool(done.all())


def test_by_hand_and_narrow_boxes():
    circuit = two_leaf_tree()  # 0.4 * [x: (0,.5) .3, (.5,1) .7] U(y; 0, 2) [arm .2/.8]  +  0.6 * x shifted by 1
    sums = ComponentSums(circuit.table)
    width = (0.25 + 1e-12) - 0.25  # the box's width as a float64 difference
    event = Event.from_boxes(circuit.variables, [[{X: (0.25, 1.25), Y: (0.5, 1.0), ARM: {"left"}}],
                                                 [{X: (0.25, 0.25 + 1e-12)}], [{X: (5.0, 6.0)}]])
    probability, done = sums.box_probability(event, torch.ones_like(event.active))
    assert bool(done.all())
    expected = 0.2 * 0.25 * (0.4 * (0.15 + 0.7) + 0.6 * 0.15)  # arm x y x (x under each component)
    assert math.isclose(float(probability[0, 0]), expected, rel_tol=1e-14)
    assert math.isclose(float(probability[1, 0]), 0.4 * 0.3 / 0.5 * width, rel_tol=1e-12)  # width x density
    assert float(probability[2, 0]) == 0.0  # beyond every component: an exact zero


def test_point_columns_go_to_the_general_path():
    circuit = two_leaf_tree()
    at_point, _ = circuit.conditional({X: 0.25})
    event = Event.from_boxes(circuit.variables, [[{X: (0.0, 1.0), Y: (0.5, 1.0)}], [{Y: (0.5, 1.0), ARM: {"left"}}]])
    probability, done = ComponentSums(at_point.table).box_probability(event, torch.ones_like(event.active))
    assert done.tolist() == [[False], [True]]
    reference = _dense_event(at_point.table, event[1]).exp()
    assert torch.allclose(probability[1].sum(), reference, rtol=1e-14)


def test_benchmark_boxes_on_four_variables_and_a_large_table():
    for leaves, boxes in ((80, 2000), (1000, 300)):
        spec = ModelSpec(leaves)
        circuit = jpt_circuit(spec)
        low, high = random_boxes(spec, boxes, 5, restrict=4)
        event = Event.from_bounds(circuit.variables, torch.from_numpy(low), torch.from_numpy(high))
        done = _agree(circuit.table, event)
        assert float(done.double().mean()) > 0.95
        circuit.table.count_uses("event boxes", 1 << 20)  # the accelerated paths are on from here
        reference = _dense_event(circuit.table, event).exp()
        assert torch.allclose(circuit.probability(event), reference, rtol=1e-9, atol=1e-300)
