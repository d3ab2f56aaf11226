"""What a leaf lowers to: the three univariate forms a leaf table can hold.

Every leaf kind, whatever its parametrisation, must say which of these it is exactly (``Leaf.lowered()``):

* :class:`Cells`: a piecewise-uniform density, mass ``probs[k]`` spread evenly on ``[edges[k], edges[k+1])``;
* :class:`Categorical`: probabilities ``probs[v]`` over a symbolic variable's codes;
* :class:`Point`: all mass at one value (its "density" taken against the counting measure).

These forms are what the compiled table, the layered evaluator, the support-determinism check and the JPT
reader work with; none of them needs to know the leaf's class. A form holds the leaf's tensors (no copy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from torch import Tensor


@dataclass(frozen=True)
class Cells:
    """A piecewise-uniform density: ``edges [K+1]`` strictly increasing, ``probs [K]`` non-negative, sum 1."""

    edges: Tensor
    probs: Tensor

    def hull(self) -> tuple[float, float]:
        """Smallest ``[low, high)`` holding the positive mass."""
        positive = np.flatnonzero(self.probs.detach().cpu().numpy() > 0)  # numpy: ~10x faster on one leaf
        edges = self.edges.detach().cpu().numpy()
        return float(edges[positive[0]]), float(edges[positive[-1] + 1])

    def positive_runs(self) -> np.ndarray:
        """``[P, 2]`` the maximal disjoint intervals ``[low, high)`` of positive mass, in increasing order."""
        edges, positive = self.edges.detach().cpu().numpy(), self.probs.detach().cpu().numpy() > 0
        flags = np.concatenate([[False], positive, [False]])
        starts = np.flatnonzero(~flags[:-1] & flags[1:])
        ends = np.flatnonzero(flags[:-1] & ~flags[1:])
        return np.stack([edges[starts], edges[ends]], -1).astype(np.float64)


@dataclass(frozen=True)
class Categorical:
    """Probabilities ``probs [V]`` over the codes ``0 .. V-1`` of a symbolic variable (sum 1)."""

    probs: Tensor

    def positive(self) -> np.ndarray:
        """``[V]`` bool: the codes of positive probability."""
        return self.probs.detach().cpu().numpy() > 0

    def hull(self) -> tuple[float, float]:
        """Smallest code range ``[low, high)`` holding the positive mass."""
        positive = np.flatnonzero(self.positive())
        return float(positive[0]), float(positive[-1] + 1)


@dataclass(frozen=True)
class Point:
    """A point mass at ``value`` (a 0-d tensor)."""

    value: Tensor

    def hull(self) -> tuple[float, float]:
        """``[value, next float)``: the one-point support as a half-open interval."""
        v = float(self.value)
        return v, math.nextafter(v, math.inf)

    def positive_runs(self) -> np.ndarray:
        """``[1, 2]`` the support as one half-open interval (see :meth:`hull`)."""
        return np.array([self.hull()], dtype=np.float64)


LeafForm = Cells | Categorical | Point
