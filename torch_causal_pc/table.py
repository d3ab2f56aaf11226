"""The compiled form of a circuit: a leaf table, i.e. a weighted sum of L fully factorised components.

Every tree-shaped circuit (every JPT) flattens exactly into one; so does any circuit whose expansion into
product components stays small. Component ``l`` has weight ``exp(log_weights[l])`` and, per variable, one
univariate factor:

* continuous column ``c``: a piecewise-uniform density given by ``edges[c, l]`` and the cumulative masses
  ``cdf[c, l]`` at those edges (rows padded by repeating the last edge), truncated to ``bounds[c, l]``
  ``= [lo, hi)`` and renormalised; or, where ``point[c]``, a point mass at ``point_value[c]`` (point evidence);
* symbolic column ``s``: ``probs[s, l]``, a distribution over the variable's codes.

The cells (edges, cdf and their search structures) live in a :class:`CellTable` that conditionals share, so
a truncation costs only new weights and bounds, never a copy of the cells.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from .circuit import Circuit
from .compiled.cells import CellTable
from .compiled.routing import RoutingTree
from .core.events import Event
from .core.variables import Symbolic, Variable
from .queries.inference import log_joint

if TYPE_CHECKING:  # the accelerators are imported on first use (see LeafTable.point_index)
    from .accel.component_sums import ComponentSums
    from .accel.marginal_tables import MarginalTables
    from .accel.point_index import PointIndex


@dataclass(eq=False)
class LeafTable(Circuit):
    """A circuit in leaf-table form (see the module docstring). Build one by compiling units (every unit
    has ``.table``) or from conditioning and marginalising; all queries of :class:`Circuit` work on it."""

    variables: tuple[Variable, ...]
    log_weights: Tensor
    cells: CellTable
    bounds: Tensor
    probs: Tensor
    point: Tensor
    point_value: Tensor
    partition: tuple[int, ...] = ()
    source_buffers: list[Tensor] = field(default_factory=list, repr=False)
    routing: RoutingTree | None = field(default=None, repr=False)

    @property
    def table(self) -> LeafTable:
        return self

    @property
    def num_components(self) -> int:
        return self.log_weights.numel()

    @property
    def dtype(self) -> torch.dtype:
        return self.log_weights.dtype

    @cached_property
    def continuous_columns(self) -> list[int]:
        return [d for d, v in enumerate(self.variables) if not isinstance(v, Symbolic)]

    @cached_property
    def symbolic_columns(self) -> list[int]:
        return [d for d, v in enumerate(self.variables) if isinstance(v, Symbolic)]

    @cached_property
    def slot(self) -> dict[int, int]:
        """Column -> its position among the continuous (or among the symbolic) columns."""
        slots = {d: i for i, d in enumerate(self.continuous_columns)}
        slots.update({d: i for i, d in enumerate(self.symbolic_columns)})
        return slots

    @cached_property
    def bound_cdf(self) -> Tensor:
        """``[C, L, 2]`` untruncated cdf at the truncation bounds."""
        c, l_ = self.bounds.shape[:2]
        column = torch.arange(c).repeat_interleave(l_ * 2)
        component = torch.arange(l_).repeat_interleave(2).repeat(c)
        return self.cells.cdf_at(column, component, self.bounds.reshape(-1)).reshape(c, l_, 2)

    @cached_property
    def untruncated(self) -> list[bool]:
        """Per continuous column: True where no factor is truncated (bounds are the whole line)."""
        whole = (self.bounds[..., 0] == -math.inf) & (self.bounds[..., 1] == math.inf)
        return whole.all(1).tolist()

    @cached_property
    def log_norm(self) -> Tensor:
        """``[C, L]`` log of each factor's mass inside its truncation bounds."""
        return (self.bound_cdf[..., 1] - self.bound_cdf[..., 0]).log()

    def cut_points(self, slot: int, *extra: Tensor) -> Tensor:
        """Sorted finite values where some factor of continuous ``slot`` can change: every component's cell
        edges and truncation bounds, plus ``extra``; each factor's density is constant between two of them."""
        parts = [self.cells.edges[slot].reshape(-1), self.bounds[slot].reshape(-1), *extra]
        line = torch.unique(torch.cat([part.to(torch.float64) for part in parts]))
        return line[torch.isfinite(line)]

    # -- the evaluator interface (see Circuit.evaluator) ------------------------------------------------
    def log_likelihood_checked(self, x: Tensor, mask: Tensor) -> Tensor:
        """``[N]`` log density at validated rows ``x [N, D]`` with marginalised entries ``mask [N, D]``."""
        return log_joint(self, x, ~mask)

    def log_probability_of(self, event: Event) -> Tensor:
        """``[E]`` log P(event) of a validated :class:`Event`."""
        return log_joint(self, event=event)

    # -- query accelerators, built once a table has answered enough queries to pay for them --------------
    def count_uses(self, kind: str, amount: int) -> int:
        """Adds ``amount`` to this table's tally of ``kind`` (e.g. routed rows); returns the new total."""
        tallies = self.__dict__.setdefault("_tallies", {})
        tallies[kind] = tallies.get(kind, 0) + amount
        return tallies[kind]

    def point_index(self, build: bool = True) -> PointIndex | None:
        """The :class:`~torch_causal_pc.accel.point_index.PointIndex` of a routed table (None if unrouted or too large
        for ``GRID_BUDGET``); with ``build=False``, only one built before."""
        from .accel.point_index import PointIndex  # lazy: numba loads on first use

        return self._accelerator("point_index", build, lambda: PointIndex.build(self) if self.routing else None)

    def marginal_tables(self, build: bool = True) -> MarginalTables | None:
        """The :class:`~torch_causal_pc.accel.marginal_tables.MarginalTables` of this table; with ``build=False``,
        only ones built before (else None)."""
        from .accel.marginal_tables import MarginalTables  # lazy: numba loads on first use

        return self._accelerator("marginal_tables", build, lambda: MarginalTables(self))

    def component_sums(self, build: bool = True) -> ComponentSums | None:
        """The :class:`~torch_causal_pc.accel.component_sums.ComponentSums` of this table; with ``build=False``,
        only ones built before (else None)."""
        from .accel.component_sums import ComponentSums  # lazy: numba loads on first use

        return self._accelerator("component_sums", build, lambda: ComponentSums(self))

    def _accelerator(self, name: str, build: bool, make: Callable[[], Any]) -> Any:
        built = self.__dict__.setdefault("_accelerators", {})
        if name not in built:
            if not build:
                return None
            built[name] = make()
        return built[name]

    def __repr__(self) -> str:
        names = ", ".join(v.name for v in self.variables)
        return f"LeafTable(components={self.num_components}, variables=[{names}])"
