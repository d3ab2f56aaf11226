"""benchmarks/learning_control.py: an adaptive planner that learns from a random share of its attempts."""

import pytest
import torch
from experiment_fakes import feasible

from benchmarks import learning_control
from robot.experiment.adaptive import AdaptiveJpt
from robot.experiment.loop import generator
from robot.experiment.pipeline import uniform_plans
from robot.experiment.planner import CausalDiagnoser, JptPlanner
from robot.experiment.training import JPT_SETTINGS, fit_planner_jpt, success_shares

TAU = 0.7
PLANS = uniform_plans(1000, generator(0))
DATA = torch.cat([PLANS, torch.where(feasible(PLANS), 0.9, 0.0).to(torch.float64)[:, None]], 1)


def build(circuit):
    return JptPlanner(circuit, TAU), CausalDiagnoser(circuit, TAU)


def refit(deployed):
    return fit_planner_jpt(DATA, JPT_SETTINGS["high"], generator(1), recorded=deployed)


@pytest.fixture(scope="module")
def circuit():
    return refit(None)


def test_the_control_learns_from_its_masks_share_and_all_of_it_at_keep_one(circuit):
    rows = torch.cat([PLANS[:300], torch.zeros(300, 1, dtype=torch.float64)], 1)  # all fail in "deployment"
    full = AdaptiveJpt(circuit, DATA, TAU, build, refit, "auto")
    every = learning_control.SubsampledLearning(circuit, DATA, TAU, build, refit, "auto", keep=1.0, mask_seed=0)
    half = learning_control.SubsampledLearning(circuit, DATA, TAU, build, refit, "auto", keep=0.5, mask_seed=3)
    for learner in (full, every, half):
        learner.observe(rows[:150])
        learner.refit()
        learner.observe(rows[150:])
    assert torch.equal(success_shares(every.table, TAU), success_shares(full.table, TAU))
    kept = torch.rand(300, generator=torch.Generator().manual_seed(3), dtype=torch.float64) < 0.5
    assert torch.equal(torch.cat(half.deployed), rows[kept])  # the refit and the updates saw the mask's rows
    assert half.rows.sum() == int(kept[150:].sum())


def test_bad_arguments_exit_with_usage_errors(capsys):
    for argv, message in ((["out", "--keep", "0"], "must be in (0, 1]"), (["out"], "required: --keep"),
                          (["out", "--keep", "0.5", "--prior-weight", "2"], "must be auto or a number in (0, 1]")):
        with pytest.raises(SystemExit) as exit:
            learning_control.main(argv)
        assert exit.value.code == 2 and message in capsys.readouterr().err
