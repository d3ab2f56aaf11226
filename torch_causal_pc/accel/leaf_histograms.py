"""The quantile-cell histograms of a JPT's leaves as one compiled loop (numba), for
:mod:`torch_causal_pc.learning.leaf_density` (the rules are documented there).

Per group (a leaf, or a parent node) of ``n`` rows sorted by value: for each candidate cell count
``K = K_max, K_max // 2, ..., 1`` the interior boundaries after the ranks ``round(j n / K)`` (halves up) that fall
between distinct values, each at the midpoint of its two values (or the upper value where the midpoint rounds
onto the lower), scored by the leave-one-out log-likelihood ``sum_k c_k log((c_k - 1) / ((n - 1) w_k))`` with
the end cells reaching the scoring range; the first best K wins (the finest on ties). The chosen cells are
written on the final range, with a one-pseudo-row tail cell on each side where the group's cell reaches
further.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import torch
from torch import Tensor


def leaf_histograms(values: Tensor, group: Tensor, num: int, scored: tuple[Tensor, Tensor],
                    core: tuple[Tensor, Tensor], cell: tuple[Tensor, Tensor],
                    precision: float) -> tuple[Tensor, Tensor, Tensor]:
    """``(edges [G, W+1], counts [G, W], cells [G])`` of the ``num`` groups' histograms (rows padded by
    repeating the last edge, counts 0 there).

    Args:
        values: ``[N]`` float64; group: ``[N]`` each row's group (every group holds a row).
        scored: ``(low [G], high [G])`` the range the cell count is chosen on.
        core: ``(low [G], high [G])`` the range the chosen cells cover (``low <= values < high``).
        cell: ``(low [G], high [G])`` the group's cell, out to which the tails reach.
        precision: the finest resolution; ``K_max = floor(1 / precision)``.
    """
    order = torch.sort(values, stable=True).indices
    order = order.index_select(0, torch.sort(group.index_select(0, order), stable=True).indices)
    rows = torch.bincount(group, minlength=num)
    start = torch.cumsum(rows, 0) - rows
    finest = max(1, math.floor(1 / precision + 1e-9))
    width = int(rows.clamp(max=finest).max()) + 2
    edges, counts = np.empty((num, width + 1)), np.zeros((num, width))
    cells = np.empty(num, dtype=np.int64)
    arrays = [t.to(torch.float64).contiguous().numpy() for t in (*scored, *core, *cell)]
    _histograms(values.index_select(0, order).to(torch.float64).numpy(), start.numpy(), rows.numpy(), *arrays,
                finest, edges, counts, cells)
    return torch.from_numpy(edges), torch.from_numpy(counts), torch.from_numpy(cells)


@numba.njit(cache=True)
def _boundary(v, first, n, k, j):
    """The rank after which boundary ``j`` of ``k`` cells falls, or 0 where it falls between tied values."""
    r = (2 * j * n + k) // (2 * k)
    return r if v[first + r - 1] < v[first + r] else 0


@numba.njit(cache=True)
def _histograms(v, start, rows, score_low, score_high, low, high, cell_low, cell_high, finest, edges, counts,
                cells):
    for g in range(start.shape[0]):
        first, n = start[g], rows[g]
        k = min(n, finest)
        best_score, best_k = -np.inf, k  # the first maximum wins: the finest K on ties
        while True:  # candidates K_max, K_max // 2, ..., 1
            score, previous, left = 0.0, 0, score_low[g]
            for j in range(1, k + 1):
                r = _boundary(v, first, n, k, j) if j < k else n
                if r == 0:
                    continue
                c = r - previous
                right = score_high[g] if j == k else _cut(v, first, r)
                if n > 1:
                    score += c * np.log((c - 1) / ((n - 1) * (right - left))) if c > 1 else -np.inf
                previous, left = r, right
            if score > best_score:
                best_score, best_k = score, k
            if k == 1:
                break
            k = max(1, k // 2)
        # the chosen cells on the final range, with the tails
        tail_left, tail_right = cell_low[g] < low[g], high[g] < cell_high[g]
        at = 0
        if tail_left:
            edges[g, 0], counts[g, 0] = cell_low[g], 1.0
            at = 1
        edges[g, at] = low[g]
        previous = 0
        for j in range(1, best_k + 1):
            r = _boundary(v, first, n, best_k, j) if j < best_k else n
            if r == 0:
                continue
            counts[g, at] = r - previous
            at += 1
            edges[g, at] = high[g] if j == best_k else _cut(v, first, r)
            previous = r
        if tail_right:
            counts[g, at] = 1.0
            at += 1
            edges[g, at] = cell_high[g]
        cells[g] = at
        edges[g, at + 1:] = edges[g, at]


@numba.njit(cache=True)
def _cut(v, first, r):
    """The boundary value after rank ``r``: the midpoint of its two values, or the upper one where the
    midpoint rounds onto the lower."""
    lo, hi = v[first + r - 1], v[first + r]
    mid = (lo + hi) / 2
    return mid if mid > lo else hi
