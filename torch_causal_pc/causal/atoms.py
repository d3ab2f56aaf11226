"""Atoms of one variable: the coarsest cells on which every component's factor of a leaf table is constant.

For a continuous column the atoms are the intervals between consecutive distinct edges (cell edges and
truncation bounds) of all components; for a symbolic column they are its values. Every causal quantity of
this package is a step function over atoms, so a value ``v`` is looked up once (one ``searchsorted``) and a
component's density at ``v`` is an exact table entry, never an approximation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import torch
from torch import Tensor

from ..core.variables import Symbolic, Variable
from ..errors import CausalQueryError
from ..table import LeafTable


@dataclass(frozen=True, eq=False)
class Atoms:
    """The atoms of ``variable`` (column ``column`` of a leaf table with L components).

    Attributes:
        edges: ``[J+1]`` atom boundaries; atom ``j`` is ``[edges[j], edges[j+1])`` (for a symbolic variable
            ``edges = 0..V`` and atom ``j`` is the value with code ``j``).
        mass: ``[L, J]`` probability of each atom under each component's (truncated) factor.
    """

    variable: Variable
    column: int
    edges: Tensor
    mass: Tensor

    @property
    def symbolic(self) -> bool:
        return isinstance(self.variable, Symbolic)

    @property
    def num_atoms(self) -> int:
        return self.edges.numel() - 1

    @cached_property
    def widths(self) -> Tensor:
        """``[J]`` atom widths (ones for symbolic atoms)."""
        if self.symbolic:
            return torch.ones(self.num_atoms, dtype=self.mass.dtype)
        return self.edges[1:] - self.edges[:-1]

    @cached_property
    def density(self) -> Tensor:
        """``[L, J]`` density of each component's factor on each atom (probability for symbolic atoms)."""
        return self.mass / self.widths

    @cached_property
    def support(self) -> Tensor:
        """``[L, J]`` bool: the atom lies in the component factor's support."""
        return self.mass > 0

    def locate(self, values: Tensor) -> Tensor:
        """``[N]`` atom holding each value (codes for symbolic variables), -1 outside every atom."""
        values = values.to(self.edges.dtype).contiguous()
        if self.symbolic:
            codes = values.long()
            return torch.where((codes >= 0) & (codes < self.num_atoms), codes, -1)
        atom = torch.searchsorted(self.edges, values, right=True) - 1
        return torch.where((atom >= 0) & (atom < self.num_atoms), atom, -1)

    @cached_property
    def _log_density_rows(self) -> Tensor:
        """``[J+1, L]`` row 0: -inf (outside every atom), row j+1: log density on atom j."""
        rows = self.density.T.log()
        return torch.cat([torch.full_like(rows[:1], -math.inf), rows]).contiguous()

    def log_density_at(self, values: Tensor) -> Tensor:
        """``[N, L]`` exact log density of every component's factor at each value (-inf outside)."""
        return self._log_density_rows[self.locate(values) + 1]

    def density_at(self, values: Tensor) -> Tensor:
        """``[N, L]`` exact density of every component's factor at each value (0 outside its support)."""
        return self.log_density_at(values).exp()


def atoms_of(table: LeafTable, column: int) -> Atoms:
    """The atoms of column ``column`` of ``table``."""
    variable = table.variables[column]
    slot = table.slot[column]
    if isinstance(variable, Symbolic):
        edges = torch.arange(variable.size + 1, dtype=table.dtype)
        return Atoms(variable, column, edges, table.probs[slot, :, : variable.size].clone())
    if bool(table.point[slot]):
        raise CausalQueryError(
            f"{variable.name!r} is fixed by point evidence in this circuit; it cannot be a "
            "cause, an effect or an adjustment variable"
        )
    bounds = table.bounds[slot].reshape(-1)
    candidates = torch.cat([table.cells.edges[slot].reshape(-1), bounds[torch.isfinite(bounds)]])
    hull = table.cells.hulls()[slot]
    low = torch.maximum(hull[:, 0], table.bounds[slot, :, 0]).min()
    high = torch.minimum(hull[:, 1], table.bounds[slot, :, 1]).max()
    edges = torch.unique(candidates[(candidates >= low) & (candidates <= high)])
    if edges.numel() < 2 or not math.isfinite(float(low)):
        raise CausalQueryError(f"{variable.name!r} has no support of positive width in this circuit")
    return Atoms(variable, column, edges, factor_masses(table, slot, edges))


def factor_masses(table: LeafTable, slot: int, edges: Tensor) -> Tensor:
    """``[L, J]`` mass of each interval ``[edges[j], edges[j+1])`` under each component's truncated factor on
    continuous ``slot`` (e.g. the atoms of a cause): its cdf, piecewise linear in the cell edges, evaluated at
    every edge in one batched ``searchsorted``."""
    cell_edges, cdf = table.cells.edges[slot], table.cells.cdf[slot]  # [L, K+1]
    low, high = table.bounds[slot, :, :1], table.bounds[slot, :, 1:]
    t = torch.minimum(torch.maximum(edges.expand(cell_edges.shape[0], -1), low), high).contiguous()
    k = (torch.searchsorted(cell_edges.contiguous(), t, right=True)).clamp(1, cell_edges.shape[1] - 1)
    e0, e1 = cell_edges.gather(1, k - 1), cell_edges.gather(1, k)
    c0, c1 = cdf.gather(1, k - 1), cdf.gather(1, k)
    width = e1 - e0
    frac = torch.where(width > 0, ((t - e0) / torch.where(width > 0, width, 1.0)).clamp(0, 1), 1.0)
    at = c0 + frac * (c1 - c0)  # [L, J+1] untruncated cdf at the clipped atom edges
    norm = table.log_norm[slot].exp().unsqueeze(1)
    mass = (at[:, 1:] - at[:, :-1]).clamp_min(0)
    return torch.where(norm > 0, mass / torch.where(norm > 0, norm, 1.0), 0.0)


def leaf_cells(table: LeafTable, column: int) -> tuple[Tensor, Tensor]:
    """``([L, K], [L, K, 2])`` density and bounds [low, high) of every component's cells on ``column``
    (truncated to the component's bounds; density 0 for empty cells). A symbolic column's cells are its values
    (bounds [code, code + 1), density = probability)."""
    variable, slot = table.variables[column], table.slot[column]
    if isinstance(variable, Symbolic):
        probs = table.probs[slot, :, : variable.size]
        codes = torch.arange(variable.size, dtype=table.dtype)
        return probs, torch.stack([codes, codes + 1], -1).expand(*probs.shape, 2)
    edges = table.cells.edges[slot]
    low = torch.maximum(edges[:, :-1], table.bounds[slot, :, :1])
    high = torch.maximum(torch.minimum(edges[:, 1:], table.bounds[slot, :, 1:]), low)
    component = torch.arange(table.num_components).unsqueeze(1).expand_as(low).reshape(-1)
    column_ids = torch.full_like(component, slot)
    cdf = table.cells.cdf_at(
        column_ids.repeat(2), component.repeat(2), torch.cat([low.reshape(-1), high.reshape(-1)])
    )
    mass = (cdf[component.numel() :] - cdf[: component.numel()]).reshape(low.shape).clamp_min(0)
    width, norm = high - low, table.log_norm[slot].exp().unsqueeze(1)
    positive = (width > 0) & (norm > 0) & (mass > 0)
    density = torch.where(positive, mass / torch.where(positive, width * norm, 1.0), 0.0)
    return density, torch.stack([low, high], -1)
