"""JPTs learned from samples of structural causal models with known interventional answers."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import torch
from scipy.stats import norm

from torch_causal_pc.causal import CausalCircuit
from torch_causal_pc.learning import fit_jpt

N = 3000
EVENT = {"y": (0.0, math.inf)}


def fit(frame: pd.DataFrame, causes: list[str]) -> CausalCircuit:
    circuit = fit_jpt(frame, features=causes, targets=["y"], min_samples_leaf=40, precision=0.1)
    return CausalCircuit(circuit, causes, "y", effect_event=EVENT)


@pytest.fixture(scope="module")
def gaussian_confounder():
    """z ~ N(0, 1), x = 0.6 z + N(0, 0.8^2), y = x + z + N(0, 0.5^2)."""
    rng = np.random.default_rng(0)
    z = rng.normal(0, 1, N)
    x = 0.6 * z + rng.normal(0, 0.8, N)
    y = x + z + rng.normal(0, 0.5, N)
    return fit(pd.DataFrame({"x": x, "z": z, "y": y}), ["x", "z"])


def test_gaussian_confounder(gaussian_confounder):
    cc = gaussian_confounder
    assert cc.verify().passed
    xs = np.array([-0.7, 0.6])
    truth = norm.cdf(xs / math.sqrt(1 + 0.25))
    observational = norm.cdf(1.6 * xs / math.sqrt(0.64 + 0.25))  # z | x ~ N(0.6 x, 0.64)
    got = cc.interventional_probability(EVENT, do={"x": xs}).numpy()
    assert np.all(np.abs(got - truth) < 0.08)
    assert np.all(np.abs(got - truth) < np.abs(observational - truth))
    plain = cc.interventional_probability(EVENT, do={"x": xs}, adjustment=[]).numpy()
    assert np.all(np.abs(plain - observational) < 0.1)  # the unadjusted answer is the observational one


@pytest.fixture(scope="module")
def mediator():
    """x ~ N(0, 1) randomised, m = x + N(0, 0.5^2), y = m + N(0, 0.5^2): m is a descendant of x."""
    rng = np.random.default_rng(1)
    x = rng.normal(0, 1, N)
    m = x + rng.normal(0, 0.5, N)
    y = m + rng.normal(0, 0.5, N)
    return fit(pd.DataFrame({"x": x, "m": m, "y": y}), ["x", "m"])


def test_adjusting_for_a_mediator_is_wrong_and_the_adjustment_set_fixes_it(mediator):
    cc = mediator
    xs = np.array([-1.0, 1.0])
    truth = norm.cdf(xs / math.sqrt(0.5))
    # the default adjustment set (the other causes) contains the mediator m: it blocks x's effect
    default = cc.interventional_probability(EVENT, do={"x": xs}).numpy()
    assert abs(default[1] - default[0]) < 0.5 * (truth[1] - truth[0])
    # x is randomised, so the empty adjustment set satisfies the backdoor criterion
    right = cc.interventional_probability(EVENT, do={"x": xs}, adjustment=[]).numpy()
    assert np.all(np.abs(right - truth) < 0.08)
    assert np.all(np.abs(right - truth) < np.abs(default - truth))


@pytest.fixture(scope="module")
def zero_effect():
    """z ~ N(0, 1), x = z + N(0, 0.5^2), y = z + N(0, 0.5^2): x has no effect but is correlated with y."""
    rng = np.random.default_rng(2)
    z = rng.normal(0, 1, N)
    x = z + rng.normal(0, 0.5, N)
    y = z + rng.normal(0, 0.5, N)
    return fit(pd.DataFrame({"x": x, "z": z, "y": y}), ["x", "z"])


def test_a_cause_without_effect_ranks_near_zero(zero_effect):
    cc = zero_effect
    scores = dict((v.name, s) for v, s in cc.rank_causes())
    zs = np.random.default_rng(3).normal(0, 1, (2, 20000))
    tau = norm.cdf(zs / 0.5)
    truth_z = float(np.abs(tau[0] - tau[1]).mean())
    assert scores["x"] < 0.05
    assert abs(scores["z"] - truth_z) < 0.08
    observational = cc.interventional_probability(EVENT, do={"x": [-1.0, 1.0]}, adjustment=[])
    assert float(observational[1] - observational[0]) > 0.5
    assert [v.name for v, _ in cc.rank_causes()][0] == "z"


def test_learned_jpt_diagnosis_and_correction(gaussian_confounder):
    from torch_causal_pc.causal import CausalSamplingCorrection

    cc = gaussian_confounder
    d = cc.diagnose({"x": -1.0, "z": -1.0})
    assert d.plan_probability.item() < 0.2 and not d.out_of_support
    assert d.recommended_probabilities[0].min().item() > d.plan_probability.item()
    rows = CausalSamplingCorrection(d, cc).sample(200, torch.Generator().manual_seed(0))
    names = [v.name for v in cc.circuit.variables]
    primary = d.primary_cause.name
    low, high = CausalSamplingCorrection(d, cc).window
    assert bool(((rows[:, names.index(primary)] >= low) & (rows[:, names.index(primary)] < high)).all())


def test_a_jpt_that_may_split_on_the_effect_fails_verification_naming_the_unit():
    rng = np.random.default_rng(4)
    z = rng.normal(0, 1, 600)
    x = 0.6 * z + rng.normal(0, 0.8, 600)
    y = x + z + rng.normal(0, 0.5, 600)
    frame = pd.DataFrame({"x": x, "z": z, "y": y})
    by_causes = fit_jpt(frame, features=["x", "z"], targets=["y"], min_samples_leaf=40, precision=0.1)
    assert CausalCircuit(by_causes, ["x", "z"], "y").verify().passed
    on_effect = fit_jpt(frame, features=["y"], targets=["x", "z", "y"], min_samples_leaf=40, precision=0.1)
    result = CausalCircuit(on_effect, ["x", "z"], "y").verify()
    assert not result.passed
    assert "root" in [v.unit_path for v in result.violations]
    assert all(v.separated_on == ("y",) for v in result.violations)
