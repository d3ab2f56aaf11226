"""Conditioning and marginalisation of leaf tables: reweight and truncate, never copy the cells."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from ..compiled.cells import CellTable, ColumnGrid
from ..compiled.factors import continuous_log_density, continuous_mass, symbolic_mass
from ..core.events import Event, as_event
from ..core.variables import Continuous, Variable, resolve
from ..errors import EventError, ZeroProbabilityError

if TYPE_CHECKING:  # annotations only: the table module sits above this one
    from ..table import LeafTable

__all__ = ["ConditionalBatch", "ZeroProbabilityError", "conditional", "conditional_batch", "marginal",
           "split_evidence"]  # ZeroProbabilityError lives in errors.py; importable here as before


def split_evidence(table: LeafTable, evidence: Any) -> tuple[dict[int, float], Event | None]:
    """Point evidence on continuous variables (``{x: 0.3}``) apart from the event part (intervals, sets)."""
    if not isinstance(evidence, Mapping):
        return {}, as_event(table.variables, evidence)
    points: dict[int, float] = {}
    rest: dict[Any, Any] = {}
    for key, value in evidence.items():
        (d,) = resolve(table.variables, [key])
        if isinstance(table.variables[d], Continuous) and isinstance(value, (int, float, Tensor)) and \
                torch.as_tensor(value).dim() == 0:
            if not math.isfinite(float(value)):
                raise EventError(f"point evidence for {table.variables[d].name!r} is {float(value)}")
            points[d] = float(value)
        else:
            rest[key] = value
    return points, (as_event(table.variables, rest) if rest else None)


def conditional(table: LeafTable, evidence: Any) -> tuple[LeafTable, Tensor]:
    """``(table | evidence, p(evidence))``; point evidence makes its variables point masses and contributes
    its density to ``p(evidence)``."""
    points, event = split_evidence(table, evidence)
    log_weights = table.log_weights
    if points:
        table, log_weights = _condition_on_points(table, points)
    if event is not None:
        if event.num_events != 1:
            raise EventError("conditional() takes one event; use conditional_batch() for a batch")
        if set(event.restricted) & set(points):
            raise EventError("a variable is given both as a point and as an interval")
        table, log_weights = _condition_on_boxes(replace(table, log_weights=log_weights), event)
    log_total = torch.logsumexp(log_weights, 0)
    if not torch.isfinite(log_total):
        raise ZeroProbabilityError(f"the evidence {evidence!r} has probability zero under this circuit")
    return _with_weights(table, log_weights - log_total), log_total.exp()


class ConditionalBatch(Sequence):
    """The conditionals of a batch of single-box events: item ``i`` is the table conditioned on event ``i``
    (``None`` where the event has probability zero), a view of the batch's tensors made on access.

    Attributes:
        log_weights: ``[E, L]`` normalised log weights of every conditional (``-inf`` rows where P = 0).
        probability: ``[E]`` P(event).
    """

    def __init__(self, table: LeafTable, log_weights: Tensor, probability: Tensor, bounds: Tensor,
                 bound_cdf: Tensor, probs: Tensor) -> None:
        self.table, self.log_weights, self.probability = table, log_weights, probability
        self._bounds, self._bound_cdf, self._probs = bounds, bound_cdf, probs
        self._possible = (probability > 0).tolist()

    def __len__(self) -> int:
        return len(self._possible)

    def __getitem__(self, index):  # noqa: ANN001, ANN204 - int -> LeafTable | None, slice -> list
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        if not self._possible[index]:
            return None
        child = replace(self.table, log_weights=self.log_weights[index], bounds=self._bounds[index],
                        probs=self._probs[index])
        child.__dict__["bound_cdf"] = self._bound_cdf[index]
        return child


def conditional_batch(table: LeafTable, events: Any) -> tuple[ConditionalBatch, Tensor]:
    """One conditional per event of a batch of single-box events, computed at once (a
    :class:`ConditionalBatch`; ``None`` marks events of probability zero), and ``[E]`` event probabilities."""
    event = as_event(table.variables, events)
    if event.num_boxes != 1:
        raise EventError("conditional_batch() takes single-box events; condition on unions one at a time")
    members = {d: m[:, 0].unsqueeze(1) for d, m in event.members.items()}
    truncated = _truncate(table, event.low[:, 0].unsqueeze(1), event.high[:, 0].unsqueeze(1), members,
                          event.restricted)
    log_weights, bounds, bound_cdf, probs = truncated
    log_total = torch.logsumexp(log_weights, 1)
    probability = log_total.exp()
    normalised = torch.where(torch.isfinite(log_total).unsqueeze(1), log_weights - log_total.unsqueeze(1), -math.inf)
    return ConditionalBatch(table, normalised, probability, bounds, bound_cdf, probs), probability


def _truncate(table: LeafTable, low: Tensor, high: Tensor, members: dict[int, Tensor],
              restricted: list[int]) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Truncation of every component to a box, batched over E boxes.

    Args:
        low, high: ``[E, L or 1, D]`` box bounds per (event, component).
        members: per symbolic column, ``[E, L or 1, V]`` value sets.
    Returns:
        unnormalised log weights ``[E, L]``, bounds and their cdf ``[E, C, L, 2]``, probs ``[E, S, L, V]``.
    """
    e, c, l_ = low.shape[0], len(table.continuous_columns), table.num_components
    component = None if low.shape[1] == 1 else torch.arange(l_)
    if component is None:  # one box per event, for all components: the dense grid path
        low, high, members = low[:, 0], high[:, 0], {d: m[:, 0] for d, m in members.items()}
    masses = []
    # per column [E, L, ...]: views of the table's own tensors until a restriction replaces them
    bounds = list(table.bounds.expand(e, c, l_, 2).unbind(1))
    bound_cdf = list(table.bound_cdf.expand(e, c, l_, 2).unbind(1))
    probs = list(table.probs.expand(e, *table.probs.shape).unbind(1))
    for d in restricted:
        slot = table.slot[d]
        if d in table.symbolic_columns:
            mass = symbolic_mass(table, slot, component, members[d])  # [E, L]
            member = members[d].unsqueeze(1) if component is None else members[d]
            padding = table.probs.shape[-1] - member.shape[-1]  # probs are padded to the widest variable
            kept = table.probs[slot] * torch.nn.functional.pad(member, (0, padding)).to(table.dtype)
            probs[slot] = torch.where(mass.unsqueeze(-1) > 0, kept / mass.unsqueeze(-1).clamp_min(1e-300),
                                      table.probs[slot])
        elif component is None and not bool(table.point[slot]) and (grid := table.cells.grid(slot)) is not None:
            mass, bounds[slot], bound_cdf[slot] = _truncate_on_grid(table, slot, grid, low[:, d], high[:, d])
        else:
            lo_d, hi_d = low[..., d], high[..., d]
            mass = continuous_mass(table, slot, component, lo_d, hi_d)
            if component is None:
                lo_d, hi_d = lo_d.unsqueeze(1), hi_d.unsqueeze(1)
            if not bool(table.point[slot]):
                old = table.bounds[slot]
                lo = torch.maximum(old[:, 0], lo_d)
                hi = torch.maximum(torch.minimum(old[:, 1], hi_d), lo)
                bounds[slot] = torch.stack([lo, hi], -1)
                bound_cdf[slot] = torch.stack([
                    torch.where(lo > old[:, 0], _cdf_at(table, slot, lo), table.bound_cdf[slot, :, 0]),
                    torch.where(hi < old[:, 1], _cdf_at(table, slot, hi), table.bound_cdf[slot, :, 1]),
                ], -1)
        masses.append(mass)
    log_weights = table.log_weights.expand(e, l_)
    for mass in masses:
        log_weights = log_weights + mass.log()
    truncated = any(d in table.continuous_columns and not bool(table.point[table.slot[d]]) for d in restricted)
    reweighted = any(d in table.symbolic_columns for d in restricted)
    return log_weights, _stack(bounds, table.bounds, e, truncated), _stack(bound_cdf, table.bound_cdf, e, truncated), \
        _stack(probs, table.probs, e, reweighted)


def _stack(columns: list[Tensor], whole: Tensor, e: int, replaced: bool) -> Tensor:
    """``[E, C, ...]`` from per-column ``[E, ...]`` tensors, or a view of ``whole`` where none was replaced."""
    return torch.stack(columns, 1) if replaced else whole.expand(e, *whole.shape)


def _truncate_on_grid(table: LeafTable, slot: int, grid: ColumnGrid, low: Tensor,
                      high: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Truncates factor ``slot`` of every component to ``[low, high)`` (``[E]`` each) on the column's dense
    grid: one search per event bound, no per-(event, component) search. Returns the ``[E, L]`` mass of the
    box under each (renormalised) factor, and the new bounds and their cdf ``[E, L, 2]``.

    The cdf is monotone, so the cdf at a clipped bound is the clipped cdf: with ``Fa, Fb`` the cdf at the old
    bounds, the new lower bound max(a, low) has cdf max(Fa, F(low)) and the new upper one has
    max(min(Fb, F(high)), that)."""
    old, old_cdf = table.bounds[slot], table.bound_cdf[slot]
    lo = torch.maximum(old[:, 0], low.unsqueeze(1))
    hi = torch.maximum(torch.minimum(old[:, 1], high.unsqueeze(1)), lo)
    cdf_lo = torch.maximum(grid.cdf_at(low), old_cdf[:, 0])
    cdf_hi = torch.maximum(torch.minimum(grid.cdf_at(high), old_cdf[:, 1]), cdf_lo)
    norm = table.log_norm[slot].exp()
    mass = torch.where(norm > 0, (cdf_hi - cdf_lo) / torch.where(norm > 0, norm, 1.0), 0.0).clamp(0, 1)
    return mass, torch.stack([lo, hi], -1), torch.stack([cdf_lo, cdf_hi], -1)


def _cdf_at(table: LeafTable, slot: int, t: Tensor) -> Tensor:
    """Untruncated cdf of every component's factor ``slot`` at ``t [E, L]``."""
    component = torch.arange(table.num_components).expand_as(t).reshape(-1)
    column = torch.full_like(component, slot)
    return table.cells.cdf_at(column, component, t.reshape(-1)).reshape(t.shape)


def _condition_on_points(table: LeafTable, points: dict[int, float]) -> tuple[LeafTable, Tensor]:
    component = torch.arange(table.num_components)
    log_weights = table.log_weights
    point, point_value = table.point.clone(), table.point_value.clone()
    for d, value in points.items():
        slot = table.slot[d]
        log_weights = log_weights + continuous_log_density(table, slot, component, torch.tensor(value))
        point[slot], point_value[slot] = True, value
    return replace(table, point=point, point_value=point_value), log_weights


def _condition_on_boxes(table: LeafTable, event: Event) -> tuple[LeafTable, Tensor]:
    """Truncation to the event; a union of B boxes turns each component into B (component-major order).
    Returns the truncated table (weights not yet normalised) and its unnormalised log weights."""
    b, l_ = event.num_boxes, table.num_components
    if b > 1:
        table = _repeat_components(table, b)
    box = torch.arange(l_ * b) % b
    low, high = event.low[0, box].unsqueeze(0), event.high[0, box].unsqueeze(0)  # [1, L*B, D]
    members = {d: m[0, box].unsqueeze(0) for d, m in event.members.items()}
    log_weights, bounds, bound_cdf, probs = _truncate(table, low, high, members, event.restricted)
    log_weights = torch.where(event.active[0, box], log_weights[0], -math.inf)
    child = replace(table, log_weights=log_weights, bounds=bounds[0], probs=probs[0],
                    routing=table.routing if b == 1 else None)
    child.__dict__["bound_cdf"] = bound_cdf[0]
    return child, log_weights


def _repeat_components(table: LeafTable, times: int) -> LeafTable:
    cells = CellTable(table.cells.edges.repeat_interleave(times, 1), table.cells.cdf.repeat_interleave(times, 1))
    return replace(
        table, log_weights=table.log_weights.repeat_interleave(times), cells=cells,
        bounds=table.bounds.repeat_interleave(times, 1), probs=table.probs.repeat_interleave(times, 1),
        source_buffers=[], routing=None,
    )


def _with_weights(table: LeafTable, log_weights: Tensor) -> LeafTable:
    child = replace(table, log_weights=log_weights)
    for name in ("bound_cdf", "log_norm"):
        if name in table.__dict__:
            child.__dict__[name] = table.__dict__[name]
    return child


def marginal(table: LeafTable, variables: Iterable[Variable | str]) -> LeafTable:
    """The table over the given variables (kept in the circuit's column order), the others summed out."""
    if isinstance(variables, (str, Variable)) or not isinstance(variables, Iterable):
        raise EventError(f"marginal() takes a list of variables or names, got {variables!r}")
    keep = sorted(set(resolve(table.variables, variables)))
    if not keep:
        raise EventError("marginal() needs at least one variable")
    cont = [table.slot[d] for d in keep if d in table.continuous_columns]
    sym = [table.slot[d] for d in keep if d in table.symbolic_columns]
    position = {d: i for i, d in enumerate(keep)}
    return replace(
        table, variables=tuple(table.variables[d] for d in keep), cells=table.cells.select_columns(cont),
        bounds=table.bounds[cont], probs=table.probs[sym], point=table.point[cont],
        point_value=table.point_value[cont], partition=tuple(position[d] for d in table.partition if d in position),
        source_buffers=[], routing=None,
    )
