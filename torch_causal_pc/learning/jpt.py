"""Joint Probability Trees: fit a tree of sum units over fully factorised leaves to data."""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from ..core.variables import Symbolic, Variable, resolve
from ..errors import InvalidParameterError
from ..units import CategoricalLeaf, IntervalLeaf, Leaf, ProductUnit, Split, SumUnit, Unit
from .densities import ColumnDensities, DensitySettings, fit_densities
from .frames import training_matrix
from .leaf_density import narrow_width, padded_range
from .selection import choose, leaf_size_candidates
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
    min_samples_leaf: int | float | str = 1,
    min_impurity_improvement: float = 0.0,
    max_depth: int | None = None,
    precision: float | Mapping[Variable | str, float] | None = None,
    effect_events: Mapping[Variable | str, float | Sequence[float]] | None = None,
    smoothing: float | str | None = None,
    dropna: bool = False,
) -> SumUnit:
    """Fits a Joint Probability Tree to ``data``; returns its root, an ordinary circuit.

    Args:
        data: ``[N, D]`` torch tensor or numpy array (symbolic columns as codes), or a pandas DataFrame
            (numeric columns become Continuous, object / string / category / bool columns Symbolic).
        variables: the column variables (default: inferred; arrays get ``x0, x1, ...``).
        features: the variables the tree may split on (default: all). No split ever uses another variable.
        targets: the variables whose impurity the splits reduce (default: all).
        min_samples_leaf: least training rows per leaf; a float in (0, 1) is a fraction of N (rounded up);
            ``"cv"`` chooses it by cross-validation from :func:`.selection.leaf_size_candidates`.
        min_impurity_improvement: a node splits only if the mean relative impurity reduction exceeds this.
        max_depth: most splits on a root-to-leaf path (None: unlimited).
        precision: finest leaf histogram resolution p in (0, 1]: a cell holds at least about a fraction p
            of its leaf's rows (one float, or a dict per variable; default 0.01). See :mod:`.leaf_density`.
        effect_events: thresholds ``{z: tau}`` (or ``{z: [tau_1, ...]}``) of continuous variables whose events
            ``z >= tau`` must stay exact: each leaf's density of ``z`` gets a cell edge at every ``tau`` and
            P(z >= tau | leaf) is the leaf's share of rows with ``z >= tau`` (with the pseudo-row rule of
            symbolic values; see :mod:`.leaf_density`); under smoothing, the mixture of that share and the
            parent's.
        smoothing: shrinkage of every leaf density toward its parent node's, cut to the leaf's cell:
            ``(1 - lam) leaf + lam parent`` (:mod:`.densities`). None or 0: none; a float in [0, 1]: that
            ``lam`` for every variable; ``"cv"``: one ``lam`` per variable chosen by 5-fold cross-validated
            log-likelihood on ``data`` (:mod:`.selection`).
        dropna: drop rows holding NaN instead of raising InvalidDataError.

    Returns:
        A :class:`SumUnit` tree: each split is a SumUnit with children ``[left, right]`` weighted by their row
        counts and tagged with a :class:`Split` (attribute ``split``); each leaf a ProductUnit of one
        IntervalLeaf / CategoricalLeaf per variable. A leaf's density of a continuous variable covers its cell:
        its whole partition cell on a feature (the root cell is the data range padded by
        :func:`.leaf_density.padded_range`), the root cell on any other variable.

    Raises:
        InvalidDataError: NaN or infinite values (without ``dropna``), naming the column and row.
        ShapeError, VariableError: data of the wrong shape or type, unknown or duplicate variables.
        InvalidParameterError: a setting out of range (e.g. ``min_samples_leaf`` < 1, ``precision`` not in
            (0, 1], ``smoothing`` not in [0, 1] nor ``"cv"``), naming it; ``"cv"`` on fewer than 10 rows.
    """
    variables, x = training_matrix(data, variables, dropna=dropna)
    n = x.shape[0]
    sizes = [v.size if isinstance(v, Symbolic) else 0 for v in variables]
    feature_cols = _columns(variables, features, "features")
    problem = _Problem(
        DensitySettings(sizes, _precisions(variables, precision), _thresholds(variables, effect_events),
                        set(feature_cols)),
        feature_cols, _columns(variables, targets, "targets"), _improvement(min_impurity_improvement),
        _depth(max_depth),
    )
    lam = _smoothing(smoothing, len(variables))  # None: chosen by cross-validation
    choose_leaf_rows = isinstance(min_samples_leaf, str) and min_samples_leaf == "cv"
    if choose_leaf_rows:
        candidates = leaf_size_candidates(n)
    else:
        candidates = [_rows_per_leaf(min_samples_leaf, n)]
        if n < 2 * candidates[0]:
            warnings.warn(
                f"{n} rows are fewer than 2 x min_samples_leaf ({candidates[0]}): the JPT is a single leaf",
                TooFewRowsWarning,
                stacklevel=2,
            )
    leaf_rows = candidates[0]
    if choose_leaf_rows or lam is None:
        leaf_rows, lam = choose(x, problem.fit, candidates, lam)
    tree, columns = problem.fit(x, leaf_rows, bool((lam > 0).any()))
    factors = _leaf_factors(variables, columns, lam.tolist())
    return _assemble(variables, tree, factors)


@dataclass
class _Problem:
    """What the arguments of :func:`fit_jpt` fix, whatever rows and leaf size a fit gets."""

    densities: DensitySettings
    features: list[int]
    targets: list[int]
    min_impurity_improvement: float
    max_depth: int | None

    def fit(self, x: Tensor, min_samples_leaf: int, coarse: bool) -> tuple[Tree, list[ColumnDensities]]:
        """Grows the tree on rows ``x [N, D]`` and fits its leaf densities (and the coarse ones, if asked)."""
        sizes = self.densities.sizes
        narrow = [0.0 if sizes[d] else narrow_width(x[:, d], self.densities.precisions[d])
                  for d in range(x.shape[1])]
        root = _root_cell(x, sizes, narrow)
        rule = SplitRule(min_samples_leaf, self.min_impurity_improvement, self.max_depth)
        tree = grow_tree(x, sizes, self.features, self.targets, rule, *root)
        return tree, fit_densities(x, tree, self.densities, narrow, root, coarse)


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
            f"min_samples_leaf must be a positive int, a fraction in (0, 1) or 'cv', got {value!r}"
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


def _smoothing(value: float | str | None, columns: int) -> Tensor | None:
    """``[D]`` the fixed smoothing weights, or None where ``"cv"`` chooses them."""
    if isinstance(value, str) and value == "cv":
        return None
    if value is None:
        value = 0.0
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
        raise InvalidParameterError(f"smoothing must be None, a number in [0, 1] or 'cv', got {value!r}")
    return torch.full((columns,), float(value), dtype=torch.float64)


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


def _leaf_factors(variables: tuple[Variable, ...], columns: list[ColumnDensities],
                  lam: list[float]) -> list[list[Leaf]]:
    """``factors[l][d]``: the univariate leaf of variable ``d`` in JPT leaf ``l``, smoothed with ``lam[d]``."""
    factors: list[list[Leaf]] = []
    for var, densities, weight in zip(variables, columns, lam, strict=True):
        smoothed = densities.smoothed(weight)
        if isinstance(var, Symbolic):
            units = CategoricalLeaf.batch(var, smoothed)
        else:
            units = IntervalLeaf.batch(var, smoothed.edges, smoothed.counts, smoothed.cells)
        if not factors:
            factors = [[] for _ in units]
        for l, unit in enumerate(units):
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
