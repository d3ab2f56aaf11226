"""The leaf-kind registry: the names model files store, and the classes they load as.

A leaf kind is registered once, where it is defined::

    @register_leaf
    class MyLeaf(Leaf): ...

``register_leaf`` checks the class against the leaf contract (:mod:`torch_causal_pc.units.leaf`) and gives it
its ``kind`` (the class name unless ``name`` is given). A subclass that is not registered itself is saved as
its registered ancestor (a subclass of ``IntervalLeaf`` that only adds methods is stored, and loads back, as
an ``IntervalLeaf``: the same buffers); ``UniformLeaf`` is registered itself, so it loads back as one.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

from ..errors import StructureError
from .leaf import Leaf

LeafType = TypeVar("LeafType", bound=type[Leaf])

_KINDS: dict[str, type[Leaf]] = {}


def register_leaf(cls: LeafType | None = None, *, name: str | None = None) -> LeafType | Callable[[LeafType], LeafType]:
    """Registers a leaf kind under ``name`` (default: its class name); usable as ``@register_leaf`` or
    ``@register_leaf(name=...)``.

    Raises:
        StructureError: ``cls`` is not a Leaf subclass, does not implement ``log_density_1d`` and ``lowered``,
            or the name is taken by another class.
    """

    def register(leaf_class: LeafType) -> LeafType:
        kind = name or leaf_class.__name__
        if not (isinstance(leaf_class, type) and issubclass(leaf_class, Leaf)):
            raise StructureError(f"register_leaf: {leaf_class!r} is not a Leaf subclass")
        missing = [m for m in ("log_density_1d", "lowered") if getattr(leaf_class, m) is getattr(Leaf, m)]
        if missing:
            raise StructureError(f"register_leaf: leaf kind {kind!r} does not implement {missing}")
        if _KINDS.get(kind, leaf_class) is not leaf_class:
            raise StructureError(f"register_leaf: the name {kind!r} is taken by {_KINDS[kind].__qualname__}")
        leaf_class.kind = kind
        _KINDS[kind] = leaf_class
        return leaf_class

    return register if cls is None else register(cls)


def unregister_leaf(name: str) -> None:
    """Removes a registered leaf kind (e.g. one a test registered)."""
    cls = _KINDS.pop(name)
    del cls.kind


@contextmanager
def registered_leaf(cls: LeafType, name: str | None = None) -> Iterator[LeafType]:
    """Registers ``cls`` for the duration of a ``with`` block."""
    register_leaf(cls, name=name)
    try:
        yield cls
    finally:
        unregister_leaf(cls.kind)


def leaf_kinds() -> dict[str, type[Leaf]]:
    """Every registered leaf kind by name (a copy)."""
    return dict(_KINDS)


def leaf_kind(name: str) -> type[Leaf]:
    """The leaf class registered under ``name``.

    Raises:
        KeyError: no leaf kind has that name.
    """
    return _KINDS[name]
