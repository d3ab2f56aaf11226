"""rho without scale bias (the density typicality), the "gain" primary-cause rule, and the predicted success
of corrections against what corrected plans achieve."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torch_causal_pc import (
    CategoricalLeaf,
    CausalCircuit,
    CausalQueryError,
    CausalSamplingCorrection,
    Continuous,
    IntervalLeaf,
    ProductUnit,
    SumUnit,
    Symbolic,
    fit_jpt,
)

from .models import SUCCESS, Y, effect_leaf, grid_circuit

A, B = Continuous("a"), Continuous("b")


def _two_causes(a_edges, a_probs, b_edges, b_probs, p=0.5):
    """One component: a and b independent, P(y >= 1) = p."""
    leaves = [IntervalLeaf(A, a_edges, a_probs), IntervalLeaf(B, b_edges, b_probs), effect_leaf(p)]
    return CausalCircuit(SumUnit([ProductUnit(leaves)], [1.0]), [A, B], Y, effect_event=SUCCESS)


def test_same_distribution_other_cells_same_rho():
    # a: two cells [0, 1) 0.3, [1, 2) 0.7; b: the same density cut into six cells
    cc = _two_causes([0.0, 1.0, 2.0], [0.3, 0.7], [0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0], [0.075] * 4 + [0.35] * 2)
    plans = torch.tensor([[0.6, 0.6], [1.2, 1.2], [1.99, 1.99], [3.0, 3.0]], dtype=torch.float64)
    d = cc.diagnose(plans)
    assert torch.allclose(d.rho[:, 0], d.rho[:, 1], atol=1e-12)
    # closed form: the values at most as dense as 0.3 carry mass 0.3; as dense as 0.7, all the mass
    assert d.rho[:, 0].tolist() == pytest.approx([0.3, 1.0, 1.0, 0.0], abs=1e-12)
    window = cc.diagnose(plans, typicality="window")  # the paper's rho: the finer cells look less typical
    assert bool((window.rho[:3, 1] < window.rho[:3, 0]).all())


def test_rescaling_a_cause_keeps_its_rho():
    edges, probs = [0.0, 0.2, 0.5, 1.5, 2.0], [0.1, 0.4, 0.3, 0.2]
    plain = _two_causes(edges, probs, [0.0, 1.0], [1.0])
    scaled = _two_causes([1000 * e for e in edges], probs, [0.0, 1.0], [1.0])
    values = torch.tensor([0.05, 0.3, 1.0, 1.7, 2.5, -1.0], dtype=torch.float64)
    other = torch.full_like(values, 0.5)
    rho = plain.diagnose(torch.stack([values, other], 1)).rho[:, 0]
    rho_scaled = scaled.diagnose(torch.stack([1000 * values, other], 1)).rho[:, 0]
    assert torch.allclose(rho, rho_scaled, atol=1e-12)
    # densities 0.5, 1.33, 0.3, 0.4: at 1.0 (density 0.3) only itself is as sparse
    assert rho.tolist() == pytest.approx([0.1 + 0.3 + 0.2, 1.0, 0.3, 0.3 + 0.2, 0.0, 0.0], abs=1e-12)


def test_rescaling_a_fitted_cause_keeps_its_rho():
    rng = np.random.default_rng(3)
    data = np.column_stack([rng.gamma(2.0, 1.0, 3000), rng.uniform(0, 1, 3000)])
    y = (data[:, 0] + data[:, 1] > 2).astype(float)
    plans = torch.tensor([[0.5, 0.5], [2.0, 0.1], [6.0, 0.9]], dtype=torch.float64)
    rhos = []
    for scale in (1.0, 1000.0):
        frame = np.column_stack([data[:, 0] * scale, data[:, 1], y])
        model = fit_jpt(torch.as_tensor(frame), min_samples_leaf=100, effect_events={"x2": 0.5})
        cc = CausalCircuit(model, ["x0", "x1"], "x2", effect_event={"x2": (0.5, math.inf)})
        rhos.append(cc.diagnose(plans * torch.tensor([scale, 1.0], dtype=torch.float64)).rho)
    assert torch.allclose(rhos[0], rhos[1], atol=1e-9)


def test_symbolic_typicality():
    arm = Symbolic("arm", ["left", "right", "up"])
    leaves = [CategoricalLeaf(arm, [0.2, 0.5, 0.3]), IntervalLeaf(A, [0.0, 1.0], [1.0]), effect_leaf(0.5)]
    cc = CausalCircuit(SumUnit([ProductUnit(leaves)], [1.0]), [arm, A], Y, effect_event=SUCCESS)
    d = cc.diagnose([{"arm": v, "a": 0.5} for v in ("left", "right", "up")])
    assert d.rho[:, 0].tolist() == pytest.approx([0.2, 1.0, 0.5], abs=1e-12)


def test_gain_rule_names_the_cause_that_can_repair(confounded):
    cc, _, success = confounded
    plans = torch.as_tensor(np.random.default_rng(4).uniform(0, 2, size=(200, 2)))
    paper, gain = cc.diagnose(plans), cc.diagnose(plans, rule="gain")
    assert torch.allclose(paper.repair_gains, gain.repair_gains, equal_nan=True)
    assert torch.allclose(gain.repair_gains, gain.recommended_probabilities - gain.probabilities.nan_to_num(0.0),
                          equal_nan=True)
    named = gain.repair_gains.gather(1, gain.primary_index.unsqueeze(1)).squeeze(1)
    assert bool((named >= gain.repair_gains.nan_to_num(-1.0).amax(1) - 1e-12).all())
    # where the gains tie, the paper's choice stands
    tied = (gain.repair_gains[:, 0] - gain.repair_gains[:, 1]).abs() < 1e-12
    assert torch.equal(gain.primary_index[tied], paper.primary_index[tied])
    # the closed form of one plan: x in its cell 0, z1 in cell 1: pi_x = success[:, 1], pi_z1 = success[0]
    one = cc.diagnose({"x": 0.25, "z1": 1.5}, rule="gain")
    assert one.repair_gains[0].tolist() == pytest.approx(
        [max(success[:, 1]) - success[0, 1], max(success[0]) - success[0, 1]], abs=1e-12)
    assert one.primary_cause.name == "z1" and "gain" in str(one)
    with pytest.raises(CausalQueryError, match="rule"):
        cc.diagnose(plans[:1], rule="best")


def _true_success(plans: np.ndarray, success: np.ndarray) -> np.ndarray:
    """P(y >= 1 | plan) of the grid model: its cell's success (0 outside the grid)."""
    cells = np.floor(plans).astype(int)
    inside = ((cells >= 0) & (cells < 2)).all(1)
    cells = cells.clip(0, 1)
    return np.where(inside, success[cells[:, 0], cells[:, 1]], 0.0)


@pytest.mark.parametrize("fitted", [False, True])
@pytest.mark.parametrize("plan", [{"x": 0.25, "z1": 1.5}, {"x": 1.7, "z1": 0.2}, {"x": 1.2, "z1": 1.2}])
def test_predicted_success_matches_corrected_plans(plan, fitted):
    """A known SCM (the grid model: joint over unit cells, success per cell). Diagnosed and corrected with the
    model itself, or with a JPT fitted on 40k of its samples, the predicted success of a correction matches
    what its corrected plans achieve under the true model, within sampling error (plus 0.02 of fit error for
    the fitted JPT)."""
    joint = np.array([[0.24, 0.14], [0.06, 0.56]])
    success = np.array([[0.9, 0.6], [0.4, 0.1]])
    truth, _ = grid_circuit(joint, success)
    if fitted:
        rows = truth.sample(40_000, torch.Generator().manual_seed(5))
        model = fit_jpt(rows, truth.variables, features=["x", "z1"], targets=["y"], min_samples_leaf=500,
                        min_impurity_improvement=0.01, effect_events={"y": 1.0})
    else:
        model = truth
    cc = CausalCircuit(model, ["x", "z1"], "y", effect_event=SUCCESS)
    for rule in ("paper", "gain"):
        correction = CausalSamplingCorrection(cc.diagnose(plan, rule=rule), cc)
        predicted = correction.predicted_success(cc, n=8192, generator=torch.Generator().manual_seed(6))
        drawn = correction.sample(8192, torch.Generator().manual_seed(7))[:, :2].numpy()
        achieved = _true_success(drawn, success)
        stderr = math.hypot(predicted.stderr, achieved.std() / math.sqrt(achieved.size))
        slack = 0.02 if fitted else 0.0
        assert abs(predicted.mean - achieved.mean()) < 4 * stderr + slack, (rule, predicted, achieved.mean())
        assert predicted.undefined_share < 0.01
