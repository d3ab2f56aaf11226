"""The marginal-deterministic vtree (md-vtree) over the causes.

A binary tree whose leaves are the causes, each inner node carrying a *query set*: the causes on which every
SumUnit governed by that node must be marginal-deterministic (children's supports, projected jointly onto
the query set, pairwise disjoint). ``from_order`` separates the causes one by one, most influential first:
the root governs all causes, its left child is the first cause, its right child the vtree of the rest.
A SumUnit is governed by the smallest node whose causes contain the causes in the unit's scope.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from ..core.variables import Variable
from ..errors import CausalQueryError


@dataclass(frozen=True)
class MdVtree:
    """A node: ``variables`` (names, in order) of its subtree, its ``query_set``, and two children (None
    at a leaf)."""

    variables: tuple[str, ...]
    query_set: frozenset[str]
    left: MdVtree | None = None
    right: MdVtree | None = None

    @staticmethod
    def from_order(order: Sequence[Variable | str]) -> MdVtree:
        """The right-linear md-vtree separating ``order[0]`` first, then ``order[1]``, and so on."""
        names = tuple(v.name if isinstance(v, Variable) else str(v) for v in order)
        if not names:
            raise CausalQueryError("an md-vtree needs at least one cause")
        if len(set(names)) != len(names):
            raise CausalQueryError(f"an md-vtree order lists a cause twice: {list(names)}")
        if len(names) == 1:
            return MdVtree(names, frozenset(names))
        return MdVtree(names, frozenset(names), MdVtree.from_order(names[:1]), MdVtree.from_order(names[1:]))

    @property
    def is_leaf(self) -> bool:
        return self.left is None

    @property
    def order(self) -> tuple[str, ...]:
        """The causes, left to right (most influential first for ``from_order``)."""
        return self.variables

    def nodes(self) -> list[MdVtree]:
        """All nodes in pre-order."""
        out = [self]
        for child in (self.left, self.right):
            if child is not None:
                out.extend(child.nodes())
        return out

    def query_sets(self) -> list[tuple[str, ...]]:
        """Every node's query set (in variable order), pre-order."""
        return [tuple(v for v in node.variables if v in node.query_set) for node in self.nodes()]

    def governing(self, causes: Iterable[str]) -> MdVtree:
        """The smallest node whose variables contain ``causes``."""
        wanted = set(causes)
        unknown = wanted - set(self.variables)
        if unknown:
            raise CausalQueryError(
                f"{sorted(unknown)} are not causes of this md-vtree {list(self.variables)}"
            )
        for child in (self.left, self.right):
            if child is not None and wanted and wanted <= set(child.variables):
                return child.governing(wanted)
        return self

    def __str__(self) -> str:
        return "\n".join(self._lines(""))

    def _lines(self, indent: str) -> list[str]:
        names = ", ".join(v for v in self.variables if v in self.query_set)
        head = f"{indent}{self.variables[0]}" if self.is_leaf else f"{indent}node Q={{{names}}}"
        lines = [head]
        for child in (self.left, self.right):
            if child is not None:
                lines.extend(child._lines(indent + "  "))
        return lines
