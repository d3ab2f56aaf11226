"""fit_jpt on data of known structure, the circuit it returns, held-out support, and bad arguments."""

import math

import numpy as np
import pandas as pd
import pytest
import torch

from torch_causal_pc import (
    CategoricalLeaf,
    Continuous,
    IntervalLeaf,
    InvalidParameterError,
    ProductUnit,
    SumUnit,
    Symbolic,
    VariableError,
)
from torch_causal_pc.learning import TooFewRowsWarning, fit_jpt, jpt_leaves, summarize


def _mixture(n: int, seed: int) -> tuple[pd.DataFrame, np.ndarray]:
    """Three well separated Gaussian blobs (sd 1) centred at (0, 0), (10, 10), (20, 0) in (a, b)."""
    rng = np.random.default_rng(seed)
    component = rng.integers(0, 3, n)
    centre_b = np.array([0.0, 10.0, 0.0])[component]
    frame = pd.DataFrame({"a": rng.normal(10.0 * component, 1.0), "b": rng.normal(centre_b, 1.0)})
    return frame, component


def _rows(frame: pd.DataFrame) -> torch.Tensor:
    return torch.tensor(frame.to_numpy(dtype=float))


def test_tree_separates_mixture_components():
    frame, component = _mixture(1500, 0)
    jpt = fit_jpt(frame, min_samples_leaf=30)
    leaf_of_row = jpt.table.routing.lookup(_rows(frame))
    assert (leaf_of_row >= 0).all()
    for leaf in leaf_of_row.unique():
        assert len(np.unique(component[(leaf_of_row == leaf).numpy()])) == 1
    # the first split falls in a gap between components
    gaps = {"a": [(4, 6), (14, 16)], "b": [(4, 6)]}[jpt.split.variable.name]
    assert any(lo < jpt.split.threshold < hi for lo, hi in gaps)


def test_result_is_an_ordinary_partitioned_circuit():
    frame, _ = _mixture(800, 1)
    frame["arm"] = np.where(frame["b"] > 0.5, "left", "right")
    jpt = fit_jpt(frame, min_samples_leaf=25)
    assert isinstance(jpt, SumUnit) and jpt.split is not None
    leaves = jpt_leaves(jpt)
    for leaf in leaves:
        assert isinstance(leaf.unit, ProductUnit)
        kinds = [type(u) for u in leaf.unit.children_units]
        assert kinds == [IntervalLeaf, IntervalLeaf, CategoricalLeaf]
    table = jpt.table
    split_columns = {
        jpt.variables.index(v)
        for v, k in zip(jpt.variables, summarize(jpt).splits.values(), strict=True)
        if k
    }
    assert set(table.partition) == split_columns
    assert table.routing is not None
    # depth-first leaf order is the table's component order
    weights = torch.tensor([leaf.weight for leaf in leaves], dtype=torch.float64)
    assert torch.allclose(table.log_weights.exp(), weights)
    assert float(weights.sum()) == pytest.approx(1.0)


def test_leaves_tile_the_root_cell_and_hold_their_rows():
    frame, _ = _mixture(600, 2)
    jpt = fit_jpt(frame, min_samples_leaf=20)
    leaves = jpt_leaves(jpt)
    rows = _rows(frame)
    component = jpt.table.routing.lookup(rows)
    low = min(leaf.box["a"][0] for leaf in leaves), min(leaf.box["b"][0] for leaf in leaves)
    high = max(leaf.box["a"][1] for leaf in leaves), max(leaf.box["b"][1] for leaf in leaves)
    area = sum((l.box["a"][1] - l.box["a"][0]) * (l.box["b"][1] - l.box["b"][0]) for l in leaves)
    assert area == pytest.approx((high[0] - low[0]) * (high[1] - low[1]))  # disjoint boxes filling the root
    counts = torch.bincount(component, minlength=len(leaves))
    assert int(counts.min()) >= 20
    for leaf, count in zip(leaves, counts.tolist(), strict=True):
        assert leaf.weight == pytest.approx(count / len(frame))
        for name, widths in leaf.widths.items():
            assert torch.allclose(
                widths.sum(), torch.tensor(leaf.box[name][1] - leaf.box[name][0], dtype=torch.float64)
            )
    box = {"a": (low[0], high[0]), "b": (low[1], high[1])}
    assert float(jpt.probability(box)) == pytest.approx(1.0)


def test_symbolic_column_that_decides_the_others():
    rng = np.random.default_rng(3)
    arm = rng.choice(["left", "right"], 1000)
    frame = pd.DataFrame(
        {
            "arm": arm,
            "x": np.where(arm == "left", rng.uniform(0, 1, 1000), rng.uniform(5, 6, 1000)),
            "ok": np.where(arm == "left", "yes", "no"),
        }
    )
    jpt = fit_jpt(frame, features=["arm"], min_samples_leaf=10)
    assert summarize(jpt).splits == {"arm": 1, "x": 0, "ok": 0}
    assert jpt.split.left_values == frozenset({"left"})
    assert float(jpt.probability({"arm": {"right"}, "x": (5.0, 6.0)})) == pytest.approx(
        (arm == "right").mean(), abs=0.01
    )
    # "no" never occurs with "left": it gets the unseen values' one pseudo-row, 1 / (n_left + 1) of the leaf
    n_left = int((arm == "left").sum())
    assert float(jpt.probability({"arm": {"left"}, "ok": {"no"}})) == pytest.approx(
        n_left / 1000 / (n_left + 1)
    )
    assert float(jpt.probability({"arm": {"right"}, "ok": {"no"}})) == pytest.approx(
        (arm == "right").mean() * (1000 - n_left) / (1000 - n_left + 1)
    )


def test_independent_target_gives_no_split_dependent_one_does():
    rng = np.random.default_rng(4)
    x = rng.uniform(0, 1, 2000)
    frame = pd.DataFrame({"x": x, "noise": rng.uniform(0, 1, 2000), "y": x + rng.normal(0, 0.05, 2000)})
    independent = fit_jpt(
        frame, features=["x"], targets=["noise"], min_samples_leaf=50, min_impurity_improvement=0.05
    )
    assert summarize(independent).leaves == 1
    dependent = fit_jpt(
        frame, features=["x"], targets=["y"], min_samples_leaf=50, min_impurity_improvement=0.05
    )
    assert summarize(dependent).splits["x"] >= 1
    # independent uniform columns: held-out mean log density approaches the truth (0) on the unit square
    test = rng.uniform(0.01, 0.99, (2000, 2))
    jpt = fit_jpt(frame[["x", "noise"]], min_samples_leaf=100, min_impurity_improvement=0.05, precision=0.1)
    assert float(jpt.log_likelihood(torch.from_numpy(test)).mean()) == pytest.approx(0.0, abs=0.1)


def test_never_splits_on_a_non_feature():
    frame, _ = _mixture(1000, 5)
    jpt = fit_jpt(frame, features=["b"], targets=["a"], min_samples_leaf=10)
    summary = summarize(jpt)
    assert summary.splits["a"] == 0 and summary.splits["b"] > 0
    assert jpt.table.partition == (1,)


def test_constant_columns_get_one_narrow_cell():
    rng = np.random.default_rng(6)
    frame = pd.DataFrame({"k": np.full(300, 3.0), "x": rng.normal(0, 1, 300), "zero": np.zeros(300)})
    jpt = fit_jpt(frame, min_samples_leaf=20, precision=0.01)
    assert summarize(jpt).splits["k"] == 0
    for leaf in jpt_leaves(jpt):
        assert leaf.widths["k"].numel() == 1 and leaf.box["k"][0] < 3.0 < leaf.box["k"][1]
        assert float(leaf.widths["k"][0]) == pytest.approx(0.03)  # precision x |3.0|
        assert leaf.box["zero"][0] < 0.0 < leaf.box["zero"][1]
    ll = jpt.log_likelihood(torch.tensor([[3.0, 0.0, 0.0], [3.5, 0.0, 0.0]], dtype=torch.float64))
    assert math.isfinite(float(ll[0])) and float(ll[1]) == -math.inf
    only = fit_jpt(torch.full((50, 2), 7.0))
    assert summarize(only).leaves == 1 and torch.isfinite(only.log_likelihood(torch.full((1, 2), 7.0))).all()


def test_training_maximum_has_positive_density():
    frame, _ = _mixture(400, 7)
    jpt = fit_jpt(frame, features=["a"], min_samples_leaf=15)
    rows = _rows(frame)
    assert torch.isfinite(jpt.log_likelihood(rows)).all()
    top = rows.max(0).values.unsqueeze(0)
    assert torch.isfinite(jpt.log_likelihood(top, mask=torch.tensor([False, True]))).all()
    assert torch.isfinite(jpt.log_likelihood(top, mask=torch.tensor([True, False]))).all()


def test_held_out_rows_rarely_get_zero_likelihood():
    rng = np.random.default_rng(8)
    cov = np.array([[1.0, 0.6, 0.2], [0.6, 1.0, 0.3], [0.2, 0.3, 1.0]])
    data = rng.multivariate_normal(np.zeros(3), cov, 3700)
    train, test = torch.from_numpy(data[:1700]), torch.from_numpy(data[1700:])
    inside = ((test >= train.min(0).values) & (test <= train.max(0).values)).all(1)
    for features in (None, ["x0"]):
        jpt = fit_jpt(train, features=features, min_samples_leaf=25)
        zero = torch.isinf(jpt.log_likelihood(test))
        assert float(zero.double().mean()) <= 0.05, features
        assert not (zero & inside).any()  # zero likelihood only outside the training range


def test_precision_per_variable_sets_cell_counts():
    rng = np.random.default_rng(9)
    frame = pd.DataFrame({"fine": rng.normal(0, 1, 400), "coarse": rng.normal(0, 1, 400)})
    jpt = fit_jpt(frame, features=["fine"], min_samples_leaf=200, precision={"coarse": 1.0, "fine": 0.005})
    for leaf in jpt_leaves(jpt):
        assert leaf.widths["coarse"].numel() <= 3  # one cell of data, plus at most two pseudo-row tails
        assert leaf.widths["fine"].numel() > 3


def test_fraction_min_samples_leaf_and_single_leaf_warning():
    frame, _ = _mixture(400, 10)
    jpt = fit_jpt(frame, min_samples_leaf=0.1)
    counts = torch.bincount(jpt.table.routing.lookup(_rows(frame)))
    assert int(counts.min()) >= 40
    with pytest.warns(TooFewRowsWarning, match="fewer than 2 x min_samples_leaf"):
        single = fit_jpt(frame.iloc[:30], min_samples_leaf=20)
    assert summarize(single).leaves == 1 and single.split is None


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"features": ["nope"]}, VariableError, "unknown variable 'nope'"),
        ({"targets": ["a", "zz"]}, VariableError, "unknown variable 'zz'"),
        ({"features": []}, InvalidParameterError, "at least one"),
        ({"min_samples_leaf": 0}, InvalidParameterError, "min_samples_leaf"),
        ({"min_samples_leaf": 2.5}, InvalidParameterError, "whole number"),
        ({"min_impurity_improvement": -1}, InvalidParameterError, "min_impurity_improvement"),
        ({"max_depth": -1}, InvalidParameterError, "max_depth"),
        ({"precision": 0.0}, InvalidParameterError, "precision"),
        ({"precision": {"q": 0.1}}, VariableError, "unknown variable 'q'"),
        ({"precision": {"a": 2}}, InvalidParameterError, "precision of 'a'"),
    ],
)
def test_bad_arguments(kwargs, error, match):
    frame, _ = _mixture(100, 11)
    with pytest.raises(error, match=match):
        fit_jpt(frame, **kwargs)


def test_max_depth_zero_is_one_leaf_and_symbolic_variables_given():
    codes = torch.tensor([[0.0, 1.0], [1.0, 2.0], [0.0, 3.0], [1.0, 4.0]])
    jpt = fit_jpt(codes, [Symbolic("s", ["a", "b"]), Continuous("v")], max_depth=0)
    assert summarize(jpt).leaves == 1
    deep = fit_jpt(codes, [Symbolic("s", ["a", "b"]), Continuous("v")], max_depth=1)
    assert summarize(deep).depth == 1


def test_multi_valued_symbolic_splits_stay_routable():
    rng = np.random.default_rng(12)
    colour = rng.choice(["a", "b", "c", "d"], 2000)
    centre = {"a": 0.0, "b": 5.0, "c": 0.0, "d": 5.0}  # {b, d} vs {a, c} is not code-contiguous
    frame = pd.DataFrame({"colour": colour, "x": rng.normal([centre[c] for c in colour], 1.0)})
    jpt = fit_jpt(frame, features=["colour"], min_samples_leaf=50)
    assert summarize(jpt).splits["colour"] == 3  # separating the four values takes three code thresholds
    assert 0 in jpt.table.partition and jpt.table.routing is not None
    for leaf in jpt_leaves(jpt):
        assert len(leaf.box["colour"]) == 1


def test_every_symbolic_value_of_a_leaf_cell_has_positive_probability():
    rng = np.random.default_rng(14)
    colour = rng.choice(["r", "g", "b", "w"], 400, p=[0.6, 0.3, 0.09, 0.01])
    frame = pd.DataFrame({"colour": colour, "x": rng.normal(0, 1, 400), "size": rng.choice(["s", "l"], 400)})
    jpt = fit_jpt(frame, features=["x", "size"], min_samples_leaf=20)
    for leaf in jpt_leaves(jpt):
        assert leaf.box["colour"] == frozenset({"r", "g", "b", "w"})  # a non-feature: every value
        assert len(leaf.box["size"]) in (1, 2)
    split = fit_jpt(frame, features=["size"], min_samples_leaf=20)
    sides = [jpt_leaves(child)[0].box["size"] for child in split.children_units]
    assert sides == [frozenset({"l"}), frozenset({"s"})]  # a split variable: exactly the routed values


def test_saved_and_loaded_jpt_keeps_its_leaves(tmp_path):
    from torch_causal_pc import load

    frame, _ = _mixture(400, 13)
    frame["arm"] = np.where(frame["a"] > 5, "left", "right")
    jpt = fit_jpt(frame, min_samples_leaf=30)
    jpt.save(tmp_path / "jpt.safetensors")
    loaded = load(tmp_path / "jpt.safetensors")
    before, after = jpt_leaves(jpt), jpt_leaves(loaded)
    assert [l.box for l in before] == [l.box for l in after]
    assert all(torch.equal(a.widths["b"], b.widths["b"]) for a, b in zip(before, after, strict=True))
    assert loaded.table.routing is not None and loaded.table.partition == jpt.table.partition
    assert summarize(loaded) == summarize(jpt) and summarize(jpt).depth > 0  # the split tags survive

    def splits(unit):
        tag = getattr(unit, "split", "untagged")
        below = [s for child in getattr(unit, "children_units", []) for s in splits(child)]
        return [tag, *below] if isinstance(unit, SumUnit) else below

    assert splits(loaded) == splits(jpt)
    by_arm = fit_jpt(frame, features=["arm"], min_samples_leaf=30)  # a symbolic split
    by_arm.save(tmp_path / "by_arm.safetensors")
    assert splits(load(tmp_path / "by_arm.safetensors")) == splits(by_arm) != ["untagged"]
    assert by_arm.split.left_values in (frozenset({"left"}), frozenset({"right"}))
