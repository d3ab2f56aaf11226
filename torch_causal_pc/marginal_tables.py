"""Probabilities of boxes that restrict at most two variables, in O(1) per box, from cached one- and
two-dimensional marginal tables.

Per variable ``d`` a factor table ``A_d [n_d, L]`` is linear in what a box asks of it:

* continuous: ``A_d[g, l]`` is component ``l``'s (truncated, renormalised) cdf at line ``g`` of the column's
  cut points (every edge and truncation bound). Each cdf is linear between two lines, so the mass of
  ``[a, b)`` is ``c^T A_d`` for a coefficient vector ``c`` with four entries: ``1-u_b, u_b`` at the two lines
  around ``b`` and ``-(1-u_a), -u_a`` around ``a`` (``u`` the position between the lines);
* symbolic: ``A_d = probs^T [V, L]`` and ``c`` is the box's value set as a 0/1 vector;
* a virtual column ``U`` with ``A_U = 1 [1, L]`` and ``c = (1)`` stands in for "no further variable".

A box restricting ``d1, d2`` (padded with ``U``) then has ``P = sum_l w_l (c1^T A_1)_l (c2^T A_2)_l
= c1^T G c2`` with ``G = A_1 diag(w) A_2^T``, the pair's joint table, built once by a matmul: every box is a
handful of gathers, whatever L is, and all boxes of a batch go through the same few tensor ops.

The four-term differences cancel when a box is small against the mass around it, so each result comes with
a bound on its rounding error (``(L + K^2) eps`` times the sum of the absolute terms); boxes whose bound
exceeds ``REL_TOL`` of their value, boxes restricting more variables or a point-evidence column, and pairs
over ``GRID_BUDGET`` (or beyond ``PAIR_BUDGET`` for all pairs together) are left to the general path
(:mod:`.inference`).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from .buckets import BucketSearch
from .events import Event
from .factors import continuous_mass
from .table import GRID_BUDGET, LeafTable

REL_TOL = 1e-10  # largest relative rounding error accepted from the table path
MAX_COLUMNS = 62  # a box's restricted columns are one int64 bitmask
PAIR_BUDGET = 1 << 23  # entries of all pair tables of one leaf table together (64 MiB of float64)
EPS = torch.finfo(torch.float64).eps


class MarginalTables:
    """The factor and pair tables of one leaf table (build once per table; see the module docstring)."""

    def __init__(self, table: LeafTable) -> None:
        self.table = table
        factors = {d: _cdf_table(table, d) for d in table.continuous_columns}
        self.interval_columns = [d for d, f in factors.items() if f is not None]
        lines = [factors[d][0] for d in self.interval_columns]
        self._init_search(lines)
        matrices = [factors[d][1] for d in self.interval_columns]
        matrices += [table.probs[table.slot[d], :, : table.variables[d].size].T.to(torch.float64)
                     for d in table.symbolic_columns]
        self.weights = _effective_weights(table, [factors[d][1][-1] for d in self.interval_columns])
        matrices.append(torch.ones(1, table.num_components, dtype=torch.float64))  # U
        self.width = max([4, *[table.variables[d].size for d in table.symbolic_columns]])
        self._init_pairs(matrices)
        path = self.interval_columns + table.symbolic_columns
        self.num_columns = len(table.variables)
        self.path_of = torch.full((self.num_columns + 1,), len(path), dtype=torch.long)  # column -> path column
        self.path_of[torch.tensor(path, dtype=torch.long)] = torch.arange(len(path))
        tabled = sum(1 << d for d in path)
        self.untabled_bits = ((1 << self.num_columns) - 1) & ~tabled
        self.rounding = (table.num_components + self.width**2) * EPS

    @classmethod
    def build(cls, table: LeafTable) -> MarginalTables | None:
        """The tables of ``table``, or None where it has more than ``MAX_COLUMNS`` variables."""
        return cls(table) if len(table.variables) <= MAX_COLUMNS else None

    def _init_search(self, lines: list[Tensor]) -> None:
        self.search = BucketSearch(lines)
        self.flat_lines = torch.cat(lines) if lines else torch.zeros(0, dtype=torch.float64)
        sizes = torch.tensor([line.numel() for line in lines], dtype=torch.long)
        # [C, 4] per interval column: first and last line, last cell, offset of its lines in flat_lines
        # (counts are exact in float64 below 2^53), gathered once per entry by _locate
        self.locate_parameters = torch.stack([
            torch.tensor([float(line[0]) for line in lines], dtype=torch.float64),
            torch.tensor([float(line[-1]) for line in lines], dtype=torch.float64),
            (sizes - 2).to(torch.float64), (sizes.cumsum(0) - sizes).to(torch.float64)], 1)

    def _init_pairs(self, matrices: list[Tensor]) -> None:
        """``G`` for the pairs ``c1 < c2`` of path columns and for ``(U, U)``, flattened into one buffer: the
        smallest first, as long as each fits ``GRID_BUDGET`` and all together ``PAIR_BUDGET``."""
        n = len(matrices)
        self.pair_base = torch.full((n, n), -1, dtype=torch.long)  # -1: not tabled (over the budgets)
        self.pair_stride = torch.zeros(n, n, dtype=torch.long)
        pairs = [(c1, c2) for c1 in range(n) for c2 in (range(c1 + 1, n) if c1 < n - 1 else [c1])]
        pairs.sort(key=lambda pair: matrices[pair[0]].shape[0] * matrices[pair[1]].shape[0])
        blocks, offset = [], 0
        for c1, c2 in pairs:
            a1, a2 = matrices[c1], matrices[c2]
            size = a1.shape[0] * a2.shape[0]
            if size > GRID_BUDGET or offset + size > PAIR_BUDGET:
                break
            blocks.append(((a1 * self.weights) @ a2.T).reshape(-1))
            self.pair_base[c1, c2], self.pair_stride[c1, c2] = offset, a2.shape[0]
            offset += size
        self.pair_values = torch.cat(blocks) if blocks else torch.zeros(0, dtype=torch.float64)

    def box_probability(self, event: Event) -> tuple[Tensor, Tensor]:
        """``(P [E, B], done [E, B])``: each box's probability where the table path answers it to ``REL_TOL``
        (``done``); other entries are 0. Inactive boxes are done, with probability 0."""
        (first, second), (first_column, second_column), eligible = self._restricted_pair(event)  # [Q] each
        boxes = first.numel()
        index, coefficient = self._coefficients(event, torch.cat([first, second]),
                                                torch.cat([first_column, second_column]))  # [2Q, K]
        (i1, i2), (c1, c2) = index.split(boxes), coefficient.split(boxes)
        base = self.pair_base[first, second]
        eligible = eligible & (base >= 0)
        at = base.clamp_min(0).view(-1, 1, 1) + i1.unsqueeze(2) * self.pair_stride[first, second].view(-1, 1, 1)
        terms = self.pair_values.take(at + i2.unsqueeze(1)) * c1.unsqueeze(2) * c2.unsqueeze(1)  # [Q, K, K]
        value = terms.sum((1, 2))
        ok = eligible & (self.rounding * terms.abs().sum((1, 2)) <= REL_TOL * value.abs())
        active = event.active.reshape(-1)
        probability = torch.where(ok & active, value.clamp_min(0), 0.0).reshape(event.active.shape)
        return probability, (ok | ~active).reshape(event.active.shape)

    def _restricted_pair(self, event: Event) -> tuple[tuple[Tensor, Tensor], tuple[Tensor, Tensor], Tensor]:
        """Per box: the path columns and the table columns (D for ``U``) of the (up to two) variables it
        restricts, padded with ``U``, and whether it restricts at most two, all tabled."""
        restricted = torch.isfinite(event.low) | torch.isfinite(event.high)
        for d, members in event.members.items():
            restricted[..., d] = ~members.all(-1)
        key = (restricted.reshape(-1, self.num_columns).long() << torch.arange(self.num_columns)).sum(-1)
        low_bit = key & -key  # the lowest set bit (0 for no bit)
        rest = key ^ low_bit
        low = torch.where(low_bit > 0, _bit_index(low_bit), self.num_columns)
        high = torch.where(rest > 0, _bit_index(rest), self.num_columns)
        eligible = ((rest & (rest - 1)) == 0) & ((key & self.untabled_bits) == 0)  # <= 2 bits, all tabled
        return (self.path_of[low], self.path_of[high]), (low, high), eligible

    def _coefficients(self, event: Event, path: Tensor, column: Tensor) -> tuple[Tensor, Tensor]:
        """``(index, coefficient)``, both ``[M, K]``: box ``m % Q``'s restriction on one of its columns (path
        column ``path``, table column ``column``, both ``[M]``) as a combination of at most K rows of that
        column's factor table; ``U`` is row 0 with coefficient 1 (see the module docstring)."""
        entries, boxes = path.numel(), event.num_events * event.num_boxes
        unit = torch.zeros(self.width, dtype=torch.float64)
        unit[0] = 1.0
        index = torch.zeros(entries, self.width, dtype=torch.long)
        coefficient = unit.expand(entries, -1)
        if self.interval_columns:
            # every entry as if on an interval column (the others on column 0, then replaced): whole-tensor ops
            interval = (path < len(self.interval_columns)).unsqueeze(1)
            at = torch.arange(entries) % boxes * self.num_columns + column.clamp(max=self.num_columns - 1)
            bounds = torch.cat([event.high.reshape(-1).take(at), event.low.reshape(-1).take(at)])
            g, u = self._locate(torch.where(interval.squeeze(1), path, 0).repeat(2), bounds)
            (g_high, g_low), (u_high, u_low) = g.chunk(2), u.chunk(2)
            rows = _pad(torch.stack([g_high, g_high + 1, g_low, g_low + 1], 1), self.width)
            weights = _pad(torch.stack([1 - u_high, u_high, u_low - 1, -u_low], 1), self.width)
            index = torch.where(interval, rows, 0)
            coefficient = torch.where(interval, weights, unit)
        for d in self.table.symbolic_columns:
            rows = torch.nonzero(column == d).flatten()
            if rows.numel():
                members = event.members[d].reshape(boxes, -1).index_select(0, rows % boxes)
                index, coefficient = index.clone(), coefficient.clone()
                index[rows, : members.shape[1]] = torch.arange(members.shape[1])
                coefficient[rows] = _pad(members.to(torch.float64), self.width)
        return index, coefficient

    def _locate(self, path: Tensor, t: Tensor) -> tuple[Tensor, Tensor]:
        """For values ``t [M]`` on interval columns ``path [M]``: the line ``g`` at or below each value
        (clamped to ``[0, n-2]``) and its position ``u`` in ``[0, 1]`` towards line ``g + 1``; below the first
        line gives ``(0, 0)``, above the last ``(n-2, 1)``."""
        first, last, last_cell, line_base = self.locate_parameters.index_select(0, path).unbind(1)
        t = t.clamp(first, last)  # finite, and the same cell
        g = (self.search.count_le_at(path, t) - 1).clamp(min=0).minimum(last_cell.long())
        base = line_base.long() + g
        left, right = self.flat_lines.take(base), self.flat_lines.take(base + 1)
        return g, ((t - left) / (right - left)).clamp(0, 1)


def _cdf_table(table: LeafTable, d: int) -> tuple[Tensor, Tensor] | None:
    """``(lines [n], A [n, L])`` of continuous column ``d``: every component's exact truncated cdf at its cut
    points; None for a point-evidence column or one over ``GRID_BUDGET``."""
    slot = table.slot[d]
    lines = table.cut_points(slot)
    if bool(table.point[slot]) or lines.numel() < 2 or lines.numel() * table.num_components > GRID_BUDGET:
        return None
    every = torch.arange(table.num_components)  # the exact per-component path, not the grid
    below = torch.full((lines.numel(), 1), -math.inf, dtype=torch.float64)
    return lines, continuous_mass(table, slot, every, below, lines.unsqueeze(1)).to(torch.float64)


def _effective_weights(table: LeafTable, continuous_totals: list[Tensor]) -> Tensor:
    """``[L]`` component weights times every factor's total mass (1, or 0 for an emptied factor), so that
    variables a box leaves free contribute their totals."""
    weights = table.log_weights.exp().to(torch.float64)
    for d in table.symbolic_columns:
        weights = weights * table.probs[table.slot[d]].sum(-1).to(torch.float64)
    for total in continuous_totals:
        weights = weights * total
    return weights


def _bit_index(power_of_two: Tensor) -> Tensor:
    """The position of the single set bit of positive int64 values (exact: powers of two are exact floats)."""
    return torch.frexp(power_of_two.to(torch.float64)).exponent.long() - 1


def _pad(values: Tensor, width: int) -> Tensor:
    """``values [..., k]`` padded with zeros to ``[..., width]``."""
    if values.shape[-1] == width:
        return values
    return torch.cat([values, values.new_zeros(*values.shape[:-1], width - values.shape[-1])], -1)
