"""The adaptive planner on the real JPT of the fake world: Beta updates of the leaves' success, re-certified
tables, the planning distribution moving away from failures, refits and exact replays."""

import dataclasses
import math

import pytest
import torch
from experiment_fakes import feasible
from hypothesis import given, settings
from hypothesis import strategies as st

from robot.experiment.adaptive import PRIOR_WEIGHT_GRID, AdaptiveJpt, empirical_bayes_weight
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


def test_a_prior_weight_discounts_the_training_rows(circuit):
    """With a0 = 0.1 every training row counts a tenth: the share becomes (a0 n p + k) / (a0 n + m)."""
    learner = AdaptiveJpt(circuit, DATA, TAU, build, lambda deployed: fit(DATA, deployed), prior_weight=0.1)
    before = success_shares(learner.table, TAU)
    plans = PLANS[feasible(PLANS)][:60]
    verdicts = torch.arange(60) % 3 == 0  # a third pass
    learner.observe(torch.cat([plans, torch.where(verdicts, 0.9, 0.0).double()[:, None]], 1))
    leaf = learner.table.routing.lookup(plans)
    after = success_shares(learner.table, TAU)
    for l in torch.unique(leaf).tolist():
        n = 0.1 * float(learner.table.log_weights.exp()[l]) * len(DATA)
        m, k = int((leaf == l).sum()), int(verdicts[leaf == l].sum())
        assert float(after[l]) == pytest.approx((n * float(before[l]) + k) / (n + m), rel=1e-9)
    assert learner.weight == 0.1


def test_after_a_refit_a_training_row_counts_a0_times_in_the_successes_too(circuit):
    """After a refit a leaf holds training and deployment rows; with a0 = 0.1 its prior is the power prior
    (0.1 s_t + s_d) / (0.1 t + d) of its routed rows (up to the fit's pseudo-rows), not the mixed share with
    fewer rows; with a0 = 1 it is the refit's own share with all its rows."""
    plans = PLANS[feasible(PLANS)][:400]
    deployed = torch.cat([plans, torch.where(torch.arange(400) % 2 == 0, 0.9, 0.0).double()[:, None]], 1)
    later = torch.cat([PLANS[:300], torch.zeros(300, 1, dtype=torch.float64)], 1)
    learners = {a0: AdaptiveJpt(circuit, DATA, TAU, build, lambda d: fit(DATA, d), a0) for a0 in (0.1, 1.0)}
    for learner in learners.values():
        learner.observe(deployed)
        learner.refit()
        learner.observe(later)
    table = learners[0.1].table
    size = table.num_components

    def counts(rows):
        leaf = table.routing.lookup(rows)
        return (torch.bincount(leaf, minlength=size).double(),
                torch.bincount(leaf, weights=(rows[:, -1] >= TAU).double(), minlength=size))

    (t, s_t), (d, s_d), (m, k) = counts(DATA), counts(deployed), counts(later)
    both = (m > 0) & (d > 0) & (t > 0)
    assert int(both.sum()) >= 10
    power = (0.1 * s_t + s_d + k) / (0.1 * t + d + m)
    assert float((success_shares(table, TAU) - power)[both].abs().max()) < 0.02
    full = learners[1.0]
    rows = full.prior_rows
    expected = (full.prior_share * rows + k) / (rows + m)
    assert torch.allclose(success_shares(full.table, TAU)[m > 0], expected[m > 0], rtol=1e-9, atol=0)


def _prequential_log_likelihood(a0, training_share, training, deployed_share, recorded, order):
    """Each verdict's log prediction from the verdicts of its leaf before it, one at a time: a leaf's prior
    holds a0 times its training rows and its recorded rows, each with its own share of successes."""
    total = 0.0
    for leaf in range(len(training)):
        seen = a0 * float(training[leaf]) + float(recorded[leaf])
        s = a0 * float(training[leaf] * training_share[leaf]) + float(recorded[leaf] * deployed_share[leaf])
        for passed in order[leaf]:
            p = s / seen
            total += math.log(p if passed else 1.0 - p)
            s, seen = s + passed, seen + 1
    return total


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(0.05, 0.95), st.integers(1, 60), st.floats(0.05, 0.95), st.integers(0, 40),
                          st.integers(0, 8), st.floats(0, 1)), min_size=1, max_size=6))
def test_empirical_bayes_weight_maximises_the_verdicts_likelihood(leaves):
    """Against brute force: the a0 of the grid whose one-verdict-at-a-time predictions are most likely, with
    leaves that hold training rows only and leaves that hold recorded deployment rows too."""
    columns = [torch.tensor([float(leaf[j]) for leaf in leaves], dtype=torch.float64) for j in range(6)]
    training_share, training, deployed_share, recorded, rows, quota = columns
    successes = (rows * quota).round()
    share = (training * training_share + recorded * deployed_share) / (training + recorded)
    excess = recorded * (share - deployed_share)  # = training (training_share - share)
    order = [[1] * int(k) + [0] * int(m - k) for m, k in zip(rows, successes, strict=True)]
    chosen = empirical_bayes_weight(share, training, recorded, rows, successes, excess)
    scores = [_prequential_log_likelihood(float(a0), training_share, training, deployed_share, recorded, order)
              for a0 in PRIOR_WEIGHT_GRID]
    best = max(scores)
    assert chosen in [float(a0) for a0, score in zip(PRIOR_WEIGHT_GRID, scores, strict=True)
                      if score >= best - 1e-9 * max(1.0, abs(best))]
    if not bool(recorded.any()):  # without recorded rows the excess is 0, and None says so
        assert empirical_bayes_weight(share, training, recorded, rows, successes) == chosen
        if not bool((rows > 1).any()):  # and with no leaf of two verdicts the likelihood does not depend on a0
            assert chosen == 1.0


def test_empirical_bayes_trusts_a_prior_the_verdicts_confirm_and_discounts_one_they_refute():
    gen = torch.Generator().manual_seed(5)
    share = torch.rand(200, generator=gen, dtype=torch.float64) * 0.8 + 0.1
    training, rows = torch.full((200,), 40.0, dtype=torch.float64), torch.full((200,), 30.0, dtype=torch.float64)
    confirmed = torch.binomial(rows, share, generator=gen)
    refuted = torch.binomial(rows, 1.0 - share, generator=gen)  # the deployment flips every leaf
    none = torch.zeros(200, dtype=torch.float64)
    assert empirical_bayes_weight(share, training, none, rows, confirmed) >= 0.5
    assert empirical_bayes_weight(share, training, none, rows, refuted) <= 0.05
    # recorded deployment rows are not discounted: a prior made of them alone keeps its weight
    assert empirical_bayes_weight(share, none, training, rows, refuted) == 1.0


def test_auto_weight_learns_faster_from_a_refuting_deployment_and_replays(circuit):
    """Deployment failures where the training world passed: the automatic weight discounts the prior, so
    the failing leaves' shares drop further than with the full prior; a replay rebuilds the same state,
    refits included, and after a refit the deployment rows it saw keep their full weight."""
    plans = PLANS[feasible(PLANS)][:400]
    failures = torch.cat([plans, torch.zeros(400, 1, dtype=torch.float64)], 1)
    full, auto = adaptive(circuit), AdaptiveJpt(circuit, DATA, TAU, build, lambda d: fit(DATA, d), "auto")
    full.observe(failures)
    auto.observe(failures)
    leaf = torch.unique(auto.table.routing.lookup(plans))
    assert auto.weight < 0.1
    assert bool((success_shares(auto.table, TAU)[leaf] < success_shares(full.table, TAU)[leaf]).all())
    assert auto.certificate.passed
    auto.refit()
    table = auto.table
    held = torch.bincount(table.routing.lookup(DATA), minlength=table.num_components).double()
    recorded = torch.bincount(table.routing.lookup(failures), minlength=table.num_components).double()
    expected = torch.where(held + recorded > 0, held / (held + recorded).clamp_min(1), 1.0)
    assert torch.equal(auto.prior_training_share, expected)
    auto.observe(failures[:100])
    replayed = AdaptiveJpt(circuit, DATA, TAU, build, lambda d: fit(DATA, d), "auto")
    replayed.replay([failures, failures[:100]], [False, True])
    assert replayed.weight == auto.weight
    assert torch.equal(success_shares(replayed.table, TAU), success_shares(auto.table, TAU))


def test_a_prior_weight_outside_its_range_is_refused(circuit):
    for weight in (0.0, 1.01, "sometimes", float("nan")):
        with pytest.raises(ValueError, match="prior_weight must be 'auto' or a number in"):
            AdaptiveJpt(circuit, DATA, TAU, build, lambda d: fit(DATA, d), weight)


def test_learning_from_draws_leaves_the_corrected_attempts_out_of_updates_refits_and_replays(circuit):
    """``learn_from="draws"``: a verdict of a plan the planner did not draw (a corrected attempt) moves no
    leaf and is no refit row; the state is the one learned from the draws alone, and a replay with the
    stored marks rebuilds it. ``"all"`` learns from every verdict whatever the marks say."""
    plans = PLANS[feasible(PLANS)][:200]
    rows = torch.cat([plans, torch.zeros(200, 1, dtype=torch.float64)], 1)
    drawn = torch.arange(200) % 3 != 0

    def learner(learn_from):
        return AdaptiveJpt(circuit, DATA, TAU, build, lambda d: fit(DATA, d), "auto", learn_from)

    marked, alone, every, unmarked = learner("draws"), learner("all"), learner("all"), learner("all")
    marked.observe(rows[:100], drawn[:100])
    alone.observe(rows[:100][drawn[:100]])
    every.observe(rows[:100], drawn[:100])
    unmarked.observe(rows[:100])
    assert torch.equal(marked.rows, alone.rows) and marked.rows.sum() == int(drawn[:100].sum())
    assert torch.equal(success_shares(marked.table, TAU), success_shares(alone.table, TAU))
    assert marked.weight == alone.weight
    assert torch.equal(every.rows, unmarked.rows) and every.rows.sum() == 100
    assert torch.equal(success_shares(every.table, TAU), success_shares(unmarked.table, TAU))
    assert not torch.equal(success_shares(marked.table, TAU), success_shares(every.table, TAU))
    marked.refit()
    assert torch.equal(torch.cat(marked.deployed), rows[:100][drawn[:100]])
    marked.observe(rows[100:], drawn[100:])
    replayed = learner("draws")
    replayed.replay([rows[:100], rows[100:]], [False, True], [drawn[:100], drawn[100:]])
    assert replayed.weight == marked.weight and torch.equal(replayed.rows, marked.rows)
    assert torch.equal(success_shares(replayed.table, TAU), success_shares(marked.table, TAU))
    assert marked.certificate.passed


def test_an_unknown_learn_from_is_refused(circuit):
    with pytest.raises(ValueError, match="learn_from must be one of"):
        AdaptiveJpt(circuit, DATA, TAU, build, lambda d: fit(DATA, d), 1.0, "corrections")


def test_a_leaf_fitted_on_one_side_of_tau_learns_the_other():
    """Fitted on successes alone (the published code's protocol, or a log of successes), every leaf's effect
    lies above tau; a leaf's failures must still lower its P(success), which needs a failure side it never
    had. The update counts the same way, and the planning distribution moves."""
    rows = DATA[DATA[:, 5] >= TAU]
    circuit = fit(rows)
    assert bool((success_shares(circuit.table, TAU) == 1).all())  # one-sided: no failure side anywhere
    learner = AdaptiveJpt(circuit, rows, TAU, build, lambda deployed: fit(rows, deployed))
    plans = rows[:40, :5]
    learner.observe(torch.cat([plans, torch.zeros(40, 1, dtype=torch.float64)], 1))
    after = success_shares(learner.table, TAU)
    leaf = learner.table.routing.lookup(plans)
    leaves = jpt_leaves(circuit)
    for l in torch.unique(leaf).tolist():
        prior = leaves[l].weight * len(rows)
        assert float(after[l]) == pytest.approx(prior / (prior + int((leaf == l).sum())), rel=1e-9)
    untouched = torch.ones(len(leaves), dtype=torch.bool)
    untouched[leaf] = False
    assert bool((after[untouched] == 1).all())
    assert learner.certificate.passed
    p_before = JptPlanner(circuit, TAU).distribution.log_weights.exp()[torch.unique(leaf)].sum()
    p_after = learner.planner.distribution.log_weights.exp()[torch.unique(leaf)].sum()
    assert float(p_after) < float(p_before)
    _check_effect_rows(learner, leaf, circuit)
    # a leaf that only ever passes keeps its one side; more failures rescale the new side like any other
    learner.observe(torch.cat([plans, torch.zeros(40, 1, dtype=torch.float64)], 1))
    for l in torch.unique(leaf).tolist():
        prior = leaves[l].weight * len(rows)
        assert float(success_shares(learner.table, TAU)[l]) == pytest.approx(
            prior / (prior + 2 * int((leaf == l).sum())), rel=1e-9)
    _check_effect_rows(learner, leaf, circuit)


def _check_effect_rows(learner, leaves, circuit):
    """The updated effect factors of ``leaves`` are distributions: edges and cdf non-decreasing from 0 to 1,
    a failure side on [0, tau) (undelivered attempts have z = 0) holding 1 - P(success), and their success
    side the fitted one, rescaled."""
    edges, cdf = learner.table.cells.edges[learner.slot], learner.table.cells.cdf[learner.slot]
    fitted_edges, fitted_cdf = circuit.table.cells.edges[learner.slot], circuit.table.cells.cdf[learner.slot]
    share = success_shares(learner.table, TAU)
    for l in torch.unique(leaves).tolist():
        assert bool((edges[l].diff() >= 0).all()) and bool((cdf[l].diff() >= -1e-15).all())
        assert float(cdf[l, 0]) == 0.0 and float(cdf[l, -1]) == pytest.approx(1.0, abs=1e-12)
        assert float(edges[l, 0]) == 0.0 and TAU in edges[l].tolist()
        above = edges[l] > TAU
        rescaled = 1 - share[l] + share[l] * torch.tensor(
            [float(fitted_cdf[l][fitted_edges[l] <= e].max()) if bool((fitted_edges[l] <= e).any()) else 0.0
             for e in edges[l][above].tolist()], dtype=torch.float64)
        assert torch.allclose(cdf[l][above], rescaled, atol=1e-12)


def test_a_new_side_that_needs_more_cells_pads_the_table_and_keeps_the_certificate_cheap(monkeypatch):
    """Where an effect factor already fills the table's width, its new side widens every factor (a repeated
    last edge), the causes keep their distributions, and later updates re-verify against the widened table
    without the full check."""
    from types import SimpleNamespace

    from torch_causal_pc.compiled.cells import CellTable

    rows = DATA[DATA[:, 5] >= TAU]
    circuit = fit(rows)
    table = circuit.table
    slot = table.slot[5]
    edges, cdf = table.cells.edges.clone(), table.cells.cdf.clone()
    width = edges.shape[-1]
    low, high = float(edges[slot, 0, 0]), float(edges[slot, 0, -1])  # leaf 0's one cell, split to fill the width
    edges[slot, 0] = torch.linspace(low, high, width, dtype=torch.float64)
    cdf[slot, 0] = torch.linspace(0.0, 1.0, width, dtype=torch.float64)
    full = SimpleNamespace(table=dataclasses.replace(table, cells=CellTable(edges, cdf)))
    learner = AdaptiveJpt(full, rows, TAU, build, lambda deployed: fit(rows, deployed))
    plan = rows[:, :5][learner.table.routing.lookup(rows) == 0][:1]
    learner.observe(torch.cat([plan, torch.zeros(1, 1, dtype=torch.float64)], 1))
    assert learner.table.cells.edges.shape[-1] == width + 2
    assert learner.certificate.passed
    prior = jpt_leaves(circuit)[0].weight * len(rows)
    assert float(success_shares(learner.table, TAU)[0]) == pytest.approx(prior / (prior + 1), rel=1e-9)
    for column in range(4):  # the causes: the same cdf wherever the old table had an edge
        s = table.slot[column]
        old_edges, old_cdf = table.cells.edges[s], table.cells.cdf[s]
        wide_edges, wide_cdf = learner.table.cells.edges[s], learner.table.cells.cdf[s]
        assert torch.equal(wide_edges[:, :width], old_edges) and torch.equal(wide_cdf[:, :width], old_cdf)
        assert torch.equal(wide_edges[:, width:], old_edges[:, -1:].expand(-1, 2))
    full_checks = []
    real_verify = CausalDiagnoser.verify
    monkeypatch.setattr(CausalDiagnoser, "verify", lambda self: full_checks.append(1) or real_verify(self))
    learner.observe(torch.cat([plan, torch.zeros(1, 1, dtype=torch.float64)], 1))
    assert learner.certificate.passed and not full_checks


def test_a_leaf_that_only_failed_learns_a_success_side(circuit):
    """The mirror case: a leaf whose effect lies below tau gains a success side on [tau, the effect's highest
    edge) at its first passing verdict."""
    from types import SimpleNamespace

    from torch_causal_pc.compiled.cells import CellTable

    table = circuit.table
    slot = table.slot[5]
    edges, cdf = table.cells.edges.clone(), table.cells.cdf.clone()
    edges[slot, 0] = torch.tensor([0.0, 0.01]).to(edges).repeat_interleave(
        torch.tensor([1, edges.shape[-1] - 1]))
    cdf[slot, 0] = torch.tensor([0.0, 1.0]).to(cdf).repeat_interleave(torch.tensor([1, cdf.shape[-1] - 1]))
    failing = SimpleNamespace(table=dataclasses.replace(table, cells=CellTable(edges, cdf)))
    learner = AdaptiveJpt(failing, DATA, TAU, build, lambda deployed: fit(DATA, deployed))
    assert float(success_shares(learner.table, TAU)[0]) == 0.0
    plan = DATA[learner.table.routing.lookup(DATA) == 0][:1, :5]
    learner.observe(torch.cat([plan, torch.full((1, 1), 0.9, dtype=torch.float64)], 1))
    prior = float(table.log_weights.exp()[0]) * len(DATA)
    assert float(success_shares(learner.table, TAU)[0]) == pytest.approx(1 / (prior + 1), rel=1e-9)
    row_edges, row_cdf = learner.table.cells.edges[slot, 0], learner.table.cells.cdf[slot, 0]
    assert float(row_edges.max()) == float(edges[slot].max()) and TAU in row_edges.tolist()
    assert bool((row_cdf.diff() >= 0).all()) and float(row_cdf[-1]) == pytest.approx(1.0, abs=1e-12)
    # the failure side keeps its shape: the cdf at 0.005 is half the failure mass
    mid = float(row_cdf[0] + (row_cdf[1] - row_cdf[0]) * 0.5)
    assert mid == pytest.approx((1 - 1 / (prior + 1)) / 2, rel=1e-9)
