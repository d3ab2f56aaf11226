"""Compilation of a unit DAG into its leaf table.

Sums concatenate their children's components, products take the cross product, so the table is exact for
any smooth, decomposable circuit. The expansion is counted before anything is allocated and refused past
``MAX_COMPONENTS`` components (sums count their children's components, shared children as often as they are
used: 80 sums with children ``[prev, prev]`` expand to 2^80) or ``MAX_EXPANSION_ENTRIES`` entries held by all
sub-circuits together; such circuits are evaluated layer by layer instead (:mod:`.layered`). The parameters
are checked as they are read (:mod:`.parameters`). A sum whose children have pairwise disjoint supports on a
variable makes that variable a partition variable (a JPT's split variables), which gives the table its
partition index.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ..compiled.cells import CellTable, stack_factors
from ..compiled.forms import Categorical, LeafForm, Point
from ..compiled.routing import RouteNode, RoutingTree
from ..core.variables import Symbolic
from ..errors import ExpansionTooLargeError, MixedPointMassError
from ..table import LeafTable
from .nodes import LeafNode, Node, NodeKind, ProductNode, SumNode, children_first, run_recursion, version_sources
from .parameters import checked_parameters

MAX_COMPONENTS = 1_000_000
MAX_EXPANSION_ENTRIES = 1 << 26  # components x columns held by the expansions of all sub-circuits (~24 bytes each)


def check_expansion(root: Node) -> list[Node]:
    """The nodes below ``root``, children first, after counting the expansion without building it.

    Raises:
        ExpansionTooLargeError: the root expands to more than ``MAX_COMPONENTS`` components, or the
            expansions of all sub-circuits together would hold more than ``MAX_EXPANSION_ENTRIES`` entries.
    """
    order = children_first(root)
    cap = MAX_COMPONENTS + 1  # counts saturate here: 2^80 is never computed
    width = max(len(root.scope), 1)
    count: dict[int, int] = {}
    total = 0  # components over all nodes
    leaf, add = NodeKind.LEAF, NodeKind.SUM
    for node in order:
        kind = node.node_kind
        if kind is leaf:
            n = 1
        elif kind is add:
            n = sum([count[id(c)] for c in node.children_units])  # type: ignore[attr-defined]
        else:
            n = 1
            for child in node.children_units:  # type: ignore[attr-defined]
                n *= count[id(child)]
                if n > cap:
                    n = cap
        if n > cap:
            n = cap
        count[id(node)] = n
        total += n
    entries = total * width
    if count[id(root)] > MAX_COMPONENTS or entries > MAX_EXPANSION_ENTRIES:
        size = (f"more than {MAX_COMPONENTS} product components" if count[id(root)] > MAX_COMPONENTS
                else f"{entries} entries (components x {width} columns) over its sub-circuits, more than "
                     f"{MAX_EXPANSION_ENTRIES}")
        raise ExpansionTooLargeError(
            f"the circuit expands to {size} (counted before expanding): log_likelihood and probability are "
            "evaluated layer by layer; conditional, marginal, mode, sample and moments need a smaller expansion"
        )
    return order


@dataclass
class _Components:
    """Components of a sub-circuit: log weights ``[n]``, leaf ids ``[n, D]`` (-1 outside the scope), and
    per column the support hull ``[n, D, 2]`` of the sub-circuit's factors."""

    log_weights: Tensor
    leaf_ids: np.ndarray
    hull: np.ndarray


class _Expander:
    def __init__(self, root: Node, lowered: dict[int, LeafForm]) -> None:
        self.columns = {v.name: d for d, v in enumerate(root.scope)}
        self.lowered = lowered  # id(leaf) -> its (checked) lowered form
        self.forms: list[LeafForm] = []  # per leaf id, the leaf's lowered form
        self.partition: set[int] = set()
        self.splits: dict[int, tuple[int, np.ndarray]] = {}  # id(sum) -> (split column, child hulls [K, 2])
        self.memo: dict[int, _Components] = {}
        self.free_hull = np.tile(np.array([-math.inf, math.inf]), (1, len(self.columns), 1))  # [1, D, 2]
        self.positive: dict[int, np.ndarray] = {}  # leaf id -> codes of positive mass (categorical leaves)

    def expand_all(self, order: list[Node]) -> _Components:
        """Expands every node of ``order`` (children first); returns the last one's (the root's) components."""
        for unit in order:
            kind = unit.node_kind
            if kind is NodeKind.LEAF:
                result = self._leaf(unit)
            elif kind is NodeKind.SUM:
                result = self._sum(unit)
            else:
                result = self._product(unit)
            self.memo[id(unit)] = result
        return result

    def expand(self, unit: Node) -> _Components:
        return self.memo[id(unit)]

    def _leaf(self, leaf: LeafNode) -> _Components:
        form = self.lowered[id(leaf)]
        ids = np.full((1, len(self.columns)), -1, dtype=np.int64)
        hull = self.free_hull.copy()
        col = self.columns[leaf.variable.name]
        ids[0, col] = len(self.forms)
        hull[0, col] = form.hull()
        self.forms.append(form)
        return _Components(torch.zeros(1, dtype=torch.float64), ids, hull)

    def _sum(self, unit: SumNode) -> _Components:
        parts = [self.expand(c) for c in unit.children_units]
        self._detect_split(unit, parts)
        log_w = torch.cat([p.log_weights + w.log().double() for p, w in zip(parts, unit.weights)])
        return _Components(log_w, np.concatenate([p.leaf_ids for p in parts]), np.concatenate([p.hull for p in parts]))

    def _detect_split(self, unit: SumNode, parts: list[_Components]) -> None:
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
        if not isinstance(self.forms[int(parts[0].leaf_ids[0, col])], Categorical):
            return None
        supports = []
        for part in parts:
            ids = np.unique(part.leaf_ids[:, col]).tolist()
            supports.append(np.unique(np.concatenate([self._positive_codes(i) for i in ids])).tolist())
        return supports

    def _positive_codes(self, leaf_id: int) -> np.ndarray:
        if leaf_id not in self.positive:
            self.positive[leaf_id] = np.flatnonzero(self.forms[leaf_id].positive())
        return self.positive[leaf_id]

    def route(self, unit: Node, offset: int, symbolic: set[int]) -> Generator:
        """The split tree below ``unit`` with its components numbered from ``offset``; None if some part of
        it holds several components that no split separates. A recursive walk: run it with
        :func:`~.nodes.run_recursion`."""
        size = self.memo[id(unit)].log_weights.numel()
        if size == 1:
            return offset
        if id(unit) not in self.splits:
            return None
        col, hulls, child_codes = self.splits[id(unit)]
        children, start = [], offset
        for child in unit.children_units:
            children.append((yield self.route(child, start, symbolic)))
            start += self.memo[id(child)].log_weights.numel()
        if any(c is None for c in children):
            return None
        order = np.argsort(hulls[:, 0], kind="stable")
        codes = [child_codes[k] for k in order] if child_codes is not None else [[] for _ in order]
        return RouteNode(col, col in symbolic, [float(hulls[k, 0]) for k in order], codes, [children[k] for k in order])

    def _product(self, unit: ProductNode) -> _Components:
        parts = [self.expand(child) for child in unit.children_units]
        if all(part.log_weights.numel() == 1 for part in parts):  # a product of single components (a JPT leaf)
            return self._single_product(parts)
        result = parts[0]
        for other in parts[1:]:
            n = result.log_weights.numel() * other.log_weights.numel()  # counted by check_expansion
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


def compile_unit(root: Node) -> LeafTable:
    """The leaf table of the DAG below ``root``.

    Raises:
        ExpansionTooLargeError: the expansion would exceed ``MAX_COMPONENTS`` components (or
            ``MAX_EXPANSION_ENTRIES``), found before anything is expanded.
        InvalidParameterError: a leaf's form or a sum's weights are not a distribution (e.g. edited in place
            since construction), naming the unit.
    """
    nodes = check_expansion(root)
    expander = _Expander(root, checked_parameters(root, nodes))
    comps = expander.expand_all(nodes)
    variables = root.scope
    dtype = _dtype(nodes)
    continuous = [d for d, v in enumerate(variables) if not isinstance(v, Symbolic)]
    symbolic = [d for d, v in enumerate(variables) if isinstance(v, Symbolic)]
    edges, cdf = stack_factors(expander.forms, comps.leaf_ids[:, continuous], dtype)
    probs = _symbolic_probs(expander.forms, comps.leaf_ids[:, symbolic], [variables[d] for d in symbolic], dtype)
    point, point_value = _points(expander.forms, comps.leaf_ids[:, continuous], dtype,
                                 [variables[d].name for d in continuous])
    route = run_recursion(expander.route(root, 0, set(symbolic)))
    codes = max([v.size for v in variables if isinstance(v, Symbolic)], default=1)
    routing = RoutingTree(route, codes) if route is not None and not isinstance(route, int) else None
    l_ = comps.log_weights.numel()
    bounds = torch.tensor([-math.inf, math.inf], dtype=dtype).expand(len(continuous), l_, 2)
    buffers = version_sources(nodes)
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


def _dtype(nodes: list[Node]) -> torch.dtype:
    """float64 if any leaf holds float64 tensors (or none holds any), else the leaves' one dtype."""
    dtypes = {b.dtype for node in nodes if node.node_kind is NodeKind.LEAF
              for b in node._buffers.values() if b is not None}
    return torch.float64 if torch.float64 in dtypes or not dtypes else dtypes.pop()


def _symbolic_probs(forms: list[LeafForm], ids: np.ndarray, variables: list[Symbolic], dtype: torch.dtype) -> Tensor:
    l_ = ids.shape[0]
    width = max([v.size for v in variables], default=1)
    probs = torch.zeros(len(variables), l_, width, dtype=dtype)
    for s, var in enumerate(variables):
        unique, inverse = np.unique(ids[:, s], return_inverse=True)
        rows = torch.stack([_categorical(forms[i], var).probs.to(dtype) for i in unique.tolist()])
        probs[s, :, : var.size] = rows[torch.from_numpy(inverse.reshape(-1))]
    return probs


def _categorical(form: LeafForm, variable: Symbolic) -> Categorical:
    assert isinstance(form, Categorical), f"a leaf over symbolic {variable.name!r} lowers to Categorical, got {form!r}"
    return form


def _points(forms: list[LeafForm], ids: np.ndarray, dtype: torch.dtype,
            names: list[str]) -> tuple[Tensor, Tensor]:
    """Columns whose every factor is the same point mass become table-level point columns.

    Raises:
        MixedPointMassError: a column mixes a point mass with other factors (names the variable); its masses
            and densities have no piecewise-uniform form.
    """
    c = ids.shape[1]
    point = torch.zeros(c, dtype=torch.bool)
    value = torch.zeros(c, dtype=dtype)
    for col in range(c):
        factors = [forms[i] for i in np.unique(ids[:, col]).tolist()]
        values = {float(f.value) for f in factors if isinstance(f, Point)}
        if not values:
            continue
        if len(values) > 1 or not all(isinstance(f, Point) for f in factors):
            raise MixedPointMassError(
                f"{names[col]!r} mixes a point mass with {'other points' if len(values) > 1 else 'a density'}: "
                "the leaf table holds a variable either at one point or as densities, so likelihoods and "
                "probabilities are evaluated layer by layer and the table's queries are refused (use a Symbolic "
                "variable for discrete values)")
        point[col], value[col] = True, values.pop()
    return point, value
