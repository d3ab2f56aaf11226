"""Row-wise search in a batch of sorted rows: a gather and a compare for narrow rows, two flat searchsorted
calls for wide ones."""

from __future__ import annotations

import torch
from torch import Tensor

NARROW = 16  # rows up to this width are searched by gather + compare (M flops per query beat two binary
# searches over the whole flattened table, which miss the cache and cost ~log2(N * M) steps each)


class SortedRows:
    """Counts, for query ``q``, how many entries of row ``rows[q]`` of a ``[N, M]`` table with non-decreasing
    rows are ``<= x[q]``.

    Narrow tables gather the query's row and compare. For wide ones, values are replaced by their exact rank
    in the sorted set of all values, so row ``n`` becomes the integer keys ``n * (U + 1) + rank``, which
    increase across the whole flattened table: one ``searchsorted`` finds the rank of ``x``, a second one the
    count within the row. No per-row gather of the table is needed.
    """

    def __init__(self, table: Tensor) -> None:
        n, self.width = table.shape
        self.table = table.contiguous()
        if self.width <= NARROW:
            return
        self.grid = torch.unique(table.flatten())  # sorted
        ranks = torch.searchsorted(self.grid, table.contiguous())
        self.stride = self.grid.numel() + 1
        self.keys = (torch.arange(n).unsqueeze(1) * self.stride + ranks).flatten()

    def count_le(self, rows: Tensor, x: Tensor) -> Tensor:
        """``[Q]`` counts of row entries ``<= x``; ``rows`` and ``x`` are ``[Q]``."""
        if self.width <= NARROW:
            return (self.table[rows] <= x.to(self.table.dtype).unsqueeze(-1)).sum(-1)
        r = torch.searchsorted(self.grid, x.to(self.grid.dtype).contiguous(), right=True)
        query = rows * self.stride + r - 1
        return torch.searchsorted(self.keys, query, right=True) - rows * self.width
