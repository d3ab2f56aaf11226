import json

import pandas as pd
import pytest
import torch
from experiment_fakes import FakeJudge, fake_components

import robot.experiment.anatomy
from robot.errors import EpisodeStoreError, ExperimentError
from robot.experiment.config import ExperimentConfig
from robot.experiment.methods import METHODS
from robot.experiment.metrics import METRICS
from robot.experiment.pipeline import experiment, open_store
from robot.worlds.loader import WORLDS_DIR

TIMES = ["time_s", "prep_time_s", "learn_time_s"]


def config(out, **overrides):
    settings = dict(
        out=out,
        iterations=40,
        seeds=5,
        successes=30,
        chunk_size=16,
        collect_batch=16,
        progress=False,
        plots=False,
    )
    settings.update(overrides)
    return ExperimentConfig(**settings)


def test_pipeline_writes_the_summary_tables_reports_and_plots(tmp_path):
    summary = experiment(config(tmp_path, plots=True), fake_components())
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk.keys() == summary.keys() >= {"high", "degraded", "collection", "settings"}
    for name in ("high", "degraded"):
        assert on_disk[name].keys() == {*METHODS.names(), "certificate", "anatomy", "leaves"}
        for method in METHODS.names():
            references = {f"reduction_vs_{r}_pct" for r in METHODS.get(method).references}
            assert set(on_disk[name][method]) == set(METRICS) | references
            stat = on_disk[name][method]["total_failed_attempts"]
            assert stat["n_seeds"] == 5 and stat["ci95"][0] <= stat["mean"] <= stat["ci95"][1]
            assert (
                on_disk[name][method]["successful_plans"]["mean"]
                + on_disk[name][method]["failed_iterations"]["mean"]
                == 40
            )
        assert on_disk[name]["baseline"]["corrected_attempts"]["mean"] == 0
        assert on_disk[name]["causal"]["reduction_vs_baseline_pct"]["mean"] > 0  # the fake's corrections help
        # the fake learner learns the table_y rule, so the adaptive baseline beats the baseline
        assert on_disk[name]["adaptive-baseline"]["reduction_vs_baseline_pct"]["mean"] > 0
        anatomy = on_disk[name]["anatomy"]
        assert set(anatomy["stages"]["baseline"]) <= {"grasp", "path"}
        assert anatomy["pass_rates"]["causal"]["corrected"]["attempts"] == on_disk[name]["causal"][
            "corrected_attempts"]["mean"] * 5
        assert on_disk[name]["certificate"]["passed"] is True
        lines = (tmp_path / f"causal_report_{name}.jsonl").read_text().splitlines()
        assert lines and all(json.loads(line)["diagnosis"]["primary_cause"] in (0, 3) for line in lines)
        for plot in ("pi_curves", "plan_map", "attempts", "learning"):
            assert (tmp_path / f"{plot}_{name}.png").read_bytes()[:4] == b"\x89PNG"
    collection = on_disk["collection"]
    assert collection["successes"] == 30 and collection["success_rate"] == pytest.approx(
        30 / collection["attempts"]
    )
    text = (tmp_path / "tables.md").read_text()
    assert "High-quality JPT" in text and "Degraded JPT" in text and "Retry-attempt reduction" in text
    for name in ("high", "degraded"):  # the model's predictions: for fresh samples and for the corrections
        anatomy = on_disk[name]["anatomy"]
        assert anatomy["predicted_fresh_success"] == 0.25
        assert 0.5 <= anatomy["predicted_correction_success"]["causal"] <= 1.0
    assert "| Unconstrained, as the model predicted | 25.0% | 25.0% | 25.0% | n/a | n/a | n/a |" in text
    assert "| Corrected, as the model predicted | n/a |" in text


def test_the_anatomy_per_block_adds_up_to_the_run(tmp_path):
    """Blocks of the refit interval (40 iterations in blocks of 16: 0-15, 16-31, 32-39): their failed
    attempts add up to each method's total, their attempts to its pass-rate counts; so do the failures by
    kind of attempt; tables.md shows both."""
    summary = experiment(config(tmp_path, jpts=("high",), refit_every=16), fake_components())
    anatomy = summary["high"]["anatomy"]
    for method in METHODS.names():
        blocks = anatomy["blocks"][method]
        assert [b["iterations"] for b in blocks] == [[0, 15], [16, 31], [32, 39]]
        total = summary["high"][method]["total_failed_attempts"]["mean"]
        assert sum(b["failed_per_seed"] for b in blocks) == pytest.approx(total)
        for kind in ("first", "retry", "corrected"):
            assert sum(b["pass_rates"][kind]["attempts"] for b in blocks) == anatomy["pass_rates"][method][kind][
                "attempts"]
        # the failures by kind add up to the total and agree with the pass rates' counts
        kinds, rates = anatomy["kinds"][method], anatomy["pass_rates"][method]
        assert sum(kinds.values()) == pytest.approx(total)
        for kind, failed in kinds.items():
            rate = rates[kind]
            assert failed == pytest.approx(0.0 if rate["pass_rate"] is None
                                           else rate["attempts"] * (1 - rate["pass_rate"]) / 5)
    assert anatomy["kinds"]["baseline"]["corrected"] == 0.0 < anatomy["kinds"]["causal"]["corrected"]
    text = (tmp_path / "tables.md").read_text()
    assert "*By block of iterations" in text and "| 32-39 |" in text
    assert "*Failed attempts by kind of attempt (mean per seed)*" in text


def test_interrupted_run_resumes_to_the_same_episodes(tmp_path):
    reference = tmp_path / "reference"
    experiment(config(reference, jpts=("high",)), fake_components())

    class Interrupting(FakeJudge):
        def test(self, plans):
            if self.calls == 7:
                raise KeyboardInterrupt
            return super().test(plans)

    interrupted = tmp_path / "interrupted"
    parts = fake_components()
    parts.judge = lambda world, tau: Interrupting(world) if world == "apartment" else FakeJudge(world)
    with pytest.raises(KeyboardInterrupt):
        experiment(config(interrupted, jpts=("high",)), parts)
    store = open_store(config(interrupted, jpts=("high",), resume=True))
    stored_iterations = {
        method: set(store.episodes(f"high/{method}").groupby(["seed", "iteration"]).groups)
        for method in METHODS.names()
    }
    assert stored_iterations["baseline"] == stored_iterations["causal"]  # both methods of a chunk together
    assert 0 < len(stored_iterations["baseline"]) < 5 * 40
    assert len(stored_iterations["baseline"]) % 16 == 0  # whole chunks only
    store.close()
    experiment(config(interrupted, jpts=("high",), resume=True), fake_components())

    def stored(out):
        store = open_store(config(out, jpts=("high",), resume=True))
        frame = store.episodes().drop(columns=TIMES).sort_values("plan_id").reset_index(drop=True)
        store.close()
        return frame

    assert stored(interrupted).equals(stored(reference))


def test_resume_rules(tmp_path):
    experiment(config(tmp_path, jpts=("high",), iterations=16, seeds=2), fake_components())
    with pytest.raises(ExperimentError, match="--resume"):
        experiment(config(tmp_path, jpts=("high",), iterations=16, seeds=2), fake_components())
    with pytest.raises(ExperimentError, match="settings differ.*tau"):
        experiment(config(tmp_path, jpts=("high",), tau=0.5, resume=True), fake_components())
    # more iterations and seeds on resume: only the new ones run
    summary = experiment(
        config(tmp_path, jpts=("high",), iterations=24, seeds=3, resume=True), fake_components()
    )
    assert summary["high"]["baseline"]["tester_calls"]["n_seeds"] == 3
    assert (
        summary["high"]["baseline"]["successful_plans"]["mean"]
        + summary["high"]["baseline"]["failed_iterations"]["mean"]
        == 24
    )


def test_a_resumed_run_refuses_an_edited_world_file(tmp_path):
    """The worlds' content is a resume setting (``worlds_sha256``), not only their paths; a store written
    before it was recorded resumes without it."""
    world = tmp_path / "deploy.json"
    world.write_text((WORLDS_DIR / "apartment.json").read_text())
    small = dict(jpts=("high",), iterations=16, seeds=1, methods=("baseline",), deploy_world=str(world))
    experiment(config(tmp_path / "run", **small), fake_components())
    open_store(config(tmp_path / "run", **small, resume=True)).close()
    data = json.loads(world.read_text())
    data["boxes"][0]["center"][0] += 0.05
    world.write_text(json.dumps(data))
    with pytest.raises(ExperimentError, match="settings differ.*worlds_sha256"):
        open_store(config(tmp_path / "run", **small, resume=True))
    experiment(config(tmp_path / "older", **small), fake_components())
    store = open_store(config(tmp_path / "older", **small, resume=True))
    store.set_meta("settings", {k: v for k, v in store.get_meta("settings").items() if k != "worlds_sha256"})
    store.close()
    data["boxes"][0]["center"][0] += 0.05  # an older store cannot tell: it resumes
    world.write_text(json.dumps(data))
    open_store(config(tmp_path / "older", **small, resume=True)).close()


def test_a_store_older_than_a_setting_resumes_with_the_behaviour_it_ran_with(tmp_path):
    """A store written before ``correct_when``, ``correction``, ``refit_targets``, ``prior_weight`` and
    ``learn_from`` existed ran the paper's loop with the joint criterion's refits, the full prior and every
    verdict learned: it resumes with those values and is refused, naming the setting, with others."""
    experiment(config(tmp_path, jpts=("high",), iterations=16, seeds=1, refit_targets="all"), fake_components())
    store = open_store(config(tmp_path, jpts=("high",), refit_targets="all", resume=True))
    newer = ("correct_when", "correction", "refit_targets", "prior_weight", "learn_from")
    older = {k: v for k, v in store.get_meta("settings").items() if k not in newer}
    store.set_meta("settings", older)
    store.close()
    with pytest.raises(ExperimentError, match="settings differ.*refit_targets.*'all', 'effect'"):
        experiment(config(tmp_path, jpts=("high",), iterations=24, seeds=1, resume=True), fake_components())
    with pytest.raises(ExperimentError, match="settings differ.*correction.*'cell', 'verified'"):
        experiment(config(tmp_path, jpts=("high",), iterations=24, seeds=1, refit_targets="all",
                          correction="verified", resume=True), fake_components())
    with pytest.raises(ExperimentError, match="settings differ.*prior_weight.*1.0, 'auto'"):
        experiment(config(tmp_path, jpts=("high",), iterations=24, seeds=1, refit_targets="all",
                          prior_weight="auto", resume=True), fake_components())
    with pytest.raises(ExperimentError, match="settings differ.*learn_from.*'all', 'draws'"):
        experiment(config(tmp_path, jpts=("high",), iterations=24, seeds=1, refit_targets="all",
                          learn_from="draws", resume=True), fake_components())
    summary = experiment(config(tmp_path, jpts=("high",), iterations=24, seeds=1, refit_targets="all",
                                resume=True), fake_components())
    assert summary["high"]["baseline"]["tester_calls"]["n_seeds"] == 1


def test_failed_certificate_stops_the_run_with_the_violation(tmp_path):
    with pytest.raises(ExperimentError, match="certificate.*\n.*SumUnit root"):
        experiment(config(tmp_path), fake_components(certificate_passes=False))


def test_bad_settings():
    with pytest.raises(ExperimentError, match="unknown JPT"):
        ExperimentConfig(out="x", jpts=("medium",))
    with pytest.raises(ExperimentError, match="iterations must be >= 1"):
        ExperimentConfig(out="x", iterations=0)
    with pytest.raises(ExperimentError, match="refit_targets must be one of"):
        ExperimentConfig(out="x", refit_targets="causes")
    with pytest.raises(ExperimentError, match="correction must be one of"):
        ExperimentConfig(out="x", correction="nearest")
    with pytest.raises(ExperimentError, match="learn_from must be one of"):
        ExperimentConfig(out="x", learn_from="corrections")
    with pytest.raises(ExperimentError, match="correct_after must be one of"):
        ExperimentConfig(out="x", correct_after="corrected")
    for weight in (0, 1.5, float("nan"), "half", None, True):
        with pytest.raises(ExperimentError, match="prior_weight must be 'auto' or a number in"):
            ExperimentConfig(out="x", prior_weight=weight)


def test_a_crashing_tester_never_crashes_the_experiment(tmp_path):
    summary = experiment(config(tmp_path, jpts=("high",)), fake_components(explode=0.38))
    store = open_store(config(tmp_path, jpts=("high",), resume=True))
    errors = store.episodes()[lambda f: f["first_failing_stage"] == "tester_error"]
    assert len(errors) and errors["reason"].str.contains("IK solver crashed").all()
    assert summary["high"]["causal"]["tester_calls"]["mean"] > 0


def test_pipeline_with_the_real_jpt_and_causal_diagnosis(tmp_path, monkeypatch):
    from robot.experiment.planner import CausalDiagnoser, JptPlanner
    from robot.experiment.training import JPT_SETTINGS, fit_planner_jpt

    monkeypatch.setattr(robot.experiment.anatomy, "MAX_DIAGNOSED", 10_000)  # every diagnosis, below
    parts = fake_components()
    parts.fit = lambda data, name, gen: fit_planner_jpt(data, JPT_SETTINGS[name], gen)
    parts.planner, parts.diagnoser = JptPlanner, CausalDiagnoser
    settings = dict(jpts=("high",), successes=300, iterations=32, seeds=2, plots=True)
    summary = experiment(config(tmp_path, **settings), parts)
    assert summary["high"]["certificate"]["passed"] is True
    assert summary["high"]["certificate"]["certificate"] == "support-determinism/v1"
    lines = [json.loads(line) for line in (tmp_path / "causal_report_high.jsonl").read_text().splitlines()]
    assert len(lines) == sum(
        summary["high"]["causal"]["corrected_attempts"]["per_seed"]
    )  # none out of support
    assert all(
        line["diagnosis"]["primary_cause"] in ("counter_x", "counter_y", "table_x", "table_y", "arm")
        for line in lines
    )
    assert (tmp_path / "pi_curves_high.png").exists()
    # the single-cause anatomy of the causal method's own diagnoses, by hand from the causal report: the fake
    # judge passes a plan iff counter_x > 1.35 and table_y < 0.1 (planner frame, the diagnoses' frame)
    own = summary["high"]["anatomy"]["own_diagnoses"]["causal"]
    assert own["plans"] == len(lines) > 0
    causes = [entry["cause"] for entry in lines[0]["diagnosis"]["causes"]]
    fixes = {cause: [] for cause in causes}
    for line in lines:
        plan = {entry["cause"]: entry["observed_value"] for entry in line["diagnosis"]["causes"]}
        for entry in line["diagnosis"]["causes"]:
            region = entry["recommended_region"]
            moved = dict(plan, **{entry["cause"]: (region[entry["cause"]][0] + region[entry["cause"]][1]) / 2
                                  if entry["cause"] != "arm" else region["arm"][0]}) if region else None
            fixes[entry["cause"]].append(moved is not None and moved["counter_x"] > 1.35 and moved["table_y"] < 0.1)
    assert own["fixed_by_cause"] == pytest.approx({c: sum(f) / len(lines) for c, f in fixes.items()})
    assert own["fixed_by_best_cause"] == pytest.approx(sum(map(any, zip(*fixes.values()))) / len(lines))
    named = [fixes[line["diagnosis"]["primary_cause"]][k] for k, line in enumerate(lines)]
    assert own["fixed_by_named_cause"] == pytest.approx(sum(named) / len(lines))
    # the fake judge implicates nothing, so the paper rule among the implicated is the run's (paper) rule
    assert own["fixed_among_implicated"]["paper"] == own["fixed_by_named_cause"]
    store = open_store(config(tmp_path, **settings, resume=True))
    passed = store.episodes("high/causal").set_index(["seed", "iteration", "attempt"])["passed"]
    store.close()
    followed = [passed.get((line["seed"], line["iteration"], line["attempt"] + 1)) for line in lines]
    followed = [bool(f) for f in followed if f is not None]
    assert own["followed_pass_rate"] == pytest.approx(sum(followed) / len(followed))
    assert own["vouched"]["share"] == 0.0 and own["vouched"]["fixed_by_best_cause"] is None  # the fake says nothing
    assert "*One cause moved alone, on each method's own diagnoses" in (tmp_path / "tables.md").read_text()


def test_worker_processes_give_the_same_episodes_and_summary(tmp_path, monkeypatch):
    monkeypatch.setattr(robot.experiment.anatomy, "MAX_PREDICTED", 7)  # a subsample, which must not depend on
    # the order in which the workers stored their chunks

    def run(out, workers):
        summary = experiment(config(out, jpts=("high",), iterations=40, workers=workers), fake_components())
        store = open_store(config(out, jpts=("high",), resume=True))
        frame = store.episodes().drop(columns=TIMES + ["id"], errors="ignore")
        frame = frame.sort_values("plan_id").reset_index(drop=True)  # workers store chunks as they finish
        store.close()
        return summary, frame

    one, one_frame = run(tmp_path / "one", 1)
    two, two_frame = run(tmp_path / "two", 2)
    assert one_frame.equals(two_frame)  # the same rows
    for method in METHODS.names():
        for metric in ("total_failed_attempts", "corrected_attempts", "max_attempts", "tester_calls"):
            assert one["high"][method][metric] == two["high"][method][metric]
    assert one["high"]["anatomy"] == two["high"]["anatomy"]
    assert one["collection"] == two["collection"]


def test_a_jpt_is_fitted_with_the_same_noise_whichever_jpts_a_run_selects(tmp_path):
    """The fit's generator (the degraded setting's training noise) is keyed by the JPT, not by its place in
    the run's selection, and every refit of an adaptive method draws the same noise again."""
    draws = {}

    def run(name, jpts):
        parts = fake_components()
        fit = parts.fit

        def recording(data, jpt, gen, recorded=None, targets=None):
            draws.setdefault((name, jpt), []).append(float(torch.rand(1, generator=gen)))
            return fit(data, jpt, gen, recorded, targets)

        parts.fit = recording
        experiment(config(tmp_path / name, jpts=jpts, iterations=40, seeds=1, refit_every=16), parts)

    run("both", ("high", "degraded"))
    run("alone", ("degraded",))
    both, alone = draws["both", "degraded"], draws["alone", "degraded"]
    assert len(both) > 2 and len(set(both)) == 1 and both == alone
    assert draws["both", "high"][0] != both[0]


@pytest.mark.parametrize(("refit_targets", "expected"), [("effect", ("z",)), ("all", None)])
def test_refits_choose_their_splits_for_the_configured_targets(tmp_path, refit_targets, expected):
    """The first fit keeps the JPT's joint criterion (all variables); an adaptive method's refits name the
    effect alone by default, or keep the joint criterion with ``refit_targets="all"``."""
    parts = fake_components()
    fit, calls = parts.fit, []

    def recording(data, jpt, gen, recorded=None, targets=None):
        calls.append((recorded is not None, targets))
        return fit(data, jpt, gen, recorded, targets)

    parts.fit = recording
    experiment(config(tmp_path, jpts=("high",), iterations=40, seeds=1, refit_every=16,
                      refit_targets=refit_targets), parts)
    first, refits = calls[0], calls[1:]
    assert first == (False, None)
    assert refits and all(call == (True, expected) for call in refits)


def test_the_anatomy_predicts_corrections_with_what_their_verdicts_implicated():
    """The stored diagnoses say what each verdict implicated; the anatomy's prediction of the corrections
    passes that on (every cause for a row that does not say; nothing where no row says)."""
    predicted_correction_success = robot.experiment.anatomy.predicted_correction_success
    seen = []

    class Predicting:
        def predicted_success(self, plans, implicated=None):
            seen.append(implicated)
            return [0.5] * len(plans)

    rows = pd.DataFrame({
        "pick_approach_x": [1.5, 1.6], "pick_approach_y": [0.0, 0.1], "place_approach_x": [3.5, 3.4],
        "place_approach_y": [0.0, 0.1], "pick_arm": ["LEFT", "RIGHT"], "passed": [False, False],
        "first_failing_stage": ["table_base", "grasp"], "milk_end_z": [0.0, 0.0],
        "diagnosis": [json.dumps({"implicated": ["table_x", "table_y"]}), json.dumps({})],
    })
    assert predicted_correction_success(Predicting(), rows, lambda plans: plans) == 0.5
    assert seen[-1].tolist() == [[False, False, True, True, False], [True] * 5]
    rows["diagnosis"] = [json.dumps({}), json.dumps({})]
    predicted_correction_success(Predicting(), rows, lambda plans: plans)
    assert seen[-1] is None


def test_a_world_whose_target_lies_below_tau_is_refused_before_any_work(tmp_path):
    from robot.errors import WorldGeometryError

    message = r"apartment.json: field .target.: .* ends at z = 0.900 m, .* tau = 0.95 m"
    with pytest.raises(WorldGeometryError, match=message):
        experiment(config(tmp_path / "run", tau=0.95), fake_components())
    assert not (tmp_path / "run").exists()  # refused before the store is made


def test_a_store_without_episodes_holds_no_run(tmp_path):
    """A run refused before it tested anything (here: a training log without a success, found while it is
    stored) leaves a store with settings and no episode; the corrected run starts there without --resume."""
    log = tmp_path / "log.csv"
    log.write_text("plan_id,pick_arm,arm_encoded,pick_approach_x,pick_approach_y,place_approach_x,"
                   "place_approach_y,milk_end_x,milk_end_y,milk_end_z\np1,LEFT,0,1.5,0.0,3.5,0.0,,,\n")
    with pytest.raises((ExperimentError, EpisodeStoreError)):
        experiment(config(tmp_path / "run", jpts=("high",), train_log=str(log), iterations=16, seeds=1),
                   fake_components())
    summary = experiment(config(tmp_path / "run", jpts=("high",), iterations=16, seeds=1), fake_components())
    assert summary["settings"]["iterations"] == 16 and summary["collection"]["source"] == "uniform"


def test_a_finished_runs_settings_are_read_back_from_its_summary(tmp_path):
    """``ExperimentConfig.of_run``: the settings a run's summary records, an older summary's missing settings
    as such runs ran, and a folder without a run refused, named."""
    ran = config(tmp_path, jpts=("high",), iterations=16, seeds=1, prior_weight="auto", correction="verified")
    experiment(ran, fake_components())
    again = ExperimentConfig.of_run(tmp_path)
    assert again.resume_settings() == ran.resume_settings()
    assert (again.iterations, again.seeds, again.jpts, again.methods) == (16, 1, ("high",), ran.methods)
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("prior_weight", "refit_targets"):
        del summary["settings"][key]
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    older = ExperimentConfig.of_run(tmp_path, db_url="sqlite:///elsewhere.sqlite")
    assert (older.prior_weight, older.refit_targets, older.url) == (1.0, "all", "sqlite:///elsewhere.sqlite")
    with pytest.raises(ExperimentError, match=f"{tmp_path / 'none'}: no finished run's summary.json"):
        ExperimentConfig.of_run(tmp_path / "none")


def test_the_prior_weights_auto_chose_are_stored_reported_and_rebuilt_on_resume(tmp_path):
    """With ``--prior-weight auto`` the a0 each adaptive run held after every chunk goes into the store with
    the chunk's episodes; the summary gives it per block and seed and tables.md a table of it. A run
    interrupted at iteration 48 and resumed to 80 (its planner replayed from the store, a refit included)
    records the same weights as the run that went through."""
    from robot.experiment.adaptive import PRIOR_WEIGHT_GRID
    from robot.experiment.pipeline import default_components

    settings = dict(jpts=("high",), successes=300, seeds=2, refit_every=32, prior_weight="auto",
                    methods=("baseline", "adaptive-baseline"))
    parts, fakes = default_components(config(tmp_path, **settings)), fake_components()
    parts.judge, parts.transfer, parts.uniform = fakes.judge, fakes.transfer, fakes.uniform  # the real JPTs
    through = experiment(config(tmp_path / "through", iterations=80, **settings), parts)
    experiment(config(tmp_path / "resumed", iterations=48, **settings), parts)
    resumed = experiment(config(tmp_path / "resumed", iterations=80, resume=True, **settings), parts)
    held = through["high"]["anatomy"]["prior_weights"]
    assert set(held) == {"adaptive-baseline"}  # only the adaptive methods
    assert len(held["adaptive-baseline"]) == 3 and all(len(block) == 2 for block in held["adaptive-baseline"])
    grid = set(PRIOR_WEIGHT_GRID.tolist())
    assert all(w in grid for block in held["adaptive-baseline"] for w in block)
    assert resumed["high"]["anatomy"]["prior_weights"] == held
    text = (tmp_path / "through" / "tables.md").read_text()
    assert "*Prior weight a0 chosen by `--prior-weight auto`" in text and "| 64-79 |" in text
    fixed = experiment(config(tmp_path / "fixed", iterations=32, **{**settings, "prior_weight": 0.1}), fakes)
    assert fixed["high"]["anatomy"]["prior_weights"]["adaptive-baseline"] == [[1.0, 1.0]]  # the fake learner
    assert "*Prior weight a0" not in (tmp_path / "fixed" / "tables.md").read_text()


def test_learning_from_the_draws_alone_changes_only_the_correcting_methods_and_resumes(tmp_path):
    """``learn_from="draws"`` with the real JPTs and the fake judge: adaptive-baseline, which never corrects,
    runs the same episodes as with every verdict learned; adaptive-causal, whose corrected attempts are now
    left out of its learning, runs others; and a run interrupted at iteration 48 and resumed to 80 (its
    planner replayed from the store's marks, a refit included) gives the episodes of the run that went
    through."""
    from robot.experiment.pipeline import default_components

    settings = dict(jpts=("high",), successes=300, seeds=2, refit_every=32, prior_weight="auto",
                    correction="verified", methods=("adaptive-baseline", "adaptive-causal"))
    fakes = fake_components()

    def run(out, **more):
        parts = default_components(config(out, **settings, **more))
        parts.judge, parts.transfer, parts.uniform = fakes.judge, fakes.transfer, fakes.uniform  # the real JPTs
        experiment(config(out, **settings, **more), parts)

    def episodes(out, **more):
        store = open_store(config(out, **settings, **more, resume=True))
        frames = {m: store.episodes(f"high/{m}").drop(columns=TIMES).sort_values("plan_id").reset_index(drop=True)
                  for m in settings["methods"]}
        store.close()
        return frames

    run(tmp_path / "all", iterations=80)
    run(tmp_path / "draws", iterations=80, learn_from="draws")
    run(tmp_path / "resumed", iterations=48, learn_from="draws")
    run(tmp_path / "resumed", iterations=80, learn_from="draws", resume=True)
    every, draws = episodes(tmp_path / "all"), episodes(tmp_path / "draws", learn_from="draws")
    assert every["adaptive-baseline"].drop(columns="run").equals(draws["adaptive-baseline"].drop(columns="run"))
    assert bool(every["adaptive-causal"]["corrected"].any())
    assert not every["adaptive-causal"].equals(draws["adaptive-causal"])
    resumed = episodes(tmp_path / "resumed", learn_from="draws")
    assert all(resumed[m].equals(draws[m]) for m in settings["methods"])


def test_stored_diagnoses_give_each_causes_move_the_named_cause_and_what_was_vouched():
    """``stored_moves`` reads the diagnoser's JSON: each cause to its cell's centre (the arm to its value),
    no move where a cause has no cell, the named cause, the cause each rule names among the implicated ones
    (from the stored scores), and whether the verdict vouched for some columns."""
    from robot.experiment.anatomy import stored_moves

    def cause(name, region, rho, recommended):
        return {"cause": name, "recommended_region": region, "probability": 0.2, "rho": rho,
                "recommended_probability": recommended}

    diagnoses = pd.Series([
        json.dumps({"primary_cause": "table_y", "implicated": ["table_x", "table_y"], "causes": [
            cause("counter_x", {"counter_x": [1.4, 1.6]}, 0.05, 0.9), cause("table_y", {"table_y": [-0.4, 0.0]},
                                                                            0.5, 0.3),
            cause("arm", {"arm": ["left"]}, 0.3, 0.6)]}),
        json.dumps({"primary_cause": "arm", "implicated": ["counter_x", "counter_y", "table_x", "table_y", "arm"],
                    "causes": [cause("counter_x", None, 0.5, None), cause("table_y", {"table_y": [0.1, 0.3]}, 0.4, 0.9),
                               cause("arm", {"arm": ["right"]}, 0.1, 0.3)]}),
    ])
    plans = torch.tensor([[1.3, 0.1, 3.5, 0.2, 1.0], [1.7, -0.2, 3.3, -0.1, 0.0]], dtype=torch.float64)
    found = stored_moves(diagnoses, plans)
    assert found["causes"] == ["counter_x", "table_y", "arm"]
    assert found["primary"].tolist() == [1, 2] and found["vouched"].tolist() == [True, False]
    # plan 0: only table_y of the three is implicated (the rules alone would name counter_x); plan 1: all are,
    # paper names the least typical (arm), gain the largest gain (table_y; counter_x has no cell)
    assert {rule: index.tolist() for rule, index in found["among_implicated"].items()} == {"paper": [1, 2],
                                                                                          "gain": [1, 1]}
    assert found["valid"].tolist() == [[True, True, True], [False, True, True]]
    moved = found["moved"]
    assert moved[0, 0].tolist() == pytest.approx([1.5, 0.1, 3.5, 0.2, 1.0])
    assert moved[0, 1].tolist() == pytest.approx([1.3, 0.1, 3.5, -0.2, 1.0])
    assert moved[0, 2].tolist() == pytest.approx([1.3, 0.1, 3.5, 0.2, 0.0])  # left is code 0
    assert moved[1, 2].tolist() == pytest.approx([1.7, -0.2, 3.3, -0.1, 1.0])
    assert stored_moves(pd.Series([json.dumps({"primary_cause": 0})]), plans[:1]) is None  # another format
