"""Smoke test of the core benchmark: the model builder, every timed query and the peer conversions, at a
tiny size. Nothing here is timed."""

import math

import numpy as np
import pytest
import torch

from benchmarks.models import DOMAIN, ModelSpec, jpt_circuit, random_boxes
from benchmarks.run import Sizes, check_agreement, our_queries
from torch_causal_pc import CategoricalLeaf, IntervalLeaf, ProductUnit, SumUnit

SPEC = ModelSpec(num_leaves=7, seed=3)


def _units(unit, kind):
    found = [unit] if isinstance(unit, kind) else []
    for child in getattr(unit, "children_units", []):
        found += _units(child, kind)
    return found


def test_builder_makes_a_jpt_shaped_circuit():
    circuit = jpt_circuit(SPEC)
    products = _units(circuit, ProductUnit)
    assert len(products) == SPEC.num_leaves
    assert len(_units(circuit, SumUnit)) == SPEC.num_leaves - 1
    assert all(len(s.children_units) == 2 for s in _units(circuit, SumUnit))
    for product in products:  # one univariate leaf per variable
        assert [type(c) for c in product.children_units] == [IntervalLeaf] * 4 + [CategoricalLeaf] * 2
    table = circuit.table
    assert table.num_components == SPEC.num_leaves
    assert table.routing is not None  # every sum is a split, so point queries are routed


def test_builder_is_reproducible_and_answers_match_the_reference_forward():
    a, b = jpt_circuit(SPEC), jpt_circuit(SPEC)
    x = a.sample(500, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(a.log_likelihood(x), b.log_likelihood(x))
    torch.testing.assert_close(a.log_likelihood(x), a(x))
    assert torch.isfinite(a.log_likelihood(x)).all()


def test_random_boxes_restrict_two_continuous_variables():
    low, high = random_boxes(SPEC, 50, seed=1)
    assert low.shape == high.shape == (50, 6)
    continuous = np.isfinite(low[:, :4])
    assert (continuous.sum(1) == 2).all()
    lows, highs = low[:, :4][continuous], high[:, :4][continuous]
    assert (lows >= DOMAIN[0]).all() and (highs > lows).all()
    assert (low[:, 4:] == 0).all() and (high[:, 4:] == [3, 4]).all()


def test_every_benchmark_query_runs_on_a_tiny_model():
    circuit = jpt_circuit(SPEC)
    sizes = Sizes(rows=50, conditionals=5, events=20, samples=30)
    x = circuit.sample(sizes.rows, generator=torch.Generator().manual_seed(1))
    low, high = (torch.from_numpy(b) for b in random_boxes(SPEC, sizes.events, seed=2))
    queries = our_queries(circuit, x, low, high, sizes, {})
    assert set(queries) == {"log_likelihood", "conditional", "conditional_batch", "probability", "mode", "sample"}
    results = {name: fn() for name, (fn, _, _) in queries.items()}
    assert results["log_likelihood"].shape == (50,)
    assert all(0 < float(p) <= 1 for _, p in results["conditional"])
    tables, p = results["conditional_batch"]
    assert len(tables) == 5 and p.shape == (5,)
    probabilities = results["probability"]
    assert probabilities.shape == (20,) and ((probabilities >= 0) & (probabilities <= 1)).all()
    assert math.isfinite(results["mode"].log_density)
    assert results["sample"].shape == (30, 6)


@pytest.mark.parametrize("peer_name", ["ProbabilisticModelPeer", "PyJPTPeer"])
def test_peer_conversion_agrees_with_our_engine(peer_name):
    pytest.importorskip("probabilistic_model" if peer_name == "ProbabilisticModelPeer" else "jpt")
    from benchmarks import peers

    circuit = jpt_circuit(SPEC)
    peer = getattr(peers, peer_name)(circuit)
    x = circuit.sample(200, generator=torch.Generator().manual_seed(4)).numpy()
    low, high = random_boxes(SPEC, 120, seed=5)
    agreement = check_agreement(circuit, peer, x, low, high)
    for key, value in agreement.items():
        if key.endswith("diff"):
            assert value < 1e-9, (key, value)
