"""Joint Probability Trees: fit a tree of sum units over fully factorised leaves to data."""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping, Sequence

import torch
from torch import Tensor

from ..core.variables import Symbolic, Variable, resolve
from ..errors import InvalidParameterError
from ..units import CategoricalLeaf, IntervalLeaf, Leaf, ProductUnit, Split, SumUnit, Unit
from .frames import training_matrix
from .leaf_density import (
    SortedLeaves,
    leaf_extremes,
    narrow_width,
    padded_range,
    value_counts,
    with_cuts,
    with_tails,
    with_unseen_values,
)
from .splits import SplitRule, Tree, grow_tree

DEFAULT_PRECISION = 0.01


class TooFewRowsWarning(UserWarning):
    """The data has fewer than ``2 * min_samples_leaf`` rows, so the JPT is a single leaf."""


def fit_jpt(
    data,
    variables: Sequence[Variable] | None = None,
    *,
    features: Iterable[Variable | str] | None = None,
    targets: Iterable[Variable | str] | None = None,
    min_samples_leaf: int | float = 1,
    min_impurity_improvement: float = 0.0,
    max_depth: int | None = None,
    precision: float | Mapping[Variable | str, float] | None = None,
    effect_events: Mapping[Variable | str, float | Sequence[float]] | None = None,
    dropna: bool = False,
) -> SumUnit:
    """Fits a Joint Probability Tree to ``data``; returns its root, an ordinary circuit.

    Args:
        data: ``[N, D]`` torch tensor or numpy array (symbolic columns as codes), or a pandas DataFrame
            (numeric columns become Continuous, object / string / category / bool columns Symbolic).
        variables: the column variables (default: inferred; arrays get ``x0, x1, ...``).
        features: the variables the tree may split on (default: all). No split ever uses another variable.
        targets: the variables whose impurity the splits reduce (default: all).
        min_samples_leaf: least training rows per leaf; a float in (0, 1) is a fraction of N (rounded up).
        min_impurity_improvement: a node splits only if the mean relative impurity reduction exceeds this.
        max_depth: most splits on a root-to-leaf path (None: unlimited).
        precision: finest leaf histogram resolution p in (0, 1]: a cell holds at least about a fraction p
            of its leaf's rows (one float, or a dict per variable; default 0.01). See :mod:`.leaf_density`.
        effect_events: thresholds ``{z: tau}`` (or ``{z: [tau_1, ...]}``) of continuous variables whose events
            ``z >= tau`` must stay exact: each leaf's density of ``z`` gets a cell edge at every ``tau`` and
            P(z >= tau | leaf) is the leaf's share of rows with ``z >= tau`` (with the pseudo-row rule of
            symbolic values; see :mod:`.leaf_density`).
        dropna: drop rows holding NaN instead of raising InvalidDataError.

    Returns:
        A :class:`SumUnit` tree: each split is a SumUnit with children ``[left, right]`` weighted by their row
        counts and tagged with a :class:`Split` (attribute ``split``); each leaf a ProductUnit of one
        IntervalLeaf / CategoricalLeaf per variable. A leaf covers its whole partition cell on the continuous
        features (the root cell is the data range padded by :func:`.leaf_density.padded_range`); on the other
        continuous variables it covers its rows' padded range.

    Raises:
        InvalidDataError: NaN or infinite values (without ``dropna``), naming the column and row.
        ShapeError, VariableError: data of the wrong shape or type, unknown or duplicate variables.
        InvalidParameterError: a setting out of range (e.g. ``min_samples_leaf`` < 1, ``precision`` not in
            (0, 1]), naming it.
    """
    variables, x = training_matrix(data, variables, dropna=dropna)
    n = x.shape[0]
    feature_cols = _columns(variables, features, "features")
    target_cols = _columns(variables, targets, "targets")
    rule = SplitRule(
        _rows_per_leaf(min_samples_leaf, n), _improvement(min_impurity_improvement), _depth(max_depth)
    )
    precisions = _precisions(variables, precision)
    thresholds = _thresholds(variables, effect_events)
    if n < 2 * rule.min_samples_leaf:
        warnings.warn(
            f"{n} rows are fewer than 2 x min_samples_leaf ({rule.min_samples_leaf}): "
            "the JPT is a single leaf",
            TooFewRowsWarning,
            stacklevel=2,
        )
    sizes = [v.size if isinstance(v, Symbolic) else 0 for v in variables]
    narrow = [0.0 if sizes[d] else narrow_width(x[:, d], precisions[d]) for d in range(len(variables))]
    root_low, root_high = _root_cell(x, sizes, narrow)
    tree = grow_tree(x, sizes, feature_cols, target_cols, rule, root_low, root_high)
    root = (root_low, root_high)
    factors = _leaf_factors(x, variables, tree, set(feature_cols), precisions, narrow, root, thresholds)
    return _assemble(variables, tree, factors)


# -- arguments -------------------------------------------------------------------------------------------
def _columns(
    variables: tuple[Variable, ...], chosen: Iterable[Variable | str] | None, what: str
) -> list[int]:
    if chosen is None:
        return list(range(len(variables)))
    if isinstance(chosen, (str, Variable)):
        chosen = [chosen]
    columns = sorted(set(resolve(variables, chosen)))
    if not columns:
        raise InvalidParameterError(f"{what} must name at least one variable")
    return columns


def _rows_per_leaf(min_samples_leaf: int | float, n: int) -> int:
    value = min_samples_leaf
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or value <= 0
    ):
        raise InvalidParameterError(
            f"min_samples_leaf must be a positive int or a fraction in (0, 1), got {value!r}"
        )
    if value < 1:
        return max(1, math.ceil(value * n))
    if value != int(value):
        raise InvalidParameterError(f"min_samples_leaf >= 1 must be a whole number of rows, got {value!r}")
    return int(value)


def _improvement(value: float) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or value < 0
    ):
        raise InvalidParameterError(f"min_impurity_improvement must be a finite number >= 0, got {value!r}")
    return float(value)


def _depth(value: int | None) -> int | None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 0):
        raise InvalidParameterError(f"max_depth must be None or an int >= 0, got {value!r}")
    return value


def _precisions(variables: tuple[Variable, ...], precision) -> list[float]:
    """One precision per column."""
    if precision is None:
        return [DEFAULT_PRECISION] * len(variables)
    if isinstance(precision, (int, float)):
        return [_check_precision(precision, "precision")] * len(variables)
    if not isinstance(precision, Mapping):
        raise InvalidParameterError(
            f"precision must be a float or a dict per variable, got {type(precision).__name__}"
        )
    values = [DEFAULT_PRECISION] * len(variables)
    for key, value in precision.items():
        (col,) = resolve(variables, [key])
        values[col] = _check_precision(value, f"precision of {variables[col].name!r}")
    return values


def _thresholds(
    variables: tuple[Variable, ...], effect_events: Mapping[Variable | str, float | Sequence[float]] | None
) -> dict[int, Tensor]:
    """Column -> sorted distinct finite thresholds ``[T]`` (float64)."""
    if effect_events is None:
        return {}
    if not isinstance(effect_events, Mapping):
        raise InvalidParameterError(
            f"effect_events must be a dict {{variable: threshold(s)}}, got {type(effect_events).__name__}")
    out: dict[int, Tensor] = {}
    for key, value in effect_events.items():
        (col,) = resolve(variables, [key])
        name = variables[col].name
        if isinstance(variables[col], Symbolic):
            raise InvalidParameterError(
                f"effect_events: {name!r} is symbolic; its values are exact already (fit on the column itself)")
        taus = [value] if isinstance(value, (int, float)) else list(value) if isinstance(value, Sequence) else None
        if not taus or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                           for v in taus):
            raise InvalidParameterError(f"effect_events of {name!r} must be finite numbers, got {value!r}")
        out[col] = torch.tensor(sorted({float(v) for v in taus}), dtype=torch.float64)
    return out


def _check_precision(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= 1:
        raise InvalidParameterError(f"{what} must be a number in (0, 1], got {value!r}")
    return float(value)


# -- leaves and assembly ---------------------------------------------------------------------------------
def _root_cell(x: Tensor, sizes: list[int], narrow: list[float]) -> tuple[Tensor, Tensor]:
    """``[D]`` padded data range of every continuous column (infinite on symbolic ones): the root's partition
    cell on the features, and where the tails of the other variables end."""
    low = torch.full((x.shape[1],), -math.inf, dtype=x.dtype)
    high = torch.full((x.shape[1],), math.inf, dtype=x.dtype)
    n = torch.tensor([x.shape[0]])
    for d in range(x.shape[1]):
        if not sizes[d]:
            lo, hi = padded_range(x[:, d].min().view(1), x[:, d].max().view(1), n, narrow[d])
            low[d], high[d] = lo[0], hi[0]
    return low, high


def _leaf_factors(
    x: Tensor,
    variables: tuple[Variable, ...],
    tree: Tree,
    features: set[int],
    precisions: list[float],
    narrow: list[float],
    root: tuple[Tensor, Tensor],
    thresholds: dict[int, Tensor],
) -> list[list[Leaf]]:
    """``factors[l][d]``: the univariate leaf of variable ``d`` in JPT leaf ``l``."""
    num_leaves = len(tree.leaf_node)
    leaf = tree.leaf_of_row
    factors: list[list[Leaf]] = [[] for _ in range(num_leaves)]
    for d, var in enumerate(variables):
        if isinstance(var, Symbolic):
            counts = value_counts(x[:, d], leaf, num_leaves, var.size)
            counts = with_unseen_values(counts, tree.leaf_codes[:, d, : var.size])
            for l, unit in enumerate(CategoricalLeaf.batch(var, counts)):
                factors[l].append(unit)
            continue
        if d in features:  # the whole partition cell
            histograms = SortedLeaves(
                x[:, d], leaf, num_leaves, tree.leaf_low[:, d], tree.leaf_high[:, d]
            ).select(precisions[d])
        else:  # the rows' padded range, with pseudo-row tails out to the root's range
            lo, hi, rows = leaf_extremes(x[:, d], leaf, num_leaves)
            low, high = padded_range(lo, hi, rows, narrow[d])
            core = SortedLeaves(x[:, d], leaf, num_leaves, low, high).select(precisions[d])
            histograms = with_tails(core, root[0][d].expand(num_leaves), root[1][d].expand(num_leaves))
        if d in thresholds:
            histograms = with_cuts(histograms, thresholds[d], x[:, d], leaf)
        for l, unit in enumerate(IntervalLeaf.batch(var, histograms.edges, histograms.counts, histograms.cells)):
            factors[l].append(unit)
    return factors


def _assemble(variables: tuple[Variable, ...], tree: Tree, factors: list[list[Leaf]]) -> SumUnit:
    units: dict[int, Unit] = {node: ProductUnit(factors[l]) for l, node in enumerate(tree.leaf_node)}
    for node in range(len(tree.count) - 1, -1, -1):
        if tree.left[node] < 0:
            continue
        left, right = tree.left[node], tree.right[node]
        unit = SumUnit([units.pop(left), units.pop(right)], [tree.count[left], tree.count[right]])
        unit.split = _split(variables[tree.feature[node]], tree, node)
        units[node] = unit
    root = units[0]
    if isinstance(root, SumUnit):
        return root
    single = SumUnit([root], [1.0])
    single.split = None
    return single


def _split(var: Variable, tree: Tree, node: int) -> Split:
    if isinstance(var, Symbolic):
        return Split(var, left_values=frozenset(var.values[c] for c in tree.left_codes[node]))
    return Split(var, threshold=tree.threshold[node])
