"""Circuit units, all ``torch.nn.Module``s: sums, products, and the registered leaf kinds."""

from .base import Unit
from .categorical import CategoricalLeaf
from .dirac import DiracLeaf
from .inner import ProductUnit, Split, SumUnit
from .interval import IntervalLeaf, UniformLeaf
from .leaf import Leaf
from .registry import leaf_kind, leaf_kinds, register_leaf, registered_leaf, unregister_leaf

__all__ = ["Unit", "Leaf", "IntervalLeaf", "UniformLeaf", "CategoricalLeaf", "DiracLeaf", "SumUnit", "ProductUnit",
           "Split", "register_leaf", "unregister_leaf", "registered_leaf", "leaf_kinds", "leaf_kind"]
