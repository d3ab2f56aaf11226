"""Corrections: CausalSamplingCorrection (window of the primary cause, the rest from p(x_-i | x_i = v*)) and
PartialResampling (kept values, the rest from p(x_R | x_K)), against closed-form conditionals."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from torch_causal_pc import (
    CausalCircuit,
    CausalQueryError,
    Continuous,
    IntractableQueryError,
    InvalidDataError,
    InvalidParameterError,
    PartialResampling,
    ProductUnit,
    ShapeError,
    SumUnit,
    UniformLeaf,
    VariableError,
    ZeroProbabilityError,
)
from torch_causal_pc.causal import CausalSamplingCorrection

from .models import SUCCESS, Y, effect_leaf, grid_circuit, random_grid


def test_continuous_primary_cause(confounded):
    cc, joint, _ = confounded
    d = cc.diagnose({"x": 0.25, "z1": 1.5})
    correction = CausalSamplingCorrection(d, cc)
    assert correction.cause.name == "x" and correction.center == 0.75 and correction.window == (0.25, 1.25)
    rows = correction.sample(20000, torch.Generator().manual_seed(3))
    names = [v.name for v in correction.variables]
    x, z = rows[:, names.index("x")], rows[:, names.index("z1")]
    assert bool(((x >= 0.25) & (x < 1.25)).all())
    assert abs(float(x.mean()) - 0.75) < 0.01
    p_z0 = joint[0, 0] / joint[0].sum()  # p(z1 in [0, 1) | x = 0.75)
    assert abs(float((z < 1).double().mean()) - p_z0) < 4 * (p_z0 * (1 - p_z0) / 20000) ** 0.5
    rediagnosed = cc.diagnose(rows[:50])  # full circuit rows are accepted as plans
    assert torch.equal(rediagnosed.plans, rows[:50, [names.index("x"), names.index("z1")]])
    again = CausalSamplingCorrection(d, cc.circuit).sample(20000, torch.Generator().manual_seed(3))
    assert torch.equal(again, rows)


def test_window_is_cut_to_the_cause_range(confounded):
    cc, _, _ = confounded
    # x primary: rho_x smaller
    d = cc.diagnose({"x": 1.75, "z1": 0.5}, eps={"x": 0.01, "z1": 10.0}, typicality="window")
    correction = CausalSamplingCorrection(d, cc)
    assert correction.cause.name == "x"
    # the best x cell given z1 = 0.5 is x0's dense cell [0.5, 1): window [0.25, 1.25]
    assert correction.window == (0.25, 1.25)
    # z1 primary, best cell [0, 1)
    d = cc.diagnose({"x": 0.25, "z1": 1.5}, eps={"x": 10.0, "z1": 0.01}, typicality="window")
    correction = CausalSamplingCorrection(d, cc)
    assert correction.cause.name == "z1" and correction.window == (0.0, 1.5)


def test_symbolic_primary_cause(arm_model):
    cc, m = arm_model
    d = cc.diagnose({"arm": "left", "w": 1.5})
    correction = CausalSamplingCorrection(d, cc)
    rows = correction.sample(20000, torch.Generator().manual_seed(0))
    names = [v.name for v in correction.variables]
    assert bool((rows[:, names.index("arm")] == 1).all())
    p_right = [m["pw"][w] * (1 - m["p_left"][w]) for w in range(2)]
    p_w0 = p_right[0] / sum(p_right)
    share = float((rows[:, names.index("w")] < 1).double().mean())
    assert abs(share - p_w0) < 4 * (p_w0 * (1 - p_w0) / 20000) ** 0.5


@pytest.mark.parametrize("plan", [{"x": 9.0, "z1": 9.0}, {"x": 5.0, "z1": 0.5}, {"x": 1e308, "z1": -1e308},
                                  {"x": 1e308, "z1": 0.5}])
def test_an_out_of_support_plan_is_corrected_into_the_support(confounded, plan):
    cc, _, _ = confounded
    d = cc.diagnose(plan)
    assert d.out_of_support and math.isnan(d.plan_probability.item())
    primary = d.primary_cause.name
    assert math.isnan(d.observed_probability)  # the redrawn cause is one the circuit does not support here
    assert math.isfinite(d.recommended_probability)
    correction = CausalSamplingCorrection(d, cc)
    assert correction.cause.name == primary
    assert "the correction redraws it" in str(d)
    rows = correction.sample(500, torch.Generator().manual_seed(0))
    assert torch.isfinite(cc.circuit.log_likelihood(rows)).all()  # every corrected plan lies in the support
    assert not cc.diagnose(rows).out_of_support_mask.any()


def test_no_correction_is_issued_from_an_undefined_recommendation(confounded):
    cc, _, _ = confounded
    d = cc.diagnose({"x": 5.0, "z1": 0.5})
    undefined = dataclasses.replace(d, recommended_bounds=torch.full_like(d.recommended_bounds, math.nan),
                                    recommended_probabilities=torch.full_like(d.recommended_probabilities, math.nan))
    with pytest.raises(CausalQueryError, match="no recommended region for 'x'"):
        CausalSamplingCorrection(undefined, cc)
    assert "no correction" in str(undefined)


def test_refuses_batches_and_non_circuits(confounded):
    cc, _, _ = confounded
    with pytest.raises(CausalQueryError, match="one plan"):
        CausalSamplingCorrection(cc.diagnose([{"x": 0.2, "z1": 0.2}, {"x": 1.2, "z1": 0.2}]), cc)
    with pytest.raises(CausalQueryError, match="needs a circuit"):
        CausalSamplingCorrection(cc.diagnose({"x": 0.2, "z1": 0.2}), object())


def _row(variables, **values) -> torch.Tensor:
    """A row over ``variables`` with the given values (NaN elsewhere: only kept values are read)."""
    return torch.tensor([values.get(v.name, math.nan) for v in variables], dtype=torch.float64)


def _close(share: float, p: float, n: int) -> bool:
    return abs(share - p) < 4 * (p * (1 - p) / n) ** 0.5 + 1e-12


def test_partial_resampling_keeps_the_values_and_draws_the_rest_given_them(confounded):
    cc, joint, success = confounded
    planning, _ = cc.circuit.conditional(SUCCESS)  # the successful plans
    names = [v.name for v in planning.variables]
    resampling = PartialResampling(planning, _row(planning.variables, x=0.75), ["x"])
    n = 20000
    rows = resampling.sample(n, torch.Generator().manual_seed(1))
    assert bool((rows[:, names.index("x")] == 0.75).all()) and bool((rows[:, names.index("y")] >= 1).all())
    # p(z1 in [0, 1) | x = 0.75, success): x's density at 0.75 is the same in both of x's cell-0 components
    weights = joint[0] * success[0]
    assert _close(float((rows[:, names.index("z1")] < 1).double().mean()), weights[0] / weights.sum(), n)
    assert resampling.kept == [names.index("x")]
    from_causal = PartialResampling(cc, _row(planning.variables, x=0.75), ["x"])  # its circuit, not p(. | E)
    assert tuple(from_causal.variables) == tuple(planning.variables)
    assert bool((from_causal.sample(500, torch.Generator().manual_seed(1))[:, names.index("y")] < 1).any())


def test_partial_resampling_of_a_symbolic_value(arm_model):
    cc, m = arm_model
    planning, _ = cc.circuit.conditional(SUCCESS)
    names = [v.name for v in planning.variables]
    n = 20000
    rows = PartialResampling(planning, _row(planning.variables, arm=1.0), ["arm"]).sample(
        n, torch.Generator().manual_seed(2))
    assert bool((rows[:, names.index("arm")] == 1).all())
    weights = [m["pw"][w] * (1 - m["p_left"][w]) * m["s"][1][w] for w in range(2)]
    assert _close(float((rows[:, names.index("w")] < 1).double().mean()), weights[0] / sum(weights), n)


def test_partial_resampling_predicts_its_success_exactly_in_expectation(confounded):
    cc, joint, success = confounded
    resampling = PartialResampling(cc.circuit, _row(cc.variables, x=0.75), ["x"])
    predicted = resampling.predicted_success(cc, 20000, torch.Generator().manual_seed(3))
    exact = float((joint[0] * success[0]).sum() / joint[0].sum())  # E over z1 ~ p(z1 | x) of P(y >= 1 | x, z1)
    assert abs(predicted.mean - exact) < 4 * predicted.stderr and predicted.undefined_share == 0.0
    assert float(resampling.density) == pytest.approx(joint[0].sum() * 0.7 / 0.5)  # p(x = 0.75)
    assert resampling.expected_success(cc) == pytest.approx(exact, abs=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_expected_success_is_exact_on_the_planning_distribution_and_its_conditionals(seed):
    """E over p(C | E) of P(E | C) = sum j s^2 / sum j s; keeping x in cell i: sum_z j s^2 / sum_z j s over row i;
    both against a large sample's mean of P(E | plan)."""
    joint, success = random_grid(np.random.default_rng(seed), (3, 4))
    circuit, (x, z) = grid_circuit(joint, success)
    cc = CausalCircuit(circuit, [x, z], Y, effect_event=SUCCESS)
    planning, _ = circuit.conditional(SUCCESS)
    fresh = (joint * success**2).sum() / (joint * success).sum()
    assert cc.expected_success(planning) == pytest.approx(fresh, abs=1e-12)
    for cell in range(3):
        kept = PartialResampling(planning, _row(planning.variables, x=cell + 0.25), ["x"])
        row = joint[cell] * success[cell]
        assert kept.expected_success(cc) == pytest.approx((row * success[cell]).sum() / row.sum(), abs=1e-12)
    sampled = cc.success_probability(planning.sample(40000, torch.Generator().manual_seed(seed)))
    assert abs(float(sampled.mean()) - fresh) < 4 * float(sampled.std()) / 200


def test_expected_success_of_a_symbolic_kept_value(arm_model):
    cc, m = arm_model
    planning, _ = cc.circuit.conditional(SUCCESS)
    kept = PartialResampling(planning, _row(planning.variables, arm=1.0), ["arm"])  # right arm
    weights = np.array([m["pw"][w] * (1 - m["p_left"][w]) * m["s"][1][w] for w in range(2)])
    assert kept.expected_success(cc) == pytest.approx((weights * np.array(m["s"][1])).sum() / weights.sum())


def test_expected_success_of_any_distribution_over_the_variables(confounded):
    """Another model's plans: E = sum over cells of q(cell) P(E | cell); a conditional of a truncated circuit."""
    cc, _, success = confounded
    other_joint = np.array([[0.1, 0.2], [0.3, 0.4]])
    other, _ = grid_circuit(other_joint, np.full((2, 2), 0.5))
    assert cc.expected_success(other) == pytest.approx(float((other_joint * success).sum()), abs=1e-12)
    x, z1 = (cc.variables[cc.column(n)] for n in ("x", "z1"))
    straddling = SumUnit([ProductUnit([UniformLeaf(x, 0.5, 2.5), UniformLeaf(z1, 0.0, 1.0), effect_leaf(0.5)])],
                         [1.0])  # x half outside the circuit's support: those plans count as failures
    assert cc.expected_success(straddling) == pytest.approx(0.25 * 0.9 + 0.5 * 0.4, abs=1e-12)
    narrow, _ = cc.circuit.conditional({"z1": (0.0, 0.5)})  # a truncated circuit, diagnosed on its own
    truncated = CausalCircuit(narrow, cc.causes, Y, effect_event=SUCCESS)
    assert truncated.expected_success(narrow) == pytest.approx(
        float((np.array([[0.24, 0.06]]) * np.array([[0.9, 0.4]])).sum() / 0.30))


@pytest.mark.parametrize("seed", range(4))
def test_expected_success_with_a_replaced_factor(seed):
    """The planning distribution with x replaced by a uniform interval or a point, in closed form."""
    joint, success = random_grid(np.random.default_rng(10 + seed), (3, 4))
    circuit, (x, z) = grid_circuit(joint, success)
    cc = CausalCircuit(circuit, [x, z], Y, effect_event=SUCCESS)
    planning, _ = circuit.conditional(SUCCESS)
    q_z = (joint * success).sum(0) / (joint * success).sum()  # the planning distribution's z
    low, high = 0.4, 3.6  # covers x cells 0, 1, 2 by 0.6, 1, 1 and 0.6 beyond the support
    overlap = np.array([0.6, 1.0, 1.0]) / (high - low)
    exact = float((q_z * (overlap[:, None] * success).sum(0)).sum())
    assert cc.expected_success(planning, replace={"x": (low, high)}) == pytest.approx(exact, abs=1e-12)
    assert cc.expected_success(planning, replace={x: 1.6}) == pytest.approx(float((q_z * success[1]).sum()))
    assert cc.expected_success(planning, replace={x: 7.0}) == 0.0  # outside the support


@pytest.mark.parametrize("seed", range(4))
def test_a_correction_knows_its_mean_success_exactly(seed):
    """CausalSamplingCorrection.expected_success: closed form (x uniform on its window, z from
    p(z | x = v*)), and the mean of predicted_success over many draws."""
    joint, success = random_grid(np.random.default_rng(20 + seed), (3, 4))
    circuit, (x, z) = grid_circuit(joint, success)
    cc = CausalCircuit(circuit, [x, z], Y, effect_event=SUCCESS)
    for plan in ({"x": 0.25, "z1": 2.5}, {"x": 2.75, "z1": 0.5}, {"x": 1.6, "z1": 3.5}):
        correction = CausalSamplingCorrection(cc.diagnose(plan), cc)
        low, high = correction.window
        if correction.cause.name == "x":
            cell = int(correction.center)
            p_z = joint[cell] / joint[cell].sum()
            cover = [max(0.0, min(high, i + 1) - max(low, i)) / (high - low) for i in range(3)]
            exact = float(sum(p_z @ success[i] * cover[i] for i in range(3)))
        else:
            p_x = joint[:, int(correction.center)] / joint[:, int(correction.center)].sum()
            cover = [max(0.0, min(high, j + 1) - max(low, j)) / (high - low) for j in range(4)]
            exact = float(sum(p_x @ success[:, j] * cover[j] for j in range(4)))
        assert correction.expected_success(cc) == pytest.approx(exact, abs=1e-12)
        predicted = correction.predicted_success(cc, 40000, torch.Generator().manual_seed(seed))
        assert abs(predicted.mean - exact) < 4.5 * predicted.stderr


def test_expected_success_of_a_symbolic_replacement(arm_model):
    cc, m = arm_model
    pw, s = m["pw"], m["s"]
    right = sum(pw[w] * s[1][w] for w in range(2))  # every plan's arm set to right, w from its marginal
    assert cc.expected_success(cc.circuit, replace={"arm": "right"}) == pytest.approx(right)
    assert cc.expected_success(cc.circuit, replace={"arm": 1}) == pytest.approx(right)


def test_expected_success_needs_determinism_and_the_circuit_variables(confounded, arm_model):
    cc, _, _ = confounded
    x = Continuous("x")
    overlapping = SumUnit([ProductUnit([UniformLeaf(x, 0.0, 1.0), effect_leaf(0.2)]),
                           ProductUnit([UniformLeaf(x, 0.5, 1.5), effect_leaf(0.9)])], [0.5, 0.5])
    mixed = CausalCircuit(overlapping, [x], Y, effect_event=SUCCESS)
    with pytest.raises(IntractableQueryError, match="marginal-deterministic"):
        mixed.expected_success(overlapping.table)
    elsewhere, _ = grid_circuit(np.full((2, 2), 0.25), np.full((2, 2), 0.5), names=("a", "b"))
    with pytest.raises(CausalQueryError, match=r"over this circuit's variables \['x', 'z1', 'y'\].*over \['a'"):
        cc.expected_success(elsewhere)
    with pytest.raises(CausalQueryError, match="'y' is not a cause"):
        cc.expected_success(cc.circuit, replace={"y": 1.5})
    with pytest.raises(InvalidParameterError, match="replace 'x': an interval"):
        cc.expected_success(cc.circuit, replace={"x": (2.0, 1.0)})
    with pytest.raises(InvalidParameterError, match="replace 'x': the point nan"):
        cc.expected_success(cc.circuit, replace={"x": math.nan})
    with pytest.raises(VariableError, match="nope"):
        cc.expected_success(cc.circuit, replace={"nope": 1.0})
    arm_cc, _ = arm_model
    with pytest.raises(InvalidParameterError, match="replace 'arm': 'up' is none of"):
        arm_cc.expected_success(arm_cc.circuit, replace={"arm": "up"})
    with pytest.raises(InvalidParameterError, match="replace 'arm': an interval"):
        arm_cc.expected_success(arm_cc.circuit, replace={"arm": (0.0, 1.0)})


def test_partial_resampling_rejects_bad_input_by_name(confounded, arm_model):
    cc, _, _ = confounded
    variables = cc.variables
    with pytest.raises(CausalQueryError, match="at least one variable"):
        PartialResampling(cc, _row(variables, x=0.75), [])
    with pytest.raises(VariableError, match="'torso'"):
        PartialResampling(cc, _row(variables, x=0.75), ["torso"])
    with pytest.raises(ShapeError, match="plan must be"):
        PartialResampling(cc, torch.zeros(2, dtype=torch.float64), ["x"])
    with pytest.raises(InvalidDataError, match="'x': the kept value nan is not finite"):
        PartialResampling(cc, _row(variables), ["x"])
    with pytest.raises(ZeroProbabilityError):
        PartialResampling(cc, _row(variables, x=5.0), ["x"])
    with pytest.raises(CausalQueryError, match="needs a circuit"):
        PartialResampling(object(), _row(variables, x=0.75), ["x"])
    arm_cc, _ = arm_model
    with pytest.raises(VariableError, match="'arm': 2.0 is not the code of one of"):
        PartialResampling(arm_cc, _row(arm_cc.variables, arm=2.0), ["arm"])
