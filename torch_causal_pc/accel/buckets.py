"""Search in a few sorted columns at once in O(1) per value: uniform buckets over each column's range.

A binary search costs a branch misprediction per step. Here each column's range is cut into ``B`` equal buckets
by the monotone map ``f(v) = min(max(floor((v - lo) * scale), 0), B - 1)``, applied in float64 to the sorted
lines once and to each query value. Because ``f`` is monotone in floating point too, every line in a lower
bucket than ``f(x)`` is ``<= x`` and every line in a higher one is ``> x``, so the count of lines ``<= x`` is
the index of ``x``'s bucket's first line plus a search among the (few) lines inside that bucket: exact, with no
rounding case. Buckets are doubled until none holds more than ``TARGET_OCCUPANCY`` lines, or ``MAX_BUCKETS``
is reached (clustered lines then share a bucket and are binary-searched).

The search runs in compiled code (numba): :func:`count_le_in` counts for one value and can be called from other
kernels, with the arrays of :class:`BucketSearch` passed one by one (a tuple of arrays unpacked per call costs
reference counting on every array, more than the search itself).
"""

from __future__ import annotations

import numba
import numpy as np
import torch
from torch import Tensor

MAX_BUCKETS = 1 << 16  # per column
TARGET_OCCUPANCY = 2  # lines per bucket: more buckets would cost more in cache misses than the compares save


class BucketSearch:
    """``count_le(x)[c, n]`` = number of entries ``<= x[c, n]`` in sorted 1-D ``lines[c]`` (finite float64).

    Flat numpy arrays (what the kernels take): ``lines`` [sum n] every column's lines, ``line_start`` [C];
    ``lo``, ``scale`` [C] the bucket maps; ``first`` [sum (B + 1)] per column the index (within the column) of
    each bucket's first line, then the column's line count; ``bucket_start`` and ``buckets`` (B) [C].
    """

    def __init__(self, lines: list[Tensor]) -> None:
        self.columns = [line.to(torch.float64).contiguous() for line in lines]
        maps = [_bucket_map(line) for line in self.columns]
        counts = np.array([line.numel() for line in self.columns], dtype=np.int64)
        self.lines = np.concatenate([line.numpy() for line in self.columns]) if lines else np.zeros(0)
        self.line_start = np.cumsum(counts) - counts
        self.lo = np.array([lo for lo, *_ in maps], dtype=np.float64)
        self.scale = np.array([scale for _, scale, _ in maps], dtype=np.float64)
        firsts = [first for *_, first in maps]
        sizes = np.array([first.size for first in firsts], dtype=np.int64)
        self.first = np.concatenate(firsts) if firsts else np.zeros(0, dtype=np.int64)
        self.bucket_start, self.buckets = np.cumsum(sizes) - sizes, sizes - 1

    def count_le(self, x: Tensor) -> Tensor:
        """``[C, N]`` counts for float64 values ``x [C, N]`` (finite)."""
        values = np.ascontiguousarray(x.to(torch.float64).numpy())
        out = np.empty(values.shape, dtype=np.int64)
        _count_le_columns(self.lines, self.line_start, self.lo, self.scale, self.first, self.bucket_start,
                          self.buckets, values, out)
        return torch.from_numpy(out)

    def count_le_at(self, column: Tensor, x: Tensor) -> Tensor:
        """``[M]`` counts for values ``x [M]`` (finite float64), each in its own ``column [M]``."""
        out = np.empty(x.numel(), dtype=np.int64)
        _count_le_all(self.lines, self.line_start, self.lo, self.scale, self.first, self.bucket_start,
                      self.buckets, np.ascontiguousarray(column.numpy(), dtype=np.int64),
                      np.ascontiguousarray(x.to(torch.float64).numpy()), out)
        return torch.from_numpy(out)


def _bucket_map(line: Tensor) -> tuple[float, float, np.ndarray]:
    """One sorted column -> ``(lo, scale, first [B + 1])``: the bucket map and each bucket's first line (then
    the line count)."""
    if line.numel() < 2:  # one bucket; lo = 0 with scale 0 maps every finite value to it
        lo, scale, count = 0.0, 0.0, 1
        bucket = np.zeros(line.numel(), dtype=np.int64)
    else:
        values = line.numpy()
        lo, span = float(values[0]), float(values[-1] - values[0])
        count = 1 << (values.size - 1).bit_length()
        while True:
            scale = count / span
            bucket = _buckets_of(values, lo, scale, count - 1)
            if np.bincount(bucket, minlength=count).max() <= TARGET_OCCUPANCY or count >= MAX_BUCKETS:
                break
            count *= 2
    first = np.searchsorted(bucket, np.arange(count + 1))  # bucket `count` starts after the last line
    return lo, scale, first.astype(np.int64)


@numba.njit(cache=True)
def bucket_of(value, lo, scale, last):
    """The monotone bucket map (the same operations for lines and queries, so both round alike)."""
    return int(min(max(np.floor((value - lo) * scale), 0.0), float(last)))


@numba.njit(cache=True)
def _buckets_of(values, lo, scale, last):
    out = np.empty(values.shape[0], np.int64)
    for i in range(values.shape[0]):
        out[i] = bucket_of(values[i], lo, scale, last)
    return out


@numba.njit(cache=True)
def count_le_in(lines, first, line_start, bucket_start, lo, scale, last, t):
    """How many lines of one column are ``<= t``: the column's lines start at ``lines[line_start]``, its
    buckets' first lines at ``first[bucket_start]``, its bucket map is ``lo``, ``scale``, ``last`` (= B - 1)."""
    at = bucket_start + bucket_of(t, lo, scale, last)
    low, high = first[at], first[at + 1]  # the bucket's lines, searched by bisection
    while low < high:
        middle = (low + high) // 2
        if lines[line_start + middle] <= t:
            low = middle + 1
        else:
            high = middle
    return low


@numba.njit(cache=True)
def _count_le_all(lines, line_start, lo, scale, first, bucket_start, buckets, column, x, out):
    for i in range(x.shape[0]):
        c = column[i]
        out[i] = count_le_in(lines, first, line_start[c], bucket_start[c], lo[c], scale[c], buckets[c] - 1, x[i])


@numba.njit(cache=True)
def _count_le_columns(lines, line_start, lo, scale, first, bucket_start, buckets, x, out):
    for c in range(x.shape[0]):
        start, buckets_start, low, step, last = line_start[c], bucket_start[c], lo[c], scale[c], buckets[c] - 1
        for i in range(x.shape[1]):
            out[c, i] = count_le_in(lines, first, start, buckets_start, low, step, last, x[c, i])
