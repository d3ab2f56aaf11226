"""The primary cause chosen among suspects (``CausalCircuit.diagnose(..., suspects=...)``, ``primary_causes``):
the rule's best suspect, against a brute-force ranking, with every cause still scored as without suspects."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from torch_causal_pc import CausalCircuit, CausalQueryError, VariableError
from torch_causal_pc.causal.diagnosis import primary_causes

from .models import SUCCESS, Y, grid_circuit, random_grid

SCORED = ("probabilities", "rho", "recommended_bounds", "recommended_probabilities", "plan_probability")


def _brute_force_primary(d, b: int, order: list[int], allowed: list[int]) -> int:
    """The rule's best of ``allowed`` for plan ``b``, by sorting tuples: paper, lowest pi at the observed value
    (undefined lowest), then lowest rho, then md-vtree rank; gain, the largest repair gain (undefined -2, equal
    within 1e-12 in float64), then the paper's order."""
    def paper_key(i: int) -> tuple:
        pi = float(d.probabilities[b, i])
        return (-1.0 if math.isnan(pi) else pi, float(d.rho[b, i]), order[i])

    if d.rule == "paper":
        return min(allowed, key=paper_key)
    gains = d.repair_gains[b].nan_to_num(-2.0)
    return min(allowed, key=lambda i: (-round(float(gains[i]) / 1e-12), *paper_key(i)))


def _three_cause_circuit(seed: int, shape: tuple[int, int, int]) -> CausalCircuit:
    rng = np.random.default_rng(seed)
    joint, success = random_grid(rng, shape)
    success = success.round(1)  # ties between causes' gains
    circuit, causes = grid_circuit(joint, success)
    return CausalCircuit(circuit, causes, Y, effect_event=SUCCESS)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rule=st.sampled_from(["paper", "gain"]),
       shape=st.tuples(st.integers(1, 3), st.integers(1, 3), st.integers(1, 3)))
def test_the_primary_cause_is_the_rules_best_suspect(seed, rule, shape):
    cc = _three_cause_circuit(seed, shape)
    rng = np.random.default_rng(seed + 1)
    plans = torch.tensor(rng.uniform(-0.5, np.array(shape) + 0.5, (12, 3)), dtype=torch.float64)  # some outside
    mask = torch.tensor(rng.random((12, 3)) < 0.5)
    mask[~mask.any(1), int(rng.integers(3))] = True
    free = cc.diagnose(plans, rule=rule)
    among = cc.diagnose(plans, rule=rule, suspects=mask)
    for name in SCORED:  # the suspects choose; they do not change what is scored
        assert torch.equal(getattr(free, name).nan_to_num(7.0), getattr(among, name).nan_to_num(7.0)), name
    order = [cc.mdvtree.order.index(c.name) for c in cc.causes]
    for b in range(len(plans)):
        allowed = mask[b].nonzero().flatten().tolist()
        assert int(among.primary_index[b]) == _brute_force_primary(among, b, order, allowed)
        assert int(free.primary_index[b]) == _brute_force_primary(free, b, order, [0, 1, 2])
    assert torch.equal(among.suspects, mask)


def test_every_cause_a_suspect_is_no_restriction(confounded):
    cc, _, _ = confounded
    plans = torch.tensor([[0.2, 0.3], [1.7, 0.4], [0.6, 1.8], [1.2, 1.9]], dtype=torch.float64)
    for rule in ("paper", "gain"):
        free = cc.diagnose(plans, rule=rule)
        assert torch.equal(cc.diagnose(plans, rule=rule, suspects=["x", "z1"]).primary_index, free.primary_index)
        assert free.suspects is None and "suspects" not in free.plan_dict(0)


def test_suspects_given_as_names_variables_or_a_mask(confounded):
    cc, _, _ = confounded
    x, z = cc.causes
    plans = torch.tensor([[0.2, 0.3], [1.7, 1.4]], dtype=torch.float64)
    by_name = cc.diagnose(plans, suspects="z1")
    assert by_name.primary_index.tolist() == [1, 1]
    assert torch.equal(cc.diagnose(plans, suspects=[z]).primary_index, by_name.primary_index)
    mask = np.array([[True, False], [False, True]])
    assert cc.diagnose(plans, suspects=mask).primary_index.tolist() == [0, 1]
    single = cc.diagnose(plans, suspects=mask)[1]  # a plan's view keeps its own suspects
    assert single.suspects.tolist() == [[False, True]]
    assert single.plan_dict()["suspects"] == ["z1"]
    assert "among z1" in str(single)
    assert single.primary_cause == z


@pytest.mark.parametrize(("suspects", "error", "message"), [
    (["w"], VariableError, "'w' is not a cause"),
    ([], CausalQueryError, "names no cause"),
    (torch.ones(3, 2, dtype=torch.bool), CausalQueryError, r"shape \[2, 2\]"),
    (torch.ones(2, 2), CausalQueryError, "bool mask"),
    (torch.tensor([[True, False], [False, False]]), CausalQueryError, "plan 1 has no suspect"),
])
def test_bad_suspects_are_refused_by_name(confounded, suspects, error, message):
    cc, _, _ = confounded
    with pytest.raises(error, match=message):
        cc.diagnose(torch.tensor([[0.2, 0.3], [1.7, 1.4]], dtype=torch.float64), suspects=suspects)


def test_primary_causes_checks_its_inputs():
    values = torch.zeros(1, 2, dtype=torch.float64)
    with pytest.raises(CausalQueryError, match="rule must be one of"):
        primary_causes(values, values, values, "lowest", [0, 1])
    with pytest.raises(CausalQueryError, match="plan 0 has no suspect"):
        primary_causes(values, values, values, "paper", [0, 1], torch.zeros(1, 2, dtype=torch.bool))
    # rank decides between two causes that tie on pi and rho; a suspect mask overrides it
    assert primary_causes(values, values, values, "paper", [1, 0]).tolist() == [1]
    assert primary_causes(values, values, values, "paper", [1, 0], torch.tensor([[True, False]])).tolist() == [0]
