"""The leaf contract: what every leaf kind is and says about itself.

A leaf kind is a subclass of :class:`Leaf` plus one registration (:func:`~torch_causal_pc.units.registry.
register_leaf`). It provides:

* ``log_density_1d(values [B]) -> [B]``: its log density (the reference that ``forward()`` evaluates);
* ``lowered()``: its exact form for the compiled table, one of :class:`~torch_causal_pc.compiled.forms.Cells`
  (piecewise-uniform), :class:`~torch_causal_pc.compiled.forms.Categorical` or
  :class:`~torch_causal_pc.compiled.forms.Point`. Every query, the support-determinism check and the JPT reader
  work on this form, so a leaf whose density is not exactly one of them cannot be a leaf kind;
* how it is saved: ``state()`` (default: its buffers) and ``from_state(variable, tensors)`` (default: the
  constructor called with the variable and the tensors by name), which must rebuild it through its checks.
"""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import Tensor

from ..compiled.forms import LeafForm
from ..core.variables import Variable
from ..errors import VariableError
from ..lowering.nodes import NodeKind
from .base import Unit


def require_variable(variable: Variable, kind: type, unit: str) -> None:
    """Raises :class:`VariableError` unless ``variable`` is a Variable of type ``kind`` (for ``unit``)."""
    if not isinstance(variable, Variable):
        raise VariableError(f"a leaf needs a Variable, got {variable!r}")
    if not isinstance(variable, kind):
        raise VariableError(f"{unit} needs a {kind.__name__.lower()} variable, got {variable!r}")



class Leaf(Unit):
    """A unit over one variable (see the module docstring for the contract of a leaf kind)."""

    node_kind = NodeKind.LEAF
    kind: ClassVar[str]  # the registered name, what model files store (set by register_leaf)

    def __init__(self, variable: Variable) -> None:
        super().__init__()
        if not isinstance(variable, Variable):
            raise VariableError(f"a leaf needs a Variable, got {variable!r}")
        self.set_plain("variable", variable)

    @property
    def scope(self) -> tuple[Variable, ...]:
        return (self.variable,)

    def log_density(self, x: Tensor, mask: Tensor, columns: dict[str, int], memo: dict[int, Tensor]) -> Tensor:
        col = columns[self.variable.name]
        values = x[:, col]
        out = self.log_density_1d(torch.where(mask[:, col], torch.zeros_like(values), values))
        return torch.where(mask[:, col], torch.zeros_like(out), out)

    def log_density_1d(self, values: Tensor) -> Tensor:
        """Log density ``[B]`` at ``values [B]`` (symbolic values as codes)."""
        raise NotImplementedError

    def lowered(self) -> LeafForm:
        """The leaf's exact form in a compiled table (views of its buffers, no copy)."""
        raise NotImplementedError

    def support_hull(self) -> tuple[float, float]:
        """Smallest ``[low, high)`` (continuous) or code range containing the support."""
        return self.lowered().hull()

    def state(self) -> dict[str, Tensor]:
        """The tensors a model file stores for this leaf, by name."""
        return {name: buffer for name, buffer in self._buffers.items() if buffer is not None}

    @classmethod
    def from_state(cls, variable: Variable, tensors: dict[str, Tensor]) -> Leaf:
        """Rebuilds a leaf from :meth:`state`, through the constructor's checks."""
        return cls(variable, **tensors)
