"""The interventional success curve of one cause: pi(v) = P(E | do(cause = v), rest of the plan), an exact
step function over the cause's atoms, evaluated lazily (a batch of plans stores only its [B, L] weights)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import torch
from torch import Tensor

from ..core.variables import Symbolic, Variable
from .atoms import Atoms

TIE = 1e-12  # pi values within this are equal (the diagnosis' ties), in float64
SPAN_CHUNK = 256  # plans whose best spans are computed at once


def tie(dtype: torch.dtype) -> float:
    """The tolerance within which pi values of ``dtype`` are equal: ``TIE``, or 16 units of the dtype's
    rounding where that is coarser (float32: pi computed on atoms differs from a component's own effect
    probability by a few units, ~1e-7)."""
    return max(TIE, 16 * torch.finfo(dtype).eps)


def ratio_profile(rest: Tensor, atoms: Atoms, h: Tensor, active: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """``([B, J], [B, J])``: pi on each atom given component weights ``rest [B, L]`` (NaN where no component
    covers the atom) and the plan density on each atom (up to a per-row constant). ``active [L]`` (bool,
    optional) names the components that can have weight; the others are skipped (same result, less work
    where few components are active)."""
    density = atoms.density
    if active is not None:
        rest, density, h = rest[:, active], density[active], h[active]
    num, den = rest @ (density * h.unsqueeze(1)), rest @ density
    return torch.where(den > 0, num / torch.where(den > 0, den, 1.0), math.nan), den


@dataclass(frozen=True, eq=False)
class Profile:
    """pi(v) of a cause for B plans.

    Attributes:
        atoms: the cause's atoms; ``edges`` ``[J+1]`` (codes 0..V for a symbolic cause).
        rest: ``[B, L]`` each plan's component weights given the rest of the plan (scaled per row).
        h: ``[L]`` each component's probability of the effect event.
        population_values: ``[J]`` the population-level P(E | do(cause in atom)), used where ``population``.
        population: ``[B]`` True where the rest of the plan lies outside the support.
        population_density: ``[J]`` the cause's population density on each atom (the plan density where
            ``population``), or None.
    """

    atoms: Atoms
    rest: Tensor
    h: Tensor
    population_values: Tensor | None
    population: Tensor
    population_density: Tensor | None = None

    @property
    def variable(self) -> Variable:
        return self.atoms.variable

    @property
    def edges(self) -> Tensor:
        return self.atoms.edges

    @cached_property
    def values(self) -> Tensor:
        """``[B, J]`` pi on each atom; NaN where the model has no support there (undefined)."""
        return self._curve(slice(None), active=None)[0]

    def _curve(self, part: slice, active: Tensor | None) -> tuple[Tensor, Tensor]:
        """``([b, J], [b, J])`` pi and the plan density on each atom for the plans ``part`` (the population
        curve and density where ``population``), over the ``active`` components (all where None)."""
        pi, density = ratio_profile(self.rest[part], self.atoms, self.h, active)
        if self.population_values is not None:
            fallback = self.population[part].unsqueeze(1)
            pi = torch.where(fallback, self.population_values, pi)
            if self.population_density is not None:
                density = torch.where(fallback, self.population_density, density)
        return pi, density

    def best_span(self, cells: Tensor, best: Tensor) -> Tensor:
        """``[B, 2]`` the widest interval around each plan's cell ``cells [B, 2]`` on which pi stays within
        :func:`tie` of ``best [B]`` (its best value) and is defined: the run of atoms holding the cell's
        densest such atom (the atom the diagnosis chose the cell by). The cell itself for a symbolic cause;
        NaN where the cell holds no such atom (or ``best`` is NaN). Computed ``SPAN_CHUNK`` plans at a time
        over the components active in them, not stored."""
        if isinstance(self.variable, Symbolic):
            return cells
        spans = [self._best_span(part, cells[part], best[part])
                 for part in (slice(s, s + SPAN_CHUNK) for s in range(0, len(cells), SPAN_CHUNK))]
        return torch.cat(spans) if spans else cells

    def _best_span(self, part: slice, cells: Tensor, best: Tensor) -> Tensor:
        pi, density = self._curve(part, active=(self.rest[part] > 0).any(0))
        edges, count = self.edges, self.atoms.num_atoms
        good = pi >= (best - tie(pi.dtype)).unsqueeze(1)  # False where pi or best is NaN
        candidate = good & (cells[:, :1] <= edges[:-1]) & (edges[1:] <= cells[:, 1:])
        seed = torch.where(candidate, density, -math.inf).argmax(1, keepdim=True)
        index = torch.arange(count)
        left = torch.where(~good & (index < seed), index, -1).amax(1) + 1
        right = torch.where(~good & (index > seed), index, count).amin(1)
        span = torch.stack([edges[left], edges[right]], 1)
        return torch.where(candidate.any(1, keepdim=True), span, math.nan)

    def __getitem__(self, plan: int) -> Profile:
        sl = slice(plan, plan + 1)
        return Profile(self.atoms, self.rest[sl], self.h, self.population_values, self.population[sl],
                       self.population_density)

    def at(self, v, plan: int = 0) -> Tensor:
        """``[N]`` pi at values ``v`` (codes or names for a symbolic cause) for plan ``plan``."""
        if isinstance(self.variable, Symbolic):
            items = [v] if isinstance(v, (str, int)) else list(v)
            atom = torch.tensor([self.variable.encode(i) for i in items])
        else:
            atom = self.atoms.locate(torch.as_tensor(v, dtype=self.edges.dtype).reshape(-1))
        values = self[plan].values[0]
        return torch.where(atom >= 0, values[atom.clamp_min(0)], math.nan)

    def grid(self, plan: int = 0) -> tuple[Tensor, Tensor]:
        """Points ``(v, pi)`` that draw the step function exactly (each atom's left and right edge); for a
        symbolic cause, ``(codes, pi)`` one per value (names in ``variable.values``)."""
        values = self[plan].values[0]
        if isinstance(self.variable, Symbolic):
            return torch.arange(values.numel(), dtype=self.edges.dtype), values
        v = torch.stack([self.edges[:-1], self.edges[1:]], 1).reshape(-1)
        return v, values.repeat_interleave(2)

    def to_dict(self, plan: int = 0) -> dict:
        values = [None if math.isnan(p) else p for p in self[plan].values[0].tolist()]
        out = {"variable": self.variable.name, "population_level": bool(self.population[plan]), "pi": values}
        if isinstance(self.variable, Symbolic):
            out["values"] = list(self.variable.values)
        else:
            out["edges"] = self.edges.tolist()
        return out
