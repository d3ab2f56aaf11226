"""The adaptive planner on the real JPT of the fake world: Beta updates of the leaves' success, re-certified
tables, the planning distribution moving away from failures, refits and exact replays."""

import math

import pytest
import torch
from experiment_fakes import feasible

from robot.experiment.adaptive import AdaptiveJpt
from robot.experiment.loop import generator
from robot.experiment.pipeline import uniform_plans
from robot.experiment.planner import CausalDiagnoser, JptPlanner
from robot.experiment.training import JPT_SETTINGS, fit_planner_jpt, success_shares
from torch_causal_pc import jpt_leaves

TAU = 0.7
PLANS = uniform_plans(2000, generator(0))
DATA = torch.cat([PLANS, torch.where(feasible(PLANS), 0.9, 0.0).to(torch.float64)[:, None]], 1)


def fit(rows, recorded=None, setting=JPT_SETTINGS["high"]):
    return fit_planner_jpt(rows, setting, generator(1), recorded=recorded)


def build(circuit):
    return JptPlanner(circuit, TAU), CausalDiagnoser(circuit, TAU)


@pytest.fixture(scope="module")
def circuit():
    return fit(DATA)


def adaptive(circuit):
    return AdaptiveJpt(circuit, DATA, TAU, build, lambda deployed: fit(DATA, deployed))


def test_a_verdict_updates_its_leaf_beta_style(circuit):
    learner = adaptive(circuit)
    leaves = jpt_leaves(circuit)
    before = success_shares(learner.table, TAU)
    feasible_plans = PLANS[feasible(PLANS)][:40]
    failures = torch.cat([feasible_plans, torch.zeros(40, 1, dtype=torch.float64)], 1)  # they fail in "deployment"
    learner.observe(failures)
    after = success_shares(learner.table, TAU)
    leaf = learner.table.routing.lookup(failures)
    for l in torch.unique(leaf).tolist():
        prior = leaves[l].weight * len(DATA)
        m = int((leaf == l).sum())
        assert float(after[l]) == pytest.approx(float(before[l]) * prior / (prior + m), rel=1e-9)
    untouched = torch.ones(len(leaves), dtype=torch.bool)
    untouched[leaf] = False
    assert torch.equal(after[untouched], before[untouched])
    assert learner.certificate.passed and learner.certificate.circuit_fingerprint != learner.certified.verify(
    ).circuit_fingerprint
    # the planning distribution moved away from the leaves that failed
    p_before = JptPlanner(circuit, TAU).distribution.log_weights.exp()[leaf].sum()
    p_after = learner.planner.distribution.log_weights.exp()[leaf].sum()
    assert float(p_after) < float(p_before)


def test_successes_raise_the_share_and_the_diagnosis_runs_on_the_update(circuit):
    learner = adaptive(circuit)
    plans = PLANS[~feasible(PLANS)][:30]
    learner.observe(torch.cat([plans, torch.full((30, 1), 0.9, dtype=torch.float64)], 1))
    leaf = learner.table.routing.lookup(plans)
    assert bool((success_shares(learner.table, TAU)[leaf] > success_shares(circuit.table, TAU)[leaf]).all())
    diagnoses = learner.diagnose(plans[:5])
    assert len(diagnoses) == 5 and all(not d.out_of_support for d in diagnoses)
    correction = learner.correct(diagnoses[0], generator(3))
    assert correction.shape == (5,)


def test_symbolic_effect_is_updated_too():
    rows = DATA.clone()
    rows[:, 5] = (rows[:, 5] >= TAU).double()
    circuit = fit_planner_jpt(rows, JPT_SETTINGS["high"], generator(1), effect="success")
    learner = AdaptiveJpt(circuit, rows, TAU, build, lambda deployed: fit_planner_jpt(
        rows, JPT_SETTINGS["high"], generator(1), effect="success", recorded=deployed))
    before = success_shares(learner.table, TAU)
    learner.observe(torch.cat([PLANS[:20], torch.zeros(20, 1, dtype=torch.float64)], 1))
    leaf = learner.table.routing.lookup(PLANS[:20])
    assert bool((success_shares(learner.table, TAU)[leaf] < before[leaf]).all())
    assert learner.table.probs[learner.slot].sum(-1).sub(1).abs().max() < 1e-12


def test_refit_and_replay_rebuild_the_same_state(circuit):
    chunks = [torch.cat([PLANS[k * 50:(k + 1) * 50], DATA[k * 50:(k + 1) * 50, 5:] * 0], 1) for k in range(3)]
    live = adaptive(circuit)
    live.observe(chunks[0])
    live.refit()
    live.observe(chunks[1])
    live.observe(chunks[2])
    replayed = adaptive(circuit)
    replayed.replay([chunks[0], chunks[1], chunks[2]], [False, True, False])
    assert live.refits == replayed.refits == 1
    assert torch.equal(success_shares(live.table, TAU), success_shares(replayed.table, TAU))
    assert torch.equal(live.table.log_weights, replayed.table.log_weights)
    assert live.certificate.circuit_fingerprint == replayed.certificate.circuit_fingerprint
    assert math.isclose(float(live.rows.sum()), 100.0)  # counts since the refit


def test_a_refit_sees_the_first_fits_noisy_log_and_the_deployment_rows_as_tested():
    """The degraded setting's noise models the training log: a refit re-uses the first fit's noisy rows and
    fits the deployment attempts as tested (noised again at every refit, rows drawn from a noisy model would
    spread the support further at each refit)."""
    noisy = JPT_SETTINGS["degraded"]
    first = fit(DATA, setting=noisy)
    refits = []
    learner = AdaptiveJpt(first, DATA, TAU, build, lambda deployed: refits.append(fit(DATA, deployed, noisy)) or
                          refits[-1])
    tested = torch.cat([PLANS[:300], torch.zeros(300, 1, dtype=torch.float64)], 1)
    learner.observe(tested)
    learner.refit()
    learner.observe(tested[:100])
    learner.refit()
    refitted = refits[-1].fitted_rows
    assert len(refits) == 2 and learner.table is not first.table
    assert torch.equal(refitted[:len(DATA)], first.fitted_rows)
    assert torch.equal(refitted[len(DATA):], torch.cat([tested, tested[:100]]))
    assert bool((first.fitted_rows[:, :4] != DATA[:, :4]).all())  # the log itself is noisy
    assert float(learner.prior_rows.sum()) == pytest.approx(len(DATA) + 400)


def test_a_refit_for_the_effect_moves_the_planner_to_where_the_deployment_passes():
    """A failure only the deployment shows (here: counter_y >= 0 fails too). Refitted on the coarse
    setting's training log plus the first planner's tested deployment attempts, a JPT whose splits are chosen
    for the effect proposes passing plans more often than one grown on the joint criterion of all six
    variables, whose splits follow where the planner's own attempts are dense."""
    def passes(plans):
        return feasible(plans) & (plans[:, 1] < 0.0)

    coarse = JPT_SETTINGS["degraded"]
    first = fit(DATA, setting=coarse)
    drawn = JptPlanner(first, TAU).sample(6000, generator(2))
    tested = torch.cat([drawn, torch.where(passes(drawn), 0.9, 0.0).to(torch.float64)[:, None]], 1)
    rates = {}
    for targets in (None, ("z",)):
        refitted = fit_planner_jpt(DATA, coarse, generator(1), recorded=tested, targets=targets)
        rates[targets] = float(passes(JptPlanner(refitted, TAU).sample(4000, generator(3))).double().mean())
    assert rates[None] > float(passes(drawn).double().mean())  # both learn something
    assert rates[("z",)] > rates[None] + 0.05
