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

CHUNK_ELEMENTS = 1 << 18  # scored (row, target column) entries per batch of continuous features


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
    """``(y [N, Q], groups [Q, G])``: target columns (numeric ones centred, symbolic ones one-hot) and the
    0/1 matrix mapping each column to its target. ``sizes[d]``: 0 for a continuous column, else its values."""
    columns, owner = [], []
    for g, col in enumerate(targets):
        if sizes[col]:
            columns.append(torch.nn.functional.one_hot(x[:, col].long(), sizes[col]).to(x.dtype))
            owner += [g] * sizes[col]
        else:
            columns.append((x[:, col] - x[:, col].mean()).unsqueeze(1))
            owner.append(g)
    groups = torch.nn.functional.one_hot(torch.tensor(owner), len(targets)).to(x.dtype)
    return torch.cat(columns, 1), groups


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
        self.y, self.groups = target_columns(x, targets, sizes)
        self.left: list[int] = []
        self.right: list[int] = []
        self.parent: list[int] = []
        self.feature: list[int] = []
        self.threshold: list[float] = []
        self.left_codes: list[tuple[int, ...] | None] = []
        self.count: list[int] = []

    def grow(self, root_low: Tensor, root_high: Tensor) -> Tree:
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
            go_left = self._route(rows, node_of_row, best)
            parents = torch.nonzero(splits).flatten()
            rank = torch.full((ids.numel(),), -1, dtype=torch.long)
            rank[parents] = torch.arange(parents.numel())
            keep = splits.index_select(0, nodes)
            child = 2 * rank.index_select(0, nodes) + (~go_left).long()
            child_counts = torch.bincount(child[keep], minlength=2 * parents.numel())
            first_child = len(self.count)
            self._new_nodes(2 * parents.numel(), child_counts)
            self._record_splits(ids[parents], parents, best, first_child)
            low, high, codes = self._child_cells(low, high, codes, parents, best)
            node_of_row[rows[keep]] = child[keep]
            orders = self._reorder(orders, node_of_row, splits, rows, keep)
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

    def _reorder(
        self, orders: Tensor, node_of_row: Tensor, splits: Tensor, rows: Tensor, keep: Tensor
    ) -> Tensor:
        """Drops rows of nodes that stopped and re-sorts by child, keeping the value order in each child."""
        if not orders.numel():
            return orders
        alive = torch.zeros(self.x.shape[0], dtype=torch.bool)
        alive[rows[keep]] = True
        kept = orders[alive.index_select(0, orders.reshape(-1)).reshape(orders.shape)].reshape(orders.shape[0], -1)
        child = node_of_row.index_select(0, kept.reshape(-1)).reshape(kept.shape)
        return kept.gather(1, torch.sort(child, dim=1, stable=True).indices)

    # -- split search --------------------------------------------------------------------------------
    def _best_splits(
        self, rows: Tensor, node_of_row: Tensor, counts: Tensor, orders: Tensor
    ) -> tuple[Tensor, dict]:
        """Best score ``[A]`` per active node and the winning split's feature/threshold/left_mask."""
        a = counts.numel()
        z, weight = self._centred(rows, node_of_row, counts)
        vmax = max([self.sizes[f] for f in self.features], default=1)
        continuous = self._continuous_all(orders, node_of_row, counts, z, weight)
        scores, thresholds, masks = [], [], []
        for f in self.features:
            if self.sizes[f]:
                s, mask = self._symbolic(f, rows, node_of_row, counts, z, weight)
                scores.append(s)
                thresholds.append(torch.full((a,), math.nan, dtype=self.x.dtype))
                masks.append(torch.nn.functional.pad(mask, (0, vmax - mask.shape[1])))
            else:
                s, t = continuous[self.continuous.index(f)]
                scores.append(s)
                thresholds.append(t)
                masks.append(torch.zeros(a, vmax, dtype=torch.bool))
        stacked = torch.stack(scores)
        which = stacked.argmax(0)  # first maximum: the lowest feature index wins ties
        local = torch.arange(a)
        score = stacked[which, local]
        best = {
            "feature": torch.tensor(self.features)[which],
            "threshold": torch.stack(thresholds)[which, local],
            "left_mask": torch.stack(masks)[which, local],
        }
        return score, best

    def _centred(self, rows: Tensor, node_of_row: Tensor, counts: Tensor) -> tuple[Tensor, Tensor]:
        """``(z [N, Q], weight [A, Q])``: target columns minus their node mean (exactly 0 where constant in
        the node), and per node and column ``1 / (G * SSE_parent)`` of the column's target (0 where that is
        0)."""
        nodes = node_of_row[rows]
        y = self.y.index_select(0, rows)
        q = y.shape[1]
        a = counts.numel()
        mean = torch.zeros(a, q, dtype=y.dtype).index_add_(0, nodes, y) / counts.unsqueeze(1)
        index = nodes.unsqueeze(1).expand(-1, q)
        hi = torch.full((a, q), -math.inf, dtype=y.dtype).scatter_reduce(0, index, y, "amax")
        lo = torch.full((a, q), math.inf, dtype=y.dtype).scatter_reduce(0, index, y, "amin")
        centred = torch.where((hi == lo).index_select(0, nodes), 0.0, y - mean.index_select(0, nodes))
        z = torch.zeros_like(self.y)
        z[rows] = centred
        parent = (
            torch.zeros(a, q, dtype=y.dtype).index_add_(0, nodes, centred * centred) @ self.groups
        )  # [A, G]
        inverse = torch.where(parent > 0, 1.0 / (parent * parent.shape[1]).clamp_min(1e-300), 0.0)
        return z, inverse @ self.groups.T

    def _continuous_all(
        self, orders: Tensor, node_of_row: Tensor, counts: Tensor, z: Tensor, weight: Tensor
    ) -> list[tuple[Tensor, Tensor]]:
        """``(best score [A], threshold [A])`` per continuous feature, features batched in chunks of about
        ``CHUNK_ELEMENTS`` scored entries."""
        if not self.continuous:
            return []
        per_feature = orders.shape[1] * z.shape[1]
        size = max(1, CHUNK_ELEMENTS // max(per_feature, 1))
        out: list[tuple[Tensor, Tensor]] = []
        for first in range(0, len(self.continuous), size):
            chunk = list(range(first, min(first + size, len(self.continuous))))
            best, threshold = self._continuous(chunk, orders[chunk], node_of_row, counts, z, weight)
            out += list(zip(best, threshold, strict=True))
        return out

    def _continuous(
        self, chunk: list[int], orders: Tensor, node_of_row: Tensor, counts: Tensor, z: Tensor, weight: Tensor
    ) -> tuple[Tensor, Tensor]:
        """Best cut per (feature, node) for the continuous features ``chunk`` (positions in
        ``self.continuous``), whose rows ``orders [F, M]`` are sorted by (node, value): ``[F, A]`` twice."""
        f, m = orders.shape
        a = counts.numel()
        columns = torch.tensor([self.continuous[i] for i in chunk])
        values = self.x.T[columns].gather(1, orders).reshape(-1)  # [F * M], segments by (feature, node)
        order = orders.reshape(-1)
        nodes = node_of_row.index_select(0, order)
        segment = (torch.arange(f).repeat_interleave(m) * a) + nodes
        starts = torch.cumsum(counts, 0) - counts
        base = (torch.arange(f).repeat_interleave(m) * m) + starts.index_select(0, nodes)
        n_left = torch.arange(f * m) - base + 1
        n_right = counts.index_select(0, nodes) - n_left
        msl = self.rule.min_samples_leaf
        nxt = torch.cat([values[1:], values[-1:]])
        at = torch.nonzero((n_left >= msl) & (n_right >= msl) & (values < nxt)).flatten()  # admissible cuts
        cumulative = torch.cat(
            [torch.zeros(1, z.shape[1], dtype=z.dtype), z.index_select(0, order).cumsum(0)]
        )
        left = cumulative.index_select(0, at + 1) - cumulative.index_select(0, base.index_select(0, at))
        n_l, n_r = n_left.index_select(0, at).to(z.dtype), n_right.index_select(0, at).to(z.dtype)
        node_at = nodes.index_select(0, at)
        scores = (left * left * weight.index_select(0, node_at)).sum(1) * (n_l + n_r) / (n_l * n_r)
        gain = torch.full((f * m,), -math.inf, dtype=z.dtype).index_put_((at,), scores)
        best = torch.full((f * a,), -math.inf, dtype=gain.dtype).scatter_reduce(0, segment, gain, "amax")
        position = torch.where(gain == best.index_select(0, segment), torch.arange(f * m), f * m)
        first = torch.full((f * a,), f * m, dtype=torch.long).scatter_reduce(0, segment, position, "amin")
        first = first.clamp(max=f * m - 2)
        lo, hi = values[first], values[first + 1]
        mid = (lo + hi) / 2
        threshold = torch.where(mid > lo, mid, hi)
        return best.reshape(f, a), threshold.reshape(f, a)

    def _symbolic(
        self, f: int, rows: Tensor, node_of_row: Tensor, counts: Tensor, z: Tensor, weight: Tensor
    ) -> tuple[Tensor, Tensor]:
        v = self.sizes[f]
        a = counts.numel()
        zr = z.index_select(0, rows)
        key = node_of_row.index_select(0, rows) * v + self.x[:, f].index_select(0, rows).long()
        ones = torch.ones_like(key, dtype=zr.dtype)
        n_value = torch.zeros(a * v, dtype=zr.dtype).index_add_(0, key, ones).reshape(a, v)
        sums = torch.zeros(a * v, zr.shape[1], dtype=zr.dtype).index_add_(0, key, zr).reshape(a, v, -1)
        subsets = left_subsets(v).to(zr.dtype)  # [P, V]
        n = counts.to(zr.dtype).unsqueeze(1)
        n_left = n_value @ subsets.T  # [A, P]
        n_right = n - n_left
        left = torch.einsum("avq,pv->apq", sums, subsets)
        gain = (left * left * weight.unsqueeze(1)).sum(2) * n / (n_left * n_right).clamp_min(1)
        msl = self.rule.min_samples_leaf
        gain = torch.where((n_left >= msl) & (n_right >= msl), gain, -math.inf)
        if not gain.shape[1]:  # a one-valued variable cannot split
            return torch.full((a,), -math.inf, dtype=zr.dtype), torch.zeros(a, v, dtype=torch.bool)
        which = gain.argmax(1)  # first maximum: the smallest code threshold wins ties
        return gain[torch.arange(a), which], subsets.bool()[which]

    def _route(self, rows: Tensor, node_of_row: Tensor, best: dict) -> Tensor:
        """``[M]`` True where an active row goes to the left child of its node's split."""
        nodes = node_of_row[rows]
        feature = best["feature"][nodes]
        value = self.x[rows, feature]
        symbolic = torch.tensor([bool(self.sizes[f]) for f in range(len(self.sizes))])[feature]
        codes = torch.where(symbolic, value, 0.0).long()
        by_set = best["left_mask"][nodes, codes] if best["left_mask"].shape[1] else torch.zeros_like(symbolic)
        return torch.where(symbolic, by_set, value < best["threshold"][nodes])


def left_subsets(v: int) -> Tensor:
    """``[V-1, V]`` bool rows: the candidate left sides ``{codes < t}``, t = 1..V-1, of a split on a
    ``v``-valued variable."""
    return torch.arange(v).unsqueeze(0) < torch.arange(1, v).unsqueeze(1)
