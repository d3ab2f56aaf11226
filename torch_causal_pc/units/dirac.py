"""Point masses: what point evidence leaves of a continuous variable."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ..compiled.forms import Point
from ..core.variables import Continuous
from ..errors import InvalidParameterError
from .base import as_float_tensor
from .leaf import Leaf, require_variable
from .registry import register_leaf


@register_leaf
class DiracLeaf(Leaf):
    """A point mass at ``value`` (what point evidence leaves of a continuous variable). Its "density" is taken
    with respect to the counting measure: log 1 = 0 at the point, -inf elsewhere."""

    def __init__(self, variable: Continuous, value: float) -> None:
        require_variable(variable, Continuous, "DiracLeaf")
        super().__init__(variable)
        value = as_float_tensor(value, f"value of {variable.name!r}")
        if value.numel() != 1:
            raise InvalidParameterError(f"value of {variable.name!r} must be one number, got {value.tolist()}")
        self.set_buffers(value=value.reshape(()))

    def log_density_1d(self, values: Tensor) -> Tensor:
        hit = values.to(self.value.dtype) == self.value
        return torch.where(hit, 0.0, -math.inf).to(self.value.dtype)

    def lowered(self) -> Point:
        return Point(self.value)

    def extra_repr(self) -> str:
        return f"{self.variable.name} = {float(self.value):.6g}"
