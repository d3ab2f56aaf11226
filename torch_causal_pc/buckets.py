"""Search in a few sorted columns at once in O(1) per value: uniform buckets over each column's range.

``searchsorted`` costs ~50 ns per value on this kind of CPU (a binary search per value); a point query over
several columns needs one per column and row. Here each column's range is cut into ``B`` equal buckets by the
monotone map ``f(v) = min(max(floor((v - lo) * scale), 0), B - 1)``, applied in float64 to the sorted lines
once and to each query value. Because ``f`` is monotone in floating point too, every line in a lower bucket
than ``f(x)`` is ``<= x`` and every line in a higher one is ``> x``, so the count of lines ``<= x`` is the
precomputed count below ``x``'s bucket plus a compare against the (at most ``K``) lines inside it: exact, with
no rounding case. Buckets are doubled until none holds more than ``TARGET_OCCUPANCY`` lines, or
``MAX_BUCKETS`` is reached.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

MAX_BUCKETS = 1 << 16  # per column
TARGET_OCCUPANCY = 2  # lines per bucket: more buckets would cost more in cache misses than the compares save
MAX_OCCUPANCY = 8  # beyond this (lines clustered tighter than MAX_BUCKETS resolves) binary search is cheaper


class BucketSearch:
    """``count_le(x)[c, n]`` = number of entries ``<= x[c, n]`` in sorted 1-D ``lines[c]`` (finite float64).
    Values come column by column (``[C, N]``), so each column's are contiguous."""

    def __init__(self, lines: list[Tensor]) -> None:
        self.columns = [line.to(torch.float64).contiguous() for line in lines]
        columns = [_Buckets(line) for line in self.columns]
        self.occupancy = max((c.occupancy for c in columns), default=0)
        sizes = torch.tensor([c.below.numel() for c in columns], dtype=torch.long)
        # [C, 4] per column: lo, scale, last bucket, offset of its buckets (exact in float64 below 2^53)
        self.parameters = torch.tensor([[c.lo, c.scale, c.below.numel() - 1.0, 0.0] for c in columns],
                                       dtype=torch.float64).reshape(-1, 4)
        self.parameters[:, 3] = (sizes.cumsum(0) - sizes).to(torch.float64)
        self.below = torch.cat([c.below for c in columns]) if columns else torch.zeros(0, dtype=torch.long)
        k = max(self.occupancy, 1)
        # slot j of every bucket, +inf where a bucket holds fewer lines: K arrays of [sum B]
        self.inside = torch.cat([c.padded(k) for c in columns], 1).unbind(0) if columns else ()

    def count_le(self, x: Tensor) -> Tensor:
        """``[C, N]`` counts for float64 values ``x [C, N]`` (finite)."""
        if self.occupancy > MAX_OCCUPANCY:
            return torch.stack([torch.searchsorted(line, x[c].contiguous(), right=True)
                                for c, line in enumerate(self.columns)])
        lo, scale, last, base = (p.unsqueeze(1) for p in self.parameters.unbind(1))  # [C, 1] each
        return self._count(_bucket_of(x, lo, scale, last) + base.long(), x)

    def count_le_at(self, column: Tensor, x: Tensor) -> Tensor:
        """``[M]`` counts for values ``x [M]`` (finite float64), each in its own ``column [M]``."""
        if self.occupancy > MAX_OCCUPANCY:
            counts = torch.zeros_like(column)
            for c, line in enumerate(self.columns):
                rows = torch.nonzero(column == c).flatten()
                counts[rows] = torch.searchsorted(line, x[rows].contiguous(), right=True)
            return counts
        lo, scale, last, base = self.parameters.index_select(0, column).unbind(1)  # each column's, per entry
        return self._count(_bucket_of(x, lo, scale, last) + base.long(), x)

    def _count(self, bucket: Tensor, x: Tensor) -> Tensor:
        """Lines below each value's bucket plus the lines of its bucket at or below it."""
        count = self.below.take(bucket)
        for slot in self.inside:
            count += slot.take(bucket) <= x
        return count


def _bucket_of(values: Tensor, lo: Tensor, scale: Tensor, last: Tensor) -> Tensor:
    """The monotone bucket map (the same ops for lines and queries, so both round alike)."""
    return ((values - lo) * scale).floor().clamp(min=0).minimum(last).long()


class _Buckets:
    """One sorted column: ``below [B]`` lines below each bucket, and the lines in each bucket."""

    def __init__(self, line: Tensor) -> None:
        self.line = line
        if line.numel() < 2:  # one bucket; lo = 0 with scale 0 maps every finite value to it
            self.lo, self.scale, bucket, count = 0.0, 0.0, torch.zeros(line.numel(), dtype=torch.long), 1
        else:
            self.lo, span = float(line[0]), float(line[-1] - line[0])
            count = 1 << (line.numel() - 1).bit_length()
            while True:
                self.scale = count / span
                bucket = self._map(line, count)
                occupancy = int(torch.bincount(bucket, minlength=count).max())
                if occupancy <= TARGET_OCCUPANCY or count >= MAX_BUCKETS:
                    break
                count *= 2
        self.bucket = bucket
        self.below = torch.searchsorted(bucket, torch.arange(count))  # [B]
        self.occupancy = int(torch.bincount(bucket, minlength=count).max()) if line.numel() else 0

    def _map(self, values: Tensor, count: int) -> Tensor:
        return _bucket_of(values, torch.tensor(self.lo, dtype=torch.float64),
                          torch.tensor(self.scale, dtype=torch.float64), torch.tensor(float(count - 1),
                                                                                      dtype=torch.float64))

    def padded(self, k: int) -> Tensor:
        """``[k, B]`` line ``j`` of each bucket in row ``j``, +inf where a bucket holds fewer."""
        slots = torch.full((k, self.below.numel()), math.inf, dtype=torch.float64)
        rank = torch.arange(self.line.numel()) - self.below[self.bucket]
        slots[rank, self.bucket] = self.line
        return slots
