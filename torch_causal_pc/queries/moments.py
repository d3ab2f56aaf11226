"""Expectation and variance of each continuous variable of a leaf table."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor

if TYPE_CHECKING:  # annotations only: the table module sits above this one
    from ..table import LeafTable



def moments(table: LeafTable) -> tuple[dict[str, float], dict[str, float]]:
    """Means and variances of the continuous variables, by name."""
    weights = table.log_weights.exp()
    means, variances = {}, {}
    for d in table.continuous_columns:
        first, second = _component_moments(table, table.slot[d])
        mean = (weights * first).nansum()
        means[table.variables[d].name] = float(mean)
        variances[table.variables[d].name] = float(((weights * second).nansum() - mean**2).clamp_min(0))
    return means, variances


def _component_moments(table: LeafTable, slot: int) -> tuple[Tensor, Tensor]:
    """``[L]`` first and second moments of each component's (truncated) factor ``slot``."""
    if bool(table.point[slot]):
        value = table.point_value[slot].expand(table.num_components)
        return value, value**2
    cells = table.cells
    lo, hi = table.bounds[slot, :, 0:1], table.bounds[slot, :, 1:2]
    edges = torch.minimum(torch.maximum(cells.edges[slot], lo), hi)  # [L, K+1] clipped to the bounds
    component = torch.arange(table.num_components).unsqueeze(1).expand_as(edges).reshape(-1)
    column = torch.full_like(component, slot)
    cdf = cells.cdf_at(column, component, edges.reshape(-1)).reshape(edges.shape)
    mass = (cdf[:, 1:] - cdf[:, :-1]) / table.log_norm[slot].exp().unsqueeze(1)
    a, b = edges[:, :-1], edges[:, 1:]
    return (mass * (a + b) / 2).sum(1), (mass * (a * a + a * b + b * b) / 3).sum(1)
