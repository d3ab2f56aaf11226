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
binary search per bound and at most K^2 lookups, whatever L is. The boxes of a batch run through one compiled
loop (numba, ``_box_probabilities``): per box this is ~100 flops and a few branches, where a chain of
whole-batch tensor ops spends its time writing and rereading intermediates.

The four-term differences cancel when a box is small against the mass around it, so each result comes with
a bound on its rounding error (``(L + K^2) eps`` times the sum of the absolute terms); boxes whose bound
exceeds ``REL_TOL`` of their value, boxes restricting more variables or a point-evidence column, and pairs
over ``GRID_BUDGET`` (or beyond ``PAIR_BUDGET`` for all pairs together) are left to the general path
(:mod:`.inference`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba
import numpy as np
import torch
from torch import Tensor

from ..compiled.cells import GRID_BUDGET
from ..compiled.factors import continuous_mass
from ..core.events import Event
from .buckets import BucketSearch, count_le_in

if TYPE_CHECKING:  # annotations only: the table module sits above this one
    from ..table import LeafTable

REL_TOL = 1e-10  # largest relative rounding error accepted from the table path
PAIR_BUDGET = 1 << 23  # entries of all pair tables of one leaf table together (64 MiB of float64)
EPS = torch.finfo(torch.float64).eps


class MarginalTables:
    """The factor and pair tables of one leaf table (build once per table; see the module docstring)."""

    def __init__(self, table: LeafTable) -> None:
        self.table = table
        factors = {d: _cdf_table(table, d) for d in table.continuous_columns}
        self.interval_columns = [d for d, f in factors.items() if f is not None]
        self.num_columns = len(table.variables)
        self._init_columns([factors[d][0].to(torch.float64).contiguous() for d in self.interval_columns])
        matrices = [factors[d][1] for d in self.interval_columns]
        matrices += [table.probs[table.slot[d], :, : table.variables[d].size].T.to(torch.float64)
                     for d in table.symbolic_columns]
        self.weights = effective_weights(table, [factors[d][1][-1] for d in self.interval_columns])
        matrices.append(torch.ones(1, table.num_components, dtype=torch.float64))  # U
        self.width = max([4, *[table.variables[d].size for d in table.symbolic_columns]])
        self._init_pairs(matrices)
        self.rounding = (table.num_components + self.width**2) * EPS

    def _init_columns(self, lines: list[Tensor]) -> None:
        """What the kernel needs per table column: its path column (-1: not tabled), and a search over the
        cut points of the interval columns."""
        path = self.interval_columns + self.table.symbolic_columns
        self.path_of = np.full(self.num_columns, -1, dtype=np.int64)
        self.path_of[path] = np.arange(len(path))
        self.search = BucketSearch(lines)

    def _init_pairs(self, matrices: list[Tensor]) -> None:
        """``G`` for the pairs ``c1 < c2`` of path columns and for ``(U, U)``, flattened into one buffer: the
        smallest first, as long as each fits ``GRID_BUDGET`` and all together ``PAIR_BUDGET``."""
        n = len(matrices)
        self.pair_base = np.full((n, n), -1, dtype=np.int64)  # -1: not tabled (over the budgets)
        self.pair_stride = np.zeros((n, n), dtype=np.int64)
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
        self.pair_values = torch.cat(blocks).numpy() if blocks else np.zeros(0)

    def box_probability(self, event: Event) -> tuple[Tensor, Tensor]:
        """``(P [E, B], done [E, B])``: each box's probability where the table path answers it to ``REL_TOL``
        (``done``); other entries are 0. Inactive boxes are done, with probability 0."""
        shape, boxes = event.active.shape, event.num_events * event.num_boxes
        low = event.low.reshape(boxes, self.num_columns).contiguous().numpy()
        high = event.high.reshape(boxes, self.num_columns).contiguous().numpy()
        members, member_start, member_count = packed_members(self.table, event)
        probability, done = np.empty(boxes), np.empty(boxes, dtype=np.bool_)
        search = self.search
        restricts = box_restricts(low, high, members, member_start, member_count)
        _box_probabilities(low, high, members, restricts, event.active.reshape(-1).numpy(),
                           self.path_of, member_start, member_count, search.lines, search.line_start, search.lo,
                           search.scale, search.first, search.bucket_start, search.buckets, self.pair_base,
                           self.pair_stride, self.pair_values, self.rounding, REL_TOL, probability, done)
        return torch.from_numpy(probability).reshape(shape), torch.from_numpy(done).reshape(shape)


@numba.njit(cache=True)
def _interval_coefficients(lines, first, line_start, bucket_start, lo, scale, last, low, high, rows, weights, k):
    """``[low, high)`` on one interval column (its cut points' search as in ``count_le_in``) -> 4 rows and
    weights of its factor table in ``rows[k]`` / ``weights[k]``: the cut points around each bound (clamped
    to the first / last cell), weighted by the bound's position between them."""
    count = first[bucket_start + last + 1]
    for side in range(2):
        t = min(max(high if side == 0 else low, lines[line_start]), lines[line_start + count - 1])
        g = min(max(count_le_in(lines, first, line_start, bucket_start, lo, scale, last, t) - 1, 0), count - 2)
        left, right = lines[line_start + g], lines[line_start + g + 1]
        u = min(max((t - left) / (right - left), 0.0), 1.0)
        rows[k, 2 * side], rows[k, 2 * side + 1] = g, g + 1
        if side == 0:
            weights[k, 0], weights[k, 1] = 1.0 - u, u
        else:
            weights[k, 2], weights[k, 3] = u - 1.0, -u
    return 4


@numba.njit(cache=True)
def _box_probabilities(low, high, members, restricts, active, path_of, member_start, member_count, lines,
                       line_start, lo, scale, first, bucket_start, buckets, pair_base, pair_stride, pair_values,
                       rounding, tolerance, probability, done):
    """Per box (rows of ``low`` / ``high`` [N, D], of ``members`` [N, M], the value sets of the symbolic
    columns packed side by side, and of ``restricts`` [N, D], the columns it restricts): ``probability``
    [N] and ``done`` [N] as in ``box_probability``.
    Per table column: its path column ``path_of`` (-1: not tabled), the start and size of its value set in
    ``members`` (size 0: continuous); the cut points' search of each interval path column as in
    :class:`BucketSearch`; the pair tables ``pair_base``, ``pair_stride``, ``pair_values``."""
    n_boxes, n_columns = low.shape
    unit = pair_base.shape[0] - 1  # the path index of U
    width = max(4, member_count.max()) if n_columns else 4
    rows, weights = np.zeros((2, width), np.int64), np.zeros((2, width))
    column, path, size = np.empty(2, np.int64), np.empty(2, np.int64), np.empty(2, np.int64)
    for box in range(n_boxes):
        probability[box], done[box] = 0.0, True
        if not active[box]:
            continue
        restricted, tabled = 0, True  # the (up to two) restricted columns, padded with U
        column[:], path[:] = -1, unit
        for d in range(n_columns):
            if restricts[box, d]:
                if restricted < 2:
                    column[restricted], path[restricted] = d, path_of[d]
                restricted += 1
                tabled &= path_of[d] >= 0
        if path[0] > path[1]:  # pair tables hold path columns in increasing order
            column[0], column[1], path[0], path[1] = column[1], column[0], path[1], path[0]
        if restricted > 2 or not tabled or pair_base[path[0], path[1]] < 0:
            done[box] = False
            continue
        for k in range(2):  # each column's restriction as a combination of rows of its factor table
            d, p = column[k], path[k]
            if d < 0:  # U
                rows[k, 0], weights[k, 0], size[k] = 0, 1.0, 1
            elif member_count[d] == 0:
                size[k] = _interval_coefficients(lines, first, line_start[p], bucket_start[p], lo[p], scale[p],
                                                 buckets[p] - 1, low[box, d], high[box, d], rows, weights, k)
            else:
                for v in range(member_count[d]):
                    rows[k, v], weights[k, v] = v, 1.0 if members[box, member_start[d] + v] else 0.0
                size[k] = member_count[d]
        base, stride = pair_base[path[0], path[1]], pair_stride[path[0], path[1]]
        value, absolute = 0.0, 0.0
        for i in range(size[0]):
            at = base + rows[0, i] * stride
            for j in range(size[1]):
                term = pair_values[at + rows[1, j]] * weights[0, i] * weights[1, j]
                value += term
                absolute += abs(term)
        done[box] = rounding * absolute <= tolerance * abs(value)
        probability[box] = max(value, 0.0) if done[box] else 0.0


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


def box_restricts(low: np.ndarray, high: np.ndarray, members: np.ndarray, member_start: np.ndarray,
                  member_count: np.ndarray) -> np.ndarray:
    """``[N, D]`` bool, for the kernels: which columns each box restricts (a finite bound, or a value set
    without some value), from its bounds ``[N, D]`` and its packed value sets (:func:`packed_members`)."""
    restricts = np.empty(low.shape, dtype=np.bool_)
    _box_restricts(low, high, members, member_start, member_count, restricts)
    return restricts


@numba.njit(cache=True)
def _box_restricts(low, high, members, member_start, member_count, restricts):
    for box in range(low.shape[0]):
        for d in range(low.shape[1]):
            if member_count[d]:
                hit = False
                for v in range(member_count[d]):
                    hit |= not members[box, member_start[d] + v]
            else:
                hit = low[box, d] > -np.inf or high[box, d] < np.inf
            restricts[box, d] = hit


def packed_members(table: LeafTable, event: Event) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The value sets of every box on the symbolic columns side by side, for the kernels: ``members``
    [E * B, M] bool, and per column of the table where its set starts in a row and its size (0: continuous)."""
    boxes = event.num_events * event.num_boxes
    count = np.zeros(len(table.variables), dtype=np.int64)
    for d in table.symbolic_columns:
        count[d] = table.variables[d].size
    sets = [event.members[d].reshape(boxes, -1).numpy() for d in table.symbolic_columns]
    members = np.concatenate(sets, 1) if sets else np.zeros((boxes, 0), dtype=np.bool_)
    return members, np.cumsum(count) - count, count


def effective_weights(table: LeafTable, continuous_totals: list[Tensor]) -> Tensor:
    """``[L]`` component weights times every factor's total mass (1, or 0 for an emptied factor), so that
    variables a box leaves free contribute their totals."""
    weights = table.log_weights.exp().to(torch.float64)
    for d in table.symbolic_columns:
        weights = weights * table.probs[table.slot[d]].sum(-1).to(torch.float64)
    for total in continuous_totals:
        weights = weights * total
    return weights
