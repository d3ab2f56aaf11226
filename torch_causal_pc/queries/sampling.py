"""Exact ancestral sampling from a leaf table: a component, then each factor by its inverse cdf."""

from __future__ import annotations

import math
import numbers
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from ..errors import InvalidParameterError

if TYPE_CHECKING:  # annotations only: the table module sits above this one
    from ..table import LeafTable



def sample(table: LeafTable, n: int, generator: torch.Generator | None = None) -> Tensor:
    """``[n, D]`` float64 samples (symbolic columns as integer codes)."""
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 0:
        raise InvalidParameterError(f"n, the number of samples, must be a non-negative int, got {n!r}")
    n = int(n)
    out = torch.empty(n, len(table.variables), dtype=torch.float64)
    if n == 0:
        return out
    component = torch.multinomial(table.log_weights.exp(), n, replacement=True, generator=generator)
    for d in table.continuous_columns:
        out[:, d] = _continuous(table, table.slot[d], component, generator)
    for d in table.symbolic_columns:
        cum = table.probs[table.slot[d]].cumsum(-1)[component]  # [n, V]
        u = torch.rand(n, 1, generator=generator, dtype=cum.dtype) * cum[:, -1:]
        out[:, d] = (u >= cum).sum(-1).clamp(max=cum.shape[-1] - 1).to(torch.float64)
    return out


def _continuous(table: LeafTable, slot: int, component: Tensor, generator: torch.Generator | None) -> Tensor:
    if bool(table.point[slot]):
        return table.point_value[slot].to(torch.float64).expand(component.numel())
    u = torch.rand(component.numel(), generator=generator, dtype=table.dtype)
    column = torch.full_like(component, slot)
    if table.untruncated[slot]:  # bounds are the whole line: no cdf window, nothing to clip
        return table.cells.quantile(column, component, u).to(torch.float64)
    lo_cdf, hi_cdf = table.bound_cdf[slot, component, 0], table.bound_cdf[slot, component, 1]
    x = table.cells.quantile(column, component, lo_cdf + u * (hi_cdf - lo_cdf))
    lo, hi = table.bounds[slot, component, 0], table.bounds[slot, component, 1]
    # rounding may leave x a hair outside the half-open truncation interval; put it back inside
    below = torch.nextafter(hi, torch.full_like(hi, -math.inf))
    return torch.minimum(torch.maximum(x, lo), below).to(torch.float64)
