"""Inner units: weighted sums (mixtures) and products (factorisations)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor, nn

from ..core.variables import Variable
from ..errors import StructureError
from ..lowering.nodes import NodeKind
from .base import Unit, normalized_weights


@dataclass(frozen=True)
class Split:
    """What a split sum means (the JPT learner tags its sums with one, in their ``split`` attribute): rows with
    ``variable < threshold`` (continuous) or ``variable`` in ``left_values`` (symbolic) go to
    ``children_units[0]``, the others to ``children_units[1]``."""

    variable: Variable
    threshold: float | None = None
    left_values: frozenset[str] | None = None

    def __str__(self) -> str:
        if self.threshold is not None:
            return f"{self.variable.name} < {self.threshold:.6g}"
        return f"{self.variable.name} in {{{', '.join(sorted(self.left_values or ()))}}}"

    def to_record(self) -> dict[str, Any]:
        """A JSON-ready record (see :meth:`from_record`)."""
        if self.threshold is not None:
            return {"variable": self.variable.name, "threshold": self.threshold}
        return {"variable": self.variable.name, "left_values": sorted(self.left_values or ())}

    @classmethod
    def from_record(cls, record: dict[str, Any], variables: dict[str, Variable]) -> Split:
        variable = variables[record["variable"]]
        if "threshold" in record:
            return cls(variable, threshold=float(record["threshold"]))
        return cls(variable, left_values=frozenset(record["left_values"]))


def _module_list(children: list[Unit]) -> nn.ModuleList:
    """An ``nn.ModuleList`` of checked units, filled without ``add_module``'s per-child name checks (which
    cost more than the rest of building a small unit)."""
    modules = nn.ModuleList()
    modules._modules.update((str(i), child) for i, child in enumerate(children))
    return modules


def _check_children(children: Sequence[Unit], kind: str) -> list[Unit]:
    try:
        children = list(children)
    except TypeError as err:
        raise StructureError(f"a {kind} takes a list of child units, got {children!r}") from err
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

    node_kind = NodeKind.SUM

    def __init__(self, children: Sequence[Unit], weights) -> None:
        super().__init__()
        children = _check_children(children, "SumUnit")
        scope = set(children[0].scope)
        for i, child in enumerate(children[1:], start=1):
            if set(child.scope) != scope:
                missing = sorted(v.name for v in scope ^ set(child.scope))
                raise StructureError(f"SumUnit is not smooth: child {i} differs from child 0 in variables {missing}")
        self.children_units = _module_list(children)
        self.set_buffers(weights=normalized_weights(weights, "SumUnit weights", len(children)))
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

    node_kind = NodeKind.PRODUCT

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
        self.children_units = _module_list(children)
        self.set_plain("_scope", tuple(v for c in children for v in c.scope))

    @property
    def scope(self) -> tuple[Variable, ...]:
        return self._scope

    def log_density(self, x: Tensor, mask: Tensor, columns: dict[str, int], memo: dict[int, Tensor]) -> Tensor:
        if id(self) not in memo:
            memo[id(self)] = torch.stack([c.log_density(x, mask, columns, memo) for c in self.children_units]).sum(0)
        return memo[id(self)]
