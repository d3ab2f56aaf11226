"""Per-factor quantities of a leaf table, batched over (query, component) pairs.

Every function takes a column's slot, a component index tensor and a value tensor of one broadcast shape
(or ``component=None``: every component, appended as a last dimension of size L), and accounts for
truncation bounds and point evidence, so the query modules never see those details.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
from torch import Tensor

if TYPE_CHECKING:  # annotations only: the table module sits above this one
    from ..table import LeafTable



def _flat(*tensors: Tensor) -> tuple[tuple[int, ...], list[Tensor]]:
    shape = torch.broadcast_shapes(*(t.shape for t in tensors))
    return tuple(shape), [t.expand(shape).reshape(-1) for t in tensors]


def _all_components(table: LeafTable, component: Tensor | None, *values: Tensor) -> tuple[Tensor, list[Tensor]]:
    if component is None:
        return torch.arange(table.num_components), [v.unsqueeze(-1) for v in values]
    return component, list(values)


def continuous_log_density(table: LeafTable, slot: int, component: Tensor | None, x: Tensor) -> Tensor:
    """Log density of continuous factor ``slot`` of ``component`` at ``x`` (truncated, renormalised)."""
    x = x.to(table.dtype)
    if not bool(table.point[slot]) and component is None and (grid := table.cells.grid(slot)) is not None:
        if table.untruncated[slot]:
            return grid.log_density_at(x)
        lo, hi, norm = table.bounds[slot, :, 0], table.bounds[slot, :, 1], table.log_norm[slot]
        inside = (x.unsqueeze(-1) >= lo) & (x.unsqueeze(-1) < hi) & torch.isfinite(norm)
        return torch.where(inside, grid.log_density_at(x) - norm, -math.inf)
    component, (x,) = _all_components(table, component, x)
    if bool(table.point[slot]):
        return torch.where(x == table.point_value[slot], 0.0, -math.inf).to(table.dtype).expand(
            torch.broadcast_shapes(component.shape, x.shape)
        )
    shape, (component, x) = _flat(component, x)
    column = torch.full_like(component, slot)
    density = table.cells.log_density(column, component, x)
    if table.untruncated[slot]:  # bounds are the whole line and every norm is 1
        return density.reshape(shape)
    lo, hi = table.bounds[slot, component, 0], table.bounds[slot, component, 1]
    norm = table.log_norm[slot, component]
    inside = (x >= lo) & (x < hi) & torch.isfinite(norm)
    return torch.where(inside, density - norm, -math.inf).reshape(shape)


def continuous_mass(table: LeafTable, slot: int, component: Tensor | None, low: Tensor, high: Tensor) -> Tensor:
    """Mass of ``[low, high)`` under continuous factor ``slot`` of ``component`` (truncated, renormalised)."""
    low, high = low.to(table.dtype), high.to(table.dtype)
    if not bool(table.point[slot]) and component is None and (grid := table.cells.grid(slot)) is not None:
        if table.untruncated[slot]:  # no bounds to clip to, no renormalisation
            return grid.mass_between(low, high).clamp(0, 1)
        # the cdf is monotone, so the cdf of a clipped bound is the clipped cdf
        lo = torch.maximum(grid.cdf_at(low), table.bound_cdf[slot, :, 0])
        hi = torch.minimum(grid.cdf_at(high), table.bound_cdf[slot, :, 1])
        norm = table.log_norm[slot].exp()
        return torch.where(norm > 0, (hi - lo).clamp_min(0) / torch.where(norm > 0, norm, 1.0), 0.0).clamp(0, 1)
    component, (low, high) = _all_components(table, component, low, high)
    if bool(table.point[slot]):
        value = table.point_value[slot]
        hit = (low <= value) & (value < high)
        return hit.to(table.dtype).expand(torch.broadcast_shapes(component.shape, low.shape, high.shape))
    shape, (component, low, high) = _flat(component, low, high)
    lo = torch.maximum(low, table.bounds[slot, component, 0])
    hi = torch.minimum(high, table.bounds[slot, component, 1])
    column = torch.full_like(component, slot)
    cdf = table.cells.cdf_at(column.repeat(2), component.repeat(2), torch.cat([lo, hi]))
    inner = (cdf[component.numel() :] - cdf[: component.numel()]).clamp_min(0)
    norm = table.log_norm[slot, component].exp()
    mass = torch.where((lo < hi) & (norm > 0), inner / torch.where(norm > 0, norm, 1.0), 0.0)
    return mass.clamp(0, 1).reshape(shape)


def symbolic_log_prob(table: LeafTable, slot: int, component: Tensor | None, code: Tensor) -> Tensor:
    """Log probability of symbolic factor ``slot`` of ``component`` at integer ``code``."""
    if component is None:
        return table.probs[slot].T.log()[code.long()]  # [..., L]
    shape, (component, code) = _flat(component, code)
    return table.probs[slot, component, code.long()].log().reshape(shape)


def symbolic_mass(table: LeafTable, slot: int, component: Tensor | None, members: Tensor) -> Tensor:
    """Mass of a value set ``members [..., V]`` (bool) under symbolic factor ``slot`` of ``component``."""
    if component is None:
        return members.to(table.dtype) @ table.probs[slot, :, : members.shape[-1]].T  # [..., L]
    values = members.shape[-1]  # the variable's size; probs are zero-padded to the widest symbolic variable
    probs = table.probs[slot, :, :values][component]  # [..., V]
    return (probs * members.to(probs.dtype)).sum(-1)
