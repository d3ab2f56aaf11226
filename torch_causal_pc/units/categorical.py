"""Categorical leaves: a distribution over a symbolic variable's values."""

from __future__ import annotations

import torch
from torch import Tensor

from ..compiled.forms import Categorical
from ..core.variables import Symbolic
from ..errors import InvalidParameterError
from .base import as_float_tensor, batched_weights, normalized_weights
from .leaf import Leaf, require_variable
from .registry import register_leaf


@register_leaf
class CategoricalLeaf(Leaf):
    """Distribution over a symbolic variable's values; ``probs [V]`` in the variable's value order."""

    def __init__(self, variable: Symbolic, probs) -> None:
        require_variable(variable, Symbolic, "CategoricalLeaf")
        self._set(variable, normalized_weights(probs, f"probs of {variable.name!r}", variable.size))

    def _set(self, variable: Symbolic, probs: Tensor) -> None:
        """Stores already validated, normalised parameters."""
        Leaf.__init__(self, variable)
        self.set_buffers(probs=probs)

    @classmethod
    def batch(cls, variable: Symbolic, probs: Tensor) -> list[CategoricalLeaf]:
        """``N`` leaves at once from the rows of ``probs [N, V]``, validated together."""
        require_variable(variable, Symbolic, "CategoricalLeaf")
        probs = as_float_tensor(probs, f"probs of {variable.name!r}")
        if probs.dim() != 2 or probs.shape[1] != variable.size:
            raise InvalidParameterError(
                f"probs of {variable.name!r} must be [N, {variable.size}], got {tuple(probs.shape)}")
        weights = batched_weights(probs, torch.ones_like(probs, dtype=torch.bool), f"probs of {variable.name!r}")
        leaves = []
        for row in weights.unbind(0):  # views of this batch's weights (see IntervalLeaf.batch)
            leaf = cls.__new__(cls)
            leaf._set(variable, row)
            leaves.append(leaf)
        return leaves

    def log_density_1d(self, values: Tensor) -> Tensor:
        codes = values.long().clamp(0, self.variable.size - 1)
        return self.probs[codes].log()

    def lowered(self) -> Categorical:
        return Categorical(self.probs)

    def extra_repr(self) -> str:
        pairs = ", ".join(f"{v}={p:.3g}" for v, p in zip(self.variable.values, self.probs.tolist()))
        return f"{self.variable.name}: {pairs}"


