"""Layered evaluation of any smooth, decomposable circuit, for DAGs whose expansion into a leaf table would
exceed ``lowering.compile.MAX_COMPONENTS`` (products of sums multiply their component counts).

The units are numbered children first and grouped into layers by depth; a layer's products are one
``index_add`` of their children's log values, its sums one weighted log-sum-exp (a ``scatter_reduce`` max,
an ``index_add`` of the shifted exponentials). The leaves of a variable are evaluated together, by their
lowered form: cells through the same :class:`~torch_causal_pc.compiled.cells.CellTable` the leaf tables use,
categorical leaves by a gather or a matrix product, point masses by a comparison. Point and event queries
(``log_likelihood`` with a mask, ``log_probability`` of unions of boxes, and both at once for
``conditional_probability``: densities at the evidence, masses of the event elsewhere) are exact, in
``O(rows x boxes x edges)`` per query, in memory linear in the number of units (a DAG of 80 sums with
children ``[prev, prev]``, which expands to 2^80 components, is 81 units here). Parameters are checked as
compilation checks them (:mod:`.parameters`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import torch
from torch import Tensor

from ..compiled.cells import CellTable, stack_factors
from ..compiled.forms import Categorical, Cells, Point
from ..core.events import Event
from .nodes import Node, NodeKind, all_nodes, children_first, version_sources
from .parameters import checked_parameters

DTYPE = torch.float64
MAX_VALUES = 1 << 23  # rows x units held at once (64 MiB of float64): larger batches go in chunks


class LayeredCircuit:
    """The layers of a unit DAG (see the module docstring)."""

    def __init__(self, root: Node, error: Exception | None = None) -> None:
        """``error``: why ``root`` has no leaf table (raised by the queries that need one).

        Raises:
            InvalidParameterError: a leaf form or sum weights that are not a distribution, naming the unit.
        """
        self.error = error
        self.variables = root.scope
        self.source_buffers = version_sources(all_nodes(root))
        units = children_first(root)
        lowered = checked_parameters(root, units)
        number = {id(u): i for i, u in enumerate(units)}
        self.num_nodes, self.root = len(units), number[id(root)]
        column = {v.name: d for d, v in enumerate(self.variables)}
        forms = {kind: [[] for _ in self.variables] for kind in (Cells, Point, Categorical)}  # (node, form) per column
        for i, unit in enumerate(units):
            if unit.node_kind is NodeKind.LEAF:
                form = lowered[id(unit)]
                forms[type(form)][column[unit.variable.name]].append((i, form))
        self.cells: dict[int, tuple[Tensor, CellTable]] = {}
        self.points: dict[int, tuple[Tensor, Tensor]] = {}
        self.categorical: dict[int, tuple[Tensor, Tensor]] = {}
        for d in range(len(self.variables)):
            nodes = {kind: torch.tensor([i for i, _ in forms[kind][d]], dtype=torch.long) for kind in forms}
            if forms[Cells][d]:
                ids = np.arange(len(forms[Cells][d])).reshape(-1, 1)
                edges, cdf = stack_factors([form for _, form in forms[Cells][d]], ids, DTYPE)
                self.cells[d] = (nodes[Cells], CellTable(edges, cdf))
            if forms[Point][d]:
                self.points[d] = (nodes[Point], torch.stack([form.value.to(DTYPE) for _, form in forms[Point][d]]))
            if forms[Categorical][d]:
                probs = torch.stack([form.probs.to(DTYPE) for _, form in forms[Categorical][d]])
                self.categorical[d] = (nodes[Categorical], probs)
        self.layers = _layers(units, number)

    # -- queries ----------------------------------------------------------------------------------------
    def log_likelihood_checked(self, x: Tensor, mask: Tensor) -> Tensor:
        """``[N]`` log density at validated float64 rows ``x [N, D]``; ``mask [N, D]`` marginalises."""
        return self.log_joint_checked(x, ~mask)

    def log_probability_of(self, event: Event) -> Tensor:
        """``[E]`` log P(event) for a batch of unions of disjoint boxes."""
        return self.log_joint_checked(None, None, event)

    def log_joint_checked(self, x: Tensor | None, observed: Tensor | None, event: Event | None = None) -> Tensor:
        """``[N]`` log of (density of the ``observed [N, D]`` entries of rows ``x [N, D]``) x (probability of
        ``event`` on the other entries); with ``x`` None, ``[E]`` log P(event). ``event`` holds one event or
        one per row, restricting unobserved entries only (validated by the caller)."""
        boxes = 1 if event is None else event.num_boxes
        n = event.num_events if x is None else x.shape[0]
        step = max(1, MAX_VALUES // (self.num_nodes * boxes))
        if n > step:
            def part(i: int) -> Event | None:
                return None if event is None else event if event.num_events == 1 else event[i : i + step]
            return torch.cat([
                self.log_joint_checked(None if x is None else x[i : i + step],
                                       None if x is None else observed[i : i + step], part(i))
                for i in range(0, n, step)
            ])
        if x is not None:  # one row per (row, box)
            x, observed = x.repeat_interleave(boxes, 0), observed.repeat_interleave(boxes, 0)
        values = self._leaf_values(x, observed, None if event is None else _per_row(event, n))
        per_box = self._propagate(values).reshape(n, boxes)
        if event is None:
            return per_box[:, 0]
        return torch.logsumexp(torch.where(event.active, per_box, -math.inf), 1)

    def _leaf_values(self, x: Tensor | None, observed: Tensor | None,
                     box: tuple[Tensor, Tensor, dict[int, Tensor]] | None) -> Tensor:
        """``[R, nodes]`` with every leaf's log value filled in: its log density at an observed entry of ``x
        [R, D]``, else its log mass in ``box`` (``low, high [R, D]`` and symbolic ``members``; the whole
        domain, log 1 = 0, where there is no box)."""
        rows = x.shape[0] if x is not None else box[0].shape[0]
        values = torch.zeros(rows, self.num_nodes, dtype=DTYPE)
        if x is not None:
            for nodes, d, density in self._log_densities(x, observed):
                values[:, nodes] = density.masked_fill(~observed[:, d, None], 0.0)
        if box is not None:
            for nodes, d, mass in self._log_masses(*box):
                values[:, nodes] = mass if x is None else torch.where(observed[:, d, None], values[:, nodes], mass)
        return values

    def _log_densities(self, x: Tensor, observed: Tensor) -> Iterator[tuple[Tensor, int, Tensor]]:
        """Per variable and kind of leaf: its leaves' node ids ``[k]``, the column, and their log densities
        ``[R, k]`` at ``x [R, D]`` (any value where an entry is not ``observed``)."""
        rows = x.shape[0]
        for d, (nodes, cells) in self.cells.items():
            k = nodes.numel()
            leaf = torch.arange(k).repeat(rows)
            density = cells.log_density(torch.zeros_like(leaf), leaf, x[:, d].repeat_interleave(k))
            yield nodes, d, density.reshape(rows, k)
        for d, (nodes, points) in self.points.items():
            yield nodes, d, torch.where(x[:, d, None] == points, 0.0, -math.inf).to(DTYPE)
        for d, (nodes, probs) in self.categorical.items():
            yield nodes, d, probs.T.log()[x[:, d].masked_fill(~observed[:, d], 0.0).long()]

    def _log_masses(
        self, low: Tensor, high: Tensor, members: dict[int, Tensor]
    ) -> Iterator[tuple[Tensor, int, Tensor]]:
        """As :meth:`_log_densities` for the log masses ``[R, k]`` of boxes ``[low, high) [R, D]`` (symbolic
        columns: the value sets ``members {d: [R, V_d]}``)."""
        rows = low.shape[0]
        for d, (nodes, cells) in self.cells.items():
            k = nodes.numel()
            leaf = torch.arange(k).repeat(rows)
            column = torch.zeros_like(leaf)
            above = cells.cdf_at(column, leaf, high[:, d].repeat_interleave(k))
            below = cells.cdf_at(column, leaf, low[:, d].repeat_interleave(k))
            yield nodes, d, (above - below).clamp(0, 1).reshape(rows, k).log()
        for d, (nodes, points) in self.points.items():
            inside = (low[:, d, None] <= points) & (points < high[:, d, None])
            yield nodes, d, torch.where(inside, 0.0, -math.inf).to(DTYPE)
        for d, (nodes, probs) in self.categorical.items():
            yield nodes, d, (members[d].to(DTYPE) @ probs.T).clamp(0, 1).log()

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


def _per_row(event: Event, n: int) -> tuple[Tensor, Tensor, dict[int, Tensor]]:
    """``(low, high [n B, D], members {d: [n B, V_d]})``: the boxes of ``event`` (one event, or n), one row
    per (row, box)."""
    def rows(t: Tensor) -> Tensor:
        return t.expand(n, *t.shape[1:]).reshape(n * t.shape[1], *t.shape[2:])
    return rows(event.low), rows(event.high), {d: rows(m) for d, m in event.members.items()}


def _layers(units: list[Node], number: dict[int, int]) -> list[tuple]:
    """Per depth (leaves are depth 0): ``(products, sums)``, each None or the parents' node ids, each edge's
    parent position among them, the edges' child ids (and, for sums, the log weights)."""
    depth = [0] * len(units)
    for i, unit in enumerate(units):
        if unit.node_kind is not NodeKind.LEAF:
            depth[i] = 1 + max(depth[number[id(c)]] for c in unit.children_units)
    layers = []
    for level in range(1, max(depth, default=0) + 1):
        members = [i for i, d in enumerate(depth) if d == level]
        kinds = [units[i].node_kind for i in members]
        layers.append((_edges(units, number, [i for i, k in zip(members, kinds) if k is NodeKind.PRODUCT], False),
                       _edges(units, number, [i for i, k in zip(members, kinds) if k is NodeKind.SUM], True)))
    return layers


def _edges(units: list[Node], number: dict[int, int], parents: list[int], weighted: bool):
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
