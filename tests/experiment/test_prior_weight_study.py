"""benchmarks/prior_weight.py on a small finished run (the real JPT, the fake judge and learner)."""

import json
import math

from experiment_fakes import fake_components

from benchmarks import prior_weight, run_study
from robot.experiment.adaptive import PRIOR_WEIGHT_GRID
from robot.experiment.config import ExperimentConfig
from robot.experiment.pipeline import experiment


def test_the_study_scores_every_weight_on_a_finished_run(tmp_path, monkeypatch, capsys):
    from robot.experiment.training import JPT_SETTINGS, fit_planner_jpt

    parts = fake_components()
    parts.fit = lambda data, name, gen, recorded=None, targets=None: fit_planner_jpt(data, JPT_SETTINGS[name], gen)
    run = tmp_path / "run"
    experiment(ExperimentConfig(out=run, jpts=("high",), successes=300, iterations=80, seeds=2, chunk_size=16,
                                collect_batch=16, refit_every=64, progress=False, plots=False,
                                methods=("baseline", "adaptive-baseline")), parts)
    monkeypatch.setattr(run_study, "default_components", lambda config: parts)
    assert prior_weight.main([str(run), "--results", str(tmp_path)]) == 0
    (result,) = json.loads((tmp_path / "prior_weight_data_seed_0.json").read_text())["results"]
    assert result["method"] == "adaptive-baseline" and result["block"] == 64
    assert [s["boundary"] for s in result["splits"]] == [16, 32, 48]
    grid = [float(a0) for a0 in PRIOR_WEIGHT_GRID]
    for split in result["splits"]:
        assert split["scored"] > 0 and 0 <= split["pass_rate"] <= 1
        assert set(split["log_loss"]) == {*map(str, prior_weight.WEIGHTS), "auto"}
        assert all(math.isfinite(v) and v >= 0 for v in split["log_loss"].values())
        assert len(split["auto_weights"]) == 2 and all(w in grid for w in split["auto_weights"])
    assert "| iteration 16 |" in (tmp_path / "prior_weight_data_seed_0.md").read_text()
    capsys.readouterr()
    assert prior_weight.main([str(run), "--method", "causal"]) == 2
    assert "no adaptive method 'causal'" in capsys.readouterr().err
    assert prior_weight.main([str(tmp_path / "none")]) == 2
    assert "no finished run's summary.json" in capsys.readouterr().err


def test_log_loss_is_the_mean_negative_log_likelihood():
    import torch

    predicted = torch.tensor([0.8, 0.25, 1.0], dtype=torch.float64)
    passed = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    expected = -(math.log(0.8) + math.log(0.75) + math.log(prior_weight.CLAMP)) / 3
    assert math.isclose(prior_weight.log_loss(predicted, passed), expected, rel_tol=1e-9)
