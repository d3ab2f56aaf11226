"""Typed errors naming the culprit."""

from __future__ import annotations

import math

import pytest
import torch

from torch_causal_pc import (
    CausalQueryError,
    Continuous,
    ExpansionTooLargeError,
    IntervalLeaf,
    IntractableQueryError,
    InvalidDataError,
    InvalidParameterError,
    ProductUnit,
    ShapeError,
    SumUnit,
    UniformLeaf,
    VariableError,
)
from torch_causal_pc.causal import CausalCircuit

from .models import SUCCESS


def test_constructor(confounded):
    cc, _, _ = confounded
    circuit = cc.circuit
    with pytest.raises(VariableError, match="'nope'"):
        CausalCircuit(circuit, ["x", "nope"], "y")
    with pytest.raises(VariableError, match="'nope'"):
        CausalCircuit(circuit, ["x"], "nope")
    with pytest.raises(CausalQueryError, match="'y' is among the causes"):
        CausalCircuit(circuit, ["x", "y"], "y")
    with pytest.raises(CausalQueryError, match="at least one cause"):
        CausalCircuit(circuit, [], "y")
    with pytest.raises(CausalQueryError, match="twice"):
        CausalCircuit(circuit, ["x", "x"], "y")
    with pytest.raises(CausalQueryError, match="wraps a circuit"):
        CausalCircuit("circuit", ["x"], "y")
    with pytest.raises(CausalQueryError, match="only the effect"):
        CausalCircuit(circuit, ["x"], "y", effect_event={"x": (0, 1)})


def test_plans(confounded, arm_model):
    cc, _, _ = confounded
    with pytest.raises(InvalidDataError, match="'z1'"):
        cc.diagnose({"x": 0.3, "z1": math.nan})
    with pytest.raises(InvalidDataError, match="plan 1: 'x'"):
        cc.diagnose(torch.tensor([[0.1, 0.2], [math.inf, 0.3]]))
    with pytest.raises(ShapeError, match=r"\[B, 2\]"):
        cc.diagnose(torch.zeros(3, 4))
    with pytest.raises(VariableError, match=r"lacks the causes \['z1'\]"):
        cc.diagnose({"x": 0.3})
    arm_cc, _ = arm_model
    with pytest.raises(VariableError, match="'middle' is not a value of 'arm'"):
        arm_cc.diagnose({"arm": "middle", "w": 0.5})
    with pytest.raises(VariableError, match="'arm'"):
        arm_cc.diagnose(torch.tensor([[2.0, 0.5]]))
    with pytest.raises(VariableError, match="'arm'"):
        arm_cc.interventional_probability(SUCCESS, do={"arm": 5})
    with pytest.raises(InvalidDataError, match=r"^plan 0: 'arm' is NaN; one of \['left', 'right'\] is required$"):
        arm_cc.diagnose({"arm": math.nan, "w": 0.5})


def test_queries(confounded):
    cc, _, _ = confounded
    with pytest.raises(CausalQueryError, match="contains the cause 'x'"):
        cc.interventional_probability(SUCCESS, do={"x": 0.5}, adjustment=["x", "z1"])
    with pytest.raises(CausalQueryError, match="contains the effect"):
        cc.interventional_probability(SUCCESS, do={"x": 0.5}, adjustment=["y"])
    with pytest.raises(CausalQueryError, match="'y' is not a cause"):
        cc.interventional_probability(SUCCESS, do={"y": 0.5})
    with pytest.raises(CausalQueryError, match="exactly one cause"):
        cc.interventional_probability(SUCCESS, do={"x": 0.5, "z1": 0.5})
    with pytest.raises(InvalidDataError, match="'x'"):
        cc.interventional_probability(SUCCESS, do={"x": [0.5, math.nan]})
    with pytest.raises(InvalidDataError, match="do value 'x': 'a' is not a number"):
        cc.interventional_probability(SUCCESS, do={"x": "a"})
    with pytest.raises(InvalidDataError, match="plan 0: 'x': 'a' is not a number"):
        cc.diagnose({"x": "a", "z1": 0.5})
    with pytest.raises(CausalQueryError, match="not in the adjustment set"):
        cc.interventional_probability(SUCCESS, do={"x": 0.5}, adjustment=[], given={"z1": 0.5})
    with pytest.raises(CausalQueryError, match="only the effect"):
        cc.interventional_probability({"z1": (0, 1)}, do={"x": 0.5})
    with pytest.raises(CausalQueryError, match="give an effect event"):
        CausalCircuit(cc.circuit, ["x"], "y").rank_causes()
    with pytest.raises(CausalQueryError, match="'y' is not a cause"):
        cc.interventional("y")


@pytest.mark.parametrize("eps", [math.nan, -0.1, 0.0, math.inf, -math.inf, "wide", None, True])
def test_eps_must_be_a_positive_finite_width_naming_the_cause(confounded, eps):
    cc, _, _ = confounded
    with pytest.raises(InvalidParameterError, match="eps of 'x' must be a positive finite number"):
        cc.diagnose({"x": 0.25, "z1": 1.5}, eps={"x": eps})


def test_eps_names_continuous_causes(confounded, arm_model):
    cc, _, _ = confounded
    with pytest.raises(CausalQueryError, match="eps names 'nope', which is not a cause"):
        cc.diagnose({"x": 0.25, "z1": 1.5}, eps={"nope": 0.1})
    with pytest.raises(CausalQueryError, match="eps names 'y', which is not a cause"):
        cc.diagnose({"x": 0.25, "z1": 1.5}, eps={"y": 0.1})
    with pytest.raises(CausalQueryError, match="eps must be a dict"):
        cc.diagnose({"x": 0.25, "z1": 1.5}, eps=0.1)
    arm_cc, _ = arm_model
    with pytest.raises(CausalQueryError, match="eps of 'arm': a symbolic cause has no half-width"):
        arm_cc.diagnose({"arm": "left", "w": 0.5}, eps={"arm": 0.1})
    x = cc.causes[0]
    assert cc.diagnose({"x": 0.25, "z1": 1.5}, eps={x: 0.05}).eps[0] == 0.05  # a Variable key works


@pytest.mark.parametrize("value", [5.0, 1e308, -1e308])
def test_a_plan_far_outside_the_support_is_out_of_support(arm_model, value):
    cc, _ = arm_model  # one continuous cause w in [0, 2) and a symbolic one (whose rho is never 0)
    d = cc.diagnose({"arm": "left", "w": value})
    assert d.out_of_support and math.isnan(d.plan_probability.item())
    assert d.primary_cause.name == "w" and d.rho[0, 1] == 0
    assert d.to_dict()["plans"][0]["plan_probability"] is None  # JSON says undefined, not a number
    low, high = d.recommended_bounds[0, 1].tolist()
    assert 0 <= low < high <= 2 and math.isfinite(d.recommended_probability)


def _shared_chain(depth):
    x, y = Continuous("x"), Continuous("y")
    prev = ProductUnit([IntervalLeaf(x, [0.0, 0.5, 1.0], [0.5, 0.5]), UniformLeaf(y, 0.0, 1.0)])
    for _ in range(depth):
        prev = SumUnit([prev, prev], [0.5, 0.5])
    return prev


def test_verify_is_bounded_on_shared_sums():
    big = CausalCircuit(_shared_chain(80), ["x"], "y")
    with pytest.raises(ExpansionTooLargeError, match="counted before expanding"):  # an IntractableQueryError
        big.verify()
    result = CausalCircuit(_shared_chain(16), ["x"], "y").verify()  # 65,536 components: a pair matrix of 4e9
    assert not result.passed and result.violations[0].overlapping_children == ((0, 1),)


def test_verify_refuses_too_many_pairs(monkeypatch):
    import torch_causal_pc.causal.verification as verification

    x, y = Continuous("x"), Continuous("y")
    circuit = SumUnit([ProductUnit([UniformLeaf(x, k, k + 1), UniformLeaf(y, 0, 1)]) for k in range(5)], [0.2] * 5)
    monkeypatch.setattr(verification, "MAX_PAIR_TESTS", 5)
    with pytest.raises(IntractableQueryError, match="root has 5 distinct components on the causes"):
        CausalCircuit(circuit, ["x"], "y").verify()
