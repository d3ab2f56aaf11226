"""Leaf distributions of a JPT, fitted for all leaves at once.

Continuous variables get piecewise-uniform densities made of equal-frequency cells ("quantile cells"):

* A leaf of n rows split into K cells has its interior boundaries after the sorted ranks
  ``r_j = round(j * n / K)``, j = 1..K-1, each at the midpoint between the values at ranks r_j and r_j + 1; a
  boundary between tied values is dropped (its two cells merge). Each cell's mass is its share of the rows,
  so every cell has positive density. The outer edges are the leaf's range, and the first and last cells
  stretch to them.
* ``precision`` p is the finest resolution: K is at most ``floor(1 / p)`` (and at most n), so a cell holds at
  least about a fraction p of the leaf's rows. Among ``K_max, K_max // 2, K_max // 4, ..., 1`` the leaf takes
  the K of highest leave-one-out log-likelihood ``sum_k c_k log((c_k - 1) / ((n - 1) w_k))`` (``c_k`` rows in
  a cell of width ``w_k``), which never picks cells of single rows. Ties keep the finer K.
* Range: the leaf's *cell* is its partition cell on a split (feature) variable and the root's range (the
  padded range of all rows) on any other. The quantile cells cover the padded range of the leaf's rows
  (:func:`padded_range`) cut to the cell, plus two tail cells out to the cell's bounds, one per side where
  the cell reaches further, that hold one pseudo-row each: by the rule of succession, after n exchangeable
  draws the next one falls beyond the largest (or smallest) with probability 1/(n+1). So the leaf covers
  exactly its cell, and a held-out value inside the training range never gets zero density. On a feature
  the cell count K is chosen with the end cells stretched to the partition cell (the rule before the tails
  came), elsewhere on the padded range (see docs/jpt.md for why).

Symbolic variables get the leaf's value counts, plus one pseudo-row shared equally by the values of the leaf's
cell (all values, or on a split variable those routed to the leaf) that none of its rows has: the same rule of
succession as the tails, so no value routed to a leaf has probability zero there.

Effect thresholds (``fit_jpt(..., effect_events={z: tau})``) keep events ``z >= tau`` exact: every leaf's
cells of ``z`` get an edge at each ``tau`` inside its range (a cell holding ``tau`` is cut in two, its mass
split by width), which cuts the range into *sides*. Each side's mass is then set by the rule of the symbolic
values, as if the side were a value: its share of the leaf's rows, plus an equal part of one pseudo-row
shared by the sides none of its rows falls in; within a side the cells keep their relative masses (tails
included). So P(z >= tau | leaf) is what a symbolic column ``z >= tau`` fitted on the same leaves would give:
the leaf's share of rows with ``z >= tau``, or the pseudo-row's part where the leaf has none or only such rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class Histograms:
    """Per-leaf cells of one variable: ``edges [L, K+1]`` (rows padded by repeating the last edge),
    ``counts [L, K]`` (pseudo-)rows per cell, and ``cells [L]`` the number of real cells of each leaf."""

    edges: Tensor
    counts: Tensor
    cells: Tensor

    def leaf(self, l: int) -> tuple[Tensor, Tensor]:
        """``(edges [k+1], counts [k])`` of leaf ``l``."""
        k = int(self.cells[l])
        return self.edges[l, : k + 1], self.counts[l, :k]

    def rows(self, index: Tensor) -> Histograms:
        """The histograms of the leaves ``index [M]``, in that order."""
        return Histograms(self.edges.index_select(0, index), self.counts.index_select(0, index),
                          self.cells.index_select(0, index))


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


def quantile_histograms(values: Tensor, group: Tensor, num: int, scored: tuple[Tensor, Tensor],
                        core: tuple[Tensor, Tensor], cell: tuple[Tensor, Tensor], precision: float) -> Histograms:
    """The quantile-cell histograms of ``num`` groups of rows (``values [N]``, ``group [N]`` in 0..G-1, every
    group holding a row), by the rules of the module docstring: K chosen by leave-one-out on the ``scored``
    range, the cells written on the ``core`` range (``low <= values < high``), plus a one-pseudo-row tail out
    to each bound of ``cell`` that reaches further (each a pair ``(low [G], high [G])``). Compiled
    (:mod:`torch_causal_pc.accel.leaf_histograms`)."""
    from ..accel.leaf_histograms import leaf_histograms  # lazy: numba loads on the first fit

    return Histograms(*leaf_histograms(values, group, num, scored, core, cell, precision))


def with_unseen_values(counts: Tensor, cell: Tensor) -> Tensor:
    """``counts [L, V]`` plus one pseudo-row spread evenly over the values of ``cell [L, V]`` (bool) that
    have no rows; leaves that have seen every value of their cell are unchanged."""
    unseen = cell & (counts == 0)
    k = unseen.sum(1, keepdim=True)
    return counts + torch.where(unseen, 1.0 / k.clamp_min(1).to(counts.dtype), 0.0)


def value_counts(codes: Tensor, leaf: Tensor, num_leaves: int, size: int) -> Tensor:
    """``[L, size]`` occurrences of each code per leaf."""
    counts = torch.zeros(num_leaves * size, dtype=torch.float64)
    counts.index_add_(0, leaf * size + codes.long(), torch.ones(codes.numel(), dtype=torch.float64))
    return counts.reshape(num_leaves, size)


def with_cuts(hist: Histograms, thresholds: Tensor, values: Tensor, leaf: Tensor) -> Histograms:
    """Edges at the sorted ``thresholds [T]`` in every leaf whose range holds them, and side masses by the
    symbolic rule (see the module docstring); ``values [N]`` and ``leaf [N]`` are the training rows."""
    for tau in thresholds.tolist():
        hist = _cut_at(hist, tau)
    num_leaves, width = hist.counts.shape
    sides = thresholds.numel() + 1
    real = torch.arange(width).unsqueeze(0) < hist.cells.unsqueeze(1)  # [L, K]
    side_of_cell = torch.searchsorted(thresholds.to(hist.edges.dtype), hist.edges[:, :-1].contiguous(), right=True)
    flat = (torch.arange(num_leaves).unsqueeze(1) * sides + side_of_cell)[real]
    present = torch.zeros(num_leaves * sides, dtype=torch.bool).index_fill_(0, flat, True).reshape(-1, sides)
    cell_total = torch.zeros(num_leaves * sides, dtype=hist.counts.dtype).index_add_(0, flat, hist.counts[real])
    side_of_row = torch.searchsorted(thresholds.to(values.dtype), values.contiguous(), right=True)
    rows = torch.bincount(leaf * sides + side_of_row, minlength=num_leaves * sides).reshape(-1, sides)
    rows = rows.to(hist.counts.dtype)
    mass = with_unseen_values(rows, present)  # [L, sides], in rows (pseudo-rows included)
    scale = torch.where(cell_total > 0, mass.reshape(-1) / cell_total.clamp_min(1e-300), 0.0)
    counts = hist.counts.clone()
    counts[real] = hist.counts[real] * scale[flat]
    return Histograms(hist.edges, counts, hist.cells)


def _cut_at(hist: Histograms, tau: float) -> Histograms:
    """``hist`` with an edge at ``tau`` in every leaf whose cells hold it strictly inside one cell; that cell's
    count is split in proportion to the two parts' widths."""
    num_leaves, width = hist.counts.shape
    edges, counts, cells = hist.edges, hist.counts, hist.cells
    first = edges[:, 0]
    last = edges.gather(1, cells.unsqueeze(1)).squeeze(1)
    k = (edges[:, 1:] <= tau).sum(1).clamp(max=width - 1)  # the cell [e_k, e_k+1) holding tau, if inside
    lo = edges.gather(1, k.unsqueeze(1)).squeeze(1)
    cut = (first < tau) & (tau < last) & (lo < tau)  # strictly inside a cell (not on an edge)
    if not bool(cut.any()):
        return hist
    column = torch.arange(width + 2).unsqueeze(0)  # new edge positions 0 .. width + 1
    kk = k.unsqueeze(1)
    shifted = torch.cat([edges, edges[:, -1:]], 1)  # [L, K+2]: room for one more edge
    source = torch.where(column <= kk, column, column - 1).clamp(max=width)
    new_edges = shifted.gather(1, source)
    new_edges = torch.where(column == kk + 1, torch.full_like(new_edges, tau), new_edges)
    new_edges = torch.where(cut.unsqueeze(1), new_edges, shifted)
    hi = edges.gather(1, (k + 1).unsqueeze(1)).squeeze(1)
    share = ((tau - lo) / torch.where(cut, hi - lo, 1.0)).to(counts.dtype)  # part of cell k below tau
    padded = torch.cat([counts, torch.zeros(num_leaves, 1, dtype=counts.dtype)], 1)  # [L, K+1]
    cell_col = column[:, : width + 1]
    source_c = torch.where(cell_col <= kk, cell_col, cell_col - 1)
    new_counts = padded.gather(1, source_c)
    c_k = counts.gather(1, kk).squeeze(1)
    new_counts = torch.where(cell_col == kk, (c_k * share).unsqueeze(1), new_counts)
    new_counts = torch.where(cell_col == kk + 1, (c_k * (1 - share)).unsqueeze(1), new_counts)
    new_counts = torch.where(cut.unsqueeze(1), new_counts, padded)
    return Histograms(new_edges, new_counts, cells + cut.long())


def cdf_at(hist: Histograms, t: Tensor) -> Tensor:
    """``[L, M]`` each leaf's normalised cdf at the points ``t [L, M]`` of its own row (0 below its edges, 1
    above them, linear inside a cell)."""
    cumulative = torch.cat([torch.zeros_like(hist.counts[:, :1]), hist.counts.cumsum(1)], 1)  # [L, K+1]
    total = cumulative.gather(1, hist.cells.unsqueeze(1))
    k = (torch.searchsorted(hist.edges, t.contiguous(), right=True)).clamp(1, hist.counts.shape[1])
    e0, e1 = hist.edges.gather(1, k - 1), hist.edges.gather(1, k)
    c0, c1 = cumulative.gather(1, k - 1), cumulative.gather(1, k)
    width = e1 - e0
    frac = torch.where(width > 0, ((t - e0) / torch.where(width > 0, width, 1.0)).clamp(0, 1), 1.0)
    return (c0 + frac * (c1 - c0)) / total


def densities_at(hist: Histograms, t: Tensor) -> Tensor:
    """``[L, M]`` each leaf's normalised density at the points ``t [L, M]`` of its own row (cells are
    half-open, ``[e_k, e_k+1)``; 0 outside the edges)."""
    cell = torch.searchsorted(hist.edges, t.contiguous(), right=True) - 1
    inside = (cell >= 0) & (cell < hist.cells.unsqueeze(1))
    k = cell.clamp(0, hist.counts.shape[1] - 1)
    width = hist.edges.gather(1, k + 1) - hist.edges.gather(1, k)
    mass = hist.counts.gather(1, k) / hist.counts.sum(1, keepdim=True)
    return torch.where(inside & (width > 0), mass / torch.where(width > 0, width, 1.0), 0.0)


def density_at(hist: Histograms, leaf: Tensor, values: Tensor) -> Tensor:
    """``[M]`` the normalised density of leaf ``leaf[m]``'s histogram at ``values[m]``."""
    return densities_at(hist.rows(leaf), values.unsqueeze(1)).squeeze(1)


def range_of(hist: Histograms) -> tuple[Tensor, Tensor]:
    """``(low [L], high [L])``: the first and the last edge of each leaf's cells."""
    return hist.edges[:, 0], hist.edges.gather(1, hist.cells.unsqueeze(1)).squeeze(1)


def mass_between(hist: Histograms, low: Tensor, high: Tensor) -> Tensor:
    """``[L]`` each leaf's normalised mass in ``[low, high)`` (``[L]`` each)."""
    cdf = cdf_at(hist, torch.stack([low, high], 1))
    return cdf[:, 1] - cdf[:, 0]


def mixture(fine: Histograms, coarse: Histograms, weight: float) -> Histograms:
    """``(1 - weight) fine + weight coarse'`` per leaf, where ``coarse'`` is ``coarse`` cut to ``fine``'s range
    and renormalised (both ``[L]``; ``coarse`` must have positive mass there). The result lives on the union of
    both edge sets inside ``fine``'s range, where both densities are constant, so each cell's mass is its
    width times the mixed density (no difference of cdfs); its counts are masses (summing to 1)."""
    low, high = range_of(fine)
    points = torch.cat([fine.edges, coarse.edges.clamp(low.unsqueeze(1), high.unsqueeze(1))], 1).sort(1).values
    new = torch.cat([torch.ones_like(points[:, :1], dtype=torch.bool), points[:, 1:] > points[:, :-1]], 1)
    column = new.long().cumsum(1) - 1  # where each distinct point goes; the others write the last edge last
    edges = points[:, -1:].expand_as(points).clone()  # padding repeats the last edge
    edges.scatter_(1, torch.where(new, column, column.shape[1] - 1), torch.where(new, points, points[:, -1:]))
    start = edges[:, :-1]
    inside = mass_between(coarse, low, high).unsqueeze(1)
    density = (1 - weight) * densities_at(fine, start) + weight * densities_at(coarse, start) / inside
    return Histograms(edges, (edges[:, 1:] - start) * density, new.sum(1) - 1)
