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
    monkeypatch.setattr(compile_module, "MAX_COMPONENTS", 4)
    circuit.invalidate()
    assert torch.allclose(circuit.log_likelihood(rows), expected_ll, atol=1e-12)
    assert torch.allclose(circuit.probability([box[0] for box in EVENTS]), expected_p, atol=1e-12)
    with pytest.raises(ExpansionTooLargeError, match="layer by layer"):
        circuit.conditional({X: (0.0, 1.0)})
    with pytest.raises(ExpansionTooLargeError):
        circuit.mode()
