"""Univariate leaves: piecewise-uniform densities, categoricals, and point masses."""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from ..errors import InvalidParameterError, VariableError
from ..variables import Continuous, Symbolic, Variable
from .base import Unit, as_float_tensor, batched_weights, normalized_weights


def _require(variable: Variable, kind: type, unit: str) -> None:
    if not isinstance(variable, Variable):
        raise VariableError(f"a leaf needs a Variable, got {variable!r}")
    if not isinstance(variable, kind):
        raise VariableError(f"{unit} needs a {kind.__name__.lower()} variable, got {variable!r}")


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


class Leaf(Unit):
    """A unit over one variable."""

    def __init__(self, variable: Variable) -> None:
        super().__init__()
        if not isinstance(variable, Variable):
            raise VariableError(f"a leaf needs a Variable, got {variable!r}")
        self.set_plain("variable", variable)

    @property
    def scope(self) -> tuple[Variable, ...]:
        return (self.variable,)

    def log_density(self, x: Tensor, mask: Tensor, columns: dict[str, int], memo: dict[int, Tensor]) -> Tensor:
        col = columns[self.variable.name]
        values = x[:, col]
        out = self.log_density_1d(torch.where(mask[:, col], torch.zeros_like(values), values))
        return torch.where(mask[:, col], torch.zeros_like(out), out)

    def log_density_1d(self, values: Tensor) -> Tensor:
        """Log density ``[B]`` at ``values [B]``."""
        raise NotImplementedError

    def support_hull(self) -> tuple[float, float]:
        """Smallest ``[low, high)`` (continuous) or code range containing the support."""
        raise NotImplementedError


class IntervalLeaf(Leaf):
    """Piecewise-uniform density: mass ``probs[k]`` spread evenly on ``[edges[k], edges[k+1])``.

    Args:
        variable: a continuous variable.
        edges: ``[K+1]`` strictly increasing finite cell boundaries.
        probs: ``[K]`` non-negative cell masses with a positive sum (normalised here).
    """

    def __init__(self, variable: Continuous, edges, probs) -> None:
        _require(variable, Continuous, "IntervalLeaf")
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
        _require(variable, Continuous, "IntervalLeaf")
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
        # one version counter per batch and variable for the staleness checks (units.base.version_sources)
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

    def support_hull(self) -> tuple[float, float]:
        positive = np.flatnonzero(self.probs.detach().cpu().numpy() > 0)  # numpy: ~10x faster on one leaf
        edges = self.edges.detach().cpu().numpy()
        return float(edges[positive[0]]), float(edges[positive[-1] + 1])

    def extra_repr(self) -> str:
        low, high = float(self.edges[0]), float(self.edges[-1])
        return f"{self.variable.name}, cells={self.probs.numel()}, [{low:.4g}, {high:.4g})"


class UniformLeaf(IntervalLeaf):
    """Uniform density on ``[low, high)``."""

    def __init__(self, variable: Continuous, low: float, high: float) -> None:
        super().__init__(variable, [float(low), float(high)], [1.0])


class CategoricalLeaf(Leaf):
    """Distribution over a symbolic variable's values; ``probs [V]`` in the variable's value order."""

    def __init__(self, variable: Symbolic, probs) -> None:
        _require(variable, Symbolic, "CategoricalLeaf")
        self._set(variable, normalized_weights(probs, f"probs of {variable.name!r}", variable.size))

    def _set(self, variable: Symbolic, probs: Tensor) -> None:
        """Stores already validated, normalised parameters."""
        Leaf.__init__(self, variable)
        self.set_buffers(probs=probs)

    @classmethod
    def batch(cls, variable: Symbolic, probs: Tensor) -> list[CategoricalLeaf]:
        """``N`` leaves at once from the rows of ``probs [N, V]``, validated together."""
        _require(variable, Symbolic, "CategoricalLeaf")
        probs = as_float_tensor(probs, f"probs of {variable.name!r}")
        if probs.dim() != 2 or probs.shape[1] != variable.size:
            raise InvalidParameterError(
                f"probs of {variable.name!r} must be [N, {variable.size}], got {tuple(probs.shape)}")
        weights = batched_weights(probs, torch.ones_like(probs, dtype=torch.bool), f"probs of {variable.name!r}")
        leaves = []
        for row in weights.unbind(0):  # views of this batch's weights (see IntervalLeaf.batch)
            leaf = cls.__new__(cls)
            leaf._set(variable, row)
            leaves.append(leaf)
        return leaves

    def log_density_1d(self, values: Tensor) -> Tensor:
        codes = values.long().clamp(0, self.variable.size - 1)
        return self.probs[codes].log()

    def support_hull(self) -> tuple[float, float]:
        positive = np.flatnonzero(self.probs.detach().cpu().numpy() > 0)
        return float(positive[0]), float(positive[-1] + 1)

    def extra_repr(self) -> str:
        pairs = ", ".join(f"{v}={p:.3g}" for v, p in zip(self.variable.values, self.probs.tolist()))
        return f"{self.variable.name}: {pairs}"


class DiracLeaf(Leaf):
    """A point mass at ``value`` (what point evidence leaves of a continuous variable). Its "density" is taken
    with respect to the counting measure: log 1 = 0 at the point, -inf elsewhere."""

    def __init__(self, variable: Continuous, value: float) -> None:
        _require(variable, Continuous, "DiracLeaf")
        super().__init__(variable)
        self.set_buffers(value=as_float_tensor(float(value), f"value of {variable.name!r}"))

    def log_density_1d(self, values: Tensor) -> Tensor:
        hit = values.to(self.value.dtype) == self.value
        return torch.where(hit, 0.0, -math.inf).to(self.value.dtype)

    def support_hull(self) -> tuple[float, float]:
        v = float(self.value)
        return v, math.nextafter(v, math.inf)

    def extra_repr(self) -> str:
        return f"{self.variable.name} = {float(self.value):.6g}"
