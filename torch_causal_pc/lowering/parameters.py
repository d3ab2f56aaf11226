"""The parameters lowering reads, checked where it reads them.

Constructors validate a unit's parameters, but buffers can be edited in place afterwards (``unit.weights[0] =
-5``). Every compilation (the first query after any edit) therefore checks what it is about to read: each
leaf's lowered form and each sum's weights, all at once (a few tensor passes over the concatenated
parameters), and names the unit at fault by its child-index path from the root.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..compiled.forms import Categorical, LeafForm, distribution_problem, first_invalid_form, invalid_distributions
from ..errors import InvalidParameterError
from .nodes import LeafNode, Node, NodeKind, SumNode, describe


def checked_parameters(root: Node, order: Sequence[Node]) -> dict[int, LeafForm]:
    """The lowered form of every leaf in ``order`` (the DAG below ``root``), by ``id`` of the leaf, after
    checking the forms and the weights of every sum.

    Raises:
        InvalidParameterError: a leaf form or sum weights that are not a distribution (a negative, NaN or
            infinite entry, a total other than 1, a wrong shape), naming the unit.
    """
    leaves = [node for node in order if node.node_kind is NodeKind.LEAF]
    forms = [leaf.lowered() for leaf in leaves]  # type: ignore[attr-defined]
    invalid = first_invalid_form(forms)
    if invalid is None:
        invalid = _wrong_size(leaves, forms)
    if invalid is not None:
        position, reason = invalid
        raise InvalidParameterError(f"{describe(root, leaves[position])}: {reason}")
    _check_sums(root, [node for node in order if node.node_kind is NodeKind.SUM])
    return {id(leaf): form for leaf, form in zip(leaves, forms, strict=True)}


def _wrong_size(leaves: list[LeafNode], forms: list[LeafForm]) -> tuple[int, str] | None:
    """The first leaf whose form does not fit its variable: a symbolic variable lowers to Categorical over its
    values, a continuous one to Cells or Point."""
    for i, (leaf, form) in enumerate(zip(leaves, forms, strict=True)):
        symbolic = leaf.variable.is_symbolic
        if symbolic != isinstance(form, Categorical):
            return i, f"it lowers to {type(form).__name__}, which a {'symbolic' if symbolic else 'continuous'} " \
                      f"variable cannot take"
        if symbolic and form.probs.numel() != leaf.variable.size:
            return i, f"its probs have {form.probs.numel()} entries, {leaf.variable.name!r} has " \
                      f"{leaf.variable.size} values"
    return None


def _check_sums(root: Node, sums: list[SumNode]) -> None:
    if not sums:
        return
    weights = [s.weights for s in sums]
    sizes = [len(s.children_units) for s in sums]
    for s, w, k in zip(sums, weights, sizes, strict=True):
        if w.dim() != 1 or w.numel() != k or not w.is_floating_point():
            raise InvalidParameterError(
                f"{describe(root, s)}: its weights (shape {tuple(w.shape)}, {w.dtype}) must be [{k}] floats, "
                "one per child")
    bad = invalid_distributions(weights)
    if bad.numel():
        i = int(bad[0])
        raise InvalidParameterError(f"{describe(root, sums[i])}: its weights {distribution_problem(weights[i])} "
                                    "(a sum's weights must be non-negative and sum to 1)")
