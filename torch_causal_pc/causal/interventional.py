"""The interventional circuit over (cause, effect): a SumUnit over the cause's cells R_k, each a ProductUnit
of p(cause | R_k) and p(effect | do(cause in R_k)), an ordinary circuit on which every query works."""

from __future__ import annotations

import torch
from torch import Tensor

from ..table import LeafTable
from ..units import CategoricalLeaf, DiracLeaf, IntervalLeaf, Leaf, ProductUnit, SumUnit, Unit
from .backdoor import BackdoorAdjustment


def factor_unit(table: LeafTable, column: int, component: int) -> Leaf:
    """Component ``component``'s factor on ``column`` as a leaf unit (truncation applied)."""
    variable, slot = table.variables[column], table.slot[column]
    if column in table.symbolic_columns:
        return CategoricalLeaf(variable, table.probs[slot, component, : variable.size])
    if bool(table.point[slot]):
        return DiracLeaf(variable, float(table.point_value[slot]))
    lo, hi = table.bounds[slot, component]
    edges = torch.unique(table.cells.edges[slot, component].clamp(lo, hi))
    comp = torch.full_like(edges, component, dtype=torch.long)
    cdf = table.cells.cdf_at(torch.full_like(comp, slot), comp, edges)
    return IntervalLeaf(variable, edges, cdf[1:] - cdf[:-1])


def _regions(cells: Tensor, keep: Tensor, merge: bool) -> list[list[int]]:
    """Runs of consecutive kept atoms whose rows of ``cells [J, L]`` are identical (single atoms unless
    ``merge``)."""
    regions: list[list[int]] = []
    for j in torch.nonzero(keep).flatten().tolist():
        if merge and regions and regions[-1][-1] == j - 1 and torch.equal(cells[j], cells[j - 1]):
            regions[-1].append(j)
        else:
            regions.append([j])
    return regions


def interventional_circuit(table: LeafTable, backdoor: BackdoorAdjustment, effect: int) -> SumUnit:
    """The circuit over (cause, effect) of P(cause) P(effect | do(cause))."""
    cause = backdoor.cause
    coefficients = backdoor.atom_coefficients
    total = coefficients.sum(1, keepdim=True)
    cells = coefficients / torch.where(total > 0, total, 1.0)  # [J, L] effect mixture weights per atom
    marginal = table.log_weights.exp() @ cause.mass  # [J] P(cause in atom j)
    regions = _regions(cells, (marginal > 0) & (total.squeeze(1) > 0), merge=not cause.symbolic)
    effect_leaves: dict[int, Leaf] = {}
    products, weights = [], []
    for atoms in regions:
        mixture = cells[atoms[0]]
        active = torch.nonzero(mixture > 0).flatten().tolist()
        leaves = [effect_leaves.setdefault(l, factor_unit(table, effect, l)) for l in active]
        effect_unit: Unit = leaves[0] if len(leaves) == 1 else SumUnit(leaves, mixture[active])
        products.append(ProductUnit([_cause_leaf(backdoor, atoms, marginal), effect_unit]))
        weights.append(marginal[atoms].sum())
    return SumUnit(products, torch.stack(weights))


def _cause_leaf(backdoor: BackdoorAdjustment, atoms: list[int], marginal: Tensor) -> Leaf:
    cause = backdoor.cause
    if cause.symbolic:
        probs = torch.zeros(cause.num_atoms, dtype=marginal.dtype)
        probs[atoms] = 1.0
        return CategoricalLeaf(cause.variable, probs)
    edges = cause.edges[atoms[0] : atoms[-1] + 2]
    return IntervalLeaf(cause.variable, edges, marginal[atoms])
