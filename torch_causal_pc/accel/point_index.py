"""Point queries of a routed leaf table by gathers: every column's line cut into cells on which each
component's log factor and the routing tree's decision are constant.

For a continuous column the cut points (``lines``) are every component's cell edges, its finite truncation
bounds, the point of a point-evidence factor (and the next float up), and the routing tree's thresholds on
that column; cell ``i`` is ``[lines[i-1], lines[i])``, with ``lines[-1] = -inf`` and ``lines[M] = +inf``. A
symbolic column's cells are its codes. A bucketed search (:mod:`.buckets`) then gives every row's cell in every
continuous column at once, and

* the log factor of component ``l`` at a row is the entry ``(cell, l)`` of the column's ``[cells, L]`` table,
  evaluated once at build time by the exact factor functions at the cell's left end;
* the component the routing tree picks is the one component whose routing box holds the row's cell in every
  split column: per column a ``[cells, W]`` table of component bitmasks (62 components per int64 word), ANDed
  over the split columns row by row in a compiled loop (used while ``W`` is small; deeper trees are walked
  instead).

So a routed log-likelihood costs a search, a few gathers and a sum per row, with no per-column factor code.
"""

from __future__ import annotations

import math
from functools import cached_property
from typing import TYPE_CHECKING

import numba
import numpy as np
import torch
from torch import Tensor

from ..compiled.cells import GRID_BUDGET
from ..compiled.factors import continuous_log_density, symbolic_log_prob
from ..compiled.routing import RoutingTree
from .buckets import BucketSearch

if TYPE_CHECKING:  # annotations only: the table module sits above this one
    from ..table import LeafTable

BITS = 62  # components per int64 mask word (bits 0..61: positive words, exact powers of two as float64)
MAX_MASK_WORDS = 16


class PointIndex:
    """The cell tables of ``table`` (see the module docstring); build with :meth:`build`. Internally columns
    are ordered continuous first, then symbolic, and rows are handled column by column (``[D, N]``)."""

    def __init__(self, table: LeafTable, lines: list[Tensor], log_factors: dict[int, Tensor],
                 masks: dict[int, Tensor] | None) -> None:
        self.table = table
        self.num_components = table.num_components
        self.order = torch.tensor(table.continuous_columns + table.symbolic_columns, dtype=torch.long)
        self.num_continuous = len(table.continuous_columns)
        self.search = BucketSearch(lines)
        columns = self.order.tolist()
        self.log_factors = torch.cat([log_factors[d].reshape(-1) for d in columns])
        sizes = torch.tensor([log_factors[d].shape[0] for d in columns])
        self.factor_base = ((sizes.cumsum(0) - sizes) * self.num_components).unsqueeze(1)  # [D, 1]
        position = {d: i for i, d in enumerate(columns)}
        self.masks = None if masks is None else [(position[d], masks[d]) for d in table.routing.columns]

    @classmethod
    def build(cls, table: LeafTable) -> PointIndex | None:
        """The index of a routed ``table``, or None where a column's table would exceed ``GRID_BUDGET``."""
        routing = table.routing
        lines = [_lines(table, table.slot[d], routing, d) for d in table.continuous_columns]
        if any((line.numel() + 1) * table.num_components > GRID_BUDGET for line in lines):
            return None
        low, high, codes = routing.regions(len(table.variables))
        words = -(-table.num_components // BITS)
        every = torch.arange(table.num_components)  # per component, not the grid: exact cell densities
        log_factors, inside = {}, {}
        for d, line in zip(table.continuous_columns, lines):
            left = torch.cat([torch.tensor([-math.inf], dtype=line.dtype), line]).unsqueeze(1)  # cells' left ends
            log_factors[d] = continuous_log_density(table, table.slot[d], every, left)  # [cells, L]
            inside[d] = (low[:, d] <= left) & (left < high[:, d])
        for d in table.symbolic_columns:
            values = torch.arange(table.variables[d].size)
            log_factors[d] = symbolic_log_prob(table, table.slot[d], None, values)  # [V, L]
            inside[d] = codes[:, d, values].T
        masks = {d: _pack(inside[d], words) for d in routing.columns} if words <= MAX_MASK_WORDS else None
        return cls(table, lines, log_factors, masks)

    def cells(self, x: Tensor) -> Tensor:
        """``[D, N]`` the cell of every entry of ``x [N, D]`` (float64, validated), columns in index order."""
        columns = x.T.index_select(0, self.order)  # [D, N], each column's values contiguous
        c = self.num_continuous
        return torch.cat([self.search.count_le(columns[:c]), columns[c:].long()])

    def component(self, x: Tensor, cells: Tensor) -> Tensor:
        """``[N]`` the component the routing tree picks for each row (the same as ``routing.lookup(x)``)."""
        if self.masks is None:
            return self.table.routing.lookup(x)
        positions, offsets, masks = self._mask_arrays
        out = np.empty(cells.shape[1], dtype=np.int64)
        _routed_components(np.ascontiguousarray(cells.numpy()), positions, offsets, masks, out)
        return torch.from_numpy(out)

    @cached_property
    def _mask_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The split columns' masks for the kernel: index positions [R], first row of each [R], rows [sum, W]."""
        positions = np.array([position for position, _ in self.masks], dtype=np.int64)
        sizes = np.array([mask.shape[0] for _, mask in self.masks], dtype=np.int64)
        masks = np.ascontiguousarray(torch.cat([mask for _, mask in self.masks]).numpy())
        return positions, np.cumsum(sizes) - sizes, masks

    def log_density(self, x: Tensor, observed: Tensor | None = None) -> Tensor:
        """``[N]`` log density of the observed entries (``observed [N, D]``, None: all) of ``x [N, D]``; every
        split column must be observed."""
        partial = observed is not None and not bool(observed.all())
        if partial:
            x = x.masked_fill(~observed, 0.0)  # unobserved entries may hold anything, NaN included
        cells = self.cells(x)
        component = self.component(x, cells)
        factors = self.log_factors.take(self.factor_base + cells * self.num_components + component)  # [D, N]
        if partial:
            factors = factors.masked_fill(~observed.T.index_select(0, self.order), 0.0)
        return self.table.log_weights.take(component) + factors.sum(0)


def _lines(table: LeafTable, slot: int, routing: RoutingTree, column: int) -> Tensor:
    """Sorted cut points of continuous ``slot`` (see the module docstring)."""
    extra = [routing.thresholds_of(column)]
    if bool(table.point[slot]):
        value = float(table.point_value[slot])
        extra.append(torch.tensor([value, math.nextafter(value, math.inf)], dtype=torch.float64))
    return table.cut_points(slot, *extra)


@numba.njit(cache=True)
def _routed_components(cells, positions, offsets, masks, out):
    """Per row ``i`` of ``cells [D, N]``: AND of its cells' component masks over the split columns; exactly one
    bit is left, in one word, and its index is the component (0 where none is: a row outside every box)."""
    words = masks.shape[1]
    for i in range(cells.shape[1]):
        out[i] = 0
        for w in range(words):
            hit = -1  # all bits
            for r in range(positions.shape[0]):
                hit &= masks[offsets[r] + cells[positions[r], i], w]
            if hit != 0:  # a power of two below 2^62: exact as a float
                out[i] = w * BITS + math.frexp(float(hit))[1] - 1
                break


def _pack(inside: Tensor, words: int) -> Tensor:
    """``[cells, W]`` int64 bitmasks of the components marked in ``inside [cells, L]``."""
    cells, components = inside.shape
    padded = torch.zeros(cells, words * BITS, dtype=torch.long)
    padded[:, :components] = inside.long()
    weights = torch.ones(BITS, dtype=torch.long) << torch.arange(BITS)
    return (padded.reshape(cells, words, BITS) * weights).sum(-1)
