"""Leaf distributions of a JPT, fitted for all leaves at once.

Continuous variables get equal-frequency histograms ("quantile cells"): with ``precision`` p a leaf of n
training rows gets cells of ``m = max(1, ceil(p * n))`` rows each. The interior cell boundaries are the
midpoints between the sorted values at ranks m, 2m, ... and their successors; a boundary that would fall
between tied values is dropped (its two cells merge). Each cell's mass is the fraction of the leaf's rows in it,
so every cell has positive density. The outer edges are the leaf's range (:func:`padded_range`, or the leaf's
partition cell on split variables), so the first and last cells stretch to them.

Symbolic variables get the empirical value frequencies of the leaf.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class Histograms:
    """Per-leaf cells of one variable: ``edges [L, K+1]`` (rows padded by repeating the last edge),
    ``counts [L, K]`` training rows per cell, and ``cells [L]`` the number of real cells of each leaf."""

    edges: Tensor
    counts: Tensor
    cells: Tensor

    def leaf(self, l: int) -> tuple[Tensor, Tensor]:
        """``(edges [k+1], counts [k])`` of leaf ``l``."""
        k = int(self.cells[l])
        return self.edges[l, : k + 1], self.counts[l, :k]


def narrow_width(values: Tensor, precision: float) -> float:
    """Width of the single cell a constant sample gets: ``precision`` times the column's range, or times
    ``max(|value|, 1)`` where the whole column is constant. Always positive and finite."""
    lo, hi = float(values.min()), float(values.max())
    scale = hi - lo if hi > lo else max(abs(lo), 1.0)
    return precision * scale


def padded_range(lo: Tensor, hi: Tensor, n: Tensor, narrow: float) -> tuple[Tensor, Tensor]:
    """``[lo - pad, hi + pad)`` for samples of ``n`` rows with extremes ``lo``/``hi`` (all ``[L]``).

    ``pad = (hi - lo) / (n - 1)``, the mean gap between neighbouring sorted samples: for uniform data it is an
    unbiased estimate of the distance from the extreme sample to the end of the support. Where the samples are
    all equal it is ``narrow / 2``. The edges are moved at least one float step outwards, so the largest
    training value has positive density on the half-open interval.
    """
    spread = hi - lo
    pad = torch.where(spread > 0, spread / (n.to(lo.dtype) - 1).clamp_min(1), narrow / 2)
    low = torch.minimum(lo - pad, torch.nextafter(lo, torch.full_like(lo, -math.inf)))
    high = torch.maximum(hi + pad, torch.nextafter(hi, torch.full_like(hi, math.inf)))
    return low, high


def leaf_extremes(values: Tensor, leaf: Tensor, num_leaves: int) -> tuple[Tensor, Tensor, Tensor]:
    """``(min [L], max [L], rows [L])`` of ``values [N]`` per leaf (``leaf [N]`` in 0..L-1)."""
    lo = torch.full((num_leaves,), math.inf, dtype=values.dtype).scatter_reduce(0, leaf, values, "amin")
    hi = torch.full((num_leaves,), -math.inf, dtype=values.dtype).scatter_reduce(0, leaf, values, "amax")
    return lo, hi, torch.bincount(leaf, minlength=num_leaves)


def quantile_histograms(
    values: Tensor, leaf: Tensor, num_leaves: int, low: Tensor, high: Tensor, precision: float
) -> Histograms:
    """Equal-frequency histograms of ``values [N]`` per leaf, spanning ``[low[l], high[l])``.

    Every leaf must hold at least one row and ``low[l] <= values < high[l]`` for its rows.
    """
    order = torch.sort(values, stable=True).indices
    order = order[torch.sort(leaf[order], stable=True).indices]
    v, owner = values[order], leaf[order]
    rows = torch.bincount(leaf, minlength=num_leaves)
    start = torch.cumsum(rows, 0) - rows
    rank = torch.arange(v.numel()) - start[owner]
    per_cell = torch.ceil(precision * rows.to(v.dtype) - 1e-9).long().clamp_min(1)
    nxt = torch.cat([v[1:], v[-1:]])
    boundary = ((rank + 1) % per_cell[owner] == 0) & (rank + 1 < rows[owner]) & (v < nxt)
    mid = (v + nxt) / 2
    cut = torch.where(mid > v, mid, nxt)
    before = torch.cumsum(boundary.long(), 0) - boundary.long()  # boundaries strictly before each row
    cell = before - before[start[owner]]
    cells = torch.bincount(owner[boundary], minlength=num_leaves) + 1
    k = int(cells.max())
    counts = torch.zeros(num_leaves, k, dtype=v.dtype)
    counts.index_put_((owner, cell), torch.ones_like(v), accumulate=True)
    edges = high.unsqueeze(1).expand(num_leaves, k + 1).clone()
    edges[:, 0] = low
    edges[owner[boundary], cell[boundary] + 1] = cut[boundary]
    return Histograms(edges, counts, cells)


def value_counts(codes: Tensor, leaf: Tensor, num_leaves: int, size: int) -> Tensor:
    """``[L, size]`` occurrences of each code per leaf."""
    counts = torch.zeros(num_leaves * size, dtype=torch.float64)
    counts.index_add_(0, leaf * size + codes.long(), torch.ones(codes.numel(), dtype=torch.float64))
    return counts.reshape(num_leaves, size)
