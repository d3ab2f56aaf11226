"""Probabilities of boxes restricting any number of variables: one sum over the components per box, in a
compiled loop, for what the marginal tables (:mod:`.marginal_tables`) do not answer.

``P(box) = sum_l w_l prod_d m_ld`` with ``m_ld`` the mass component ``l``'s factor gives the box's restriction
on variable ``d`` (variables the box leaves free contribute their total, folded into ``w``). A continuous
factor's truncated, renormalised cdf is linear between its own *knots* (its cell edges and truncation bounds),
0 below them and its total above, so it is stored as its values at those knots, computed once by the exact
factor code (:func:`~.factors.continuous_mass`); a mass is then a scan over a handful of knots and an
interpolation, and a box within one knot segment takes ``width x slope`` (no cancellation). A component whose
cdf is constant over a box's interval (beyond its knots, or where it has no mass) contributes exactly 0 and
is skipped. A symbolic factor's mass is the sum of its
probabilities over the value set.

Each result comes with a bound on its rounding error (``(L + 16 D) eps`` times the sum of the absolute
terms); boxes whose bound exceeds ``REL_TOL`` of their value, and boxes restricting a point-evidence column,
are left to the general path (:mod:`.inference`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba
import numpy as np
import torch
from torch import Tensor

from ..compiled.factors import continuous_mass
from ..core.events import Event
from .marginal_tables import EPS, REL_TOL, box_restricts, effective_weights, packed_members

if TYPE_CHECKING:  # annotations only: the table module sits above this one
    from ..table import LeafTable

CONTINUOUS, SYMBOLIC, POINT = 0, 1, 2  # column kinds


class ComponentSums:
    """Every component's factors of one leaf table in kernel form (see the module docstring)."""

    def __init__(self, table: LeafTable) -> None:
        self.table = table
        continuous, point = set(table.continuous_columns), table.point.tolist()
        columns = range(len(table.variables))
        self.kind = np.array([SYMBOLIC if d not in continuous else POINT if point[table.slot[d]] else CONTINUOUS
                              for d in columns], dtype=np.int64)
        self.slot = np.array([table.slot[d] for d in columns], dtype=np.int64)
        self.knots, self.cdf, self.slope = _knots(table)
        self.probs = table.probs.to(torch.float64).contiguous().numpy()
        totals = [torch.from_numpy(self.cdf[slot, :, -1]) for slot in range(self.cdf.shape[0])
                  if self.kind[table.continuous_columns[slot]] == CONTINUOUS]
        self.weights = effective_weights(table, totals).numpy()
        self.rounding = (table.num_components + 16 * len(table.variables)) * EPS
        self.point_value = table.point_value.to(torch.float64).contiguous().numpy()
        self.log_weights = table.log_weights.to(torch.float64).contiguous().numpy()
        self.edges = table.cells.edges.to(torch.float64).contiguous().numpy()  # [C, L, K+1], untruncated cells
        self.cells_cdf = table.cells.cdf.to(torch.float64).contiguous().numpy()
        self.bounds = table.bounds.to(torch.float64).contiguous().numpy()  # [C, L, 2]
        self.bound_cdf = table.bound_cdf.to(torch.float64).contiguous().numpy()

    def truncated_log_weights(self, event: Event) -> tuple[Tensor, Tensor, np.ndarray]:
        """``(log_weights [E, L], log_probability [E], restricts [E, D])`` for single-box events: the normalised
        log weights of the table truncated to each box (every component's weight times its factors' masses
        in the box, over their sum; all -inf where the box has probability 0), the log of that sum, log
        P(box), and which columns each box restricts. On a point-evidence column the mass is 1 where the
        point lies in the interval, else 0."""
        boxes = event.num_events * event.num_boxes
        low = event.low.reshape(boxes, -1).contiguous().numpy()
        high = event.high.reshape(boxes, -1).contiguous().numpy()
        members, member_start, member_count = packed_members(self.table, event)
        restricts = box_restricts(low, high, members, member_start, member_count)
        out, log_total = np.empty((boxes, self.log_weights.shape[0])), np.empty(boxes)
        _truncated_log_weights(low, high, members, restricts, member_start, member_count, self.kind, self.slot,
                               self.knots, self.cdf, self.slope, self.probs, self.point_value, self.log_weights,
                               out, log_total)
        return torch.from_numpy(out), torch.from_numpy(log_total), restricts

    def truncated_bounds(self, slot: int, low: float, high: float) -> tuple[Tensor, Tensor]:
        """``(bounds [L, 2], bound_cdf [L, 2])`` of continuous factor ``slot`` of every component truncated
        further to ``[low, high)``: ``lo = max(old lo, low)``, ``hi = max(min(old hi, high), lo)``, and the
        untruncated cdf there (the old value where a bound does not move), as ``CellTable.cdf_at`` computes it."""
        components = self.log_weights.shape[0]
        bounds, cdf = np.empty((components, 2)), np.empty((components, 2))
        _truncated_bounds(self.edges, self.cells_cdf, self.bounds, self.bound_cdf, slot, low, high, bounds, cdf)
        return torch.from_numpy(bounds), torch.from_numpy(cdf)

    def box_probability(self, event: Event, todo: Tensor) -> tuple[Tensor, Tensor]:
        """``(P [E, B], done [E, B])`` for the boxes marked in ``todo [E, B]`` (the others: 0, not done);
        ``done`` where the sum is certified to ``REL_TOL``. Inactive boxes are done, with probability 0."""
        shape, boxes = event.active.shape, event.num_events * event.num_boxes
        low = event.low.reshape(boxes, -1).contiguous().numpy()
        high = event.high.reshape(boxes, -1).contiguous().numpy()
        members, member_start, member_count = packed_members(self.table, event)
        probability, done = np.zeros(boxes), np.zeros(boxes, dtype=np.bool_)
        restricts = box_restricts(low, high, members, member_start, member_count)
        _box_sums(low, high, members, restricts, member_start, member_count,
                  event.active.reshape(-1).numpy(), todo.reshape(-1).contiguous().numpy(), self.kind, self.slot,
                  self.knots, self.cdf, self.slope, self.probs, self.weights, self.rounding, REL_TOL, probability,
                  done)
        return torch.from_numpy(probability).reshape(shape), torch.from_numpy(done).reshape(shape)


def _knots(table: LeafTable) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(knots, cdf, slope)``, each ``[C, L, K + 3]``: per continuous factor its sorted knots (cell edges and
    truncation bounds clamped to them), its truncated, renormalised cdf there, and the cdf's slope from each
    knot to the next (0 on zero-width segments and after the last)."""
    edges = table.cells.edges.to(torch.float64)  # [C, L, K + 1]
    if edges.shape[0] == 0:
        return (np.zeros((0, table.num_components, 1)),) * 3
    bounds = table.bounds.to(torch.float64).clamp(edges[..., :1], edges[..., -1:])  # [C, L, 2]
    knots = torch.cat([edges, bounds], -1).sort(-1).values
    below = torch.full_like(knots, -math.inf)
    every = torch.arange(table.num_components).unsqueeze(1)
    cdf = torch.stack([continuous_mass(table, slot, every, below[slot], knots[slot]).to(torch.float64)
                       if not bool(table.point[slot]) else torch.zeros_like(knots[slot])
                       for slot in range(knots.shape[0])])
    knots, cdf = knots.contiguous().numpy(), cdf.contiguous().numpy()
    width, rise = np.diff(knots, axis=-1), np.diff(cdf, axis=-1)
    slope = np.divide(rise, width, out=np.zeros_like(rise), where=width > 0)
    return knots, cdf, np.concatenate([slope, np.zeros_like(slope[..., :1])], -1)


@numba.njit(cache=True, inline="always")
def _knot_mass(knots, cdf, slope, s, l, low, high):
    """Mass of ``[low, high)`` under the cdf of factor ``(s, l)``: its values ``cdf[s, l]`` at its sorted
    ``knots[s, l]``, linear in between with ``slope[s, l]``, 0 below, its last value above -> ``(mass, sum
    of the absolute terms)``; ``(0, 0)`` exactly where the cdf is constant over the interval (beyond the
    knots, or where the factor has no mass). Rows are indexed in place (an array view per call costs
    reference counting in the inner loop)."""
    last = knots.shape[2] - 1
    g_low, g_high = -1, -1  # the knot segment of each bound: knots[g] <= t < knots[g + 1] (-1 below, last above)
    for j in range(last + 1):  # counted without branches: a search would mispredict on every step
        g_low += knots[s, l, j] <= low
        g_high += knots[s, l, j] <= high
    left = 0.0 if g_low < 0 else cdf[s, l, g_low]  # the cdf at the ends of the segments spanned
    right = cdf[s, l, last] if g_high >= last else cdf[s, l, g_high + 1]
    if left == right:  # a monotone cdf, constant over the interval: an exact zero
        return 0.0, 0.0
    if g_low == g_high:  # one segment: width x slope
        mass = (high - low) * slope[s, l, g_low]
        return mass, abs(mass)
    below = left if g_low < 0 else left + (low - knots[s, l, g_low]) * slope[s, l, g_low]
    above = right if g_high >= last else cdf[s, l, g_high] + (high - knots[s, l, g_high]) * slope[s, l, g_high]
    return above - below, abs(above) + abs(below)


@numba.njit(cache=True)
def _box_sums(low, high, members, restricts, member_start, member_count, active, todo, kind, slot, knots, cdf,
              slope, probs, weights, rounding, tolerance, probability, done):
    """Per box (rows of ``low`` / ``high`` [N, D], of the packed value sets ``members`` [N, M] and of
    ``restricts`` [N, D], the columns it restricts) in ``todo``: ``probability`` and ``done`` [N] as in
    ``ComponentSums.box_probability``."""
    n_boxes, n_columns = low.shape
    restricted = np.empty(n_columns, np.int64)
    first, last = knots[:, :, 0].copy(), knots[:, :, -1].copy()  # [C, L] each factor's knot span
    n_components = weights.shape[0]
    zero_weight, miss = weights == 0.0, np.empty(n_components, np.bool_)
    for box in range(n_boxes):
        if not todo[box]:
            continue
        if not active[box]:
            done[box] = True
            continue
        count, point = 0, False
        for d in range(n_columns):
            if restricts[box, d]:
                restricted[count] = d
                count += 1
                point |= kind[d] == POINT
        if point:
            continue
        value, absolute = 0.0, 0.0
        miss[:] = zero_weight  # first, column by column (vectorised): which components' knot spans it misses
        for k in range(count):
            d = restricted[k]
            if kind[d] == CONTINUOUS:
                s, a, b = slot[d], low[box, d], high[box, d]
                for component in range(n_components):
                    miss[component] |= (b <= first[s, component]) | (a >= last[s, component])
        for component in range(n_components):
            if miss[component]:
                continue
            term, bound = weights[component], weights[component]
            for k in range(count):
                if bound == 0.0:  # an exact zero: the component's factor misses the box
                    break
                d = restricted[k]
                s = slot[d]
                if kind[d] == CONTINUOUS:
                    mass, size = _knot_mass(knots, cdf, slope, s, component, low[box, d], high[box, d])
                else:
                    mass = 0.0
                    for v in range(member_count[d]):
                        if members[box, member_start[d] + v]:
                            mass += probs[s, component, v]
                    size = mass
                term *= mass
                bound *= size
            if bound != 0.0:
                value += term
                absolute += bound
        done[box] = rounding * absolute <= tolerance * abs(value)
        probability[box] = max(value, 0.0) if done[box] else 0.0


@numba.njit(cache=True)
def _truncated_log_weights(low, high, members, restricts, member_start, member_count, kind, slot, knots, cdf,
                           slope, probs, point_value, log_weights, out, log_total):
    """Per box (rows of ``low`` / ``high`` [N, D], ``members`` [N, M], ``restricts`` [N, D]): ``out[box, l]``,
    ``log_weights[l]`` plus the log of every restricted factor's mass in the box, normalised by
    ``log_total[box]``, their logsumexp (see ``ComponentSums.truncated_log_weights``). Components whose knot
    span an interval misses are -inf at once."""
    n_boxes, n_columns = low.shape
    n_components = log_weights.shape[0]
    restricted = np.empty(n_columns, np.int64)
    for box in range(n_boxes):
        count = 0
        for d in range(n_columns):
            if restricts[box, d]:
                restricted[count] = d
                count += 1
        largest = -np.inf
        for component in range(n_components):
            total = log_weights[component]
            for k in range(count):
                if total == -np.inf:
                    break
                d = restricted[k]
                s, a, b = slot[d], low[box, d], high[box, d]
                if kind[d] == CONTINUOUS:
                    if b <= knots[s, component, 0] or a >= knots[s, component, knots.shape[2] - 1]:
                        mass = 0.0
                    else:
                        mass = _knot_mass(knots, cdf, slope, s, component, a, b)[0]
                elif kind[d] == POINT:
                    mass = 1.0 if a <= point_value[s] < b else 0.0
                else:
                    mass = 0.0
                    for v in range(member_count[d]):
                        if members[box, member_start[d] + v]:
                            mass += probs[s, component, v]
                total = total + np.log(mass) if mass > 0.0 else -np.inf
            out[box, component] = total
            largest = max(largest, total)
        if largest == -np.inf:  # probability zero: every weight stays -inf
            log_total[box] = -np.inf
            continue
        summed = 0.0
        for component in range(n_components):
            summed += np.exp(out[box, component] - largest)
        log_total[box] = largest + np.log(summed)
        for component in range(n_components):
            out[box, component] -= log_total[box]


@numba.njit(cache=True)
def _cell_cdf(edges, cdf, s, component, t):
    """The untruncated cdf of factor ``(s, component)`` at ``t``, with the arithmetic of ``CellTable.cdf_at``."""
    cells = edges.shape[2] - 1
    k = 0
    for j in range(cells + 1):
        k += edges[s, component, j] <= t
    k = min(max(k, 1), cells)
    e0, e1 = edges[s, component, k - 1], edges[s, component, k]
    c0, c1 = cdf[s, component, k - 1], cdf[s, component, k]
    width = e1 - e0
    frac = min(max((t - e0) / width, 0.0), 1.0) if width > 0 else 1.0
    return c0 + frac * (c1 - c0)


@numba.njit(cache=True)
def _truncated_bounds(edges, cdf, bounds, bound_cdf, s, low, high, out_bounds, out_cdf):
    for component in range(bounds.shape[1]):
        old_low, old_high = bounds[s, component, 0], bounds[s, component, 1]
        lo = max(old_low, low)
        hi = max(min(old_high, high), lo)
        out_bounds[component, 0], out_bounds[component, 1] = lo, hi
        out_cdf[component, 0] = _cell_cdf(edges, cdf, s, component, lo) if lo > old_low else bound_cdf[s, component, 0]
        out_cdf[component, 1] = _cell_cdf(edges, cdf, s, component, hi) if hi < old_high else bound_cdf[s, component, 1]
