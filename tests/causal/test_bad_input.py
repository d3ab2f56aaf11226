"""Typed errors naming the culprit."""

from __future__ import annotations

import math

import pytest
import torch

from torch_causal_pc import CausalQueryError, InvalidDataError, ShapeError, VariableError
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
    with pytest.raises(CausalQueryError, match="not in the adjustment set"):
        cc.interventional_probability(SUCCESS, do={"x": 0.5}, adjustment=[], given={"z1": 0.5})
    with pytest.raises(CausalQueryError, match="only the effect"):
        cc.interventional_probability({"z1": (0, 1)}, do={"x": 0.5})
    with pytest.raises(CausalQueryError, match="give an effect event"):
        CausalCircuit(cc.circuit, ["x"], "y").rank_causes()
    with pytest.raises(CausalQueryError, match="'y' is not a cause"):
        cc.interventional("y")
