"""What lowering reads of a unit DAG: the node protocol, and the walks over a DAG.

A circuit node is one of three kinds, fixed by what a probabilistic circuit is: a leaf over one variable (which
lowers to one of the forms of :mod:`torch_causal_pc.compiled.forms`), a weighted sum, or a product. Units say
which they are with ``node_kind``; lowering never tests their classes, so a new leaf kind needs no change here.
"""

from __future__ import annotations

import enum
from collections.abc import Generator, Iterable, Sequence
from typing import Any, Protocol

from torch import Tensor

from ..compiled.forms import LeafForm
from ..core.variables import Variable


class NodeKind(enum.Enum):
    """The three kinds of circuit nodes."""

    LEAF = "leaf"
    SUM = "sum"
    PRODUCT = "product"


class Node(Protocol):
    """A circuit node as lowering reads it (every :class:`~torch_causal_pc.units.Unit` is one).

    * every node: ``node_kind``, ``scope`` and its own buffers ``_buffers`` (an ``nn.Module``'s);
    * a leaf: ``variable`` and ``lowered()``, its exact form;
    * a sum: ``children_units`` and normalised ``weights [K]``;
    * a product: ``children_units`` with pairwise disjoint scopes.
    """

    node_kind: NodeKind
    _buffers: dict[str, Tensor | None]

    @property
    def scope(self) -> tuple[Variable, ...]: ...


class LeafNode(Node, Protocol):
    variable: Variable

    def lowered(self) -> LeafForm: ...


class SumNode(Node, Protocol):
    children_units: Sequence[Node]
    weights: Tensor


class ProductNode(Node, Protocol):
    children_units: Sequence[Node]


def children(node: Node) -> Sequence[Node]:
    """The node's children (none for a leaf)."""
    return () if node.node_kind is NodeKind.LEAF else node.children_units  # type: ignore[attr-defined]


def all_nodes(root: Node) -> list[Node]:
    """Every node of the DAG below ``root`` once (shared nodes once), in no particular order."""
    seen: dict[int, Node] = {}
    stack = [root]
    while stack:
        node = stack.pop()
        if id(node) not in seen:
            seen[id(node)] = node
            stack.extend(children(node))
    return list(seen.values())


def children_first(root: Node) -> list[Node]:
    """Every node once, each after all of its children (iterative post-order)."""
    order: list[Node] = []
    seen: set[int] = set()
    stack: list[tuple[Node, bool]] = [(root, False)]
    while stack:
        node, expanded = stack.pop()
        if id(node) in seen:
            continue
        if expanded or node.node_kind is NodeKind.LEAF:
            seen.add(id(node))
            order.append(node)
            continue
        stack.append((node, True))
        stack.extend((child, False) for child in reversed(list(children(node))) if id(child) not in seen)
    return order


def version_sources(nodes: Iterable[Node]) -> list[Tensor]:
    """The tensors whose version counters cover every buffer of ``nodes``: a buffer that is a view shares
    its base's counter (an in-place edit through the view bumps it), so each base is read once. Batch-built
    leaves hold views of one tensor per batch, which is what keeps staleness checks cheap."""
    sources: dict[int, Tensor] = {}
    for node in nodes:
        for buffer in node._buffers.values():
            if buffer is not None:
                base = buffer if buffer._base is None else buffer._base
                sources.setdefault(id(base), base)
    return list(sources.values())


def first_paths(root: Node) -> dict[int, tuple[int, ...]]:
    """Breadth first: the shortest child-index path from ``root`` to every node (by ``id``)."""
    paths, frontier = {id(root): ()}, [root]
    while frontier:
        following = []
        for node in frontier:
            for k, child in enumerate(children(node)):
                if id(child) not in paths:
                    paths[id(child)] = (*paths[id(node)], k)
                    following.append(child)
        frontier = following
    return paths


def render_path(index_path: tuple[int, ...]) -> str:
    """``root.children[1].children[0]`` for the index path ``(1, 0)``."""
    return "root" + "".join(f".children[{k}]" for k in index_path)


def describe(root: Node, node: Node) -> str:
    """A node named for an error message: its class and its child-index path from ``root``, e.g.
    ``SumUnit root.children[0]`` (computed on demand: only errors need it)."""
    path = first_paths(root).get(id(node))
    where = render_path(path) if path is not None else "(not below the root)"
    variable = getattr(node, "variable", None) if node.node_kind is NodeKind.LEAF else None
    over = f" over {variable.name!r}" if variable is not None else ""
    return f"{type(node).__name__}{over} {where}"


def run_recursion(walk: Generator[Any, Any, Any]) -> Any:
    """Runs a recursive walk written as a generator, without Python recursion (so a DAG thousands of units
    deep cannot raise RecursionError): the walk yields the generator of each recursive call and receives
    its result, ``result = yield self.walk(child)``; its ``return`` value is the result of the call."""
    stack, value = [walk], None
    while stack:
        try:
            call = stack[-1].send(value)
        except StopIteration as done:
            stack.pop()
            value = done.value
        else:
            stack.append(call)
            value = None
    return value
