"""JPT-shaped benchmark circuits: a tree of binary SumUnits whose children have disjoint supports on the
split variable, with one ProductUnit of univariate leaves per tree leaf.

The tree is grown top-down over a box: each split picks a variable and cuts the box in two (a threshold on a
continuous variable, a partition of the remaining values of a symbolic one); each tree leaf is a ProductUnit
of an IntervalLeaf (several random cells, like a quantile histogram) per continuous variable, confined to the
leaf's box, and a CategoricalLeaf per symbolic variable, zero outside the box's value set. That is the shape
a JPT learner produces, so every split variable becomes a partition variable of the compiled table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from torch_causal_pc import (
    CategoricalLeaf,
    Continuous,
    IntervalLeaf,
    ProductUnit,
    SumUnit,
    Symbolic,
    Unit,
    Variable,
)

DOMAIN = (0.0, 100.0)  # every continuous variable lives in [0, 100)


def _f32(values):
    """Rounded to the nearest float32 (kept as float64): random_events, behind probabilistic-model, stores
    interval bounds as float32, so float32-representable edges make the peer's copy of a model exact."""
    return np.asarray(values, dtype=np.float32).astype(np.float64)


@dataclass(frozen=True)
class ModelSpec:
    """Size and shape of a benchmark circuit."""

    num_leaves: int
    num_continuous: int = 4
    symbolic_sizes: tuple[int, ...] = (3, 4)
    max_cells: int = 6
    seed: int = 0

    @property
    def name(self) -> str:
        return f"jpt-{self.num_leaves}"


def jpt_variables(spec: ModelSpec) -> tuple[Variable, ...]:
    """``x0..x{C-1}`` continuous, then ``s0..`` symbolic with values ``v0..``."""
    continuous = [Continuous(f"x{i}") for i in range(spec.num_continuous)]
    symbolic = [
        Symbolic(f"s{i}", [f"v{k}" for k in range(size)]) for i, size in enumerate(spec.symbolic_sizes)
    ]
    return (*continuous, *symbolic)


def jpt_circuit(spec: ModelSpec) -> Unit:
    """The circuit of ``spec``: ``num_leaves`` ProductUnits under ``num_leaves - 1`` binary SumUnits."""
    if spec.num_leaves < 1:
        raise ValueError(f"a JPT needs at least one leaf, got {spec.num_leaves}")
    variables = jpt_variables(spec)
    rng = np.random.default_rng(spec.seed)
    box = _Box(
        low=np.full(spec.num_continuous, DOMAIN[0]),
        high=np.full(spec.num_continuous, DOMAIN[1]),
        values=[list(range(size)) for size in spec.symbolic_sizes],
    )
    return _grow(variables, spec, box, spec.num_leaves, rng)


@dataclass
class _Box:
    low: np.ndarray  # [C]
    high: np.ndarray  # [C]
    values: list[list[int]]  # allowed codes per symbolic variable


def _grow(
    variables: tuple[Variable, ...], spec: ModelSpec, box: _Box, leaves: int, rng: np.random.Generator
) -> Unit:
    if leaves == 1:
        return _leaf(variables, spec, box, rng)
    left_box, right_box = _split(spec, box, rng)
    left = int(np.clip(round(leaves * rng.uniform(0.35, 0.65)), 1, leaves - 1))
    children = [
        _grow(variables, spec, left_box, left, rng),
        _grow(variables, spec, right_box, leaves - left, rng),
    ]
    weights = np.array([left, leaves - left], dtype=float) * rng.uniform(0.5, 1.5, size=2)
    return SumUnit(children, weights)


def _split(spec: ModelSpec, box: _Box, rng: np.random.Generator) -> tuple[_Box, _Box]:
    splittable = [i for i, vals in enumerate(box.values) if len(vals) > 1]
    if splittable and rng.uniform() < 0.25:
        s = int(rng.choice(splittable))
        vals = list(rng.permutation(box.values[s]))
        cut = int(rng.integers(1, len(vals)))
        parts = sorted(int(v) for v in vals[:cut]), sorted(int(v) for v in vals[cut:])
        return tuple(_Box(box.low, box.high, [*box.values[:s], p, *box.values[s + 1 :]]) for p in parts)
    c = int(rng.integers(spec.num_continuous))
    threshold = float(_f32(box.low[c] + rng.uniform(0.3, 0.7) * (box.high[c] - box.low[c])))
    left_high, right_low = box.high.copy(), box.low.copy()
    left_high[c], right_low[c] = threshold, threshold
    return _Box(box.low, left_high, box.values), _Box(right_low, box.high, box.values)


def _leaf(
    variables: tuple[Variable, ...], spec: ModelSpec, box: _Box, rng: np.random.Generator
) -> ProductUnit:
    factors: list[Unit] = []
    for c in range(spec.num_continuous):
        cells = int(rng.integers(2, spec.max_cells + 1))
        inner = np.sort(_f32(rng.uniform(box.low[c], box.high[c], size=cells - 1)))
        edges = np.concatenate([[box.low[c]], inner, [box.high[c]]])
        if np.any(np.diff(edges) <= 0):  # a duplicate draw: fall back to equal cells
            edges = _f32(np.linspace(box.low[c], box.high[c], cells + 1))
        factors.append(IntervalLeaf(variables[c], edges, rng.dirichlet(np.ones(cells))))
    for s, size in enumerate(spec.symbolic_sizes):
        probs = np.zeros(size)
        probs[box.values[s]] = rng.dirichlet(np.ones(len(box.values[s])))
        factors.append(CategoricalLeaf(variables[spec.num_continuous + s], probs))
    return ProductUnit(factors)


def random_boxes(spec: ModelSpec, num: int, seed: int, restrict: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """``[num, D]`` low/high bounds of random boxes restricting ``restrict`` continuous variables each (others
    unbounded), for interval probability and conditional queries."""
    rng = np.random.default_rng(seed)
    d = spec.num_continuous + len(spec.symbolic_sizes)
    low, high = np.full((num, d), -np.inf), np.full((num, d), np.inf)
    for row in range(num):
        for c in rng.choice(spec.num_continuous, size=restrict, replace=False):
            a, b = np.sort(rng.uniform(*DOMAIN, size=2))
            low[row, c], high[row, c] = _f32([a, max(b, a + 5.0)])
    for s, size in enumerate(spec.symbolic_sizes):  # symbolic columns: the whole code range [0, size)
        low[:, spec.num_continuous + s], high[:, spec.num_continuous + s] = 0, size
    return low, high
