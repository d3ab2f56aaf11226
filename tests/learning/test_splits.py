"""Greedy growth against brute force: every split is the best admissible one for its node's rows, and every
leaf is a node no admissible split improves enough."""

import math

import numpy as np
import pytest
import torch

from torch_causal_pc import Continuous, Symbolic
from torch_causal_pc.learning import fit_jpt
from torch_causal_pc.learning.splits import left_subsets


def _sse(y: np.ndarray) -> float:
    return float(((y - y.mean(0)) ** 2).sum()) if len(y) else 0.0


def _impurity(block: np.ndarray, target_sizes: list[int]) -> list[float]:
    """Per target: SSE (numeric) or n * Gini (symbolic) of the rows in ``block``."""
    out = []
    for col, size in enumerate(target_sizes):
        values = block[:, col]
        if size:
            p = np.bincount(values.astype(int), minlength=size) / len(values)
            out.append(len(values) * (1 - float((p**2).sum())))
        else:
            out.append(_sse(values))
    return out


def _score(y: np.ndarray, left: np.ndarray, sizes: list[int]) -> float:
    parent, lhs, rhs = _impurity(y, sizes), _impurity(y[left], sizes), _impurity(y[~left], sizes)
    gains = [(p - a - b) / p if p > 1e-12 else 0.0 for p, a, b in zip(parent, lhs, rhs, strict=True)]
    return float(np.mean(gains))


def _candidates(x: np.ndarray, variables, features, msl):
    """Every admissible split of rows ``x``: (feature, left mask, description)."""
    for f in features:
        values = x[:, f]
        if isinstance(variables[f], Symbolic):
            for t in range(1, variables[f].size):  # thresholds on the value codes
                left = values < t
                if left.sum() >= msl and (~left).sum() >= msl:
                    yield f, left
        else:
            distinct = np.unique(values)
            for lo, hi in zip(distinct[:-1], distinct[1:], strict=True):
                left = values < (lo + hi) / 2
                if left.sum() >= msl and (~left).sum() >= msl:
                    yield f, left


def _check_node(unit, x, variables, features, targets, msl, mii, max_depth, depth):
    sizes = [variables[t].size if isinstance(variables[t], Symbolic) else 0 for t in targets]
    y = x[:, targets]
    scores = [(_score(y, left, sizes), f) for f, left in _candidates(x, variables, features, msl)]
    best = max((s for s, _ in scores), default=-math.inf)
    split = getattr(unit, "split", None)
    if split is None:  # a leaf: nothing admissible beats the threshold
        assert best <= mii + 1e-9 or (max_depth is not None and depth >= max_depth)
        return 1
    f = variables.index(split.variable)
    assert f in features
    if split.threshold is not None:
        left = x[:, f] < split.threshold
    else:
        left = np.isin(x[:, f], [split.variable.encode(v) for v in split.left_values])
    assert left.sum() >= msl and (~left).sum() >= msl
    assert _score(y, left, sizes) == pytest.approx(best, abs=1e-9)
    assert best > mii
    assert unit.weights.tolist() == pytest.approx([left.mean(), 1 - left.mean()])
    a, b = unit.children_units
    args = (variables, features, targets, msl, mii, max_depth, depth + 1)
    return _check_node(a, x[left], *args) + _check_node(b, x[~left], *args)


def _mixed_data(seed: int, n: int = 90):
    rng = np.random.default_rng(seed)
    colour = rng.integers(0, 4, n)
    size = rng.integers(0, 2, n)
    a = rng.normal(colour.astype(float), 1.0)
    b = np.round(rng.uniform(0, 3, n), 1)  # ties
    c = rng.normal(0, 1, n) + 2 * size
    variables = [
        Continuous("a"),
        Continuous("b"),
        Continuous("c"),
        Symbolic("colour", ["r", "g", "b", "w"]),
        Symbolic("size", ["s", "l"]),
    ]
    return variables, np.stack([a, b, c, colour, size], 1).astype(float)


@pytest.mark.parametrize(
    ("seed", "features", "targets", "msl", "mii", "max_depth"),
    [
        (0, [0, 1, 2, 3, 4], [0, 1, 2, 3, 4], 5, 0.0, None),
        (1, [0, 3], [1, 2, 4], 4, 0.0, None),
        (2, [1, 2, 4], [0, 3], 3, 0.05, None),
        (3, [0, 1, 2, 3, 4], [2], 6, 0.0, 3),
    ],
)
def test_every_split_is_the_brute_force_best(seed, features, targets, msl, mii, max_depth):
    variables, x = _mixed_data(seed)
    jpt = fit_jpt(
        torch.from_numpy(x),
        variables,
        features=[variables[f] for f in features],
        targets=[variables[t].name for t in targets],
        min_samples_leaf=msl,
        min_impurity_improvement=mii,
        max_depth=max_depth,
    )
    leaves = _check_node(jpt, x, variables, features, targets, msl, mii, max_depth, 0)
    assert leaves == jpt.table.num_components


def test_left_subsets_are_code_thresholds():
    assert left_subsets(4).tolist() == [
        [True, False, False, False],
        [True, True, False, False],
        [True, True, True, False],
    ]
    assert left_subsets(1).shape == (0, 1)


def test_growth_is_deterministic():
    variables, x = _mixed_data(7, n=300)
    first = fit_jpt(torch.from_numpy(x), variables, min_samples_leaf=5)
    second = fit_jpt(torch.from_numpy(x), variables, min_samples_leaf=5)
    assert torch.equal(first.table.log_weights, second.table.log_weights)
    assert torch.equal(first.table.cells.edges, second.table.cells.edges)
    assert torch.equal(first.table.probs, second.table.probs)
