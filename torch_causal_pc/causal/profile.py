"""The interventional success curve of one cause: pi(v) = P(E | do(cause = v), rest of the plan), an exact
step function over the cause's atoms."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from ..variables import Symbolic, Variable


@dataclass(frozen=True, eq=False)
class Profile:
    """pi(v) of ``variable`` for B plans.

    Attributes:
        edges: ``[J+1]`` atom edges (codes 0..V for a symbolic cause); pi is constant on each atom.
        values: ``[B, J]`` pi on each atom; NaN where the model has no support (undefined).
        population: ``[B]`` bool, True where the rest of the plan lies outside the support and the curve is
            the population-level P(E | do(cause = v)) instead.
    """

    variable: Variable
    edges: Tensor
    values: Tensor
    population: Tensor

    def __getitem__(self, plan: int) -> Profile:
        sl = slice(plan, plan + 1)
        return Profile(self.variable, self.edges, self.values[sl], self.population[sl])

    def at(self, v, plan: int = 0) -> Tensor:
        """``[N]`` pi at values ``v`` (codes or names for a symbolic cause) for plan ``plan``."""
        if isinstance(self.variable, Symbolic):
            items = [v] if isinstance(v, (str, int)) else list(v)
            atom = torch.tensor([self.variable.encode(i) for i in items])
        else:
            values = torch.as_tensor(v, dtype=self.edges.dtype).reshape(-1)
            atom = torch.searchsorted(self.edges, values, right=True) - 1
        inside = (atom >= 0) & (atom < self.values.shape[1])
        return torch.where(inside, self.values[plan, atom.clamp(0, self.values.shape[1] - 1)], math.nan)

    def grid(self, plan: int = 0) -> tuple[Tensor, Tensor]:
        """Points ``(v, pi)`` that draw the step function exactly (each atom's left and right edge); for a
        symbolic cause, ``(codes, pi)`` one per value (names in ``variable.values``)."""
        values = self.values[plan]
        if isinstance(self.variable, Symbolic):
            return torch.arange(values.numel(), dtype=self.edges.dtype), values
        v = torch.stack([self.edges[:-1], self.edges[1:]], 1).reshape(-1)
        return v, values.repeat_interleave(2)

    def to_dict(self, plan: int = 0) -> dict:
        values = [None if math.isnan(p) else p for p in self.values[plan].tolist()]
        out = {"variable": self.variable.name, "population_level": bool(self.population[plan]), "pi": values}
        if isinstance(self.variable, Symbolic):
            out["values"] = list(self.variable.values)
        else:
            out["edges"] = self.edges.tolist()
        return out
