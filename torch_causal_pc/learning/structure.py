"""Reading a fitted JPT: its splits, its leaves with their partition cells and cell widths, and a summary.

A JPT is a tree of :class:`SumUnit` (one per split, children ``[left, right]``) over leaf
:class:`ProductUnit` s holding one univariate leaf per variable. :func:`fit_jpt` tags each split SumUnit
with a :class:`Split` in its ``split`` attribute (``None`` on a root that never split). The tags are plain
Python attributes, not part of ``state_dict()``; ``save``/``load`` keep them. :func:`jpt_leaves` works on any
tree of sums over leaf products, tagged or not.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from torch import Tensor

from ..compiled.forms import Categorical, Cells
from ..errors import StructureError
from ..units import Leaf, ProductUnit, SumUnit, Unit


@dataclass
class JPTLeaf:
    """One leaf of a JPT.

    ``component`` is its row in the compiled ``circuit.table`` (leaves are listed depth first, left to right,
    which is the table's component order); ``weight`` its mixture weight. ``box`` maps each variable name to
    the leaf's support: ``(low, high)`` (half-open) for continuous variables, which on split variables is the
    leaf's whole partition cell, and the frozenset of values with positive probability for symbolic ones.
    ``edges``/``widths`` map continuous variable names to the leaf's cell edges ``[K+1]`` and widths ``[K]``.
    """

    component: int
    weight: float
    unit: ProductUnit
    box: dict[str, tuple[float, float] | frozenset[str]]
    edges: dict[str, Tensor]
    widths: dict[str, Tensor]
    depth: int  # splits above the leaf


def jpt_leaves(circuit: Unit) -> list[JPTLeaf]:
    """The leaves of a JPT (any tree of sum units over products of univariate leaves), depth first."""
    found: list[JPTLeaf] = []
    stack: list[tuple[Unit, float, int]] = [(circuit, 1.0, 0)]
    while stack:
        unit, weight, depth = stack.pop()
        if isinstance(unit, SumUnit):
            pairs = list(zip(unit.children_units, unit.weights.tolist(), strict=True))
            stack.extend((child, weight * w, depth + (len(pairs) > 1)) for child, w in reversed(pairs))
        elif isinstance(unit, ProductUnit) and all(isinstance(c, Leaf) for c in unit.children_units):
            found.append(_leaf_record(len(found), unit, weight, depth))
        elif isinstance(unit, Leaf):
            raise StructureError(f"a JPT leaf is a ProductUnit of univariate leaves, found a bare {unit!r}")
        else:
            raise StructureError(
                f"not a JPT: found a {type(unit).__name__} that is not a sum or a leaf product"
            )
    return found


def _leaf_record(component: int, unit: ProductUnit, weight: float, depth: int) -> JPTLeaf:
    box: dict[str, tuple[float, float] | frozenset[str]] = {}
    edges: dict[str, Tensor] = {}
    widths: dict[str, Tensor] = {}
    for leaf in unit.children_units:
        name, form = leaf.variable.name, leaf.lowered()
        if isinstance(form, Categorical):
            box[name] = frozenset(v for v, p in zip(leaf.variable.values, form.probs.tolist(), strict=True) if p > 0)
        else:
            box[name] = form.hull()
            if isinstance(form, Cells):
                edges[name] = form.edges
                widths[name] = form.edges[1:] - form.edges[:-1]
    return JPTLeaf(component, weight, unit, box, edges, widths, depth)


@dataclass
class TreeSummary:
    """Size of a fitted JPT: ``leaves``, ``depth`` (splits on the longest root-to-leaf path) and the number of
    splits per variable (every variable listed, 0 where never split)."""

    leaves: int
    depth: int
    splits: dict[str, int]

    def __str__(self) -> str:
        counts = ", ".join(f"{name}={k}" for name, k in self.splits.items())
        return f"leaves: {self.leaves}\ndepth: {self.depth}\nsplits per variable: {counts}"


def summarize(circuit: Unit) -> TreeSummary:
    """Leaves, depth and per-variable split counts of a JPT fitted by :func:`fit_jpt` (from its ``split``
    tags)."""
    counts: Counter[str] = Counter()
    leaves = depth = 0
    stack: list[tuple[Unit, int]] = [(circuit, 0)]
    while stack:
        unit, level = stack.pop()
        split = getattr(unit, "split", None) if isinstance(unit, SumUnit) else None
        if split is not None:
            counts[split.variable.name] += 1
            stack.extend((child, level + 1) for child in unit.children_units)
        elif isinstance(unit, SumUnit):
            stack.extend((child, level) for child in unit.children_units)
        else:
            leaves += 1
            depth = max(depth, level)
    return TreeSummary(leaves, depth, {v.name: counts[v.name] for v in circuit.variables})
