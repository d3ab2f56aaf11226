"""The real JPT planner and causal diagnoser on data from the fake world with a known feasible region."""

import math

import pandas as pd
import pytest
import torch
from experiment_fakes import FEASIBLE, feasible

from robot.experiment.loop import generator
from robot.experiment.pipeline import uniform_plans
from robot.experiment.planner import CausalDiagnoser, JptPlanner
from robot.experiment.training import (
    CAUSES,
    JPT_SETTINGS,
    fit_planner_jpt,
    leaf_success,
    plan_variables,
    training_data,
)
from torch_causal_pc import Symbolic, fit_jpt, jpt_leaves

TAU = 0.7
_PLANS = uniform_plans(2000, generator(0))
CIRCUIT_DATA = torch.cat([_PLANS, torch.where(feasible(_PLANS), 0.9, 0.0).to(torch.float64)[:, None]], 1)


@pytest.fixture(scope="module")
def circuit():
    return fit_planner_jpt(CIRCUIT_DATA, JPT_SETTINGS["high"], generator(1))


def test_training_effect_is_the_height_only_where_the_plan_ran_to_its_end():
    episodes = pd.DataFrame(
        {
            "pick_approach_x": [1.5, 1.5, 1.5],
            "pick_approach_y": [0.0, 0.1, 0.2],
            "place_approach_x": [3.5] * 3,
            "place_approach_y": [0.0] * 3,
            "pick_arm": ["LEFT", "RIGHT", "LEFT"],
            "passed": [True, False, False],
            "first_failing_stage": [None, "grasp", "placed_height"],
            "milk_end_z": [0.9, 0.9, 0.1],
        }
    )
    data = training_data(episodes)
    assert data[:, 4].tolist() == [0.0, 1.0, 0.0]
    assert data[:, 5].tolist() == [0.9, 0.0, 0.1]  # a geometric failure delivers nothing
    assert training_data(episodes, "success")[:, 5].tolist() == [1.0, 0.0, 0.0]


def test_planning_distribution_conditions_on_success(circuit):
    planner = JptPlanner(circuit, TAU)
    rows = planner.distribution.sample(4000, generator=generator(2))
    assert bool((rows[:, 5] >= TAU).all())
    plans = planner.sample(4000, generator(2))
    assert plans.shape == (4000, 5) and torch.equal(plans, rows[:, :5])
    assert feasible(plans).double().mean() > 0.95  # the tree separates the feasible box well
    assert planner.success_probability == pytest.approx(0.75 * 0.625, abs=0.05)


@pytest.mark.parametrize("rule, typicality", [("gain", "density"), ("paper", "window")])
def test_diagnosis_names_the_violated_cause_and_the_correction_repairs_it(circuit, rule, typicality):
    """The gain rule names the one cause that can repair; on this planner so does the paper's rule with the
    paper's rho (with the density typicality it need not: within the support every pi at the observed value
    is the same, and the paper's rule names the least typical value)."""
    diagnoser = CausalDiagnoser(circuit, TAU, rule, typicality)
    assert diagnoser.verify().passed
    plans = uniform_plans(400, generator(3))
    only_table = plans[(plans[:, 0] > 1.45) & (plans[:, 3] > 0.2)]  # feasible but for table_y
    diagnoses = diagnoser.diagnose(only_table)
    primary = [d.to_dict()["primary_cause"] for d in diagnoses]
    assert primary.count("table_y") >= 0.9 * len(primary)
    assert all(not d.out_of_support for d in diagnoses)
    on_table = [d for d in diagnoses if d.to_dict()["primary_cause"] == "table_y"]
    corrected = torch.stack([diagnoser.correct(d, generator(4, k)) for k, d in enumerate(on_table)])
    windows = torch.tensor([diagnoser.sampler(d).window for d in on_table], dtype=torch.float64)
    assert bool(((corrected[:, 3] >= windows[:, 0]) & (corrected[:, 3] <= windows[:, 1])).all())
    # the window is v* +- one cell width around the best cell, so it reaches past the feasible edge at 0.1:
    # a good share, not all, of the corrections repair the plan (none of the rejected plans was feasible)
    assert (corrected[:, 3] < FEASIBLE[3][1]).double().mean() > 0.6
    assert feasible(corrected).double().mean() > 0.5
    curves = diagnoser.curves(points=41)
    assert set(curves) == set(CAUSES)
    values, probability, names = curves["table_y"]
    assert names is None and curves["arm"][2] == ["left", "right"]
    assert probability[values < 0.05].min() > 0.5 and probability[values > 0.15].max() < 0.1


def test_every_leaf_sees_its_success_share(circuit):
    """With the z effect (an effect threshold at tau), P(z >= tau | leaf) is each leaf's share of passing
    training rows; on the same tree a success column gives the same numbers to 1e-9."""
    data = CIRCUIT_DATA
    check = leaf_success(circuit, data, TAU)
    assert check["max_gap_to_success_share"] < 1e-9 and check["distinct_success"] > 2
    both = torch.cat([data, (data[:, 5:] >= TAU).double()], 1)
    variables = (*plan_variables("z"), Symbolic("success", ["failure", "success"]))
    tree = fit_jpt(both, variables, features=list(CAUSES), min_samples_leaf=JPT_SETTINGS["high"].min_samples_leaf,
                   precision=JPT_SETTINGS["high"].precision, effect_events={"z": TAU})
    for leaf in jpt_leaves(tree):
        units = {u.variable.name: u for u in leaf.unit.children_units}
        p_z = float(units["z"].probability({units["z"].variable: (TAU, math.inf)})[0])
        p_success = float(units["success"].probability({units["success"].variable: {"success"}})[0])
        assert abs(p_z - p_success) < 1e-9


def test_expected_better_issues_only_corrections_predicted_to_beat_a_fresh_sample(circuit):
    """``correct_when="expected-better"``: a correction is drawn exactly where the circuit predicts it to pass
    more often than a fresh sample of the planning distribution. For a JPT (one leaf per plan, routing on the
    causes) that fresh prediction is sum_l w_l s_l^2 / sum_l w_l s_l (weights w_l, success shares s_l); both
    predictions are exact means, which large samples confirm."""
    gated = CausalDiagnoser(circuit, TAU, correct_when="expected-better")
    always = CausalDiagnoser(circuit, TAU)
    table = circuit.table
    weights, leaves = table.log_weights.exp(), torch.arange(table.num_components)
    z = torch.full_like(leaves, table.slot[len(table.variables) - 1])
    shares = 1.0 - table.cells.cdf_at(z, leaves, torch.full((len(leaves),), TAU, dtype=torch.float64))
    exact = float((weights * shares**2).sum() / (weights * shares).sum())
    assert gated.predicted_fresh_success == pytest.approx(exact, abs=1e-12)
    plans = uniform_plans(300, generator(5))
    rejected = plans[~feasible(plans)][:60]
    issued = declined = 0
    for k, (a, b) in enumerate(zip(gated.diagnose(rejected), always.diagnose(rejected), strict=True)):
        predicted = gated.predicted_correction_success(a)
        plan = gated.correct(a, generator(6, k))
        if predicted > gated.predicted_fresh_success:
            issued += 1
            assert torch.equal(plan, always.correct(b, generator(6, k)))
        else:
            declined += 1
            assert plan is None
        assert always.correct(b, generator(6, k)) is not None
    assert issued and declined
    for k, diagnosis in enumerate(gated.diagnose(rejected[:3])):  # exact: a large sample's mean agrees
        sampled = gated.sampler(diagnosis).predicted_success(gated.causal, 20000, generator(7, k))
        assert abs(gated.predicted_correction_success(diagnosis) - sampled.mean) < 4.5 * sampled.stderr
    predictions = gated.predicted_success(rejected)
    assert sum(not math.isnan(p) for p in predictions) == issued
    with pytest.raises(ValueError, match="correct_when"):
        CausalDiagnoser(circuit, TAU, correct_when="sometimes")


def test_the_verified_correction_keeps_what_the_verdict_vouched_for(circuit):
    """``correction="verified"``: where the verdict implicates only some columns, the others are kept exactly
    and the implicated ones drawn from the planning distribution given them (``PartialResampling``); where it
    implicates none, all, or says nothing, the correction is the cell correction."""
    verified = CausalDiagnoser(circuit, TAU, correction="verified")
    cell = CausalDiagnoser(circuit, TAU)
    plans = uniform_plans(400, generator(3))
    only_table = plans[(plans[:, 0] > 1.45) & (plans[:, 3] > 0.2)][:40]  # feasible but for table_y
    table_side = torch.tensor([False, False, True, True, False]).expand(len(only_table), 5)
    kept = ~table_side[0]
    corrected = torch.stack([verified.correct(d, generator(4, k))
                             for k, d in enumerate(verified.diagnose(only_table, table_side))])
    assert torch.equal(corrected[:, kept], only_table[:, kept])
    assert feasible(corrected).double().mean() > 0.9  # the planning distribution given the kept columns
    by_cell = torch.stack([cell.correct(d, generator(4, k)) for k, d in enumerate(cell.diagnose(only_table))])
    assert feasible(corrected).double().mean() > feasible(by_cell).double().mean()
    first = verified.diagnose(only_table[:1], table_side[:1])[0]
    assert first.vouched == [0, 1, 4] and first.to_dict()["implicated"] == ["table_x", "table_y"]
    for implicated in (None, torch.zeros(len(only_table), 5, dtype=torch.bool),
                       torch.ones(len(only_table), 5, dtype=torch.bool)):
        for k, (a, b) in enumerate(zip(verified.diagnose(only_table, implicated), cell.diagnose(only_table),
                                       strict=True)):
            assert a.vouched is None
            assert torch.equal(verified.correct(a, generator(4, k)), cell.correct(b, generator(4, k)))
    gated = CausalDiagnoser(circuit, TAU, correct_when="expected-better", correction="verified")
    for k, d in enumerate(gated.diagnose(only_table, table_side)):  # backed by the verdict: never declined
        assert torch.equal(gated.correct(d, generator(4, k)), corrected[k])
    cell_gated = CausalDiagnoser(circuit, TAU, correct_when="expected-better", correction="verified")
    declined = 0
    for k, d in enumerate(cell_gated.diagnose(only_table)):  # no verdict: the cell correction, gated
        predicted, plan = cell_gated.predicted_correction_success(d), cell_gated.correct(d, generator(4, k))
        assert (plan is None) == (not predicted > cell_gated.predicted_fresh_success)
        declined += plan is None
    assert 0 < declined < len(only_table)
    # the verified correction's prediction is exact: a large sample's mean of P(success | plan) agrees
    diagnosis = gated.diagnose(only_table[:1], table_side[:1])[0]
    sampled = gated._resampling(diagnosis).predicted_success(gated.causal, 20000, generator(6))
    assert abs(gated.predicted_correction_success(diagnosis) - sampled.mean) < 4 * sampled.stderr + 1e-9
    with pytest.raises(ValueError, match="correction must be one of"):
        CausalDiagnoser(circuit, TAU, correction="nearest")


def test_the_named_correction_moves_the_implicated_cause_it_names_alone(circuit):
    """``correction="named"``: the diagnosis names its primary cause among the implicated causes, and where
    the verdict vouched for part of the plan that cause alone is drawn on its recommended cell, the rest of the
    plan kept; its predicted success is the exact mean of P(success | plan) over those draws. Where the verdict
    vouches for nothing, or the plan is out of support, it is the cell correction; the gate never declines it."""
    named = CausalDiagnoser(circuit, TAU, rule="gain", correction="named")
    cell = CausalDiagnoser(circuit, TAU, rule="gain")
    plans = uniform_plans(400, generator(3))
    only_table = plans[(plans[:, 0] > 1.45) & (plans[:, 3] > 0.2)][:40]  # feasible but for table_y
    table_side = torch.tensor([False, False, True, True, False]).expand(len(only_table), 5)
    diagnoses = named.diagnose(only_table, table_side)
    unrestricted = cell.diagnose(only_table)
    assert {d.result.primary_cause.name for d in diagnoses} <= {"table_x", "table_y"}
    by_paper = {d.result.primary_cause.name for d in CausalDiagnoser(circuit, TAU).diagnose(only_table)}
    assert by_paper - {"table_x", "table_y"}  # the paper's rule alone names others: the restriction bites
    assert {d.result.primary_cause.name for d in CausalDiagnoser(circuit, TAU, correction="named").diagnose(
        only_table, table_side)} <= {"table_x", "table_y"}
    assert diagnoses[0].to_dict()["suspects"] == ["table_x", "table_y"]
    corrected = torch.stack([named.correct(d, generator(4, k)) for k, d in enumerate(diagnoses)])
    for k, d in enumerate(diagnoses):
        column = CAUSES.index(d.result.primary_cause.name)
        others = [c for c in range(5) if c != column]
        assert torch.equal(corrected[k, others], only_table[k, others])
        low, high = d.result.recommended_bounds[0, d.result.primary_index[0]].tolist()
        assert low <= float(corrected[k, column]) < high
    assert feasible(corrected).double().mean() > 0.9  # table_y into the cell the model finds feasible
    # the prediction is exact: the mean of P(success | plan) over many draws of one correction agrees
    d = diagnoses[0]
    draws = torch.stack([named.correct(d, generator(5, k)) for k in range(4000)])
    rows = torch.zeros(len(draws), 6, dtype=torch.float64)
    rows[:, named.columns] = draws
    p = named.causal.success_probability(rows).nan_to_num(0.0)
    assert abs(named.predicted_correction_success(d) - float(p.mean())) < 4 * float(p.std()) / math.sqrt(len(p)) + 1e-9
    gated = CausalDiagnoser(circuit, TAU, rule="gain", correct_when="expected-better", correction="named")
    for k, d in enumerate(gated.diagnose(only_table, table_side)):  # backed by the verdict: never declined
        assert torch.equal(gated.correct(d, generator(4, k)), corrected[k])
    for implicated in (None, torch.zeros(len(only_table), 5, dtype=torch.bool),
                       torch.ones(len(only_table), 5, dtype=torch.bool)):  # no vouched part: the cell correction
        for k, (a, b) in enumerate(zip(named.diagnose(only_table, implicated), unrestricted, strict=True)):
            assert int(a.result.primary_index[0]) == int(b.result.primary_index[0])
            assert torch.equal(named.correct(a, generator(4, k)), cell.correct(b, generator(4, k)))
    outside = only_table[:1].clone()
    outside[0, 0] = 100.0  # counter_x far outside the support
    (far,) = named.diagnose(outside, table_side[:1])
    assert far.out_of_support and not torch.equal(named.correct(far, generator(4, 0))[[0, 1, 4]], outside[0, [0, 1, 4]])


def test_the_predicted_correction_issues_the_kept_correction_the_circuit_expects_more_of(circuit):
    """``correction="predicted"``: where the verdict vouched for part of the plan, the verified or the named
    correction, whichever has the higher exact prediction (verified on a tie), drawn as that correction
    draws it; its prediction is that maximum; elsewhere the cell correction."""
    predicted = CausalDiagnoser(circuit, TAU, correction="predicted")
    verified = CausalDiagnoser(circuit, TAU, correction="verified")
    named = CausalDiagnoser(circuit, TAU, correction="named")
    cell = CausalDiagnoser(circuit, TAU)
    plans = uniform_plans(600, generator(7))
    rejected = plans[~feasible(plans)][:60]
    implicated = torch.zeros(len(rejected), 5, dtype=torch.bool)
    implicated[:, 2:4] = True  # the table side
    implicated[::3] = torch.tensor([True, True, False, False, True])  # the counter side and the arm
    choices = []
    for k, (p, v, n) in enumerate(zip(predicted.diagnose(rejected, implicated), verified.diagnose(rejected, implicated),
                                      named.diagnose(rejected, implicated), strict=True)):
        by_verified, by_named = verified.predicted_correction_success(v), named.predicted_correction_success(n)
        choice = "named" if by_named > by_verified else "verified"
        choices.append(choice)
        assert predicted.predicted_correction_success(p) == max(by_verified, by_named)
        expected = (named.correct(n, generator(8, k)) if choice == "named" else verified.correct(v, generator(8, k)))
        assert torch.equal(predicted.correct(p, generator(8, k)), expected)
        assert p.to_dict()["primary_cause"] == n.to_dict()["primary_cause"]  # named among the implicated
    assert set(choices) == {"named", "verified"}  # both are chosen somewhere
    for k, (p, c) in enumerate(zip(predicted.diagnose(rejected), cell.diagnose(rejected), strict=True)):
        assert torch.equal(predicted.correct(p, generator(8, k)), cell.correct(c, generator(8, k)))  # no verdict
