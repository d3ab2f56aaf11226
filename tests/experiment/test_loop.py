import dataclasses

import pytest
import torch
from experiment_fakes import FEASIBLE, SHIFT, FakeDiagnoser, FakeJudge, FakePlanner, feasible, shifted

from robot.experiment.loop import LoopSpec, charge, generator, run_chunk, run_chunks
from robot.experiment.methods import METHODS
from robot.experiment.verdicts import TESTER_ERROR, safe_test


def spec(method, seed=0, judge=None, diagnoser=None, max_attempts=10, chunk_size=64, correct_after="drawn"):
    return LoopSpec(
        METHODS.get(method),
        seed,
        FakePlanner(),
        judge or FakeJudge(),
        diagnoser or FakeDiagnoser(),
        to_world=shifted,
        max_attempts=max_attempts,
        chunk_size=chunk_size,
        correct_after=correct_after,
    )


def by_iteration(attempts):
    out = {}
    for a in attempts:
        out.setdefault(a.iteration, []).append(a)
    return out


def assert_common_random_numbers(method, correct_after="drawn"):
    """The contract of every method: it sees the baseline's first candidate in every iteration, and each of
    its unconstrained attempts is the baseline's attempt of the same index."""
    base = by_iteration(run_chunk(spec("baseline"), 0, list(range(64))))
    runs = by_iteration(run_chunk(spec(method, correct_after=correct_after), 0, list(range(64))))
    assert base.keys() == runs.keys() == set(range(64))
    for i in range(64):
        assert torch.equal(base[i][0].plan, runs[i][0].plan)
        for a in runs[i]:
            if not a.corrected and a.attempt <= len(base[i]):
                assert torch.equal(a.plan, base[i][a.attempt - 1].plan)


@pytest.mark.parametrize("correct_after", ["drawn", "any"])
@pytest.mark.parametrize("method", METHODS.names())
def test_every_registered_method_draws_the_common_random_numbers(method, correct_after):
    assert_common_random_numbers(method, correct_after)


def test_the_registered_methods():
    assert METHODS.names() == ("baseline", "resample-implicated", "causal", "adaptive-baseline",
                               "adaptive-resample-implicated", "adaptive-causal")
    baseline, resample, causal, adaptive_baseline, adaptive_resample, adaptive_causal = METHODS
    assert [m.diagnoses for m in METHODS] == [False, False, True, False, False, True]
    assert [m.adapts for m in METHODS] == [False, False, False, True, True, True]
    assert [m.keeps_vouched(False) for m in METHODS] == [False, True, False, False, True, False]
    assert not resample.keeps_vouched(True)  # one-shot, as a correction
    assert causal.references == ("baseline", "resample-implicated")
    assert adaptive_causal.references == ("baseline", "adaptive-baseline", "adaptive-resample-implicated")


def test_each_iteration_ends_at_a_pass_or_the_cap_and_verdicts_follow_the_rule():
    attempts = run_chunk(spec("baseline", max_attempts=3), 0, list(range(64)))
    for runs in by_iteration(attempts).values():
        assert [a.attempt for a in runs] == list(range(1, len(runs) + 1))
        assert all(not a.passed for a in runs[:-1])
        assert runs[-1].passed or len(runs) == 3
        for a in runs:
            assert a.passed == bool(feasible((a.plan - SHIFT)[None])[0])
            assert not a.corrected and a.diagnosis is None


def test_corrections_are_one_shot_and_never_chain():
    diagnoser = FakeDiagnoser()
    attempts = run_chunk(spec("causal", diagnoser=diagnoser), 0, list(range(64)))
    assert any(a.corrected for a in attempts)
    for runs in by_iteration(attempts).values():
        for previous, current in zip(runs, runs[1:], strict=False):
            eligible = not previous.corrected and not previous.out_of_support
            assert current.corrected == eligible  # a correction follows every diagnosable rejection
            assert previous.diagnosis is not None or previous.corrected
            if current.corrected:  # from the diagnosis of the plan just rejected
                assert torch.allclose(
                    torch.tensor(previous.diagnosis["plan"], dtype=torch.float64), previous.plan - SHIFT
                )
    assert all(not d.out_of_support for d in diagnoser.corrected_from)


def test_correcting_after_any_rejection_corrects_a_corrected_attempts_rejection_too():
    """With ``correct_after="any"`` a corrected attempt's rejection is diagnosed and corrected like any other
    (every diagnosable rejection is followed by a correction drawn from its own diagnosis), and the
    resample-implicated methods keep what such a verdict vouched for; ``"drawn"`` is the one-shot loop."""
    attempts = run_chunk(spec("causal", correct_after="any"), 0, list(range(64)))
    chained = 0
    for runs in by_iteration(attempts).values():
        for previous, current in zip(runs, runs[1:], strict=False):
            assert current.corrected == (not previous.out_of_support)
            assert previous.diagnosis is not None
            assert torch.allclose(torch.tensor(previous.diagnosis["plan"], dtype=torch.float64),
                                  previous.plan - SHIFT)
            chained += previous.corrected and current.corrected
    assert chained > 0
    judge = TellingJudge()
    kept_after_kept = 0
    for attempts in by_iteration(run_chunk(spec("resample-implicated", judge=judge, correct_after="any"), 0,
                                           list(range(64)))).values():
        for before, a in zip(attempts, attempts[1:]):
            assert a.corrected  # the fake verdict vouches for part of every rejected plan
            kept_after_kept += before.corrected
    assert kept_after_kept > 0
    with pytest.raises(ValueError, match="correct_after must be one of"):
        spec("causal", correct_after="sometimes")


def test_out_of_support_rejections_get_no_correction_and_are_flagged():
    attempts = run_chunk(spec("causal", chunk_size=256), 0, list(range(256)))
    flagged = [a for a in attempts if a.out_of_support]
    assert flagged and all(not a.passed and (a.plan - SHIFT)[1] > 0.35 for a in flagged)
    runs = by_iteration(attempts)
    for a in flagged:
        following = [b for b in runs[a.iteration] if b.attempt == a.attempt + 1]
        assert all(not b.corrected for b in following)
    # the baseline flags the same rejected plans the same way (without using it)
    base = run_chunk(spec("baseline", chunk_size=256), 0, list(range(256)))
    assert all(a.out_of_support == (not a.passed and bool((a.plan - SHIFT)[1] > 0.35)) for a in base)


def test_causal_recovers_with_fewer_failures_on_the_fake_world():
    base = run_chunk(spec("baseline", chunk_size=256), 0, list(range(256)))
    causal = run_chunk(spec("causal", chunk_size=256), 0, list(range(256)))
    assert sum(not a.passed for a in causal) < sum(not a.passed for a in base)


def test_results_do_not_depend_on_how_a_chunk_is_split():
    whole = run_chunk(spec("causal"), 0, list(range(64)))
    parts = run_chunk(spec("causal"), 0, list(range(0, 20))) + run_chunk(
        spec("causal"), 0, list(range(20, 64))
    )
    key = sorted((a.iteration, a.attempt, tuple(a.plan.tolist()), a.passed) for a in whole)
    assert key == sorted((a.iteration, a.attempt, tuple(a.plan.tolist()), a.passed) for a in parts)


def test_a_judge_exception_fails_only_its_plan_with_the_reason():
    judge = FakeJudge(explode=0.3)
    verdicts, wall = safe_test(
        judge,
        torch.tensor(
            [[1.5, 2.5 + 0.0, 4.3, 4.0, 0.0], [1.5, 2.5 + 0.39, 4.3, 4.0, 1.0]], dtype=torch.float64
        ),
    )
    assert verdicts.passed.tolist() == [True, False]
    assert verdicts.stage == [None, TESTER_ERROR] and "IK solver crashed" in verdicts.reason[1]
    assert wall >= 0
    attempts = run_chunk(spec("causal", judge=FakeJudge(explode=0.3)), 0, list(range(64)))
    errors = [a for a in attempts if a.stage == TESTER_ERROR]
    assert errors and all(not a.passed and "RuntimeError" in a.reason for a in errors)


def test_time_charging_and_generators():
    shares = charge(3.0, torch.tensor([1.0, 2.0, 0.0], dtype=torch.float64))
    assert torch.allclose(shares, torch.tensor([1.0, 2.0, 0.0], dtype=torch.float64))
    assert torch.allclose(charge(2.0, torch.zeros(4)), torch.full((4,), 0.5, dtype=torch.float64))
    assert torch.equal(
        torch.rand(3, generator=generator(1, 2, 3)), torch.rand(3, generator=generator(1, 2, 3))
    )
    assert not torch.equal(
        torch.rand(3, generator=generator(1, 2, 3)), torch.rand(3, generator=generator(1, 3, 2))
    )
    attempts = run_chunk(spec("causal"), 0, list(range(64)))
    assert all(a.time_s > 0 and a.prep_time_s >= 0 for a in attempts)


def test_bad_loop_settings_are_rejected():
    with pytest.raises(ValueError, match="method 'random' is not registered"):
        spec("random")
    with pytest.raises(ValueError, match="diagnoser"):
        LoopSpec(METHODS.get("causal"), 0, FakePlanner(), FakeJudge(), None)
    with pytest.raises(ValueError, match="chunk 0 has 65"):
        run_chunk(spec("baseline"), 0, list(range(65)))


def test_a_failing_correction_falls_back_to_the_unconstrained_candidate():
    class Broken(FakeDiagnoser):
        def correct(self, diagnosis, generator):
            raise ValueError("no recommended region")

    base = by_iteration(run_chunk(spec("baseline"), 0, list(range(64))))
    causal = by_iteration(run_chunk(spec("causal", diagnoser=Broken()), 0, list(range(64))))
    for i, runs in causal.items():
        assert all(not a.corrected for a in runs)
        assert [a.plan.tolist() for a in runs] == [a.plan.tolist() for a in base[i]]


def test_a_declined_correction_draws_the_unconstrained_candidate():
    """A diagnoser may decline a correction (``correct`` returns None): the next attempt is then the common
    unconstrained candidate, not counted as corrected; the corrections it issues are drawn as before."""
    class Choosy(FakeDiagnoser):
        def correct(self, diagnosis, generator):
            return None if diagnosis.primary == 3 else super().correct(diagnosis, generator)

    base = by_iteration(run_chunk(spec("baseline"), 0, list(range(64))))
    choosy = by_iteration(run_chunk(spec("causal", diagnoser=Choosy()), 0, list(range(64))))
    always = by_iteration(run_chunk(spec("causal"), 0, list(range(64))))
    declined = issued = 0
    for i, runs in choosy.items():
        for before, a in zip(runs, runs[1:]):
            after_diagnosis = not before.corrected and before.diagnosis is not None and not before.out_of_support
            if after_diagnosis and before.diagnosis["primary_cause"] == 3:
                declined += 1
                assert not a.corrected and torch.equal(a.plan, base[i][a.attempt - 1].plan)
            elif after_diagnosis:
                issued += 1
                assert a.corrected
        first = runs[0]
        if first.diagnosis is not None and not first.out_of_support and first.diagnosis["primary_cause"] == 0:
            assert torch.equal(runs[1].plan, always[i][1].plan)  # the same correction as without declining
    assert declined > 0 and issued > 0


def _outcomes(attempts):
    return [(a.iteration, a.attempt, a.plan.tolist(), a.passed, a.corrected, a.stage) for a in attempts]


def test_runs_in_lockstep_share_judge_calls_and_equal_separate_runs():
    judge = FakeJudge()
    baseline, causal = spec("baseline", judge=judge), spec("causal", judge=judge)
    together = run_chunks([(baseline, list(range(64))), (causal, list(range(10, 40)))], 0)
    calls = judge.calls
    alone = [run_chunk(spec("baseline"), 0, list(range(64))), run_chunk(spec("causal"), 0, list(range(10, 40)))]
    assert [_outcomes(run) for run in together] == [_outcomes(run) for run in alone]
    assert calls == max(a.attempt for run in together for a in run)  # one judge call per attempt round
    with pytest.raises(ValueError, match="one judge"):
        run_chunks([(spec("baseline"), [0]), (spec("causal"), [0])], 0)


class TellingJudge(FakeJudge):
    """Says what it implicates: counter_x where it is infeasible, table_y where it is."""

    def test(self, plans):
        verdicts = super().test(plans)
        local = plans - self.shift
        implicated = torch.zeros(len(plans), 5, dtype=torch.bool)
        implicated[:, 0], implicated[:, 3] = local[:, 0] <= FEASIBLE[0][0], local[:, 3] >= FEASIBLE[3][1]
        return dataclasses.replace(verdicts, implicated=implicated)


def test_what_a_verdict_implicates_reaches_the_diagnoser_with_its_plan():
    class Recording(FakeDiagnoser):
        def __init__(self):
            super().__init__()
            self.seen = []

        def diagnose(self, plans, implicated=None):
            self.seen.append((plans.clone(), implicated))
            return super().diagnose(plans, implicated)

    diagnoser = Recording()
    run_chunk(spec("causal", judge=TellingJudge(), diagnoser=diagnoser), 0, list(range(64)))
    assert diagnoser.seen
    for plans, implicated in diagnoser.seen:
        assert implicated is not None and implicated.shape == (len(plans), 5)
        assert torch.equal(implicated[:, 0], plans[:, 0] <= FEASIBLE[0][0])
        assert torch.equal(implicated[:, 3], plans[:, 3] >= FEASIBLE[3][1])
    plain = Recording()
    run_chunk(spec("causal", diagnoser=plain), 0, list(range(64)))
    assert all(implicated is None for _, implicated in plain.seen)  # the judge said nothing


def test_a_plan_the_judge_failed_on_implicates_every_column():
    judge = TellingJudge(explode=0.3)
    plans = torch.tensor([[1.5, 2.5, 4.3, 4.0, 0.0], [1.0, 2.5 + 0.39, 4.3, 4.0, 1.0]], dtype=torch.float64)
    verdicts, _ = safe_test(judge, plans)
    assert verdicts.stage == [None, TESTER_ERROR]
    assert verdicts.implicated.tolist() == [[False] * 5, [True] * 5]
    assert verdicts.rows(1, 2).implicated.tolist() == [[True] * 5]


def test_resample_implicated_keeps_what_the_verdict_vouched_for_once():
    judge = TellingJudge()
    base = by_iteration(run_chunk(spec("baseline", judge=judge), 0, list(range(64))))
    runs = by_iteration(run_chunk(spec("resample-implicated", judge=judge), 0, list(range(64))))
    kept = 0
    for i, attempts in runs.items():
        for before, a in zip(attempts, attempts[1:]):
            candidate = base[i][a.attempt - 1].plan if a.attempt <= len(base[i]) else None
            if before.corrected:
                assert not a.corrected  # never chained
                continue
            assert a.corrected and a.diagnosis is None
            vouched = torch.tensor([
                before.plan[0] - SHIFT[0] > FEASIBLE[0][0], True, True, before.plan[3] - SHIFT[3] < FEASIBLE[3][1],
                True])
            assert torch.equal(a.plan[vouched], before.plan[vouched])
            if candidate is not None:
                assert torch.equal(a.plan[~vouched], candidate[~vouched])
            kept += 1
    assert kept
    plain = by_iteration(run_chunk(spec("resample-implicated"), 0, list(range(64))))  # the judge says nothing
    assert all(not a.corrected for attempts in plain.values() for a in attempts)
