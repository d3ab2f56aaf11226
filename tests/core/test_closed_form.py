"""Queries on a two-leaf tree, checked against answers computed by hand."""

import math

import pytest
import torch

from torch_causal_pc import (
    Continuous,
    DiracLeaf,
    IntervalLeaf,
    IntractableQueryError,
    MixedPointMassError,
    NoLeafTableError,
    ProductUnit,
    SumUnit,
    UniformLeaf,
    union,
)
from torch_causal_pc.queries.conditioning import ZeroProbabilityError

from .circuits import ARM, X, Y, two_leaf_tree


@pytest.fixture
def tree():
    return two_leaf_tree()


def test_log_likelihood_by_hand(tree):
    rows = torch.tensor([[0.25, 1.0, 0], [1.75, 0.5, 1], [3.0, 0.5, 1]], dtype=torch.float64)
    expected = [0.4 * 0.6 * 0.5 * 0.2, 0.6 * 1.4 * 0.5 * 0.8, 0.0]
    assert torch.allclose(tree.log_likelihood(rows).exp(), torch.tensor(expected, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(tree(rows).exp(), torch.tensor(expected, dtype=torch.float64), atol=1e-12)


def test_marginalising_with_a_mask(tree):
    rows = torch.tensor([[0.25, 7.0, 0]], dtype=torch.float64)
    got = tree.log_likelihood(rows, mask=torch.tensor([False, True, True])).exp()
    assert float(got) == pytest.approx(0.4 * 0.6)


def test_probabilities_by_hand(tree):
    got = tree.probability([{X: (0, 0.5)}, {"arm": {"left"}}, {Y: (0, 1), X: (0.25, 1.25)}])
    expected = [0.4 * 0.3, 0.2, 0.5 * (0.4 * 0.85 + 0.6 * 0.15)]
    assert torch.allclose(got, torch.tensor(expected, dtype=torch.float64), atol=1e-12)
    assert float(tree.probability(union({X: (0, 0.5)}, {X: (1.5, 2)}))) == pytest.approx(0.12 + 0.42)


def test_interval_conditional(tree):
    cond, p = tree.conditional({X: (0.25, 1.25)})
    assert float(p) == pytest.approx(0.43)
    assert cond.routing is tree.table.routing  # truncation only shrinks supports: the tree still routes
    assert float(cond.probability({X: (0.25, 0.5)})) == pytest.approx(0.4 * 0.15 / 0.43)
    assert float(cond.probability({X: (1.25, 9)})) == 0.0
    row = torch.tensor([[1.1, 1.0, 1]], dtype=torch.float64)
    assert float(cond.log_likelihood(row).exp()) == pytest.approx(0.6 * 0.6 * 0.5 * 0.8 / 0.43)


def test_point_evidence(tree):
    cond, density = tree.conditional({X: 0.3})
    assert float(density) == pytest.approx(0.4 * 0.6)
    samples = cond.sample(50, torch.Generator().manual_seed(1))
    assert torch.all(samples[:, 0] == 0.3)
    assert cond.expectation()["x"] == pytest.approx(0.3)
    cond, p = tree.conditional({"arm": "left", X: (0, 1)})
    assert float(p) == pytest.approx(0.4 * 0.2)


@pytest.mark.parametrize("edges", [[0.06, 0.3], [0.0, 0.7, 1.0], [0.1, 1.0299999999999998, 2.0]])
def test_point_evidence_is_the_density_at_the_value_itself(edges):
    """A point next to a cell edge (0.06, 0.7 and 1.03 are not float32 numbers) gets the density the
    likelihood gives it, on either side of the edge."""
    x, y = Continuous("x"), Continuous("y")
    circuit = ProductUnit([IntervalLeaf(x, edges, [1.0] * (len(edges) - 1)), UniformLeaf(y, 0.0, 1.0)])
    for value in (*edges, 1.03, 0.999999999999, math.nextafter(edges[-1], 0.0)):
        likelihood = float(circuit.log_likelihood(torch.tensor([[value, 0.5]], dtype=torch.float64)).exp())
        if likelihood == 0.0:
            with pytest.raises(ZeroProbabilityError):
                circuit.conditional({x: value})
        else:
            assert float(circuit.conditional({x: value})[1]) == pytest.approx(likelihood, rel=1e-12)


def test_mode_of_a_conditional_that_empties_a_component():
    x, y = Continuous("x"), Continuous("y")
    circuit = SumUnit([ProductUnit([IntervalLeaf(x, [0.0, 0.5, 1.0], [0.3, 0.7]), UniformLeaf(y, 0.0, 1.0)]),
                       ProductUnit([UniformLeaf(x, 1.0, 2.0), UniformLeaf(y, 0.0, 2.0)])], [0.5, 0.5])
    posterior, p = circuit.conditional({x: (0.0, 0.8)})  # the second component has no mass left
    mode = posterior.mode()
    assert mode.boxes() == [{"x": (0.5, 0.8), "y": (0.0, 1.0)}]
    assert math.exp(mode.log_density) == pytest.approx(0.5 * 1.4 / float(p))


def test_a_point_mass_mixed_with_other_factors_is_evaluated_layer_by_layer():
    """DiracLeaf(x, 0.3) with weight 0.4 and U(0, 1) with 0.6: interval masses by hand; the table's queries
    are refused, naming the variable."""
    x, y = Continuous("x"), Continuous("y")
    mixed = SumUnit([DiracLeaf(x, 0.3), UniformLeaf(x, 0.0, 1.0)], [0.4, 0.6])
    for (low, high), mass in [((0.3, 0.4), 0.46), ((0.2, 0.3), 0.06), ((0.2, 0.35), 0.49), ((0.5, 1.0), 0.3),
                              ((-math.inf, math.inf), 1.0)]:
        assert float(mixed.probability({x: (low, high)})) == pytest.approx(mass)
    points = SumUnit([ProductUnit([DiracLeaf(x, 0.3), UniformLeaf(y, 0.0, 1.0)]),
                      ProductUnit([DiracLeaf(x, 0.5), UniformLeaf(y, 1.0, 2.0)])], [0.4, 0.6])
    assert float(points.probability({x: (0.0, 0.4)})) == pytest.approx(0.4)
    assert float(points.probability({x: (0.4, 1.0), y: (1.5, 2.0)})) == pytest.approx(0.3)
    for circuit, kind in ((mixed, "a density"), (points, "other points")):
        with pytest.raises(MixedPointMassError, match=f"'x' mixes a point mass with {kind}"):
            circuit.sample(3)
        with pytest.raises(NoLeafTableError):
            circuit.conditional({x: (0.0, 0.4)})


def test_mode_by_hand(tree):
    mode = tree.mode()
    assert mode.boxes() == [{"x": (1.5, 2.0), "y": (0.0, 2.0), "arm": {"right"}}]
    assert mode.log_density == pytest.approx(math.log(0.6 * 1.4 * 0.5 * 0.8))


def test_moments_by_hand(tree):
    # x = 0.4 * mixture(0.3 U(0,.5), 0.7 U(.5,1)) + 0.6 * shifted by 1
    m0 = 0.3 * 0.25 + 0.7 * 0.75
    second0 = 0.3 * (0.25**2 + 0.5**2 / 12) + 0.7 * (0.75**2 + 0.5**2 / 12)
    mean = m0 + 0.6
    second = 0.4 * second0 + 0.6 * (second0 + 2 * m0 + 1)
    assert tree.expectation()["x"] == pytest.approx(mean)
    assert tree.variance()["x"] == pytest.approx(second - mean**2)
    assert tree.variance()["y"] == pytest.approx(4 / 12)


def test_mode_of_overlapping_mixture_is_refused():
    mixture = SumUnit([UniformLeaf(X, 0, 2), UniformLeaf(X, 1, 3)], [0.5, 0.5])
    with pytest.raises(IntractableQueryError, match="components 0 and 1"):
        mixture.mode()
    gapped = SumUnit([IntervalLeaf(X, [0.0, 1.0, 2.0, 3.0], [0.5, 0.0, 0.5]),
                      IntervalLeaf(X, [0.5, 1.5, 2.5], [0.5, 0.5])], [0.5, 0.5])  # meet on [0.5, 1) and [2, 2.5)
    with pytest.raises(IntractableQueryError, match="components 0 and 1"):
        gapped.mode()
    a, b = 1.0 + 2**-52, 1.0 + 2**-51  # a cell one float wide: no midpoint inside it, the bounds compared
    for low, high in ((a, b), (1e308, 1.5e308)):
        same = SumUnit([IntervalLeaf(X, [low, high], [1.0]), IntervalLeaf(X, [low, high], [1.0])], [0.6, 0.4])
        with pytest.raises(IntractableQueryError, match="components 0 and 1"):
            same.mode()


def test_mode_of_a_deterministic_mixture_with_interleaved_supports():
    """Supports [0, 1) u [2, 3) and [1, 2): their hulls overlap, the supports do not; the mode is exact."""
    interleaved = SumUnit([IntervalLeaf(X, [0.0, 1.0, 2.0, 3.0], [0.2, 0.0, 0.8]),
                           IntervalLeaf(X, [1.0, 1.5, 2.0], [0.3, 0.7])], [0.6, 0.4])
    mode = interleaved.mode()
    assert mode.boxes() == [{"x": (1.5, 2.0)}] and mode.log_density == pytest.approx(math.log(0.4 * 0.7 / 0.5))
    rows = torch.linspace(0.0, 2.999, 3001, dtype=torch.float64).unsqueeze(1)
    assert float(interleaved.log_likelihood(rows).max()) == pytest.approx(mode.log_density)
    # truncation counts: given x >= 1.2, the components' supports are [2, 3) and [1.2, 2)
    given, _ = SumUnit([IntervalLeaf(X, [0.0, 1.0, 2.0, 3.0], [0.2, 0.3, 0.5]),
                        IntervalLeaf(X, [1.0, 1.5, 2.0], [0.3, 0.7])], [0.5, 0.5]).conditional({X: (1.2, 3.0)})
    with pytest.raises(IntractableQueryError):  # [1.2, 2) of the first meets the second
        given.mode()


def test_tree_gets_a_partition_index(tree):
    assert tree.table.partition == (0,)
    assert tree.table.routing is not None
    assert ARM in tree.variables


def test_batched_bounds_leave_the_caller_tensors_alone(tree):
    from torch_causal_pc import Event

    low = torch.tensor([[0.0, -math.inf, 0.0]], dtype=torch.float64)
    high = torch.tensor([[0.5, math.inf, 1.0]], dtype=torch.float64)
    before = low.clone(), high.clone()
    p = tree.probability(Event.from_bounds(tree.variables, low, high))
    assert float(p) == pytest.approx(0.4 * 0.3 * 0.2)
    assert torch.equal(low, before[0]) and torch.equal(high, before[1])


def test_conditional_batch_is_a_sequence_of_views(tree):
    events = [{X: (0.0, 0.5)}, {X: (5.0, 6.0)}, {X: (1.0, 2.0), ARM: {"left"}}]  # the second has P = 0
    batch, probability = tree.conditional_batch(events)
    assert len(batch) == 3 and batch[1] is None and batch[1:][0] is None
    assert torch.allclose(probability, torch.tensor([0.4 * 0.3, 0.0, 0.6 * 0.2], dtype=torch.float64))
    for i in (0, 2):
        alone, p = tree.conditional(events[i])
        assert math.isclose(float(p), float(probability[i]), rel_tol=1e-12)
        assert torch.allclose(batch[i].probability({Y: (0.0, 1.0)}), alone.probability({Y: (0.0, 1.0)}))
        assert torch.allclose(batch[i].log_weights.exp().sum(), torch.tensor(1.0, dtype=torch.float64))
    assert torch.isinf(batch.log_weights[1]).all()
