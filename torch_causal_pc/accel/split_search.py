"""The split search of one tree level as compiled loops (numba), for :mod:`torch_causal_pc.learning.splits`.

Per active node of the level and per feature, the best admissible cut, scored as the mean over targets of the
relative impurity reduction (see that module): one pass over the node's rows sorted by value keeps the left
sums of the centred target columns, and every cut between two distinct values with at least
``min_samples_leaf`` rows on each side is scored as ``sum_q S_q^2 w_q n / (n_left n_right)``. Symbolic features
are scored from per-(node, value) sums, with left sides ``{codes < t}``. The winner of a node is the first
maximum in feature order, then in threshold order (so growth stays deterministic). The bookkeeping between
levels stays in torch.
"""

from __future__ import annotations

import numba
import numpy as np
import torch
from torch import Tensor


def level_splits(x: Tensor, y: Tensor, owner: Tensor, rows: Tensor, node_of_row: Tensor, counts: Tensor,
                 orders: Tensor, features: list[int], continuous: list[int], sizes: list[int],
                 min_samples_leaf: int) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The best split of every active node of a level.

    Args:
        x: ``[N, D]`` float64 rows (symbolic columns as codes); y: ``[N, Q]`` target columns; owner: ``[Q]``
            the target of each column.
        rows: ``[M]`` the active rows; node_of_row: ``[N]`` their node (0..A-1); counts: ``[A]`` rows per node.
        orders: ``[F, M]`` per continuous feature (``continuous[f]``) the active rows sorted by (node, value).
        features: the feature columns, in tie-breaking order; sizes: per column 0 (continuous) or its values.

    Returns:
        ``(score [A], feature [A], threshold [A], left_codes [A, V])``: -inf and feature -1 where no cut is
        admissible; the threshold of a continuous split (NaN for a symbolic one), the codes a symbolic split
        sends left.
    """
    a = counts.numel()
    width = max([sizes[f] for f in features] + [1])
    score = np.full(a, -np.inf)
    feature = np.full(a, -1, dtype=np.int64)
    threshold = np.full(a, np.nan)
    left = np.zeros((a, width), dtype=np.bool_)
    position = {column: i for i, column in enumerate(continuous)}
    kind = np.array([-1 if sizes[f] else position[f] for f in features], dtype=np.int64)
    _level_splits(np.ascontiguousarray(x.numpy()), np.ascontiguousarray(y.numpy()), owner.numpy(),
                  int(owner.max()) + 1 if owner.numel() else 0, rows.numpy(), node_of_row.numpy(), counts.numpy(),
                  np.ascontiguousarray(orders.numpy()), np.array(features, dtype=np.int64), kind,
                  np.array(sizes, dtype=np.int64), min_samples_leaf, score, feature, threshold, left)
    return torch.from_numpy(score), torch.from_numpy(feature), torch.from_numpy(threshold), torch.from_numpy(left)


@numba.njit(cache=True)
def _centred(y, owner, targets, rows, node, counts):
    """``(z [N, Q], weight [A, Q])``: the target columns minus their node mean (0 where constant in the node),
    and ``1 / (G * SSE_parent)`` of each column's target per node (0 where that SSE is 0)."""
    n, q = y.shape
    a = counts.shape[0]
    total = np.zeros((a, q))
    low, high = np.full((a, q), np.inf), np.full((a, q), -np.inf)
    for i in range(rows.shape[0]):
        r = rows[i]
        k = node[r]
        for j in range(q):
            v = y[r, j]
            total[k, j] += v
            low[k, j] = min(low[k, j], v)
            high[k, j] = max(high[k, j], v)
    z = np.zeros((n, q))
    sse = np.zeros((a, targets))
    for i in range(rows.shape[0]):
        r = rows[i]
        k = node[r]
        for j in range(q):
            if high[k, j] > low[k, j]:
                d = y[r, j] - total[k, j] / counts[k]
                z[r, j] = d
                sse[k, owner[j]] += d * d
    weight = np.zeros((a, q))
    for k in range(a):
        for j in range(q):
            s = sse[k, owner[j]]
            if s > 0:
                weight[k, j] = 1.0 / max(s * targets, 1e-300)
    return z, weight


@numba.njit(cache=True)
def _level_splits(x, y, owner, targets, rows, node, counts, orders, features, kind, sizes, msl, score, feature,
                  threshold, left):
    z, weight = _centred(y, owner, targets, rows, node, counts)
    a, q = counts.shape[0], y.shape[1]
    m = rows.shape[0]
    sums = np.zeros(q)
    best = np.empty(a)
    cut = np.empty(a, np.int64)
    for p in range(features.shape[0]):
        f = features[p]
        best[:] = -np.inf
        cut[:] = -1
        if kind[p] >= 0:  # continuous: one pass over each node's rows in value order
            order = orders[kind[p]]
            start = 0
            while start < m:
                k = node[order[start]]
                n = counts[k]
                sums[:] = 0.0
                for i in range(start, start + n - 1):
                    r = order[i]
                    for j in range(q):
                        sums[j] += z[r, j]
                    n_left = i - start + 1
                    n_right = n - n_left
                    if n_left < msl or n_right < msl or not x[r, f] < x[order[i + 1], f]:
                        continue
                    gain = 0.0
                    for j in range(q):
                        gain += sums[j] * sums[j] * weight[k, j]
                    gain *= n / (n_left * n_right)
                    if gain > best[k]:
                        best[k], cut[k] = gain, i
                start += n
            for k in range(a):
                if best[k] > score[k]:
                    i = cut[k]
                    lo, hi = x[orders[kind[p], i], f], x[orders[kind[p], i + 1], f]
                    mid = (lo + hi) / 2
                    score[k], feature[k] = best[k], f
                    threshold[k] = mid if mid > lo else hi
                    left[k, :] = False
        else:  # symbolic: per (node, value) sums, left sides {codes < t}
            v = sizes[f]
            n_value = np.zeros((a, v))
            value_sums = np.zeros((a, v, q))
            for i in range(m):
                r = rows[i]
                c = int(x[r, f])
                n_value[node[r], c] += 1
                for j in range(q):
                    value_sums[node[r], c, j] += z[r, j]
            for k in range(a):
                n = counts[k]
                sums[:] = 0.0
                n_left = 0.0
                for t in range(1, v):
                    n_left += n_value[k, t - 1]
                    for j in range(q):
                        sums[j] += value_sums[k, t - 1, j]
                    n_right = n - n_left
                    if n_left < msl or n_right < msl:
                        continue
                    gain = 0.0
                    for j in range(q):
                        gain += sums[j] * sums[j] * weight[k, j]
                    gain *= n / max(n_left * n_right, 1.0)
                    if gain > best[k]:
                        best[k], cut[k] = gain, t
                if best[k] > score[k]:
                    score[k], feature[k], threshold[k] = best[k], f, np.nan
                    left[k, :] = False
                    left[k, : cut[k]] = True


def split_rows(x: Tensor, rows: Tensor, node_of_row: Tensor, splits: Tensor, feature: Tensor, threshold: Tensor,
               left_codes: Tensor, sizes: list[int], orders: Tensor) -> tuple[Tensor, Tensor]:
    """Sends the active rows of the splitting nodes to their children.

    Args:
        rows, node_of_row, orders: as for :func:`level_splits`; splits: ``[A]`` the nodes that split, with
            their ``feature``, ``threshold`` and ``left_codes`` ``[A, V]``.

    Returns:
        ``(child [M], orders [F, M'])``: each active row's child (``2 * rank + side``, rank the node's position
        among those that split, side 0 left; -1 where its node stops), and per continuous feature the rows
        that go on sorted by (child, value).
    """
    child = np.empty(rows.numel(), dtype=np.int64)
    rank = (torch.cumsum(splits.long(), 0) - 1).numpy()
    kept = _children(np.ascontiguousarray(x.numpy()), rows.numpy(), node_of_row.numpy(), splits.numpy(),
                     feature.numpy(), threshold.numpy(), left_codes.numpy(), np.array(sizes, dtype=np.int64), rank,
                     child)
    new_orders = np.empty((orders.shape[0], kept), dtype=np.int64)
    _reorder(np.ascontiguousarray(orders.numpy()), rows.numpy(), child, 2 * int(rank[-1] + 1) if rank.size else 0,
             x.shape[0], new_orders)
    return torch.from_numpy(child), torch.from_numpy(new_orders)


@numba.njit(cache=True)
def _children(x, rows, node, splits, feature, threshold, left, sizes, rank, child):
    kept = 0
    for i in range(rows.shape[0]):
        r = rows[i]
        k = node[r]
        if not splits[k]:
            child[i] = -1
            continue
        f = feature[k]
        goes_left = left[k, int(x[r, f])] if sizes[f] else x[r, f] < threshold[k]
        child[i] = 2 * rank[k] + (0 if goes_left else 1)
        kept += 1
    return kept


@numba.njit(cache=True)
def _reorder(orders, rows, child, children, n, out):
    """Stable partition of every row of ``orders`` by child (each child's rows keep their value order)."""
    child_of_row = np.full(n, -1, np.int64)
    start = np.zeros(children + 1, np.int64)
    for i in range(rows.shape[0]):
        child_of_row[rows[i]] = child[i]
        if child[i] >= 0:
            start[child[i] + 1] += 1
    for c in range(children):
        start[c + 1] += start[c]
    fill = np.empty(children, np.int64)
    for f in range(orders.shape[0]):
        fill[:] = start[:children]
        for i in range(orders.shape[1]):
            c = child_of_row[orders[f, i]]
            if c >= 0:
                out[f, fill[c]] = orders[f, i]
                fill[c] += 1
