"""benchmarks/learning_bias.py on a small finished run (the real JPT, the fake judge and learner)."""

import json

import pytest
from experiment_fakes import fake_components

from benchmarks import learning_bias, run_study
from robot.experiment.config import ExperimentConfig
from robot.experiment.pipeline import experiment


def test_the_study_sets_each_kind_of_attempt_against_the_first_attempts_of_its_leaves(tmp_path, monkeypatch,
                                                                                       capsys):
    from robot.experiment.training import JPT_SETTINGS, fit_planner_jpt

    parts = fake_components()
    parts.fit = lambda data, name, gen, recorded=None, targets=None: fit_planner_jpt(data, JPT_SETTINGS[name], gen)
    run = tmp_path / "run"
    summary = experiment(ExperimentConfig(
        out=run, jpts=("high",), successes=300, iterations=80, seeds=2, chunk_size=16, collect_batch=16,
        refit_every=64, progress=False, plots=False, methods=("baseline", "adaptive-baseline", "adaptive-causal")),
        parts)
    monkeypatch.setattr(run_study, "default_components", lambda config: parts)
    assert learning_bias.main([str(run), "--results", str(tmp_path)]) == 0
    content = json.loads((tmp_path / "learning_bias_data_seed_0.json").read_text())
    assert content["learn_from"] == "all"
    results = {r["method"]: r for r in content["results"]}
    assert set(results) == {"adaptive-baseline", "adaptive-causal"}  # the adaptive methods only
    first_block = summary["high"]["anatomy"]["blocks"]
    for method, result in results.items():
        assert result["block"] == 64
        counts = first_block[method][0]["pass_rates"]
        assert result["first"]["attempts"] == counts["first"]["attempts"]
        for kind in learning_bias.KINDS:
            own = result[kind]
            assert own["attempts"] == counts[kind]["attempts"]
            assert own["passed"] <= own["in_leaves_with_first_attempts"] <= own["attempts"]
            assert 0.0 <= own["expected_at_first_attempts_rate"] <= own["in_leaves_with_first_attempts"]
    assert results["adaptive-baseline"]["corrected"]["attempts"] == 0
    assert results["adaptive-causal"]["corrected"]["attempts"] > 0
    assert "| high | adaptive-causal | 0-63 |" in (tmp_path / "learning_bias_data_seed_0.md").read_text()
    capsys.readouterr()
    assert learning_bias.main([str(tmp_path / "none")]) == 2
    assert "no finished run's summary.json" in capsys.readouterr().err
    plain = tmp_path / "plain"
    experiment(ExperimentConfig(out=plain, jpts=("high",), successes=300, iterations=16, seeds=1, chunk_size=16,
                                collect_batch=16, progress=False, plots=False, methods=("baseline",)), parts)
    capsys.readouterr()
    assert learning_bias.main([str(plain)]) == 2
    assert "the run has no adaptive method (it has ['baseline'])" in capsys.readouterr().err


def test_the_expected_passes_are_the_leaves_first_attempt_rates_times_the_kinds_attempts(monkeypatch):
    """Two leaves: first attempts pass 1 of 4 in leaf 0 and 3 of 3 in leaf 1; corrected attempts: 2 in
    leaf 0 (both pass), 1 in leaf 1, 1 in leaf 2 (no first attempts there: left out)."""
    import pandas as pd
    import torch

    class Table:
        num_components = 3

    attempt = [1, 1, 1, 1, 1, 1, 1, 2, 2, 2, 2]
    corrected = [False] * 7 + [True] * 4
    episodes = pd.DataFrame({"attempt": attempt, "corrected": corrected})
    leaf = torch.tensor([0, 0, 0, 0, 1, 1, 1, 0, 0, 1, 2])
    passed = torch.tensor([1, 0, 0, 0, 1, 1, 1, 1, 1, 0, 1], dtype=torch.float64)
    block = run_study.FirstBlock(Table(), 100, 64, episodes, leaf, passed)
    monkeypatch.setattr(learning_bias, "first_block", lambda config, jpt, method: block)
    result = learning_bias.study(None, "high", "adaptive-causal")
    assert result["first"] == {"attempts": 7, "passed": 4}
    assert result["corrected"]["attempts"] == 4 and result["corrected"]["in_leaves_with_first_attempts"] == 3
    assert result["corrected"]["passed"] == 2
    assert result["corrected"]["expected_at_first_attempts_rate"] == pytest.approx(2 * 0.25 + 1 * 1.0)
    assert result["retry"]["attempts"] == 0 and result["retry"]["expected_at_first_attempts_rate"] == 0.0
