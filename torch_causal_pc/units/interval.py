"""Piecewise-uniform leaves: mass spread evenly over cells (the JPT's densities), and the uniform (one cell)."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ..compiled.forms import Cells
from ..core.variables import Continuous, Variable
from ..errors import InvalidParameterError
from .base import as_float_tensor, batched_weights, normalized_weights
from .leaf import Leaf, require_variable
from .registry import register_leaf


def _check_increasing(edges: Tensor, name: str, used: Tensor | None = None) -> None:
    """Raises unless every row of ``edges [N, K+1]`` increases strictly over its used cells (``used [N, K]``;
    unused edges are +inf)."""
    steps = edges[:, 1:] - edges[:, :-1]
    bad = ~(steps > 0) if used is None else ~(steps > 0) & used
    if bool(bad.any()):
        row, k = (int(i) for i in torch.nonzero(bad)[0])
        where = f"row {row}: " if used is not None else ""
        raise InvalidParameterError(
            f"edges of {name!r} must increase strictly: {where}edges[{k}]={float(edges[row, k])} "
            f">= edges[{k + 1}]={float(edges[row, k + 1])}"
        )



@register_leaf
class IntervalLeaf(Leaf):
    """Piecewise-uniform density: mass ``probs[k]`` spread evenly on ``[edges[k], edges[k+1])``.

    Args:
        variable: a continuous variable.
        edges: ``[K+1]`` strictly increasing finite cell boundaries.
        probs: ``[K]`` non-negative cell masses with a positive sum (normalised here).
    """

    def __init__(self, variable: Continuous, edges, probs) -> None:
        require_variable(variable, Continuous, "IntervalLeaf")
        name = variable.name
        edges = as_float_tensor(edges, f"edges of {name!r}")
        if edges.dim() != 1 or edges.numel() < 2:
            raise InvalidParameterError(f"edges of {name!r} must be a 1-D tensor of >= 2 values")
        _check_increasing(edges.unsqueeze(0), name)
        weights = normalized_weights(probs, f"probs of {name!r}", edges.numel() - 1).to(edges.dtype)
        self._set(variable, edges, weights)

    def _set(self, variable: Continuous, edges: Tensor, probs: Tensor) -> None:
        """Stores already validated, normalised parameters."""
        Leaf.__init__(self, variable)
        self.set_buffers(edges=edges, probs=probs)

    @classmethod
    def batch(cls, variable: Continuous, edges: Tensor, probs: Tensor,
              cells: Tensor | None = None) -> list[IntervalLeaf]:
        """``N`` leaves at once, validated together: leaf ``i`` has ``edges[i, :cells[i] + 1]`` and
        ``probs[i, :cells[i]]`` (``edges [N, K+1]``, ``probs [N, K]``; ``cells [N]`` defaults to K)."""
        require_variable(variable, Continuous, "IntervalLeaf")
        name = variable.name
        edges, probs = as_float_tensor(edges, f"edges of {name!r}"), as_float_tensor(probs, f"probs of {name!r}")
        n, k = probs.shape if probs.dim() == 2 else (0, 0)
        if probs.dim() != 2 or edges.shape != (n, k + 1) or k < 1:
            raise InvalidParameterError(f"{name!r}: batched edges [N, K+1] and probs [N, K] (K >= 1) expected, "
                                        f"got {tuple(edges.shape)} and {tuple(probs.shape)}")
        cells = torch.full((n,), k) if cells is None else torch.as_tensor(cells, dtype=torch.long)
        used = torch.arange(k) < cells.unsqueeze(1)  # [N, K] the cells each leaf has
        _check_increasing(torch.where(torch.cat([used[:, :1], used], 1), edges, math.inf), name, used)
        weights = batched_weights(probs, used, f"probs of {name!r}").to(edges.dtype)
        sizes = cells.tolist()
        # each leaf's buffers are views of two tensors of this batch (masked copies, owned by no one else):
        # one version counter per batch and variable for the staleness checks (lowering.nodes.version_sources)
        own_edges = torch.split(edges[torch.cat([used[:, :1], used], 1)], [c + 1 for c in sizes])
        own_probs = torch.split(weights[used], sizes)
        leaves = []
        for leaf_edges, leaf_probs in zip(own_edges, own_probs, strict=True):
            leaf = cls.__new__(cls)
            leaf._set(variable, leaf_edges, leaf_probs)
            leaves.append(leaf)
        return leaves

    @property
    def widths(self) -> Tensor:
        """``[K]`` cell widths."""
        return self.edges[1:] - self.edges[:-1]

    def log_density_1d(self, values: Tensor) -> Tensor:
        cell = torch.searchsorted(self.edges, values.to(self.edges.dtype).contiguous(), right=True) - 1
        inside = (cell >= 0) & (cell < self.probs.numel())
        density = (self.probs / self.widths)[cell.clamp(0, self.probs.numel() - 1)]
        return torch.where(inside, density.log(), torch.full_like(density, -math.inf))

    def lowered(self) -> Cells:
        return Cells(self.edges, self.probs)

    def extra_repr(self) -> str:
        low, high = float(self.edges[0]), float(self.edges[-1])
        return f"{self.variable.name}, cells={self.probs.numel()}, [{low:.4g}, {high:.4g})"


@register_leaf
class UniformLeaf(IntervalLeaf):
    """Uniform density on ``[low, high)``: an :class:`IntervalLeaf` of one cell, saved and loaded as itself."""

    def __init__(self, variable: Continuous, low: float, high: float) -> None:
        require_variable(variable, Continuous, "UniformLeaf")
        super().__init__(variable, [low, high], [1.0])

    @classmethod
    def from_state(cls, variable: Variable, tensors: dict[str, Tensor]) -> UniformLeaf:
        """Rebuilds the leaf from its stored ``edges [2]`` and ``probs [1]`` (their dtype kept), through the
        interval leaf's checks.

        Raises:
            InvalidParameterError: the tensors are not one cell's, naming the variable.
        """
        require_variable(variable, Continuous, "UniformLeaf")
        shapes = {name: tuple(t.shape) for name, t in tensors.items()}
        if shapes != {"edges": (2,), "probs": (1,)}:
            raise InvalidParameterError(f"a UniformLeaf of {variable.name!r} stores edges [2] and probs [1], "
                                        f"got {shapes}")
        leaf = cls.__new__(cls)
        IntervalLeaf.__init__(leaf, variable, tensors["edges"], tensors["probs"])
        return leaf


