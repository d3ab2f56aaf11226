"""A bridge to probabilistic-model 26.7.0 (the ``peers`` extra) for side-by-side benchmarks: the same leaf
table rebuilt as a probabilistic-model circuit (one ProductUnit per component, each piecewise-uniform
factor a SumUnit of UniformDistribution leaves, each categorical a SymbolicDistribution)."""

from __future__ import annotations

import math

from probabilistic_model.distributions.distributions import SymbolicDistribution
from probabilistic_model.distributions.uniform import UniformDistribution
from probabilistic_model.probabilistic_circuit.rx.probabilistic_circuit import (
    ProbabilisticCircuit,
    ProductUnit,
    SumUnit,
    leaf,
)
from probabilistic_model.utils import MissingDict
from random_events.interval import closed_open
from random_events.set import Set
from random_events.variable import Continuous as PmContinuous
from random_events.variable import Symbolic as PmSymbolic

from torch_causal_pc import LeafTable, Symbolic


def pm_variables(table: LeafTable) -> dict[str, object]:
    out = {}
    for var in table.variables:
        if isinstance(var, Symbolic):
            out[var.name] = PmSymbolic(var.name, domain=Set.from_iterable(list(var.values)))
        else:
            out[var.name] = PmContinuous(var.name)
    return out


def to_pm(table: LeafTable) -> tuple[ProbabilisticCircuit, dict[str, object]]:
    """The probabilistic-model circuit of ``table`` (untruncated tables only) and its variables by name."""
    variables = pm_variables(table)
    pc = ProbabilisticCircuit()
    root = SumUnit(probabilistic_circuit=pc)
    for l in range(table.num_components):
        if not math.isfinite(float(table.log_weights[l])):
            continue
        product = ProductUnit(probabilistic_circuit=pc)
        for d, var in enumerate(table.variables):
            product.add_subcircuit(_factor(pc, table, d, l, variables[var.name]))
        root.add_subcircuit(product, float(table.log_weights[l]))
    return pc, variables


def _factor(pc: ProbabilisticCircuit, table: LeafTable, d: int, l: int, pm_var):
    slot = table.slot[d]
    var = table.variables[d]
    if isinstance(var, Symbolic):
        probs = table.probs[slot, l, : var.size].tolist()
        by_name = dict(zip(var.values, probs, strict=False))
        mapping = {hash(el): by_name[str(el.element)] for el in pm_var.domain.simple_sets}
        return leaf(SymbolicDistribution(variable=pm_var, probabilities=MissingDict(float, mapping)), pc)
    edges, cdf = table.cells.edges[slot, l].tolist(), table.cells.cdf[slot, l].tolist()
    cells = [
        (edges[k], edges[k + 1], cdf[k + 1] - cdf[k])
        for k in range(len(edges) - 1)
        if edges[k + 1] > edges[k] and cdf[k + 1] > cdf[k]
    ]
    leaves = [
        leaf(UniformDistribution(variable=pm_var, interval=closed_open(a, b).simple_sets[0]), pc)
        for a, b, _ in cells
    ]
    if len(leaves) == 1:
        return leaves[0]
    mixture = SumUnit(probabilistic_circuit=pc)
    for unit, (_, _, mass) in zip(leaves, cells, strict=False):
        mixture.add_subcircuit(unit, math.log(mass))
    return mixture
