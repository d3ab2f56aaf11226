"""Routing: for tree-shaped deterministic circuits (every JPT), the path of a point down the split sums,
so a point query evaluates one component per row instead of all L of them.

The tree is stored as flat arrays and walked level by level with batched gathers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import torch
from torch import Tensor

from ..errors import InvalidParameterError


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
    def from_state(cls, arrays: dict[str, Tensor], sizes: dict[str, int], num_components: int,
                   symbolic_columns: Sequence[bool]) -> RoutingTree:
        """The tree saved by :meth:`state`, checked by :meth:`check` (``symbolic_columns[d]``: whether column
        d is symbolic).

        Raises:
            InvalidParameterError: arrays that are not a routing tree over these columns, naming the array.
        """
        tree = cls.__new__(cls)
        for name in cls.ARRAYS:
            array = arrays[name]
            if not isinstance(array, Tensor) or array.is_complex() or (
                    array.is_floating_point() != (name == "thresholds")):
                kind = "floating" if name == "thresholds" else "integer or bool"
                raise InvalidParameterError(f"routing.{name} must be an {kind} tensor, got "
                                            f"{getattr(array, 'dtype', type(array).__name__)}")
            setattr(tree, name, array)
        tree.column, tree.lut, tree.child = tree.column.long(), tree.lut.long(), tree.child.long()
        tree.symbolic, tree.thresholds = tree.symbolic.bool(), tree.thresholds.to(torch.float64)
        for name in ("num_splits", "depth", "root"):
            if isinstance(sizes[name], bool) or not isinstance(sizes[name], int):
                raise InvalidParameterError(f"routing {name} must be an int, got {sizes[name]!r}")
        tree.num_splits, tree.depth, tree.root = sizes["num_splits"], sizes["depth"], sizes["root"]
        tree.check(symbolic_columns, num_components)
        return tree

    def check(self, symbolic_columns: Sequence[bool], num_components: int) -> None:
        """Checks that the arrays are a routing tree over columns whose kinds are ``symbolic_columns`` and
        ``num_components`` terminals: shapes; split columns in range and of the kind the split says; sorted
        thresholds, no NaN; lut entries that name a child slot; every split's children numbered after it, every
        node but the root (node 0) the child of exactly one split, terminals that route to themselves; and
        ``depth`` the tree's depth. (That each component lies in the region routed to it is a property of the
        table: :meth:`LeafTable.validate` checks it with :meth:`regions`.)

        Raises:
            InvalidParameterError: naming the array at fault.
        """
        n, nodes = self.num_splits, self.num_splits + num_components
        width = self.child.shape[1] if self.child.dim() == 2 else 0
        shapes_ok = (self.column.shape == self.symbolic.shape == (nodes,) and self.child.dim() == 2
                     and self.child.shape[0] == nodes and width >= 1 and self.lut.dim() == 2
                     and self.lut.shape[0] == nodes and self.lut.shape[1] >= 1
                     and self.thresholds.shape == (nodes, max(width - 1, 1)))
        if not shapes_ok or n < 1:
            raise InvalidParameterError(
                f"routing arrays (column {tuple(self.column.shape)}, symbolic {tuple(self.symbolic.shape)}, "
                f"thresholds {tuple(self.thresholds.shape)}, lut {tuple(self.lut.shape)}, child "
                f"{tuple(self.child.shape)}) do not describe {n} splits over {num_components} components")
        if self.root != 0:
            raise InvalidParameterError(f"routing root must be node 0 (splits are numbered from it), got {self.root}")
        column, thresholds = self.column[:n], self.thresholds[:n]
        if bool(((column < 0) | (column >= len(symbolic_columns))).any()):
            raise InvalidParameterError(f"routing.column names columns outside 0..{len(symbolic_columns) - 1}")
        kinds = torch.tensor(list(symbolic_columns), dtype=torch.bool)
        if not torch.equal(kinds[column], self.symbolic[:n]):
            raise InvalidParameterError("routing.symbolic disagrees with the kinds of the columns the splits test")
        padded = torch.cat([thresholds, torch.full((n, 1), math.inf, dtype=thresholds.dtype)], 1)
        if bool(torch.isnan(thresholds).any()) or bool((thresholds == -math.inf).any()) \
                or bool((padded[:, 1:] < padded[:, :-1]).any()):
            raise InvalidParameterError("routing.thresholds must be sorted, finite ones first, no NaN")
        if bool(((self.lut < 0) | (self.lut >= width)).any()):
            raise InvalidParameterError(f"routing.lut names child slots outside 0..{width - 1}")
        terminals = torch.arange(n, nodes).unsqueeze(1)
        if not bool((self.child[n:] == terminals).all()):
            raise InvalidParameterError("routing.child: a terminal does not route to itself")
        used = self.used_slots()
        parent = torch.arange(n).unsqueeze(1).expand(n, width)
        targets = self.child[:n][used]
        if bool(((targets <= parent[used]) | (targets >= nodes)).any()):
            raise InvalidParameterError("routing.child: a split's child is not a node numbered after it")
        indegree = torch.bincount(targets, minlength=nodes)
        if int(indegree[0]) != 0 or not bool((indegree[1:] == 1).all()):
            raise InvalidParameterError("routing.child: the splits do not form a tree (a node is reached twice "
                                        "or never)")
        depth, frontier = 0, torch.tensor([0])
        while True:  # levels of a tree: each step goes to higher node numbers, so this ends
            frontier = frontier[frontier < n]
            if not frontier.numel():
                break
            frontier = self.child[frontier][used[frontier]]
            depth += 1
        if self.depth != depth:
            raise InvalidParameterError(f"routing depth is {self.depth}, the tree's is {depth}")

    def used_slots(self) -> Tensor:
        """``[splits, width]`` bool: the child slots a split routes some value to (a continuous split's first
        ``finite thresholds + 1`` slots, a symbolic split's slots named in its lut)."""
        n, width = self.num_splits, self.child.shape[1]
        slots = torch.arange(width)
        finite = torch.isfinite(self.thresholds[:n]).long().cumprod(1).sum(1)  # leading finite thresholds
        continuous = slots <= finite.unsqueeze(1)
        symbolic = (self.lut[:n].unsqueeze(-1) == slots).any(1)
        return torch.where(self.symbolic[:n].unsqueeze(1), symbolic, continuous)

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
        it. A component no row reaches gets an empty box. Computed one tree level at a time (a tree checked by
        :meth:`check`)."""
        n, num_components, k = self.num_splits, self.child.shape[0] - self.num_splits, self.lut.shape[1]
        low = torch.full((num_components, num_columns), math.inf, dtype=torch.float64)  # unreachable: empty
        high = torch.full((num_components, num_columns), -math.inf, dtype=torch.float64)
        codes = torch.zeros(num_components, num_columns, k, dtype=torch.bool)
        used = self.used_slots()
        node = torch.tensor([self.root])
        lo = torch.full((1, num_columns), -math.inf, dtype=torch.float64)
        hi = torch.full((1, num_columns), math.inf, dtype=torch.float64)
        allowed = torch.ones(1, num_columns, k, dtype=torch.bool)
        for _ in range(self.child.shape[0] + 1):  # a tree has fewer levels than nodes
            terminal = node >= n
            component = node[terminal] - n
            low[component], high[component], codes[component] = lo[terminal], hi[terminal], allowed[terminal]
            node, lo, hi, allowed = node[~terminal], lo[~terminal], hi[~terminal], allowed[~terminal]
            if not node.numel():
                break
            parent, slot = torch.nonzero(used[node], as_tuple=True)
            split = node[parent]
            d = self.column[split]
            rows = torch.arange(parent.numel())
            lo, hi, allowed = lo[parent].clone(), hi[parent].clone(), allowed[parent].clone()
            cuts = torch.cat([torch.full((split.numel(), 1), -math.inf, dtype=torch.float64), self.thresholds[split],
                              torch.full((split.numel(), 1), math.inf, dtype=torch.float64)], 1)
            continuous = ~self.symbolic[split]
            lo[rows, d] = torch.where(continuous, torch.maximum(lo[rows, d], cuts[rows, slot]), lo[rows, d])
            hi[rows, d] = torch.where(continuous, torch.minimum(hi[rows, d], cuts[rows, slot + 1]), hi[rows, d])
            routed = self.lut[split] == slot.unsqueeze(1)  # [rows, K]: the codes a symbolic split sends here
            allowed[rows, d] = torch.where(continuous.unsqueeze(1), allowed[rows, d], allowed[rows, d] & routed)
            node = self.child[split, slot]
        return low, high, codes
