"""Per-factor quantities of a leaf table, batched over (query, component) pairs.

Every function takes a column's slot, a component index tensor and a value tensor of one broadcast shape,
and accounts for truncation bounds and point evidence, so the query modules never see those details.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from .table import LeafTable


def _flat(*tensors: Tensor) -> tuple[tuple[int, ...], list[Tensor]]:
    shape = torch.broadcast_shapes(*(t.shape for t in tensors))
    return tuple(shape), [t.expand(shape).reshape(-1) for t in tensors]


def continuous_log_density(table: LeafTable, slot: int, component: Tensor, x: Tensor) -> Tensor:
    """Log density of continuous factor ``slot`` of ``component`` at ``x`` (truncated, renormalised)."""
    if bool(table.point[slot]):
        return torch.where(x == table.point_value[slot], 0.0, -math.inf).to(table.dtype).expand(
            torch.broadcast_shapes(component.shape, x.shape)
        )
    shape, (component, x) = _flat(component, x.to(table.dtype))
    column = torch.full_like(component, slot)
    density = table.cells.log_density(column, component, x)
    lo, hi = table.bounds[slot, component, 0], table.bounds[slot, component, 1]
    norm = table.log_norm[slot, component]
    inside = (x >= lo) & (x < hi) & torch.isfinite(norm)
    return torch.where(inside, density - norm, -math.inf).reshape(shape)


def continuous_mass(table: LeafTable, slot: int, component: Tensor, low: Tensor, high: Tensor) -> Tensor:
    """Mass of ``[low, high)`` under continuous factor ``slot`` of ``component`` (truncated, renormalised)."""
    if bool(table.point[slot]):
        value = table.point_value[slot]
        hit = (low <= value) & (value < high)
        return hit.to(table.dtype).expand(torch.broadcast_shapes(component.shape, low.shape, high.shape))
    shape, (component, low, high) = _flat(component, low.to(table.dtype), high.to(table.dtype))
    lo = torch.maximum(low, table.bounds[slot, component, 0])
    hi = torch.minimum(high, table.bounds[slot, component, 1])
    column = torch.full_like(component, slot)
    cdf = table.cells.cdf_at(column.repeat(2), component.repeat(2), torch.cat([lo, hi]))
    inner = (cdf[component.numel() :] - cdf[: component.numel()]).clamp_min(0)
    norm = table.log_norm[slot, component].exp()
    mass = torch.where((lo < hi) & (norm > 0), inner / torch.where(norm > 0, norm, 1.0), 0.0)
    return mass.clamp(0, 1).reshape(shape)


def symbolic_log_prob(table: LeafTable, slot: int, component: Tensor, code: Tensor) -> Tensor:
    """Log probability of symbolic factor ``slot`` of ``component`` at integer ``code``."""
    shape, (component, code) = _flat(component, code)
    return table.probs[slot, component, code.long()].log().reshape(shape)


def symbolic_mass(table: LeafTable, slot: int, component: Tensor, members: Tensor) -> Tensor:
    """Mass of a value set ``members [..., V]`` (bool) under symbolic factor ``slot`` of ``component``."""
    probs = table.probs[slot][component]  # [..., V]
    return (probs * members[..., : probs.shape[-1]].to(probs.dtype)).sum(-1)
