"""Layered evaluation of any smooth, decomposable circuit, for DAGs whose expansion into a leaf table would
exceed ``compile.MAX_COMPONENTS`` (products of sums multiply their component counts).

The units are numbered children first and grouped into layers by depth; a layer's products are one
``index_add`` of their children's log values, its sums one weighted log-sum-exp (a ``scatter_reduce`` max,
an ``index_add`` of the shifted exponentials). The leaves of a variable are evaluated together: interval
leaves through the same :class:`~torch_causal_pc.table.CellTable` the leaf tables use, categorical leaves
by a gather or a matrix product. Point and event queries (``log_likelihood`` with a mask, ``log_probability``
of unions of boxes) are exact, in ``O(rows x edges)`` per query.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from .events import Event
from .table import CellTable
from .units import CategoricalLeaf, DiracLeaf, IntervalLeaf, Leaf, ProductUnit, SumUnit, Unit
from .units.base import version_sources

DTYPE = torch.float64
MAX_VALUES = 1 << 23  # rows x units held at once (64 MiB of float64): larger batches go in chunks


class LayeredCircuit:
    """The layers of a unit DAG (see the module docstring)."""

    def __init__(self, root: Unit, error: Exception | None = None) -> None:
        """``error``: why ``root`` has no leaf table (raised by the queries that need one)."""
        from .compile import _all_units, _continuous_cells

        self.error = error
        self.variables = root.scope
        self.source_buffers = version_sources(_all_units(root))
        units = _children_first(root)
        number = {id(u): i for i, u in enumerate(units)}
        self.num_nodes, self.root = len(units), number[id(root)]
        column = {v.name: d for d, v in enumerate(self.variables)}
        leaves = [(i, u) for i, u in enumerate(units) if isinstance(u, Leaf)]
        self.cells: dict[int, tuple[Tensor, CellTable]] = {}
        self.points: dict[int, tuple[Tensor, Tensor]] = {}
        self.categorical: dict[int, tuple[Tensor, Tensor]] = {}
        for d in range(len(self.variables)):
            mine = [(i, u) for i, u in leaves if column[u.variable.name] == d]
            nodes = {kind: torch.tensor([i for i, u in mine if isinstance(u, kind)], dtype=torch.long)
                     for kind in (IntervalLeaf, DiracLeaf, CategoricalLeaf)}
            if nodes[IntervalLeaf].numel():
                interval = [u for _, u in mine if isinstance(u, IntervalLeaf)]
                ids = np.arange(len(interval)).reshape(-1, 1)
                edges, cdf = _continuous_cells(interval, ids, DTYPE)
                self.cells[d] = (nodes[IntervalLeaf], CellTable(edges, cdf))
            if nodes[DiracLeaf].numel():
                values = torch.stack([u.value.to(DTYPE) for _, u in mine if isinstance(u, DiracLeaf)])
                self.points[d] = (nodes[DiracLeaf], values)
            if nodes[CategoricalLeaf].numel():
                probs = torch.stack([u.probs.to(DTYPE) for _, u in mine if isinstance(u, CategoricalLeaf)])
                self.categorical[d] = (nodes[CategoricalLeaf], probs)
        self.layers = _layers(units, number)

    # -- queries ----------------------------------------------------------------------------------------
    def log_likelihood_checked(self, x: Tensor, mask: Tensor) -> Tensor:
        """``[N]`` log density at validated float64 rows ``x [N, D]``; ``mask [N, D]`` marginalises."""
        step = max(1, MAX_VALUES // self.num_nodes)
        if x.shape[0] > step:
            return torch.cat([self.log_likelihood_checked(x[i : i + step], mask[i : i + step])
                              for i in range(0, x.shape[0], step)])
        values = torch.zeros(x.shape[0], self.num_nodes, dtype=DTYPE)
        for d, (nodes, cells) in self.cells.items():
            n, k = x.shape[0], nodes.numel()
            leaf = torch.arange(k).repeat(n)
            log_density = cells.log_density(torch.zeros_like(leaf), leaf, x[:, d].repeat_interleave(k))
            values[:, nodes] = log_density.reshape(n, k).masked_fill(mask[:, d, None], 0.0)
        for d, (nodes, points) in self.points.items():
            hit = torch.where(x[:, d, None] == points, 0.0, -math.inf).to(DTYPE)
            values[:, nodes] = hit.masked_fill(mask[:, d, None], 0.0)
        for d, (nodes, probs) in self.categorical.items():
            codes = x[:, d].masked_fill(mask[:, d], 0.0).long()
            values[:, nodes] = probs.T.log()[codes].masked_fill(mask[:, d, None], 0.0)
        return self._propagate(values)

    def log_probability_of(self, event: Event) -> Tensor:
        """``[E]`` log P(event) for a batch of unions of disjoint boxes."""
        step = max(1, MAX_VALUES // (self.num_nodes * event.num_boxes))
        if event.num_events > step:
            return torch.cat([self.log_probability_of(event[i : i + step])
                              for i in range(0, event.num_events, step)])
        low = event.low.reshape(-1, len(self.variables))
        high = event.high.reshape(-1, len(self.variables))
        values = torch.zeros(low.shape[0], self.num_nodes, dtype=DTYPE)
        for d, (nodes, cells) in self.cells.items():
            r, k = low.shape[0], nodes.numel()
            leaf = torch.arange(k).repeat(r)
            column = torch.zeros_like(leaf)
            above = cells.cdf_at(column, leaf, high[:, d].repeat_interleave(k))
            below = cells.cdf_at(column, leaf, low[:, d].repeat_interleave(k))
            values[:, nodes] = (above - below).clamp(0, 1).reshape(r, k).log()
        for d, (nodes, points) in self.points.items():
            inside = (low[:, d, None] <= points) & (points < high[:, d, None])
            values[:, nodes] = torch.where(inside, 0.0, -math.inf).to(DTYPE)
        for d, (nodes, probs) in self.categorical.items():
            members = event.members[d].reshape(low.shape[0], -1).to(DTYPE)
            values[:, nodes] = (members @ probs.T).clamp(0, 1).log()
        per_box = self._propagate(values).reshape(event.active.shape)
        return torch.logsumexp(torch.where(event.active, per_box, -math.inf), 1)

    def _propagate(self, values: Tensor) -> Tensor:
        """Fills the inner units' log values ``[N, nodes]`` layer by layer; returns the root's ``[N]``."""
        n = values.shape[0]
        for products, sums in self.layers:
            if products is not None:
                parents, local, children = products
                total = torch.zeros(n, parents.numel(), dtype=DTYPE).index_add_(1, local, values[:, children])
                values[:, parents] = total
            if sums is not None:
                parents, local, children, log_weights = sums
                terms = values[:, children] + log_weights
                top = torch.full((n, parents.numel()), -math.inf, dtype=DTYPE).scatter_reduce(
                    1, local.expand(n, -1), terms, "amax")
                shift = torch.where(torch.isfinite(top), top, 0.0)
                total = torch.zeros_like(top).index_add_(1, local, (terms - shift[:, local]).exp())
                values[:, parents] = total.log() + shift
        return values[:, self.root]


def _children_first(root: Unit) -> list[Unit]:
    """Every unit once, each after all of its children (iterative post-order)."""
    order: list[Unit] = []
    seen: set[int] = set()
    stack: list[tuple[Unit, bool]] = [(root, False)]
    while stack:
        unit, expanded = stack.pop()
        if id(unit) in seen:
            continue
        if expanded or isinstance(unit, Leaf):
            seen.add(id(unit))
            order.append(unit)
            continue
        stack.append((unit, True))
        stack.extend((child, False) for child in reversed(list(unit.children_units)) if id(child) not in seen)
    return order


def _layers(units: list[Unit], number: dict[int, int]) -> list[tuple]:
    """Per depth (leaves are depth 0): ``(products, sums)``, each None or the parents' node ids, each edge's
    parent position among them, the edges' child ids (and, for sums, the log weights)."""
    depth = [0] * len(units)
    for i, unit in enumerate(units):
        if not isinstance(unit, Leaf):
            depth[i] = 1 + max(depth[number[id(c)]] for c in unit.children_units)
    layers = []
    for level in range(1, max(depth, default=0) + 1):
        members = [i for i, d in enumerate(depth) if d == level]
        layers.append((_edges(units, number, [i for i in members if isinstance(units[i], ProductUnit)], False),
                       _edges(units, number, [i for i in members if isinstance(units[i], SumUnit)], True)))
    return layers


def _edges(units: list[Unit], number: dict[int, int], parents: list[int], weighted: bool):
    if not parents:
        return None
    local, children, log_weights = [], [], []
    for position, i in enumerate(parents):
        kids = [number[id(c)] for c in units[i].children_units]
        local += [position] * len(kids)
        children += kids
        if weighted:
            log_weights.append(units[i].weights.to(DTYPE).log())
    edges = (torch.tensor(parents), torch.tensor(local), torch.tensor(children))
    return (*edges, torch.cat(log_weights)) if weighted else edges
