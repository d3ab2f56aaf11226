"""Exactness of P(effect | do(cause)) against closed forms (continuous and symbolic causes)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from torch_causal_pc import (
    Continuous,
    IntractableQueryError,
    ProductUnit,
    SumUnit,
    UniformLeaf,
)
from torch_causal_pc.causal import CausalCircuit

from .models import SUCCESS, Y, as_tensor, grid_circuit, random_grid


def test_a_conditional_that_empties_components_keeps_its_adjusted_answers():
    """On p(. | z1 < 1) of the confounded grid, do(x) is P(y >= 1 | x, z1 in [0, 1)) (one stratum left)."""
    joint, success = np.array([[0.4, 0.1], [0.1, 0.4]]), np.array([[0.2, 0.6], [0.5, 0.9]])
    circuit, (x, z) = grid_circuit(joint, success)
    posterior, _ = circuit.conditional({z: (0.0, 1.0)})
    cc = CausalCircuit(posterior, [x, z], Y, effect_event=SUCCESS)
    assert cc.verify().passed
    got = cc.interventional_probability(SUCCESS, do={x: as_tensor([0.25, 1.75])})
    assert torch.allclose(got, as_tensor([0.2, 0.5]), atol=1e-12)
    assert torch.allclose(cc.positivity(x, as_tensor([0.25])), as_tensor([1.0]))
    assert all(math.isfinite(ate) for _, ate in cc.rank_causes())


def test_confounded_do_differs_from_observation_and_matches_closed_form(confounded):
    cc, joint, success = confounded
    x = cc.causes[0]
    pz = joint.sum(0)
    truth = [(pz * success[i]).sum() for i in range(2)]
    observed = [(joint[i] * success[i]).sum() / joint[i].sum() for i in range(2)]
    got = cc.interventional_probability(SUCCESS, do={x: [0.1, 0.7, 1.2, 1.99]})
    assert torch.allclose(got, as_tensor([truth[0], truth[0], truth[1], truth[1]]), atol=1e-12, rtol=0)
    plain = cc.interventional_probability(SUCCESS, do={x: [0.2, 1.2]}, adjustment=[])
    assert torch.allclose(plain, as_tensor(observed), atol=1e-12, rtol=0)
    assert abs(truth[0] - observed[0]) > 0.05 and abs(truth[1] - observed[1]) > 0.05


def test_outside_the_cause_support_is_nan(confounded):
    cc, _, _ = confounded
    got = cc.interventional_probability(SUCCESS, do={"x": [-0.5, 2.0, 7.0]})
    assert torch.isnan(got).all()


def test_symbolic_cause(arm_model):
    cc, m = arm_model
    truth = [sum(m["pw"][w] * m["s"][a][w] for w in range(2)) for a in range(2)]
    got = cc.interventional_probability(SUCCESS, do={"arm": ["left", "right", 0]})
    assert torch.allclose(got, as_tensor([truth[0], truth[1], truth[0]]), atol=1e-12, rtol=0)
    joint = [
        [m["pw"][w] * (m["p_left"][w] if a == 0 else 1 - m["p_left"][w]) for w in range(2)] for a in range(2)
    ]
    observed = [sum(joint[a][w] * m["s"][a][w] for w in range(2)) / sum(joint[a]) for a in range(2)]
    plain = cc.interventional_probability(SUCCESS, do={"arm": ["left", "right"]}, adjustment=[])
    assert torch.allclose(plain, as_tensor(observed), atol=1e-12, rtol=0)
    assert abs(truth[0] - observed[0]) > 0.05


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), nx=st.integers(1, 3), n1=st.integers(1, 3), n2=st.integers(1, 3))
def test_three_causes_against_brute_force(seed, nx, n1, n2):
    rng = np.random.default_rng(seed)
    joint, success = random_grid(rng, (nx, n1, n2))
    circuit, (x, z1, z2) = grid_circuit(joint, success)
    cc = CausalCircuit(circuit, [x, z1, z2], Y)
    values = as_tensor(np.arange(nx) + 0.25)
    p12 = joint.sum(0)
    truth = (success * p12).sum((1, 2))
    got = cc.interventional_probability(SUCCESS, do={x: values})
    assert np.allclose(got.numpy(), truth, atol=1e-9, rtol=0)
    # c-specific: given z1 = j, adjust for z2
    j = int(rng.integers(n1))
    p2_given_1 = p12[j] / p12[j].sum()
    truth_c = (success[:, j, :] * p2_given_1).sum(1)
    got_c = cc.interventional_probability(SUCCESS, do={x: values}, given={z1: j + 0.5})
    assert np.allclose(got_c.numpy(), truth_c, atol=1e-9, rtol=0)
    # adjustment for z1 alone (z2 integrated out inside P(y | x, z1)): needs grouping of identical factors
    p_y_x1 = (joint * success).sum(2) / joint.sum(2)
    truth_1 = (p_y_x1 * joint.sum((0, 2))).sum(1)
    got_1 = cc.interventional_probability(SUCCESS, do={x: values}, adjustment=[z1])
    assert np.allclose(got_1.numpy(), truth_1, atol=1e-9, rtol=0)
    # evidence on every adjustment variable: the conditional
    got_full = cc.interventional_probability(SUCCESS, do={x: values}, given={z1: j + 0.5, z2: 0.5})
    assert np.allclose(got_full.numpy(), success[:, j, 0], atol=1e-9, rtol=0)


def test_batched_given_values(confounded):
    cc, _, success = confounded
    got = cc.interventional_probability(SUCCESS, do={"x": [0.2, 0.2, 1.5]}, given={"z1": [0.5, 1.5, 1.5]})
    assert torch.allclose(got, as_tensor([success[0, 0], success[0, 1], success[1, 1]]), atol=1e-12, rtol=0)


def test_interventional_circuit_answers_like_interventional_probability(confounded):
    cc, joint, success = confounded
    circuit = cc.interventional("x")
    assert [v.name for v in circuit.variables] == ["x", "y"]
    xs = as_tensor([0.1, 0.7, 1.2, 1.9])
    rows = torch.stack([xs, torch.zeros(4)], 1)
    got = circuit.conditional_probability(SUCCESS, rows, torch.tensor([True, False]))
    assert torch.allclose(got, cc.interventional_probability(SUCCESS, do={"x": xs}), atol=1e-12, rtol=0)
    # p(cause) is the population marginal; P(y >= 1) under the circuit is E_x[P(y >= 1 | do(x))]
    px = joint.sum(1)
    pz = joint.sum(0)
    expected = sum(px[i] * (pz * success[i]).sum() for i in range(2))
    assert abs(float(circuit.probability(SUCCESS)) - expected) < 1e-12
    assert abs(float(circuit.probability({"x": (0.0, 0.5)})) - 0.3 * px[0]) < 1e-12
    samples = circuit.sample(10, torch.Generator().manual_seed(0))
    assert samples.shape == (10, 2)


def test_interventional_circuit_of_a_symbolic_cause(arm_model):
    cc, m = arm_model
    circuit = cc.interventional("arm")
    truth = sum(m["pw"][w] * m["s"][1][w] for w in range(2))
    rows = torch.tensor([[1.0, 0.0]])
    got = circuit.conditional_probability(SUCCESS, rows, torch.tensor([True, False]))
    assert abs(float(got) - truth) < 1e-12


def test_positivity_gap_is_reported_and_renormalised():
    """x in [0,1) only ever occurs with z in [0,1): at x = 0.5 the z in [1,2) are not covered."""
    x, z = Continuous("x"), Continuous("z")

    def comp(xc, zc, p):
        from .models import effect_leaf

        return ProductUnit([UniformLeaf(x, xc, xc + 1), UniformLeaf(z, zc, zc + 1), effect_leaf(p)])

    circuit = SumUnit([comp(0, 0, 0.8), comp(1, 0, 0.3), comp(1, 1, 0.6)], [0.3, 0.2, 0.5])
    cc = CausalCircuit(circuit, [x, z], Y)
    coverage = cc.positivity(x, [0.5, 1.5])
    assert torch.allclose(coverage, as_tensor([0.5, 1.0]), atol=1e-12, rtol=0)
    got = cc.interventional_probability(SUCCESS, do={x: [0.5, 1.5]})
    assert torch.allclose(got, as_tensor([0.8, 0.5 * 0.3 + 0.5 * 0.6]), atol=1e-12, rtol=0)


def test_overlapping_supports_make_population_queries_intractable_but_conditionals_exact():
    x, z = Continuous("x"), Continuous("z")
    from .models import effect_leaf

    a = ProductUnit([UniformLeaf(x, 0, 1), UniformLeaf(z, 0, 2), effect_leaf(0.9)])
    b = ProductUnit([UniformLeaf(x, 0, 2), UniformLeaf(z, 1, 2), effect_leaf(0.2)])
    cc = CausalCircuit(SumUnit([a, b], [0.5, 0.5]), [x, z], Y)
    with pytest.raises(IntractableQueryError, match="components 0 and 1"):
        cc.interventional_probability(SUCCESS, do={x: 0.5})
    # the conditional given every other cause is exact for any circuit: at (0.5, 1.5) densities .25 and .25
    got = cc.interventional_probability(SUCCESS, do={x: 0.5}, given={z: 1.5})
    assert abs(float(got) - (0.5 * 0.5 * 0.9 + 0.5 * 0.5 * 0.2) / (0.5 * 0.5 + 0.5 * 0.5)) < 1e-12
    got = cc.interventional_probability(SUCCESS, do={x: 0.5}, given={z: 0.5})
    assert abs(float(got) - 0.9) < 1e-12


def test_effect_event_union_and_symbolic_effect():
    from torch_causal_pc import CategoricalLeaf, Symbolic, union

    x, outcome = Continuous("x"), Symbolic("outcome", ["ok", "spill", "drop"])
    circuit = SumUnit(
        [
            ProductUnit([UniformLeaf(x, 0, 1), CategoricalLeaf(outcome, [0.5, 0.3, 0.2])]),
            ProductUnit([UniformLeaf(x, 1, 2), CategoricalLeaf(outcome, [0.1, 0.1, 0.8])]),
        ],
        [0.5, 0.5],
    )
    cc = CausalCircuit(circuit, [x], outcome)
    got = cc.interventional_probability({outcome: {"ok", "spill"}}, do={x: [0.5, 1.5]})
    assert torch.allclose(got, as_tensor([0.8, 0.2]), atol=1e-12, rtol=0)
    cc2 = CausalCircuit(grid_circuit(np.array([[1.0]]), np.array([[0.7]]))[0], ["x", "z1"], "y")
    got = cc2.interventional_probability(union({"y": (0.0, 0.5)}, {"y": (1.0, 2.0)}), do={"x": 0.5})
    assert abs(float(got) - (0.3 * 0.5 + 0.7)) < 1e-12


def test_float32_circuits_work():
    joint, success = np.array([[0.5, 0.5]]), np.array([[0.2, 0.4]])
    circuit, (x, z) = grid_circuit(joint, success)
    cc = CausalCircuit(circuit.to(torch.float32), [x, z], Y)
    got = cc.interventional_probability(SUCCESS, do={x: 0.5})
    assert math.isclose(float(got), 0.3, abs_tol=1e-6)


def test_effect_events_with_tensor_thresholds_are_not_confused(confounded):
    """Effect masses are cached per event; thresholds that differ below repr's precision must not share."""
    cc, _, _ = confounded
    a = cc.interventional_probability(
        {"y": (torch.tensor(1.00001, dtype=torch.float64), math.inf)}, do={"x": 0.5}
    )
    b = cc.interventional_probability(
        {"y": (torch.tensor(1.00002, dtype=torch.float64), math.inf)}, do={"x": 0.5}
    )
    c = cc.interventional_probability({"y": (1.00001, math.inf)}, do={"x": 0.5})
    assert float(a) != float(b) and float(a) == float(c)
