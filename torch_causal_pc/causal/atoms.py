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

from ..errors import CausalQueryError
from ..factors import continuous_mass
from ..table import LeafTable
from ..variables import Symbolic, Variable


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
            return values.long()
        atom = torch.searchsorted(self.edges, values, right=True) - 1
        return torch.where((atom >= 0) & (atom < self.num_atoms), atom, -1)

    def density_at(self, values: Tensor) -> Tensor:
        """``[N, L]`` exact density of every component's factor at each value (0 outside its support)."""
        atom = self.locate(values)
        dens = self.density[:, atom.clamp_min(0)].T
        return torch.where((atom >= 0).unsqueeze(1), dens, 0.0)


def atoms_of(table: LeafTable, column: int) -> Atoms:
    """The atoms of column ``column`` of ``table``."""
    variable = table.variables[column]
    slot = table.slot[column]
    if isinstance(variable, Symbolic):
        edges = torch.arange(variable.size + 1, dtype=table.dtype)
        return Atoms(variable, column, edges, table.probs[slot, :, : variable.size].clone())
    if bool(table.point[slot]):
        raise CausalQueryError(f"{variable.name!r} is fixed by point evidence in this circuit; it cannot be a "
                               "cause, an effect or an adjustment variable")
    bounds = table.bounds[slot].reshape(-1)
    candidates = torch.cat([table.cells.edges[slot].reshape(-1), bounds[torch.isfinite(bounds)]])
    hull = table.cells.hulls()[slot]
    low = torch.maximum(hull[:, 0], table.bounds[slot, :, 0]).min()
    high = torch.minimum(hull[:, 1], table.bounds[slot, :, 1]).max()
    edges = torch.unique(candidates[(candidates >= low) & (candidates <= high)])
    if edges.numel() < 2 or not math.isfinite(float(low)):
        raise CausalQueryError(f"{variable.name!r} has no support of positive width in this circuit")
    component = torch.arange(table.num_components).unsqueeze(1)
    mass = continuous_mass(table, slot, component, edges[:-1].unsqueeze(0), edges[1:].unsqueeze(0))
    return Atoms(variable, column, edges, mass)
