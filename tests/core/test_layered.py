"""The layered evaluator answers what the leaf table answers, and takes over where the expansion is too large."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import torch_causal_pc.lowering.compile as compile_module
from torch_causal_pc import (
    CategoricalLeaf,
    DiracLeaf,
    Event,
    ExpansionTooLargeError,
    IntervalLeaf,
    ProductUnit,
    SumUnit,
    UniformLeaf,
)
from torch_causal_pc.lowering.layered import LayeredCircuit

from .circuits import ARM, X, Y, random_mixture, random_tree

EVENTS = [[{X: (-0.5, 0.4)}], [{Y: (0.0, 0.7), ARM: {"left"}}],
          [{X: (-2.0, -0.2)}, {X: (0.3, 0.9), Y: (-1.0, 0.0)}], [{}]]


def _region(generator: torch.Generator, width: int) -> SumUnit:
    """A small region-graph circuit: sums over products of sums, with one sub-circuit shared by two parents."""
    def leaf(var):
        if var is ARM:
            return CategoricalLeaf(ARM, torch.rand(2, generator=generator, dtype=torch.float64) + 0.1)
        edges = torch.sort(torch.rand(4, generator=generator, dtype=torch.float64) * 2 - 1).values
        return IntervalLeaf(var, edges, torch.rand(3, generator=generator, dtype=torch.float64) + 0.05)

    def weights(k):
        return torch.rand(k, generator=generator, dtype=torch.float64) + 0.1

    shared = SumUnit([leaf(ARM) for _ in range(width)], weights(width))
    xy = [SumUnit([ProductUnit([leaf(X), leaf(Y)]) for _ in range(width)], weights(width)) for _ in range(width)]
    return SumUnit([ProductUnit([part, shared]) for part in xy], weights(width))


def _check_against_table(circuit, rows: torch.Tensor) -> None:
    layered = LayeredCircuit(circuit)
    mask = torch.zeros_like(rows, dtype=torch.bool)
    mask[::2, 1] = True
    for m in (torch.zeros_like(mask), mask):
        expected = circuit.log_likelihood(rows, m)
        got = layered.log_likelihood_checked(rows, m)
        assert torch.equal(torch.isinf(got), torch.isinf(expected))
        finite = torch.isfinite(expected)
        assert torch.allclose(got[finite], expected[finite], atol=1e-12)
    event = Event.from_boxes(circuit.variables, EVENTS)
    assert torch.allclose(layered.log_probability_of(event).exp(), circuit.probability(event), atol=1e-12)
    # evidence on x, events on the other variables: one for all rows, and one per row
    observed = torch.zeros_like(mask)
    observed[:, 0] = True
    on_rest = [[{Y: (0.0, 0.7), ARM: {"left"}}], [{Y: (-2.0, -0.2)}, {Y: (0.3, 0.9)}], [{}]]
    per_row = Event.from_boxes(circuit.variables, [on_rest[i % 3] for i in range(rows.shape[0])])
    for event in [Event.from_boxes(circuit.variables, [box]) for box in on_rest] + [per_row]:
        expected = circuit.table.log_joint_checked(rows, observed, event)
        got = layered.log_joint_checked(rows, observed, event)
        assert torch.equal(torch.isinf(got), torch.isinf(expected))
        finite = torch.isfinite(expected)
        assert torch.allclose(got[finite], expected[finite], atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.one_of(random_tree(), random_mixture()), st.integers(0, 2**31 - 1))
def test_layered_equals_the_leaf_table(circuit, seed):
    _check_against_table(circuit, circuit.sample(64, torch.Generator().manual_seed(seed)))


def test_region_graph_with_shared_units():
    circuit = _region(torch.Generator().manual_seed(0), 3)
    _check_against_table(circuit, circuit.sample(200, torch.Generator().manual_seed(1)))


def test_point_leaves():
    circuit = SumUnit([ProductUnit([DiracLeaf(X, 0.5), UniformLeaf(Y, 0, 1), CategoricalLeaf(ARM, [0.5, 0.5])]),
                       ProductUnit([DiracLeaf(X, 0.5), UniformLeaf(Y, 1, 3), CategoricalLeaf(ARM, [0.1, 0.9])])],
                      [0.25, 0.75])
    rows = torch.tensor([[0.5, 0.5, 0], [0.5, 2.0, 1], [0.4, 0.5, 0]], dtype=torch.float64)
    got = LayeredCircuit(circuit).log_likelihood_checked(rows, torch.zeros_like(rows, dtype=torch.bool))
    expected = torch.tensor([math.log(0.25 * 0.5), math.log(0.75 * 0.5 * 0.9), -math.inf], dtype=torch.float64)
    assert torch.allclose(got, expected)
    event = Event.from_boxes(circuit.variables, [[{X: (0.0, 0.6), Y: (0.5, 1.5)}], [{X: (0.6, 1.0)}]])
    assert torch.allclose(LayeredCircuit(circuit).log_probability_of(event).exp(),
                          torch.tensor([0.25 * 0.5 + 0.75 * 0.25, 0.0], dtype=torch.float64))


def test_too_large_circuits_answer_likelihoods_and_probabilities(monkeypatch):
    circuit = _region(torch.Generator().manual_seed(2), 3)
    rows = circuit.sample(100, torch.Generator().manual_seed(3))
    expected_ll, expected_p = circuit.log_likelihood(rows), circuit.probability([box[0] for box in EVENTS])
    given_x = torch.tensor([True, False, False])
    expected_c = circuit.conditional_probability({Y: (0.0, 0.7), ARM: {"left"}}, rows, given_x)
    monkeypatch.setattr(compile_module, "MAX_COMPONENTS", 4)
    circuit.invalidate()
    assert torch.allclose(circuit.log_likelihood(rows), expected_ll, atol=1e-12)
    assert torch.allclose(circuit.probability([box[0] for box in EVENTS]), expected_p, atol=1e-12)
    got_c = circuit.conditional_probability({Y: (0.0, 0.7), ARM: {"left"}}, rows, given_x)
    assert isinstance(circuit.evaluator(), LayeredCircuit) and torch.allclose(got_c, expected_c, atol=1e-12)
    with pytest.raises(ExpansionTooLargeError, match="layer by layer"):
        circuit.conditional({X: (0.0, 1.0)})
    with pytest.raises(ExpansionTooLargeError):
        circuit.mode()


def _shared_chain(depth: int):
    """``depth`` sums, each over ``[prev, prev, U(0, 1 + k/10)]``: 2^depth-ish components, ``depth + ...`` units.
    Returns the root and the exact P(x < 0.5) and density at 0.25 (the recurrence, level by level)."""
    prev = IntervalLeaf(X, [0.0, 0.5, 2.0], [0.3, 0.7])
    p, density = 0.3, 0.6  # P(x < 0.5), density at 0.25 of the first leaf
    for k in range(depth):
        width = 1.0 + k / 10
        prev = SumUnit([prev, prev, UniformLeaf(X, 0.0, width)], [0.25, 0.35, 0.4])
        p = 0.6 * p + 0.4 * 0.5 / width
        density = 0.6 * density + 0.4 / width
    return prev, p, density


def test_shared_sums_are_counted_before_expanding_and_answered_layer_by_layer():
    import resource
    import time

    start, peak = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    circuit, p, density = _shared_chain(80)  # 2^81 - 1 components; a few KB as units
    assert isinstance(circuit.evaluator(), LayeredCircuit)
    with pytest.raises(ExpansionTooLargeError, match="more than 1000000 product components \\(counted before"):
        _ = circuit.table
    assert float(circuit.probability({X: (-math.inf, 0.5)})) == pytest.approx(p, rel=1e-12)
    assert float(circuit.likelihood(torch.tensor([[0.25]]))) == pytest.approx(density, rel=1e-12)
    both = ProductUnit([circuit, UniformLeaf(Y, 0.0, 2.0)])  # P(y < 0.5 | x) = 1/4 for any x in the support
    given = both.conditional_probability({Y: (0.0, 0.5)}, torch.tensor([[0.25, 0.0], [9.0, 0.0]]),
                                         torch.tensor([True, False]))
    assert float(given[0]) == pytest.approx(0.25, rel=1e-12) and math.isnan(float(given[1]))
    assert time.perf_counter() - start < 30
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak < 200 * 1024  # KiB: nothing expanded


def test_a_small_file_of_shared_sums_loads_and_answers(tmp_path):
    from torch_causal_pc import load

    prev = IntervalLeaf(X, [0.0, 1.0, 2.0], [0.5, 0.5])
    for _ in range(80):
        prev = SumUnit([prev, prev], [0.5, 0.5])
    path = tmp_path / "shared.safetensors"
    prev.save(path)
    assert path.stat().st_size < 20_000
    loaded = load(path)
    assert float(loaded.probability({X: (0.0, 1.0)})) == pytest.approx(0.5, rel=1e-12)
    with pytest.raises(ExpansionTooLargeError):
        loaded.sample(1)


def test_the_expansion_is_also_capped_in_entries(monkeypatch):
    circuit = _region(torch.Generator().manual_seed(2), 3)
    monkeypatch.setattr(compile_module, "MAX_EXPANSION_ENTRIES", 10)
    circuit.invalidate()
    with pytest.raises(ExpansionTooLargeError, match="entries .* over its sub-circuits, more than 10"):
        _ = circuit.table
    assert torch.isfinite(circuit.probability({X: (0.0, 0.5)})).all()


def test_deep_circuits_need_no_recursion(tmp_path):
    from torch_causal_pc import load

    circuit = ProductUnit([IntervalLeaf(X, [0.0, 0.5, 1.0], [0.25, 0.75]), UniformLeaf(Y, 0, 1)])
    for k in range(1200):  # deeper than Python's recursion limit (1000); a split every level keeps it routed
        circuit = SumUnit([circuit, ProductUnit([UniformLeaf(X, 1.0 + k, 2.0 + k), UniformLeaf(Y, 0, 1)])],
                          [0.999, 0.001])
    assert circuit.table.routing is not None and circuit.table.routing.depth == 1200
    expected = 0.999**1200 * 0.25
    assert float(circuit.probability({X: (0.0, 0.5)})) == pytest.approx(expected, rel=1e-9)
    path = tmp_path / "deep.safetensors"
    circuit.save(path)
    assert float(load(path).probability({X: (0.0, 0.5)})) == pytest.approx(expected, rel=1e-9)
