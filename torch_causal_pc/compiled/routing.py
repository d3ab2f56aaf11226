"""Routing: for tree-shaped deterministic circuits (every JPT), the path of a point down the split sums,
so a point query evaluates one component per row instead of all L of them.

The tree is stored as flat arrays and walked level by level with batched gathers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import torch
from torch import Tensor


@dataclass
class RouteNode:
    """A split sum during construction: its column, child lower bounds (continuous) or code -> child maps
    (symbolic), and children (RouteNode or a component index)."""

    column: int
    symbolic: bool
    lows: list[float]
    codes: list[list[int]]
    children: list[RouteNode | int]


class RoutingTree:
    """Flat arrays of the split tree. Nodes ``0..N-1`` are splits; ``N + l`` is the terminal of component l,
    stored as a node that routes to itself, so a walk needs no test for having arrived."""

    def __init__(self, root: RouteNode | int, num_codes: int) -> None:
        nodes: list[RouteNode] = []
        self._number(root, nodes)
        n = len(nodes)
        width = max((len(node.children) for node in nodes), default=1)
        self.num_splits = n
        self.column = torch.zeros(max(n, 1), dtype=torch.long)
        self.symbolic = torch.zeros(max(n, 1), dtype=torch.bool)
        self.thresholds = torch.full((max(n, 1), max(width - 1, 1)), math.inf, dtype=torch.float64)
        self.lut = torch.zeros(max(n, 1), max(num_codes, 1), dtype=torch.long)
        self.child = torch.zeros(max(n, 1), width, dtype=torch.long)
        self.depth = self._fill(root, nodes)
        self.root = self._id(root, nodes)
        self._absorb_terminals(int(self.child.max()) - n + 1)

    def _absorb_terminals(self, num_components: int) -> None:
        n, width = self.num_splits, self.child.shape[1]
        terminals = torch.arange(n, n + num_components)
        self.column = torch.cat([self.column, torch.zeros(num_components, dtype=torch.long)])
        self.symbolic = torch.cat([self.symbolic, torch.zeros(num_components, dtype=torch.bool)])
        self.thresholds = torch.cat([self.thresholds, torch.full((num_components, self.thresholds.shape[1]), math.inf,
                                                                 dtype=torch.float64)])
        self.lut = torch.cat([self.lut, torch.zeros(num_components, self.lut.shape[1], dtype=torch.long)])
        self.child = torch.cat([self.child, terminals.unsqueeze(1).expand(-1, width)])

    def _number(self, root: RouteNode | int, nodes: list[RouteNode]) -> None:
        """Appends the splits below ``root`` in depth-first preorder (iteratively: trees may be deep)."""
        stack = [root]
        while stack:
            node = stack.pop()
            if isinstance(node, RouteNode):
                nodes.append(node)
                stack.extend(reversed(node.children))

    def _id(self, node: RouteNode | int, nodes: list[RouteNode]) -> int:
        if isinstance(node, RouteNode):
            return next(i for i, other in enumerate(nodes) if other is node)
        return len(nodes) + node

    def _fill(self, root: RouteNode | int, nodes: list[RouteNode]) -> int:
        ids = {id(node): i for i, node in enumerate(nodes)}
        depth = 0
        stack = [(root, 0)]
        while stack:
            node, level = stack.pop()
            if not isinstance(node, RouteNode):
                depth = max(depth, level)
                continue
            i = ids[id(node)]
            self.column[i], self.symbolic[i] = node.column, node.symbolic
            for k, child in enumerate(node.children):
                self.child[i, k] = ids[id(child)] if isinstance(child, RouteNode) else len(nodes) + child
                stack.append((child, level + 1))
            if node.symbolic:
                for k, codes in enumerate(node.codes):
                    self.lut[i, codes] = k
            else:
                self.thresholds[i, : len(node.lows) - 1] = torch.tensor(node.lows[1:], dtype=torch.float64)
        return depth

    ARRAYS = ("column", "symbolic", "thresholds", "lut", "child")

    def state(self) -> tuple[dict[str, Tensor], dict[str, int]]:
        """The flat arrays and the sizes that :meth:`from_state` rebuilds the tree from (for saving)."""
        return ({name: getattr(self, name) for name in self.ARRAYS},
                {"num_splits": self.num_splits, "depth": self.depth, "root": self.root})

    @classmethod
    def from_state(cls, arrays: dict[str, Tensor], sizes: dict[str, int], num_components: int) -> RoutingTree:
        """The tree saved by :meth:`state`, checked for consistency (ValueError otherwise)."""
        tree = cls.__new__(cls)
        for name in cls.ARRAYS:
            setattr(tree, name, arrays[name])
        tree.column, tree.lut, tree.child = tree.column.long(), tree.lut.long(), tree.child.long()
        tree.symbolic, tree.thresholds = tree.symbolic.bool(), tree.thresholds.to(torch.float64)
        tree.num_splits, tree.depth, tree.root = int(sizes["num_splits"]), int(sizes["depth"]), int(sizes["root"])
        nodes = tree.num_splits + num_components
        shapes_ok = (tree.column.shape == tree.symbolic.shape == (nodes,) and tree.thresholds.shape[0] == nodes
                     and tree.lut.shape[0] == nodes and tree.child.shape[0] == nodes)
        if not shapes_ok or not 0 <= tree.root < nodes or not 0 <= tree.depth <= nodes:
            raise ValueError("routing arrays do not match the table's components")
        if int(tree.child.min()) < 0 or int(tree.child.max()) >= nodes or int(tree.lut.min()) < 0 \
                or int(tree.lut.max()) >= tree.child.shape[1]:
            raise ValueError("routing arrays point outside the tree")
        return tree

    @cached_property
    def columns(self) -> list[int]:
        """The columns some split tests, sorted."""
        return sorted(set(self.column[: self.num_splits].tolist()))

    def lookup(self, x: Tensor) -> Tensor:
        """``[B]`` the one component whose support can hold each row of ``x [B, D]``."""
        rows, d = x.shape
        flat_x, offsets = x.contiguous().reshape(-1), torch.arange(rows) * d
        width, codes_per_node = self.child.shape[1], self.lut.shape[1]
        child, lut = self.child.reshape(-1), self.lut.reshape(-1)
        binary, any_symbolic = width == 2, bool(self.symbolic.any())
        current = torch.full((rows,), self.root, dtype=torch.long)
        for _ in range(self.depth):
            value = flat_x.take(offsets + self.column.index_select(0, current))
            thresholds = self.thresholds.index_select(0, current)
            position = (value >= thresholds[:, 0]).long() if binary else (value.unsqueeze(1) >= thresholds).sum(1)
            if any_symbolic:
                codes = value.long().clamp(0, codes_per_node - 1)
                by_code = lut.take(current * codes_per_node + codes)
                position = torch.where(self.symbolic.index_select(0, current), by_code, position)
            current = child.take(current * width + position)
        return current - self.num_splits

    def thresholds_of(self, column: int) -> Tensor:
        """The finite split thresholds on continuous ``column``, unsorted."""
        splits = torch.nonzero((self.column[: self.num_splits] == column) & ~self.symbolic[: self.num_splits])
        values = self.thresholds[splits.flatten()].flatten()
        return values[torch.isfinite(values)]

    def regions(self, num_columns: int) -> tuple[Tensor, Tensor, Tensor]:
        """Each component's routing box: ``low, high [L, D]`` (continuous columns, ``[low, high)``) and
        ``codes [L, D, K]`` (symbolic columns: the codes routed there), exactly the rows :meth:`lookup` sends to
        it. A component no row reaches gets an empty box."""
        num_components, width = self.child.shape[0] - self.num_splits, self.lut.shape[1]
        low = [[math.inf] * num_columns for _ in range(num_components)]  # unreachable: empty
        high = [[-math.inf] * num_columns for _ in range(num_components)]
        allowed_bits = [[0] * num_columns for _ in range(num_components)]  # bit v: code v routed here
        column, symbolic = self.column.tolist(), self.symbolic.tolist()
        thresholds, children, lut = self.thresholds.tolist(), self.child.tolist(), self.lut.tolist()
        everything = (1 << width) - 1
        stack = [(self.root, [-math.inf] * num_columns, [math.inf] * num_columns, [everything] * num_columns)]
        while stack:
            node, lo, hi, allowed = stack.pop()
            if node >= self.num_splits:
                component = node - self.num_splits
                low[component], high[component], allowed_bits[component] = lo, hi, allowed
                continue
            d = column[node]
            if symbolic[node]:
                for position in sorted(set(lut[node])):
                    routed = sum(1 << v for v, p in enumerate(lut[node]) if p == position)
                    stack.append((children[node][position], lo, hi,
                                  [bits & routed if c == d else bits for c, bits in enumerate(allowed)]))
                continue
            cuts = [-math.inf, *thresholds[node], math.inf]
            for k, child in enumerate(children[node]):
                if cuts[k] == math.inf:  # padding of a node with fewer children than the widest
                    break
                child_lo, child_hi = list(lo), list(hi)
                child_lo[d], child_hi[d] = max(lo[d], cuts[k]), min(hi[d], cuts[k + 1])
                stack.append((child, child_lo, child_hi, allowed))
        codes = (torch.tensor(allowed_bits).reshape(num_components, num_columns, 1) >> torch.arange(width)) & 1
        return (torch.tensor(low, dtype=torch.float64).reshape(num_components, num_columns),
                torch.tensor(high, dtype=torch.float64).reshape(num_components, num_columns), codes.bool())
