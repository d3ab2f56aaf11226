"""Greedy C4.5-style tree growth, one tree level at a time, vectorised over nodes and split candidates.

Impurity: a numeric target's impurity is its variance, a symbolic target's is its Gini index, which is the
summed variance of the value indicators. Both are written as sums of squared deviations (SSE) of "target
columns" (a numeric target is one column, a symbolic one its one-hot columns), so one code path scores both.
A split's score is the mean over targets of the *relative* impurity reduction
``(SSE_parent - SSE_left - SSE_right) / SSE_parent`` (0 for a target that is constant in the node). With the
columns centred on the node mean, a column's reduction is ``S_left^2 * n / (n_left * n_right)``, where
``S_left`` is the sum of the centred column over the left side: one cumulative sum scores every threshold.

Candidates: for a continuous feature every boundary between two distinct sorted values of the node (scored all
at once from segmented cumulative sums over the rows sorted by (node, value)); for a symbolic feature every
threshold on its value codes, i.e. ``{values before v} | {v and after}`` in the variable's value order (scored
from per-(node, value) sums). Code-contiguous sides are what the core's compile step recognises as disjoint
supports (it compares code ranges), so every split stays visible to its partition detection and routing.
A node splits on the best candidate whose two sides both hold at least ``min_samples_leaf`` rows, if its score
exceeds ``min_impurity_improvement`` and ``max_depth`` allows. Ties go to the lowest feature index, then the
smallest threshold: growth is deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class SplitRule:
    """Settings of :func:`grow_tree` (``min_samples_leaf`` already resolved to a row count)."""

    min_samples_leaf: int
    min_impurity_improvement: float
    max_depth: int | None


@dataclass
class Tree:
    """A grown tree; nodes are numbered breadth first, the root is 0.

    ``left[i]``/``right[i]`` are child ids (-1 for a leaf), ``parent[i]`` the parent's (-1 for the root); a
    split sends a row left when ``x[feature] < threshold`` (continuous) or ``x[feature] in left_codes``
    (symbolic). ``node_low``/``node_high`` ``[nodes, D]`` are each node's partition cell on the continuous
    columns (the root's padded range on those the tree never cuts; infinite on symbolic ones) and
    ``node_codes [nodes, D, V]`` its cell on the symbolic columns (True for the codes routed to it).
    ``leaf_of_row [N]`` gives each training row's leaf number (0..L-1), ``leaf_node [L]`` the node of each
    leaf.
    """

    left: list[int]
    right: list[int]
    parent: list[int]
    feature: list[int]
    threshold: list[float]
    left_codes: list[tuple[int, ...] | None]
    count: list[int]
    leaf_of_row: Tensor
    leaf_node: list[int]
    node_low: Tensor
    node_high: Tensor
    node_codes: Tensor

    @property
    def leaf_low(self) -> Tensor:
        """``[L, D]`` each leaf's partition cell, lower bounds."""
        return self.node_low[self.leaf_node]

    @property
    def leaf_high(self) -> Tensor:
        """``[L, D]`` each leaf's partition cell, upper bounds."""
        return self.node_high[self.leaf_node]

    @property
    def leaf_codes(self) -> Tensor:
        """``[L, D, V]`` each leaf's cell on the symbolic columns."""
        return self.node_codes[self.leaf_node]

    def route(self, x: Tensor) -> Tensor:
        """``[M]`` the leaf number (0..L-1) of each row of ``x [M, D]`` (rows outside the root cell go to the
        leaf their side of every threshold leads to), one batched step per tree level."""
        left = torch.tensor(self.left)
        is_symbolic = torch.tensor([codes is not None for codes in self.left_codes])
        feature = torch.tensor(self.feature).clamp_min(0)
        threshold = torch.tensor(self.threshold, dtype=x.dtype)
        width = self.node_codes.shape[2]
        goes_left = torch.zeros(len(self.left), width, dtype=torch.bool)  # symbolic splits: codes sent left
        for node, codes in enumerate(self.left_codes):
            if codes is not None:
                goes_left[node, list(codes)] = True
        leaf_number = torch.full((len(self.left),), -1, dtype=torch.long)
        leaf_number[self.leaf_node] = torch.arange(len(self.leaf_node))
        node = torch.zeros(x.shape[0], dtype=torch.long)
        inner = left.index_select(0, node) >= 0
        while bool(inner.any()):
            at = node[inner]
            value = x[inner].gather(1, feature.index_select(0, at).unsqueeze(1)).squeeze(1)
            code = torch.where(is_symbolic.index_select(0, at), value, 0.0).long().clamp(0, width - 1)
            to_left = torch.where(is_symbolic.index_select(0, at), goes_left[at, code], value < threshold[at])
            node[inner] = torch.where(to_left, left[at], left[at] + 1)  # the right child follows the left one
            inner = left.index_select(0, node) >= 0
        return leaf_number.index_select(0, node)


def target_columns(x: Tensor, targets: list[int], sizes: list[int]) -> tuple[Tensor, Tensor]:
    """``(y [N, Q], owner [Q])``: target columns (numeric ones centred, symbolic ones one-hot) and the target
    (0..G-1) each column belongs to. ``sizes[d]``: 0 for a continuous column, else its values."""
    columns, owner = [], []
    for g, col in enumerate(targets):
        if sizes[col]:
            columns.append(torch.nn.functional.one_hot(x[:, col].long(), sizes[col]).to(x.dtype))
            owner += [g] * sizes[col]
        else:
            columns.append((x[:, col] - x[:, col].mean()).unsqueeze(1))
            owner.append(g)
    return torch.cat(columns, 1), torch.tensor(owner, dtype=torch.long)


def grow_tree(
    x: Tensor,
    sizes: list[int],
    features: list[int],
    targets: list[int],
    rule: SplitRule,
    root_low: Tensor,
    root_high: Tensor,
) -> Tree:
    """Grows the tree on rows ``x [N, D]`` (float64, symbolic columns as codes).

    ``features``/``targets``: column ids; ``sizes[d]``: 0 for continuous columns, else the number of values;
    ``root_low``/``root_high`` ``[D]``: the root's partition cell on the continuous features.
    """
    return _Grower(x, sizes, features, targets, rule).grow(root_low, root_high)


class _Grower:
    def __init__(
        self, x: Tensor, sizes: list[int], features: list[int], targets: list[int], rule: SplitRule
    ) -> None:
        self.x, self.sizes, self.rule = x, sizes, rule
        self.features = features
        self.continuous = [f for f in features if not sizes[f]]
        self.y, self.owner = target_columns(x, targets, sizes)
        self.left: list[int] = []
        self.right: list[int] = []
        self.parent: list[int] = []
        self.feature: list[int] = []
        self.threshold: list[float] = []
        self.left_codes: list[tuple[int, ...] | None] = []
        self.count: list[int] = []

    def grow(self, root_low: Tensor, root_high: Tensor) -> Tree:
        from ..accel import split_search  # lazy: numba loads on the first fit

        self.kernels = split_search
        n, d = self.x.shape
        rows = torch.arange(n)
        # active rows sorted by (node, value), one order per continuous feature
        orders = (
            torch.stack([torch.sort(self.x[:, f], stable=True).indices for f in self.continuous])
            if self.continuous
            else torch.empty(0, n, dtype=torch.long)
        )
        node_of_row = torch.zeros(n, dtype=torch.long)
        ids = torch.zeros(1, dtype=torch.long)
        low, high = root_low.unsqueeze(0).clone(), root_high.unsqueeze(0).clone()
        vmax = max(max(self.sizes), 1)
        codes = (torch.arange(vmax).unsqueeze(0) < torch.tensor(self.sizes).unsqueeze(1)).unsqueeze(
            0
        )  # [1, D, V]
        self._new_nodes(1, torch.tensor([n]))
        self.parent[0] = -1
        leaf_of_row = torch.full((n,), -1, dtype=torch.long)
        leaf_node: list[int] = []
        node_low, node_high, node_codes = [], [], []  # per level, the cells of its nodes (ids consecutive)
        depth = 0
        while ids.numel():
            node_low.append(low)
            node_high.append(high)
            node_codes.append(codes)
            counts = torch.bincount(node_of_row[rows], minlength=ids.numel())
            if self.rule.max_depth is not None and depth >= self.rule.max_depth:
                score = torch.full((ids.numel(),), -math.inf, dtype=self.x.dtype)
                best = None
            else:
                score, best = self._best_splits(rows, node_of_row, counts, orders)
            splits = score > self.rule.min_impurity_improvement
            # nodes that stop become leaves
            stop = torch.nonzero(~splits).flatten()
            leaf_index = torch.full((ids.numel(),), -1, dtype=torch.long)
            leaf_index[stop] = len(leaf_node) + torch.arange(stop.numel())
            nodes = node_of_row.index_select(0, rows)  # (index_select: 2-3x faster than t[index] on 1-D)
            stopped = rows[~splits.index_select(0, nodes)]
            leaf_of_row[stopped] = leaf_index[node_of_row[stopped]]
            leaf_node += ids[stop].tolist()
            if not splits.any():
                break
            parents = torch.nonzero(splits).flatten()
            child, orders = self.kernels.split_rows(self.x, rows, node_of_row, splits, best["feature"],
                                                    best["threshold"], best["left_mask"], self.sizes, orders)
            keep = child >= 0
            child_counts = torch.bincount(child[keep], minlength=2 * parents.numel())
            first_child = len(self.count)
            self._new_nodes(2 * parents.numel(), child_counts)
            self._record_splits(ids[parents], parents, best, first_child)
            low, high, codes = self._child_cells(low, high, codes, parents, best)
            node_of_row[rows[keep]] = child[keep]
            rows = rows[keep]
            ids = first_child + torch.arange(2 * parents.numel())
            depth += 1
        return Tree(
            self.left,
            self.right,
            self.parent,
            self.feature,
            self.threshold,
            self.left_codes,
            self.count,
            leaf_of_row,
            leaf_node,
            torch.cat(node_low),
            torch.cat(node_high),
            torch.cat(node_codes),
        )

    # -- bookkeeping ---------------------------------------------------------------------------------
    def _new_nodes(self, k: int, counts: Tensor) -> None:
        self.left += [-1] * k
        self.right += [-1] * k
        self.parent += [-1] * k
        self.feature += [-1] * k
        self.threshold += [math.nan] * k
        self.left_codes += [None] * k
        self.count += counts.tolist()

    def _record_splits(self, node_ids: Tensor, parents: Tensor, best: dict, first_child: int) -> None:
        for j, (node, local) in enumerate(zip(node_ids.tolist(), parents.tolist(), strict=True)):
            self.left[node], self.right[node] = first_child + 2 * j, first_child + 2 * j + 1
            self.parent[first_child + 2 * j] = self.parent[first_child + 2 * j + 1] = node
            f = int(best["feature"][local])
            self.feature[node] = f
            if self.sizes[f]:
                self.left_codes[node] = tuple(
                    torch.nonzero(best["left_mask"][local, : self.sizes[f]]).flatten().tolist()
                )
            else:
                self.threshold[node] = float(best["threshold"][local])

    def _child_cells(
        self, low: Tensor, high: Tensor, codes: Tensor, parents: Tensor, best: dict
    ) -> tuple[Tensor, Tensor, Tensor]:
        """The children's partition cells: bounds ``[2P, D]`` on continuous columns, codes ``[2P, D, V]``."""
        low, high, codes = (t[parents].repeat_interleave(2, 0) for t in (low, high, codes))
        feature = best["feature"][parents]
        numeric = torch.tensor([not self.sizes[f] for f in feature.tolist()], dtype=torch.bool)
        k = torch.nonzero(numeric).flatten()
        threshold = best["threshold"][parents][k]
        high[2 * k, feature[k]] = threshold
        low[2 * k + 1, feature[k]] = threshold
        j = torch.nonzero(~numeric).flatten()
        if j.numel():
            left = best["left_mask"][parents][j]
            width = min(left.shape[1], codes.shape[2])
            codes[2 * j, feature[j], :width] &= left[:, :width]
            codes[2 * j + 1, feature[j], :width] &= ~left[:, :width]
        return low, high, codes

    # -- split search --------------------------------------------------------------------------------
    def _best_splits(
        self, rows: Tensor, node_of_row: Tensor, counts: Tensor, orders: Tensor
    ) -> tuple[Tensor, dict]:
        """Best score ``[A]`` per active node and the winning split's feature/threshold/left_mask, by the
        compiled level search (:mod:`torch_causal_pc.accel.split_search`)."""
        score, feature, threshold, left = self.kernels.level_splits(
            self.x, self.y, self.owner, rows, node_of_row, counts, orders, self.features, self.continuous,
            self.sizes, self.rule.min_samples_leaf,
        )
        return score, {"feature": feature, "threshold": threshold, "left_mask": left}


def left_subsets(v: int) -> Tensor:
    """``[V-1, V]`` bool rows: the candidate left sides ``{codes < t}``, t = 1..V-1, of a split on a
    ``v``-valued variable."""
    return torch.arange(v).unsqueeze(0) < torch.arange(1, v).unsqueeze(1)
