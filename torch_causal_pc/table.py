"""The compiled form of a circuit: a leaf table, i.e. a weighted sum of L fully factorised components.

Every tree-shaped circuit (every JPT) flattens exactly into one; so does any circuit whose expansion into
product components stays small. Component ``l`` has weight ``exp(log_weights[l])`` and, per variable, one
univariate factor:

* continuous column ``c``: a piecewise-uniform density given by ``edges[c, l]`` and the cumulative masses
  ``cdf[c, l]`` at those edges (rows padded by repeating the last edge), truncated to ``bounds[c, l]``
  ``= [lo, hi)`` and renormalised; or, where ``point[c]``, a point mass at ``point_value[c]`` (point evidence);
* symbolic column ``s``: ``probs[s, l]``, a distribution over the variable's codes.

The cells (edges, cdf and their search structures) live in a :class:`CellTable` that conditionals share, so
a truncation costs only new weights and bounds, never a copy of the cells.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from .circuit import Circuit
from .lookup import SortedRows
from .routing import RoutingTree
from .variables import Symbolic, Variable

if TYPE_CHECKING:  # they import this module
    from .component_sums import ComponentSums
    from .events import Event
    from .marginal_tables import MarginalTables
    from .point_index import PointIndex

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


@dataclass(eq=False)
class LeafTable(Circuit):
    """A circuit in leaf-table form (see the module docstring). Build one by compiling units (every unit
    has ``.table``) or from conditioning and marginalising; all queries of :class:`Circuit` work on it."""

    variables: tuple[Variable, ...]
    log_weights: Tensor
    cells: CellTable
    bounds: Tensor
    probs: Tensor
    point: Tensor
    point_value: Tensor
    partition: tuple[int, ...] = ()
    source_buffers: list[Tensor] = field(default_factory=list, repr=False)
    routing: RoutingTree | None = field(default=None, repr=False)

    @property
    def table(self) -> LeafTable:
        return self

    @property
    def num_components(self) -> int:
        return self.log_weights.numel()

    @property
    def dtype(self) -> torch.dtype:
        return self.log_weights.dtype

    @cached_property
    def continuous_columns(self) -> list[int]:
        return [d for d, v in enumerate(self.variables) if not isinstance(v, Symbolic)]

    @cached_property
    def symbolic_columns(self) -> list[int]:
        return [d for d, v in enumerate(self.variables) if isinstance(v, Symbolic)]

    @cached_property
    def slot(self) -> dict[int, int]:
        """Column -> its position among the continuous (or among the symbolic) columns."""
        slots = {d: i for i, d in enumerate(self.continuous_columns)}
        slots.update({d: i for i, d in enumerate(self.symbolic_columns)})
        return slots

    @cached_property
    def bound_cdf(self) -> Tensor:
        """``[C, L, 2]`` untruncated cdf at the truncation bounds."""
        c, l_ = self.bounds.shape[:2]
        column = torch.arange(c).repeat_interleave(l_ * 2)
        component = torch.arange(l_).repeat_interleave(2).repeat(c)
        return self.cells.cdf_at(column, component, self.bounds.reshape(-1)).reshape(c, l_, 2)

    @cached_property
    def untruncated(self) -> list[bool]:
        """Per continuous column: True where no factor is truncated (bounds are the whole line)."""
        whole = (self.bounds[..., 0] == -math.inf) & (self.bounds[..., 1] == math.inf)
        return whole.all(1).tolist()

    @cached_property
    def log_norm(self) -> Tensor:
        """``[C, L]`` log of each factor's mass inside its truncation bounds."""
        return (self.bound_cdf[..., 1] - self.bound_cdf[..., 0]).log()

    def cut_points(self, slot: int, *extra: Tensor) -> Tensor:
        """Sorted finite values where some factor of continuous ``slot`` can change: every component's cell
        edges and truncation bounds, plus ``extra``; each factor's density is constant between two of them."""
        parts = [self.cells.edges[slot].reshape(-1), self.bounds[slot].reshape(-1), *extra]
        line = torch.unique(torch.cat([part.to(torch.float64) for part in parts]))
        return line[torch.isfinite(line)]

    # -- the evaluator interface (see Circuit.evaluator) ------------------------------------------------
    def log_likelihood_checked(self, x: Tensor, mask: Tensor) -> Tensor:
        """``[N]`` log density at validated rows ``x [N, D]`` with marginalised entries ``mask [N, D]``."""
        from .inference import log_joint

        return log_joint(self, x, ~mask)

    def log_probability_of(self, event: Event) -> Tensor:
        """``[E]`` log P(event) of a validated :class:`Event`."""
        from .inference import log_joint

        return log_joint(self, event=event)

    # -- query accelerators, built once a table has answered enough queries to pay for them --------------
    def count_uses(self, kind: str, amount: int) -> int:
        """Adds ``amount`` to this table's tally of ``kind`` (e.g. routed rows); returns the new total."""
        tallies = self.__dict__.setdefault("_tallies", {})
        tallies[kind] = tallies.get(kind, 0) + amount
        return tallies[kind]

    def point_index(self, build: bool = True) -> PointIndex | None:
        """The :class:`~torch_causal_pc.point_index.PointIndex` of a routed table (None if unrouted or too large
        for ``GRID_BUDGET``); with ``build=False``, only one built before."""
        from .point_index import PointIndex

        return self._accelerator("point_index", build, lambda: PointIndex.build(self) if self.routing else None)

    def marginal_tables(self, build: bool = True) -> MarginalTables | None:
        """The :class:`~torch_causal_pc.marginal_tables.MarginalTables` of this table; with ``build=False``,
        only ones built before (else None)."""
        from .marginal_tables import MarginalTables

        return self._accelerator("marginal_tables", build, lambda: MarginalTables(self))

    def component_sums(self, build: bool = True) -> ComponentSums | None:
        """The :class:`~torch_causal_pc.component_sums.ComponentSums` of this table; with ``build=False``,
        only ones built before (else None)."""
        from .component_sums import ComponentSums

        return self._accelerator("component_sums", build, lambda: ComponentSums(self))

    def _accelerator(self, name: str, build: bool, make: Callable[[], Any]) -> Any:
        built = self.__dict__.setdefault("_accelerators", {})
        if name not in built:
            if not build:
                return None
            built[name] = make()
        return built[name]

    def __repr__(self) -> str:
        names = ", ".join(v.name for v in self.variables)
        return f"LeafTable(components={self.num_components}, variables=[{names}])"
