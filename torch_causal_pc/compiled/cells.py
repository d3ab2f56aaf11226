"""The cells of a compiled table: every (continuous column, component) factor's piecewise-uniform edges and
cumulative masses, with the search structures that queries share.

* :class:`CellTable`: padded ``edges``/``cdf`` ``[C, L, K+1]`` and per-factor density, cdf and quantile;
* :class:`ColumnGrid`: one column on the union of all components' edges, for queries that need every
  component at once;
* :class:`SortedRows`: row-wise search in a batch of sorted rows;
* :func:`stack_factors`: the padded edges and cdf of a list of leaf forms.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import cached_property

import numpy as np
import torch
from torch import Tensor

from .forms import Cells, LeafForm, Point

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


GRID_BUDGET = 1 << 21  # entries of one column's dense grid (lines x components)


class ColumnGrid:
    """One continuous column on the union of all components' edges: ``cdf [G, L]`` of every component at
    every line and its ``slope [G, L]`` (the density) up to the next line. Every component's cdf is linear
    between two lines, so one ``searchsorted`` per query value serves all L components."""

    def __init__(self, lines: Tensor, cdf: Tensor, slope: Tensor) -> None:
        self.lines, self.cdf, self.slope = lines, cdf, slope

    def _locate(self, t: Tensor) -> tuple[Tensor, Tensor]:
        t = t.clamp(self.lines[0], self.lines[-1])
        g = (torch.searchsorted(self.lines, t.contiguous(), right=True) - 1).clamp(0, self.lines.numel() - 1)
        return g, t

    def cdf_at(self, t: Tensor) -> Tensor:
        """``[..., L]`` every component's cdf at ``t [...]``."""
        return self._cdf_located(*self._locate(t))

    def _cdf_located(self, g: Tensor, t: Tensor) -> Tensor:
        return self.cdf[g] + (t - self.lines[g]).unsqueeze(-1) * self.slope[g]

    def mass_between(self, low: Tensor, high: Tensor) -> Tensor:
        """``[..., L]`` every component's mass in ``[low, high)``. Within one grid cell it is ``(high - low)``
        times the density, not a difference of cdfs, so narrow intervals keep their relative precision."""
        g_low, t_low = self._locate(low)
        g_high, t_high = self._locate(high)
        below, above = self._cdf_located(g_low, t_low), self._cdf_located(g_high, t_high)
        inside = (t_high - t_low).unsqueeze(-1) * self.slope[g_low]
        return torch.where((g_low == g_high).unsqueeze(-1), inside, above - below)

    def log_density_at(self, x: Tensor) -> Tensor:
        """``[..., L]`` every component's log density at ``x [...]``."""
        g, _ = self._locate(x)
        outside = (x < self.lines[0]) | (x >= self.lines[-1])
        return torch.where(outside.unsqueeze(-1), -math.inf, self.slope[g].log())


class CellTable:
    """Piecewise-uniform cells of every (continuous column, component): ``edges``, ``cdf`` ``[C, L, K+1]``."""

    def __init__(self, edges: Tensor, cdf: Tensor) -> None:
        self.edges = edges
        self.cdf = cdf
        self.num_columns, self.num_components, width = edges.shape
        self.num_cells = width - 1

    @cached_property
    def edge_rows(self) -> SortedRows:
        return SortedRows(self.edges.reshape(-1, self.num_cells + 1))

    @cached_property
    def cdf_rows(self) -> SortedRows:
        return SortedRows(self.cdf.reshape(-1, self.num_cells + 1))

    @cached_property
    def log_cell_density(self) -> Tensor:
        """``[C, L, K]`` log density inside each cell (-inf for empty or zero-width padding cells)."""
        mass = self.cdf[..., 1:] - self.cdf[..., :-1]
        width = self.edges[..., 1:] - self.edges[..., :-1]
        positive = (mass > 0) & (width > 0)
        density = torch.where(positive, mass / torch.where(width > 0, width, 1.0), 0.0)
        return density.log()

    def grid(self, column: int) -> ColumnGrid | None:
        """The dense grid of ``column`` (built on first use), or None where it would exceed GRID_BUDGET."""
        grids = self.__dict__.setdefault("_grids", {})
        if column not in grids:
            lines = torch.unique(self.edges[column])
            if lines.numel() * self.num_components > GRID_BUDGET:
                grids[column] = None
            else:
                n, comps = lines.numel(), torch.arange(self.num_components)
                rows = torch.full((n * self.num_components,), column)
                cdf = self.cdf_at(rows, comps.repeat(n), lines.repeat_interleave(self.num_components))
                cdf = cdf.reshape(n, self.num_components)
                width = (lines[1:] - lines[:-1]).unsqueeze(1)
                slope = torch.cat([(cdf[1:] - cdf[:-1]).clamp_min(0) / width, torch.zeros_like(cdf[:1])])
                grids[column] = ColumnGrid(lines, cdf, slope)
        return grids[column]

    def row(self, column: Tensor, component: Tensor) -> Tensor:
        return column * self.num_components + component

    def cell_of(self, column: Tensor, component: Tensor, x: Tensor) -> Tensor:
        """Index ``[Q]`` of the cell holding ``x``: -1 left of the edges, K (or more) right of them."""
        return self.edge_rows.count_le(self.row(column, component), x) - 1

    def log_density(self, column: Tensor, component: Tensor, x: Tensor) -> Tensor:
        """``[Q]`` untruncated log density at ``x``."""
        cell = self.cell_of(column, component, x)
        inside = (cell >= 0) & (cell < self.num_cells)
        flat = self.row(column, component) * self.num_cells + cell.clamp(0, self.num_cells - 1)
        return torch.where(inside, self.log_cell_density.reshape(-1)[flat], -math.inf)

    def cdf_at(self, column: Tensor, component: Tensor, t: Tensor) -> Tensor:
        """``[Q]`` untruncated mass below ``t``, piecewise linear in ``t``."""
        row = self.row(column, component)
        k = self.edge_rows.count_le(row, t).clamp(1, self.num_cells)
        base = row * (self.num_cells + 1)
        e0, e1 = self.edges.reshape(-1)[base + k - 1], self.edges.reshape(-1)[base + k]
        c0, c1 = self.cdf.reshape(-1)[base + k - 1], self.cdf.reshape(-1)[base + k]
        width = e1 - e0
        frac = torch.where(width > 0, ((t - e0) / torch.where(width > 0, width, 1.0)).clamp(0, 1), 1.0)
        return c0 + frac * (c1 - c0)

    def quantile(self, column: Tensor, component: Tensor, u: Tensor) -> Tensor:
        """``[Q]`` inverse of :meth:`cdf_at` for ``u`` in ``(0, 1)``."""
        row = self.row(column, component)
        k = (self.cdf_rows.count_le(row, u) - 1).clamp(0, self.num_cells - 1)
        base = row * (self.num_cells + 1)
        e0, e1 = self.edges.reshape(-1)[base + k], self.edges.reshape(-1)[base + k + 1]
        c0, c1 = self.cdf.reshape(-1)[base + k], self.cdf.reshape(-1)[base + k + 1]
        mass = c1 - c0
        frac = torch.where(mass > 0, (u - c0) / torch.where(mass > 0, mass, 1.0), 0.0)
        return e0 + frac * (e1 - e0)

    def select_columns(self, columns: list[int]) -> CellTable:
        return CellTable(self.edges[columns], self.cdf[columns])

    def hulls(self) -> Tensor:
        """``[C, L, 2]`` smallest interval holding each factor's positive mass."""
        mass = self.cdf[..., 1:] - self.cdf[..., :-1]
        positive = mass > 0
        k = self.num_cells
        first = torch.where(positive, torch.arange(k), k).amin(-1)
        last = torch.where(positive, torch.arange(k), -1).amax(-1)
        lo = self.edges.gather(-1, first.clamp(max=k).unsqueeze(-1)).squeeze(-1)
        hi = self.edges.gather(-1, (last + 1).clamp(min=0).unsqueeze(-1)).squeeze(-1)
        return torch.stack([lo, hi], -1)


def stack_factors(forms: Sequence[LeafForm], ids: np.ndarray, dtype: torch.dtype) -> tuple[Tensor, Tensor]:
    """``[C, L, K+1]`` padded edges and cdf of the continuous factors ``forms[ids[l, c]]`` (``ids [L, C]``);
    a point mass becomes one zero-width cell holding all mass."""
    c, l_ = ids.shape[1], ids.shape[0]
    if c == 0:
        return torch.zeros(0, l_, 2, dtype=dtype), torch.zeros(0, l_, 2, dtype=dtype)
    unique, inverse = np.unique(ids, return_inverse=True)
    rows_e, rows_p = [], []
    for form_id in unique.tolist():
        form = forms[form_id]
        if isinstance(form, Point):
            rows_e.append(form.value.to(dtype).expand(2))
            rows_p.append(torch.ones(1, dtype=dtype))
        else:
            assert isinstance(form, Cells), f"a continuous factor lowers to Cells or Point, got {form!r}"
            rows_e.append(form.edges.to(dtype))
            rows_p.append(form.probs.to(dtype))
    edges = _pad_repeat_last(rows_e)
    cumulative = _pad_repeat_last(rows_p, pad=0.0).cumsum(1)  # row by row, as each leaf's own cumsum
    total = cumulative.gather(1, torch.tensor([[p.numel() - 1] for p in rows_p]))
    cdf = torch.cat([torch.zeros(len(rows_p), 1, dtype=dtype), cumulative / total], 1)  # exactly 1 at the end
    index = torch.from_numpy(inverse.reshape(l_, c).T.copy())
    return edges[index], cdf[index]


def _pad_repeat_last(rows: list[Tensor], pad: float | None = None) -> Tensor:
    """``[R, W]``: the 1-D ``rows`` padded to the longest, with each row's last value (or ``pad``)."""
    lengths = torch.tensor([r.numel() for r in rows])
    flat = torch.cat(rows)
    last = lengths.cumsum(0) - 1
    fill = flat[last] if pad is None else torch.full((len(rows),), pad, dtype=flat.dtype)
    out = fill.unsqueeze(1).repeat(1, int(lengths.max()))
    row = torch.repeat_interleave(torch.arange(len(rows)), lengths)
    out[row, torch.arange(flat.numel()) - (last + 1 - lengths)[row]] = flat
    return out
