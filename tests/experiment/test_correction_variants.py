"""benchmarks/correction_variants.py on a small finished run (the real JPT and diagnosis, the fake judge)."""

import json

from experiment_fakes import fake_components

from benchmarks import correction_variants
from robot.experiment.config import ExperimentConfig
from robot.experiment.pipeline import experiment


def test_the_study_compares_every_correction_on_a_finished_run(tmp_path, monkeypatch, capsys):
    from robot.experiment.planner import CausalDiagnoser, JptPlanner
    from robot.experiment.training import JPT_SETTINGS, fit_planner_jpt

    parts = fake_components()
    parts.fit = lambda data, name, gen: fit_planner_jpt(data, JPT_SETTINGS[name], gen)
    parts.planner, parts.diagnoser = JptPlanner, CausalDiagnoser
    run = tmp_path / "run"
    experiment(ExperimentConfig(out=run, jpts=("high",), successes=300, iterations=32, seeds=2, chunk_size=16,
                                collect_batch=16, progress=False, plots=False, methods=("baseline", "causal")),
               parts)
    monkeypatch.setattr(correction_variants, "default_components", lambda config: parts)
    assert correction_variants.main([str(run), "--plans", "12", "--draws", "2", "--results", str(tmp_path)]) == 0
    (result,) = json.loads((tmp_path / "correction_variants_data_seed_0.json").read_text())["results"]
    assert result["jpt"] == "high" and 0 < result["plans"] <= 12 and result["draws"] == 2
    assert list(result["corrections"]) == ["cell", "cell, inside", "span", "span, conditional", "fresh"]
    assert all(0 <= c["pass_rate"] <= 1 and 0 <= c["predicted"] <= 1 for c in result["corrections"].values())
    for widths in result["widths_mm"].values():  # the JPT is deterministic on the causes: spans hold the cells
        assert widths["span_median"] >= widths["cell_median"] > 0
    assert all(0 <= m["fixed_by_primary"] <= m["fixed_by_best_single"] <= 1 for m in result["moves"].values())
    assert "| cell |" in (tmp_path / "correction_variants_data_seed_0.md").read_text()
    # a run whose reference method has no unconstrained rejection: nothing to study, said so
    monkeypatch.setattr(correction_variants, "unconstrained_rejections", lambda episodes: episodes.iloc[:0])
    empty = correction_variants.study(ExperimentConfig.of_run(run), "high", 12, 2)
    assert empty["plans"] == 0 and empty["corrections"] == {}
    assert "No rejected unconstrained plan" in correction_variants.markdown([empty], run)
    capsys.readouterr()
    assert correction_variants.main([str(run), "--jpts", "degraded", "--results", str(tmp_path)]) == 2
    assert "the run has no JPT ['degraded'] (it has ['high'])" in capsys.readouterr().err


def test_the_study_needs_a_finished_run(tmp_path, capsys):
    assert correction_variants.main([str(tmp_path)]) == 2
    assert "no finished run's summary.json" in capsys.readouterr().err
