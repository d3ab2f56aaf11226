"""rank_causes (ATE_norm) and the md-vtree."""

from __future__ import annotations

import numpy as np
import pytest

from torch_causal_pc import CausalQueryError, Continuous, ProductUnit, SumUnit, UniformLeaf
from torch_causal_pc.causal import CausalCircuit, MdVtree
from torch_causal_pc.causal.ranking import mean_absolute_difference

from .models import SUCCESS, Y, effect_leaf, grid_circuit


def test_ate_norm_closed_form(confounded):
    cc, joint, success = confounded
    pz, px = joint.sum(0), joint.sum(1)
    tau_x = [(pz * success[i]).sum() for i in range(2)]
    tau_z = [(px * success[:, j]).sum() for j in range(2)]
    ranking = dict((v.name, s) for v, s in cc.rank_causes())
    assert ranking["x"] == pytest.approx(2 * px[0] * px[1] * abs(tau_x[0] - tau_x[1]), abs=1e-12)
    assert ranking["z1"] == pytest.approx(2 * pz[0] * pz[1] * abs(tau_z[0] - tau_z[1]), abs=1e-12)
    assert [v.name for v, _ in cc.rank_causes()] == ["x", "z1"]


def test_a_confounded_cause_without_effect_scores_zero():
    """y depends on z only; x is strongly correlated with z (and so with y) but has no causal effect."""
    joint = np.array([[0.45, 0.05], [0.05, 0.45]])  # [x, z]
    success = np.array([[0.9, 0.1], [0.9, 0.1]])  # depends on z only
    circuit, (x, z) = grid_circuit(joint, success)
    cc = CausalCircuit(circuit, [x, z], Y)
    observational = cc.interventional_probability(SUCCESS, do={x: [0.5, 1.5]}, adjustment=[])
    assert float(observational[0] - observational[1]) > 0.5
    scores = dict((v.name, s) for v, s in cc.rank_causes(SUCCESS))
    assert scores["x"] == pytest.approx(0.0, abs=1e-12)
    assert scores["z1"] > 0.3


def test_ate_norm_does_not_depend_on_the_cause_units():
    x, z = Continuous("x"), Continuous("z")

    def model(scale):
        parts = [
            ProductUnit(
                [UniformLeaf(x, scale * a, scale * (a + 1)), UniformLeaf(z, b, b + 1), effect_leaf(p)]
            )
            for a, b, p in [(0, 0, 0.9), (1, 0, 0.2), (0, 1, 0.5), (1, 1, 0.4)]
        ]
        return CausalCircuit(SumUnit(parts, [0.1, 0.2, 0.3, 0.4]), [x, z], Y)

    small, large = model(1.0).rank_causes(SUCCESS), model(1000.0).rank_causes(SUCCESS)
    assert [s for _, s in small] == pytest.approx([s for _, s in large], abs=1e-12)


def test_mean_absolute_difference_brute_force():
    rng = np.random.default_rng(0)
    import torch

    v, m = torch.as_tensor(rng.uniform(size=7)), torch.as_tensor(rng.uniform(size=7))
    mn = m / m.sum()
    brute = float((mn[:, None] * mn[None, :] * (v[:, None] - v[None, :]).abs()).sum())
    assert mean_absolute_difference(v, m) == pytest.approx(brute, abs=1e-12)


def test_vtree_from_order_and_printing():
    tree = MdVtree.from_order(["a", "b", "c"])
    assert tree.order == ("a", "b", "c")
    assert tree.query_sets() == [("a", "b", "c"), ("a",), ("b", "c"), ("b",), ("c",)]
    assert tree.governing(["b", "c"]).variables == ("b", "c")
    assert tree.governing(["a", "c"]).variables == ("a", "b", "c")
    assert tree.governing(["c"]).is_leaf
    assert str(tree) == "node Q={a, b, c}\n  a\n  node Q={b, c}\n    b\n    c"
    with pytest.raises(CausalQueryError):
        MdVtree.from_order(["a", "a"])
    with pytest.raises(CausalQueryError):
        MdVtree.from_order([])


def test_default_vtree_separates_the_most_influential_cause_first():
    joint = np.array([[0.25, 0.25], [0.25, 0.25]])
    success = np.array([[0.5, 0.6], [0.5, 0.6]])  # only z1 matters
    circuit, (x, z) = grid_circuit(joint, success)
    assert CausalCircuit(circuit, [x, z], Y, effect_event=SUCCESS).mdvtree.order == ("z1", "x")
    assert CausalCircuit(circuit, [x, z], Y).mdvtree.order == ("x", "z1")
    cc = CausalCircuit(circuit, [x, z], Y)
    with pytest.raises(CausalQueryError, match="covers"):
        cc.mdvtree = MdVtree.from_order(["x"])
