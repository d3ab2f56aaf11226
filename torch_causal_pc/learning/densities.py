"""The leaf densities of one grown tree, for every variable: each leaf's own, and the coarse density it is
shrunk toward (its parent node's, cut to the leaf's cell), with what fitting and cross-validation ask of them.

A leaf's density of variable ``d`` after smoothing with weight ``lam`` is

    (1 - lam) p_leaf(x) + lam p_parent(x | x in the leaf's cell)

where ``p_parent`` is fitted by the same rules (:mod:`.leaf_density`) on the rows of the leaf's parent node, on
the parent's cell, and the leaf's cell is its partition cell on a feature and the root's range on any other
variable (for a symbolic variable: the codes routed to the leaf, all codes on a non-feature). Both densities
are positive on exactly the leaf's cell, so the mixture has the leaf's support: the tree's partition and its
routing do not change. ``lam = 0`` is the unsmoothed leaf, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from .leaf_density import (
    Histograms,
    density_at,
    leaf_extremes,
    mass_between,
    mixture,
    padded_range,
    quantile_histograms,
    range_of,
    value_counts,
    with_cuts,
    with_unseen_values,
)
from .splits import Tree


@dataclass
class DensitySettings:
    """Per column: ``sizes`` (0 continuous, else the number of values), ``precisions``, the effect
    ``thresholds`` ``{column: [T]}``; and the tree's ``features``."""

    sizes: list[int]
    precisions: list[float]
    thresholds: dict[int, Tensor]
    features: set[int]


@dataclass
class ColumnDensities:
    """One variable's densities in the ``L`` leaves of a tree.

    Continuous: ``leaf`` and ``coarse`` are :class:`Histograms` ``[L]`` (``coarse`` row ``l`` is the parent's
    histogram, whose range holds leaf ``l``'s cell). Symbolic: ``[L, V]`` probabilities (``coarse`` already cut
    to the leaf's codes and renormalised).
    """

    leaf: Histograms | Tensor
    coarse: Histograms | Tensor

    @property
    def symbolic(self) -> bool:
        return isinstance(self.leaf, Tensor)

    def smoothed(self, lam: float) -> Histograms | Tensor:
        """The leaf densities shrunk with weight ``lam`` in [0, 1] (``leaf`` itself for 0): histograms whose
        counts are masses, or ``[L, V]`` probabilities."""
        if lam == 0:
            return self.leaf
        if self.symbolic:
            return (1 - lam) * _normalised(self.leaf) + lam * self.coarse
        return mixture(self.leaf, self.coarse, lam)

    def at(self, leaf: Tensor, values: Tensor) -> tuple[Tensor, Tensor]:
        """``(fine [M], coarse [M])``: the leaf's and the coarse density (probability for a symbolic variable)
        of row ``m``'s leaf ``leaf[m]`` at ``values[m]``; the smoothed density is their mixture."""
        if self.symbolic:
            codes = values.long().unsqueeze(1)
            return (_normalised(self.leaf).index_select(0, leaf).gather(1, codes).squeeze(1),
                    self.coarse.index_select(0, leaf).gather(1, codes).squeeze(1))
        low, high = range_of(self.leaf)
        inside = (values >= low.index_select(0, leaf)) & (values < high.index_select(0, leaf))
        coarse = torch.where(inside, density_at(self.coarse, leaf, values), 0.0)
        mass = mass_between(self.coarse, low, high).index_select(0, leaf)
        return density_at(self.leaf, leaf, values), coarse / mass


def fit_densities(x: Tensor, tree: Tree, settings: DensitySettings, narrow: list[float],
                  root: tuple[Tensor, Tensor], coarse: bool) -> list[ColumnDensities]:
    """Every column's :class:`ColumnDensities` for the tree grown on rows ``x [N, D]``; ``narrow[d]`` is the
    width a constant sample of column ``d`` gets, ``root`` the root cell ``(low [D], high [D])``. Without
    ``coarse`` the coarse densities are the leaves' own (no parent fit: what an unsmoothed fit needs)."""
    parent_node, group_of_leaf = _parents(tree)
    group_of_row = group_of_leaf.index_select(0, tree.leaf_of_row)
    out = []
    for d in range(x.shape[1]):
        leaf = _fit_column(x[:, d], d, tree.leaf_of_row, tree.leaf_node, tree, settings, narrow[d], root)
        if not coarse:
            out.append(ColumnDensities(leaf, _normalised(leaf) if settings.sizes[d] else leaf))
            continue
        parent = _fit_column(x[:, d], d, group_of_row, parent_node, tree, settings, narrow[d], root)
        if settings.sizes[d]:  # the parent's probabilities on the leaf's codes, renormalised
            cell = tree.leaf_codes[:, d, : settings.sizes[d]]
            kept = parent.index_select(0, group_of_leaf) * cell
            out.append(ColumnDensities(leaf, kept / kept.sum(1, keepdim=True)))
        else:
            out.append(ColumnDensities(leaf, parent.rows(group_of_leaf)))
    return out


def _parents(tree: Tree) -> tuple[list[int], Tensor]:
    """``(nodes [G], group [L])``: the distinct parent nodes of the leaves (the root for a tree that is one
    leaf) and each leaf's position among them."""
    parent = [max(tree.parent[node], 0) for node in tree.leaf_node]
    nodes = sorted(set(parent))
    position = {node: g for g, node in enumerate(nodes)}
    return nodes, torch.tensor([position[p] for p in parent], dtype=torch.long)


def _fit_column(values: Tensor, d: int, group: Tensor, nodes: list[int], tree: Tree, settings: DensitySettings,
                narrow: float, root: tuple[Tensor, Tensor]) -> Histograms | Tensor:
    """The densities of column ``d`` fitted on the rows of each group (``group [N]`` in 0..G-1; group ``g`` is
    tree node ``nodes[g]``, whose cell it covers): :class:`Histograms` ``[G]``, or ``[G, V]`` counts with the
    unseen values' pseudo-row."""
    num = len(nodes)
    if settings.sizes[d]:
        counts = value_counts(values, group, num, settings.sizes[d])
        return with_unseen_values(counts, tree.node_codes[nodes, d, : settings.sizes[d]])
    # the group's cell: its partition cell on a feature, the root's range on any other variable
    if d in settings.features:
        cell_low, cell_high = tree.node_low[nodes, d], tree.node_high[nodes, d]
    else:
        cell_low, cell_high = root[0][d].expand(num), root[1][d].expand(num)
    # the rows' padded range inside the cell, with pseudo-row tails out to the cell's bounds; the cell count
    # is chosen on the whole partition cell on a feature (see :mod:`.leaf_density`), on that range elsewhere
    lo, hi, rows = leaf_extremes(values, group, num)
    low, high = padded_range(lo, hi, rows, narrow)
    low, high = torch.maximum(low, cell_low), torch.minimum(high, cell_high)
    scored = (cell_low, cell_high) if d in settings.features else (low, high)
    histograms = quantile_histograms(values, group, num, scored, (low, high), (cell_low, cell_high),
                                     settings.precisions[d])
    if d in settings.thresholds:
        histograms = with_cuts(histograms, settings.thresholds[d], values, group)
    return histograms


def _normalised(counts: Tensor) -> Tensor:
    return counts / counts.sum(1, keepdim=True)
