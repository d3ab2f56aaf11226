"""The partition index: for circuits whose components have pairwise disjoint supports on some variables
(a JPT's split variables), a grid over those variables that maps a point to the one component that can hold it.

A point query then touches one component per row instead of all L of them.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

MAX_GRID_CELLS = 1 << 22


class PartitionIndex:
    """Grid over the partition columns: ``grid[cell]`` is the component whose support holds the cell, or -1."""

    def __init__(self, columns: list[int], lines: list[Tensor | None], sizes: list[int], grid: Tensor) -> None:
        self.columns = columns
        self.lines = lines  # sorted grid lines of continuous columns (None for symbolic ones)
        self.grid = grid
        strides = np.cumprod([1, *sizes[::-1]])[:-1][::-1]
        self.sizes = torch.tensor(sizes)
        self.strides = torch.tensor(strides.copy())

    @staticmethod
    def build(table) -> PartitionIndex | None:  # noqa: ANN001 - LeafTable, imported lazily
        """The index of ``table`` on its partition columns, or None if they do not partition its support."""
        columns = list(table.partition)
        if not columns:
            return None
        alive = torch.isfinite(table.log_weights)
        hulls = table.cells.hulls() if table.continuous_columns else None
        lines, sizes, ranges = [], [], []
        for col in columns:
            slot = table.slot[col]
            if col in table.symbolic_columns:
                support = (table.probs[slot] > 0).numpy()
                lines.append(None)
                sizes.append(support.shape[1])
                ranges.append([np.nonzero(row)[0] for row in support])
            else:
                lo = torch.maximum(hulls[slot, :, 0], table.bounds[slot, :, 0])
                hi = torch.minimum(hulls[slot, :, 1], table.bounds[slot, :, 1])
                grid_lines = torch.unique(torch.cat([lo[alive], hi[alive]]))
                first = torch.searchsorted(grid_lines, lo).numpy()
                last = torch.searchsorted(grid_lines, hi).numpy()
                lines.append(grid_lines)
                sizes.append(max(grid_lines.numel() - 1, 1))
                ranges.append([np.arange(a, b) for a, b in zip(first, last)])
        if math.prod(sizes) > MAX_GRID_CELLS:
            return None
        grid = np.full(sizes, -1, dtype=np.int64)
        for component in torch.nonzero(alive).flatten().tolist():
            block = np.ix_(*(r[component] for r in ranges))
            if (grid[block] != -1).any():
                return None  # two components share a cell: not a partition
            grid[block] = component
        return PartitionIndex(columns, lines, sizes, torch.from_numpy(grid.reshape(-1)))

    def lookup(self, x: Tensor) -> Tensor:
        """``[B]`` component holding each row of ``x [B, D]``, -1 where no component does."""
        flat = torch.zeros(x.shape[0], dtype=torch.long)
        valid = torch.ones(x.shape[0], dtype=torch.bool)
        for i, col in enumerate(self.columns):
            values = x[:, col]
            if self.lines[i] is None:
                cell = values.long()
            else:
                cell = torch.searchsorted(self.lines[i], values.contiguous(), right=True) - 1
            valid &= (cell >= 0) & (cell < self.sizes[i])
            flat += cell.clamp(0, int(self.sizes[i]) - 1) * self.strides[i]
        return torch.where(valid, self.grid[flat], -1)
