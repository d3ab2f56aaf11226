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

:meth:`LeafTable.validate` checks all of this (what ``load`` runs on a saved table, and what a table built
by hand should pass).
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
from .compiled.forms import mass_tolerance
from .compiled.routing import RoutingTree
from .core.events import Event
from .core.variables import Symbolic, Variable, check_unique
from .errors import InvalidParameterError, VariableError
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

    def validate(self) -> None:
        """Checks that the tensors are a leaf table (see the module docstring): shapes that agree with the
        variables; log weights without NaN or +inf that sum to 1; finite, non-decreasing edges; cdfs that are
        non-decreasing from 0 to 1; truncation bounds without NaN, low <= high, each live component with mass
        inside them; symbolic probabilities that are distributions over their variable's values; point columns
        whose value lies in every live component's cells and bounds; partition columns that exist; and a
        routing tree (:meth:`RoutingTree.check`) that sends every point of each live component's support to
        that component. Costs a few passes over the tensors (and one walk of the routing tree).

        Raises:
            InvalidParameterError: naming the tensor at fault (``log_weights``, ``edges``, ``cdf``,
                ``bounds``, ``probs``, ``point``, ``point_value``, ``partition`` or ``routing.*``).
            VariableError: duplicate variable names.
        """
        _validate(self)

    # -- the evaluator interface (see Circuit.evaluator) ------------------------------------------------
    def log_likelihood_checked(self, x: Tensor, mask: Tensor) -> Tensor:
        """``[N]`` log density at validated rows ``x [N, D]`` with marginalised entries ``mask [N, D]``."""
        return log_joint(self, x, ~mask)

    def log_probability_of(self, event: Event) -> Tensor:
        """``[E]`` log P(event) of a validated :class:`Event`."""
        return log_joint(self, event=event)

    def log_joint_checked(self, x: Tensor, observed: Tensor, event: Event | None = None) -> Tensor:
        """``[N]`` log of (density of the ``observed [N, D]`` entries of validated rows ``x [N, D]``) x
        (probability of ``event``, one or one per row, on the other entries)."""
        return log_joint(self, x, observed, event)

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


def _fail(tensor: str, problem: str) -> None:
    raise InvalidParameterError(f"leaf table {tensor}: {problem}")


def _first(mask: Tensor) -> tuple[int, ...]:
    return tuple(int(i) for i in torch.nonzero(mask)[0])


def _validate(table: LeafTable) -> None:
    if not isinstance(table.variables, tuple) or not all(isinstance(v, Variable) for v in table.variables):
        raise VariableError("a leaf table's variables must be a tuple of Variables")
    check_unique(table.variables)
    lw, edges, cdf = table.log_weights, table.cells.edges, table.cells.cdf
    tensors = {"log_weights": lw, "edges": edges, "cdf": cdf, "bounds": table.bounds, "probs": table.probs,
               "point_value": table.point_value}
    for name, tensor in tensors.items():
        if not isinstance(tensor, Tensor) or not tensor.is_floating_point():
            _fail(name, f"must be a floating tensor, got {getattr(tensor, 'dtype', type(tensor).__name__)}")
    if not isinstance(table.point, Tensor) or table.point.dtype != torch.bool:
        _fail("point", f"must be a bool tensor, got {getattr(table.point, 'dtype', type(table.point).__name__)}")
    c, s = len(table.continuous_columns), len(table.symbolic_columns)
    sizes = [table.variables[d].size for d in table.symbolic_columns]
    l_ = lw.numel()
    if lw.dim() != 1 or l_ == 0:
        _fail("log_weights", f"must be [L] with L >= 1, got {tuple(lw.shape)}")
    if edges.dim() != 3 or edges.shape[:2] != (c, l_) or edges.shape[2] < 2 or cdf.shape != edges.shape:
        _fail("edges", f"edges {tuple(edges.shape)} and cdf {tuple(cdf.shape)} must both be [{c}, {l_}, K+1], K >= 1")
    if table.bounds.shape != (c, l_, 2):
        _fail("bounds", f"must be [{c}, {l_}, 2], got {tuple(table.bounds.shape)}")
    width = table.probs.shape[2] if table.probs.dim() == 3 else -1
    if table.probs.dim() != 3 or table.probs.shape[:2] != (s, l_) or width < max(sizes, default=1):
        _fail("probs", f"must be [{s}, {l_}, V] with V >= {max(sizes, default=1)}, got {tuple(table.probs.shape)}")
    if table.point.shape != (c,) or table.point_value.shape != (c,):
        _fail("point", f"point {tuple(table.point.shape)} and point_value {tuple(table.point_value.shape)} "
                       f"must be [{c}]")
    tolerance = mass_tolerance(lw.dtype)
    if bool(torch.isnan(lw).any()) or bool((lw == math.inf).any()):
        _fail("log_weights", "holds NaN or +inf")
    total = float(torch.logsumexp(lw.double(), 0))
    if not abs(total) <= tolerance:
        _fail("log_weights", f"the weights sum to {math.exp(total) if total < 700 else math.inf}, not 1")
    alive = torch.isfinite(lw)
    _validate_cells(table, alive)
    probs = table.probs.double()
    if not bool(torch.isfinite(probs).all()) or bool((probs < 0).any()):
        _fail("probs", "holds NaN, infinite or negative entries")
    for slot, size in enumerate(sizes):
        if bool((probs[slot, :, size:] != 0).any()):
            _fail("probs", f"{table.variables[table.symbolic_columns[slot]].name!r} has mass beyond its {size} values")
        wrong = ~((probs[slot].sum(-1) - 1).abs() <= mass_tolerance(table.probs.dtype))
        if bool(wrong.any()):
            name = table.variables[table.symbolic_columns[slot]].name
            _fail("probs", f"{name!r}, component {_first(wrong)[0]}: the probabilities do not sum to 1")
    if not isinstance(table.partition, tuple) or len(set(table.partition)) != len(table.partition) or not all(
            isinstance(d, int) and not isinstance(d, bool) and 0 <= d < len(table.variables) for d in table.partition):
        _fail("partition", f"must be distinct column indices 0..{len(table.variables) - 1}, got {table.partition!r}")
    if table.routing is not None:
        table.routing.check([v.is_symbolic for v in table.variables], l_)
        if table.routing.lut.shape[1] < max(sizes, default=1):
            _fail("routing.lut", f"has {table.routing.lut.shape[1]} code columns, a symbolic variable has "
                                 f"{max(sizes)} values")
        _validate_routes(table, alive)


def _validate_cells(table: LeafTable, alive: Tensor) -> None:
    edges, cdf, bounds = table.cells.edges.double(), table.cells.cdf.double(), table.bounds.double()
    tolerance = mass_tolerance(table.cells.cdf.dtype)
    if not bool(torch.isfinite(edges).all()):
        _fail("edges", f"not finite at [column slot, component, edge] {_first(~torch.isfinite(edges))}")
    if bool((edges[..., 1:] < edges[..., :-1]).any()):
        _fail("edges", f"decrease at [column slot, component, edge] {_first(edges[..., 1:] < edges[..., :-1])}")
    if not bool(torch.isfinite(cdf).all()):
        _fail("cdf", "holds NaN or infinite entries")
    if bool((cdf[..., 1:] < cdf[..., :-1]).any()):
        _fail("cdf", f"decreases at [column slot, component, edge] {_first(cdf[..., 1:] < cdf[..., :-1])}")
    if not bool((cdf[..., 0].abs() <= tolerance).all()) or not bool(((cdf[..., -1] - 1).abs() <= tolerance).all()):
        _fail("cdf", "must start at 0 and end at 1 in every (column, component)")
    if bool(torch.isnan(bounds).any()) or bool((bounds[..., 0] > bounds[..., 1]).any()):
        _fail("bounds", "hold NaN or a low bound above its high bound")
    point, value = table.point, table.point_value.double()
    if not bool(torch.isfinite(value).all()):
        _fail("point_value", "holds NaN or infinite entries")
    live = alive.unsqueeze(0).expand(point.numel(), -1)
    cells = live & ~point.unsqueeze(1)
    mass = (table.bound_cdf[..., 1] - table.bound_cdf[..., 0]).double()
    if bool((cells & ~(mass > 0)).any()):
        _fail("bounds", f"a live component has no mass inside its bounds at [column slot, component] "
                        f"{_first(cells & ~(mass > 0))}")
    v = value.unsqueeze(1)
    inside = (edges[..., 0] <= v) & (v <= edges[..., -1]) & (bounds[..., 0] <= v) & (v <= bounds[..., 1])
    stray = live & point.unsqueeze(1) & ~inside
    if bool(stray.any()):
        _fail("point_value", f"the point of column slot {_first(stray)[0]} lies outside the cells or bounds of "
                             f"live component {_first(stray)[1]}")


def _validate_routes(table: LeafTable, alive: Tensor) -> None:
    """Every live component's support lies in the region the routing tree sends to it."""
    low, high, codes = table.routing.regions(len(table.variables))
    hulls = table.cells.hulls().double()
    lo = torch.maximum(hulls[..., 0], table.bounds[..., 0].double())
    hi = torch.minimum(hulls[..., 1], table.bounds[..., 1].double())
    value = table.point_value.double().unsqueeze(1)
    point = table.point.unsqueeze(1)
    lo, hi = torch.where(point, value, lo), torch.where(point, value, hi)
    for slot, d in enumerate(table.continuous_columns):
        rl, rh = low[:, d], high[:, d]
        outside = alive & ~((lo[slot] >= rl) & (hi[slot] <= rh) & (lo[slot] < rh))
        if bool(outside.any()):
            _fail("routing", f"component {_first(outside)[0]} has support on {table.variables[d].name!r} outside "
                             "the region the routing tree sends to it")
    for slot, d in enumerate(table.symbolic_columns):
        size = table.variables[d].size
        positive = table.probs[slot, :, :size] > 0
        outside = alive & (positive & ~codes[:, d, :size]).any(1)
        if bool(outside.any()):
            _fail("routing", f"component {_first(outside)[0]} has mass on values of {table.variables[d].name!r} "
                             "that the routing tree sends elsewhere")
