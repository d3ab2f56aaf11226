"""Circuit units, all ``torch.nn.Module``s."""

from .base import Unit
from .inner import ProductUnit, Split, SumUnit
from .leaves import CategoricalLeaf, DiracLeaf, IntervalLeaf, Leaf, UniformLeaf

__all__ = ["Unit", "Leaf", "IntervalLeaf", "UniformLeaf", "CategoricalLeaf", "DiracLeaf", "SumUnit", "ProductUnit",
           "Split"]
