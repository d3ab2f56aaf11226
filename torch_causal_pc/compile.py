"""Compilation of a unit DAG into its leaf table.

Sums concatenate their children's components, products take the cross product, so the table is exact for
any smooth, decomposable circuit; the expansion is refused past ``MAX_COMPONENTS``. A sum whose children have
pairwise disjoint supports on a variable makes that variable a partition variable (a JPT's split variables),
which gives the table its partition index.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from .errors import ExpansionTooLargeError, IntractableQueryError
from .routing import RouteNode, RoutingTree
from .table import CellTable, LeafTable
from .units import CategoricalLeaf, DiracLeaf, IntervalLeaf, Leaf, ProductUnit, SumUnit, Unit
from .units.base import version_sources
from .variables import Symbolic

MAX_COMPONENTS = 1_000_000


@dataclass
class _Components:
    """Components of a sub-circuit: log weights ``[n]``, leaf ids ``[n, D]`` (-1 outside the scope), and
    per column the support hull ``[n, D, 2]`` of the sub-circuit's factors."""

    log_weights: Tensor
    leaf_ids: np.ndarray
    hull: np.ndarray


class _Expander:
    def __init__(self, root: Unit) -> None:
        self.columns = {v.name: d for d, v in enumerate(root.scope)}
        self.leaves: list[Leaf] = []
        self.leaf_hull: list[tuple[float, float]] = []
        self.partition: set[int] = set()
        self.splits: dict[int, tuple[int, np.ndarray]] = {}  # id(sum) -> (split column, child hulls [K, 2])
        self.memo: dict[int, _Components] = {}
        self.free_hull = np.tile(np.array([-math.inf, math.inf]), (1, len(self.columns), 1))  # [1, D, 2]
        self.positive: dict[int, np.ndarray] = {}  # leaf id -> codes of positive mass (categorical leaves)

    def expand(self, unit: Unit) -> _Components:
        if id(unit) not in self.memo:
            if isinstance(unit, Leaf):
                result = self._leaf(unit)
            elif isinstance(unit, SumUnit):
                result = self._sum(unit)
            elif isinstance(unit, ProductUnit):
                result = self._product(unit)
            else:
                raise IntractableQueryError(f"cannot compile unit of type {type(unit).__name__}")
            self.memo[id(unit)] = result
        return self.memo[id(unit)]

    def _leaf(self, leaf: Leaf) -> _Components:
        ids = np.full((1, len(self.columns)), -1, dtype=np.int64)
        hull = self.free_hull.copy()
        col = self.columns[leaf.variable.name]
        ids[0, col] = len(self.leaves)
        hull[0, col] = leaf.support_hull()
        self.leaves.append(leaf)
        return _Components(torch.zeros(1, dtype=torch.float64), ids, hull)

    def _sum(self, unit: SumUnit) -> _Components:
        parts = [self.expand(c) for c in unit.children_units]
        self._detect_split(unit, parts)
        log_w = torch.cat([p.log_weights + w.log().double() for p, w in zip(parts, unit.weights)])
        return _Components(log_w, np.concatenate([p.leaf_ids for p in parts]), np.concatenate([p.hull for p in parts]))

    def _detect_split(self, unit: SumUnit, parts: list[_Components]) -> None:
        if len(parts) < 2:
            return
        scope = np.nonzero(parts[0].leaf_ids[0] >= 0)[0]
        child_hulls = np.stack([np.stack([p.hull[:, :, 0].min(0), p.hull[:, :, 1].max(0)], -1) for p in parts])
        # every column at once: the children's hulls, sorted by their low ends, do not overlap
        order = np.argsort(child_hulls[:, :, 0], axis=0, kind="stable")
        lo = np.take_along_axis(child_hulls[:, :, 0], order, 0)
        hi = np.take_along_axis(child_hulls[:, :, 1], order, 0)
        disjoint = np.all(lo[1:] >= hi[:-1], axis=0)  # [D]
        for col in scope:
            codes = self._symbolic_supports(parts, int(col))
            if codes is not None:  # symbolic: disjoint value sets, contiguous or not ({b} vs {a, c})
                split = all(len(set(a) & set(b)) == 0 for i, a in enumerate(codes) for b in codes[i + 1 :])
            else:
                split = bool(disjoint[col])
            if split:
                self.partition.add(int(col))
                self.splits.setdefault(id(unit), (int(col), child_hulls[:, col], codes))

    def _symbolic_supports(self, parts: list[_Components], col: int) -> list[list[int]] | None:
        """Per child, the codes of positive mass in column ``col``; None for a continuous column."""
        leaf = self.leaves[int(parts[0].leaf_ids[0, col])]
        if not isinstance(leaf, CategoricalLeaf):
            return None
        supports = []
        for part in parts:
            ids = np.unique(part.leaf_ids[:, col]).tolist()
            supports.append(np.unique(np.concatenate([self._positive_codes(i) for i in ids])).tolist())
        return supports

    def _positive_codes(self, leaf_id: int) -> np.ndarray:
        if leaf_id not in self.positive:
            self.positive[leaf_id] = np.flatnonzero(self.leaves[leaf_id].probs.detach().cpu().numpy() > 0)
        return self.positive[leaf_id]

    def route(self, unit: Unit, offset: int, symbolic: set[int]) -> RouteNode | int | None:
        """The split tree below ``unit`` with its components numbered from ``offset``; None if some part of
        it holds several components that no split separates."""
        size = self.memo[id(unit)].log_weights.numel()
        if size == 1:
            return offset
        if id(unit) not in self.splits:
            return None
        col, hulls, child_codes = self.splits[id(unit)]
        children, start = [], offset
        for child in unit.children_units:
            children.append(self.route(child, start, symbolic))
            start += self.memo[id(child)].log_weights.numel()
        if any(c is None for c in children):
            return None
        order = np.argsort(hulls[:, 0], kind="stable")
        codes = [child_codes[k] for k in order] if child_codes is not None else [[] for _ in order]
        return RouteNode(col, col in symbolic, [float(hulls[k, 0]) for k in order], codes, [children[k] for k in order])

    def _product(self, unit: ProductUnit) -> _Components:
        parts = [self.expand(child) for child in unit.children_units]
        if all(part.log_weights.numel() == 1 for part in parts):  # a product of single components (a JPT leaf)
            return self._single_product(parts)
        result = parts[0]
        for other in parts[1:]:
            n = result.log_weights.numel() * other.log_weights.numel()
            if n > MAX_COMPONENTS:
                raise ExpansionTooLargeError(
                    f"the circuit expands to more than {MAX_COMPONENTS} product components: log_likelihood and "
                    "probability are evaluated layer by layer; conditional, marginal, mode, sample and moments "
                    "need a smaller expansion"
                )
            ids = np.maximum(result.leaf_ids[:, None], other.leaf_ids[None, :]).reshape(n, -1)
            hull = np.where(result.leaf_ids[:, None, :, None] >= 0, result.hull[:, None], other.hull[None, :])
            log_w = (result.log_weights[:, None] + other.log_weights[None, :]).reshape(-1)
            result = _Components(log_w, ids, hull.reshape(n, -1, 2))
        return result

    @staticmethod
    def _single_product(parts: list[_Components]) -> _Components:
        """The one component of a product of single components (children have disjoint scopes): each column
        from the child that covers it. The same as the pairwise cross products, in one step."""
        ids = np.concatenate([part.leaf_ids for part in parts])  # [k, D]
        owner = (ids >= 0).argmax(0)  # covering child per column (0 where none: its free hull)
        columns = np.arange(ids.shape[1])
        log_w = parts[0].log_weights
        for part in parts[1:]:  # summed in child order, as the pairwise products do
            log_w = log_w + part.log_weights
        hull = np.concatenate([part.hull for part in parts])[owner, columns]
        return _Components(log_w, ids.max(0, keepdims=True), hull[None])


def compile_unit(root: Unit) -> LeafTable:
    """The leaf table of ``root``."""
    expander = _Expander(root)
    comps = expander.expand(root)
    variables = root.scope
    dtype = _dtype(expander.leaves)
    continuous = [d for d, v in enumerate(variables) if not isinstance(v, Symbolic)]
    symbolic = [d for d, v in enumerate(variables) if isinstance(v, Symbolic)]
    edges, cdf = _continuous_cells(expander.leaves, comps.leaf_ids[:, continuous], dtype)
    probs = _symbolic_probs(expander.leaves, comps.leaf_ids[:, symbolic], [variables[d] for d in symbolic], dtype)
    point, point_value = _points(expander.leaves, comps.leaf_ids[:, continuous], dtype)
    route = expander.route(root, 0, set(symbolic))
    codes = max([v.size for v in variables if isinstance(v, Symbolic)], default=1)
    routing = RoutingTree(route, codes) if route is not None and not isinstance(route, int) else None
    l_ = comps.log_weights.numel()
    bounds = torch.tensor([-math.inf, math.inf], dtype=dtype).expand(len(continuous), l_, 2)
    buffers = version_sources(_all_units(root))
    return LeafTable(
        variables,
        comps.log_weights.to(dtype),
        CellTable(edges, cdf),
        bounds,
        probs,
        point,
        point_value,
        tuple(sorted(expander.partition)),
        buffers,
        routing,
    )


def _all_units(root: Unit) -> list[Unit]:
    seen: dict[int, Unit] = {}
    stack = [root]
    while stack:
        unit = stack.pop()
        if id(unit) not in seen:
            seen[id(unit)] = unit
            stack.extend(getattr(unit, "children_units", []))
    return list(seen.values())


def _dtype(leaves: list[Leaf]) -> torch.dtype:
    dtypes = {b.dtype for leaf in leaves for b in leaf._buffers.values() if b is not None}
    return torch.float64 if torch.float64 in dtypes or not dtypes else dtypes.pop()


def _continuous_cells(leaves: list[Leaf], ids: np.ndarray, dtype: torch.dtype) -> tuple[Tensor, Tensor]:
    """``[C, L, K+1]`` padded edges and cdf of every component's continuous factors."""
    c, l_ = ids.shape[1], ids.shape[0]
    if c == 0:
        return torch.zeros(0, l_, 2, dtype=dtype), torch.zeros(0, l_, 2, dtype=dtype)
    unique, inverse = np.unique(ids, return_inverse=True)
    rows_e, rows_p = [], []
    for leaf_id in unique.tolist():
        leaf = leaves[leaf_id]
        if isinstance(leaf, DiracLeaf):  # a point mass: one zero-width cell holding all mass
            rows_e.append(leaf.value.to(dtype).expand(2))
            rows_p.append(torch.ones(1, dtype=dtype))
        else:
            assert isinstance(leaf, IntervalLeaf)
            rows_e.append(leaf.edges.to(dtype))
            rows_p.append(leaf.probs.to(dtype))
    edges = _pad_repeat_last(rows_e)
    cumulative = _pad_repeat_last(rows_p, pad=0.0).cumsum(1)  # row by row, as each leaf's own cumsum
    total = cumulative.gather(1, torch.tensor([[p.numel() - 1] for p in rows_p]))
    cdf = torch.cat([torch.zeros(len(rows_p), 1, dtype=dtype), cumulative / total], 1)  # exactly 1 at the end
    index = torch.from_numpy(inverse.reshape(l_, c).T.copy())
    return edges[index], cdf[index]


def _pad_repeat_last(rows: list[Tensor], pad: float | None = None) -> Tensor:
    """``[R, W]``: the 1-D ``rows`` padded to the longest, with each row's last value (or ``pad``)."""
    lengths = torch.tensor([r.numel() for r in rows])
    flat = torch.cat(rows)
    last = lengths.cumsum(0) - 1
    fill = flat[last] if pad is None else torch.full((len(rows),), pad, dtype=flat.dtype)
    out = fill.unsqueeze(1).repeat(1, int(lengths.max()))
    row = torch.repeat_interleave(torch.arange(len(rows)), lengths)
    out[row, torch.arange(flat.numel()) - (last + 1 - lengths)[row]] = flat
    return out


def _symbolic_probs(leaves: list[Leaf], ids: np.ndarray, variables: list[Symbolic], dtype: torch.dtype) -> Tensor:
    l_ = ids.shape[0]
    width = max([v.size for v in variables], default=1)
    probs = torch.zeros(len(variables), l_, width, dtype=dtype)
    for s, var in enumerate(variables):
        unique, inverse = np.unique(ids[:, s], return_inverse=True)
        rows = torch.stack([_categorical(leaves[i]).probs.to(dtype) for i in unique.tolist()])
        probs[s, :, : var.size] = rows[torch.from_numpy(inverse.reshape(-1))]
    return probs


def _categorical(leaf: Leaf) -> CategoricalLeaf:
    assert isinstance(leaf, CategoricalLeaf)
    return leaf


def _points(leaves: list[Leaf], ids: np.ndarray, dtype: torch.dtype) -> tuple[Tensor, Tensor]:
    """Columns whose every factor is the same point mass become table-level point columns."""
    c = ids.shape[1]
    point = torch.zeros(c, dtype=torch.bool)
    value = torch.zeros(c, dtype=dtype)
    for col in range(c):
        factors = {leaves[i] for i in np.unique(ids[:, col]).tolist()}
        values = {float(f.value) for f in factors if isinstance(f, DiracLeaf)}
        if len(values) == 1 and all(isinstance(f, DiracLeaf) for f in factors):
            point[col], value[col] = True, values.pop()
    return point, value
