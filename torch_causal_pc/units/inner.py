"""Inner units: weighted sums (mixtures) and products (factorisations)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from ..errors import StructureError
from ..variables import Variable
from .base import Unit, normalized_weights


def _check_children(children: Sequence[Unit], kind: str) -> list[Unit]:
    children = list(children)
    if not children:
        raise StructureError(f"a {kind} needs at least one child")
    for i, child in enumerate(children):
        if not isinstance(child, Unit):
            raise StructureError(f"{kind} child {i} is not a Unit: {child!r}")
    return children


class SumUnit(Unit):
    """A mixture ``sum_k weights[k] * children[k]``. Smooth: every child has the same scope.

    Args:
        children: units over the same variables.
        weights: ``[K]`` non-negative, positive sum (normalised here).
    """

    def __init__(self, children: Sequence[Unit], weights) -> None:
        super().__init__()
        children = _check_children(children, "SumUnit")
        scope = set(children[0].scope)
        for i, child in enumerate(children[1:], start=1):
            if set(child.scope) != scope:
                missing = sorted(v.name for v in scope ^ set(child.scope))
                raise StructureError(f"SumUnit is not smooth: child {i} differs from child 0 in variables {missing}")
        self.children_units = nn.ModuleList(children)
        self.register_buffer("weights", normalized_weights(weights, "SumUnit weights", len(children)))
        self.set_plain("_scope", children[0].scope)

    @property
    def scope(self) -> tuple[Variable, ...]:
        return self._scope

    def log_density(self, x: Tensor, mask: Tensor, columns: dict[str, int], memo: dict[int, Tensor]) -> Tensor:
        if id(self) not in memo:
            parts = torch.stack([c.log_density(x, mask, columns, memo) for c in self.children_units], dim=-1)
            memo[id(self)] = torch.logsumexp(parts + self.weights.log(), dim=-1)
        return memo[id(self)]

    def extra_repr(self) -> str:
        return f"weights={[round(w, 4) for w in self.weights.tolist()]}"


class ProductUnit(Unit):
    """A factorisation ``prod_k children[k]``. Decomposable: children have pairwise disjoint scopes."""

    def __init__(self, children: Sequence[Unit]) -> None:
        super().__init__()
        children = _check_children(children, "ProductUnit")
        owner: dict[str, int] = {}
        for i, child in enumerate(children):
            for var in child.scope:
                if var.name in owner:
                    raise StructureError(
                        f"ProductUnit is not decomposable: children {owner[var.name]} and {i} share {var.name!r}"
                    )
                owner[var.name] = i
        self.children_units = nn.ModuleList(children)
        self.set_plain("_scope", tuple(v for c in children for v in c.scope))

    @property
    def scope(self) -> tuple[Variable, ...]:
        return self._scope

    def log_density(self, x: Tensor, mask: Tensor, columns: dict[str, int], memo: dict[int, Tensor]) -> Tensor:
        if id(self) not in memo:
            memo[id(self)] = torch.stack([c.log_density(x, mask, columns, memo) for c in self.children_units]).sum(0)
        return memo[id(self)]
