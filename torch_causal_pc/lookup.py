"""Row-wise search in a batch of sorted rows, in two flat searchsorted calls."""

from __future__ import annotations

import torch
from torch import Tensor


class SortedRows:
    """Counts, for query ``q``, how many entries of row ``rows[q]`` of a ``[N, M]`` table with non-decreasing
    rows are ``<= x[q]``.

    Values are replaced by their exact rank in the sorted set of all values, so row ``n`` becomes the integer
    keys ``n * (U + 1) + rank``, which increase across the whole flattened table: one ``searchsorted`` finds
    the rank of ``x``, a second one the count within the row. No per-row gather of the table is needed.
    """

    def __init__(self, table: Tensor) -> None:
        n, self.width = table.shape
        self.grid = torch.unique(table.flatten())  # sorted
        ranks = torch.searchsorted(self.grid, table.contiguous())
        self.stride = self.grid.numel() + 1
        self.keys = (torch.arange(n).unsqueeze(1) * self.stride + ranks).flatten()

    def count_le(self, rows: Tensor, x: Tensor) -> Tensor:
        """``[Q]`` counts of row entries ``<= x``; ``rows`` and ``x`` are ``[Q]``."""
        r = torch.searchsorted(self.grid, x.to(self.grid.dtype).contiguous(), right=True)
        query = rows * self.stride + r - 1
        return torch.searchsorted(self.keys, query, right=True) - rows * self.width
