"""Conditioning and marginalisation of leaf tables: reweight and truncate, never copy the cells."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor

from ..compiled.cells import CellTable
from ..compiled.factors import continuous_log_density, continuous_mass, symbolic_mass
from ..core.events import Event, as_event, is_number
from ..core.variables import Continuous, Variable, resolve
from ..errors import EventError, ZeroProbabilityError

if TYPE_CHECKING:  # annotations only: the table and the accelerators sit above this module or load lazily
    from ..accel.component_sums import ComponentSums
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
        point = is_number(value) or isinstance(value, Tensor) and value.dim() == 0
        if point and isinstance(table.variables[d], Continuous):
            if not math.isfinite(float(value)):
                raise EventError(f"point evidence for {table.variables[d].name!r} is {float(value)}")
            points[d] = float(value)
        else:
            rest[key] = value
    return points, (as_event(table.variables, rest) if rest else None)


def conditional(table: LeafTable, evidence: Any) -> tuple[LeafTable, Tensor]:
    """``(table | evidence, p(evidence))``; point evidence makes its variables point masses and contributes
    its density to ``p(evidence)``. A single box without points is truncated by the table's compiled
    :class:`~torch_causal_pc.accel.component_sums.ComponentSums` (built on first use); unions of boxes and boxes
    after point evidence by :func:`_truncate`."""
    points, event = split_evidence(table, evidence)
    if event is not None and event.num_events != 1:
        raise EventError("conditional() takes one event; use conditional_batch() for a batch")
    if event is not None and not points and event.num_boxes == 1:
        sums = table.component_sums()
        log_weights, log_total, restricts = sums.truncated_log_weights(event)  # float64, as the kernels compute
        if log_total[0] == -math.inf:
            raise ZeroProbabilityError(f"the evidence {evidence!r} has probability zero under this circuit")
        child = _truncated(table, sums, event, 0, restricts[0], log_weights[0].to(table.dtype))
        return child, log_total[0].exp().to(table.dtype)
    log_weights = table.log_weights
    if points:
        table, log_weights = _condition_on_points(table, points)
    if event is not None:
        if set(event.restricted) & set(points):
            raise EventError("a variable is given both as a point and as an interval")
        table, log_weights = _condition_on_boxes(replace(table, log_weights=log_weights), event)
    log_total = torch.logsumexp(log_weights, 0)
    if not torch.isfinite(log_total):
        raise ZeroProbabilityError(f"the evidence {evidence!r} has probability zero under this circuit")
    return _with_weights(table, log_weights - log_total), log_total.exp()


def _truncated(table: LeafTable, sums: ComponentSums, event: Event, index: int, restricts: np.ndarray,
               log_weights: Tensor) -> LeafTable:
    """``table`` truncated to box ``index`` of a single-box ``event`` (the columns it restricts marked in
    ``restricts [D]``), with the given (normalised) ``log_weights [L]``: new bounds and their cdf on the
    restricted continuous columns (from the table's ``sums``), reweighted probabilities on the restricted
    symbolic ones."""
    bounds, bound_cdf, probs = table.bounds, table.bound_cdf, table.probs
    low, high = event.low[index, 0].tolist(), event.high[index, 0].tolist()
    for d in np.flatnonzero(restricts).tolist():
        slot = table.slot[d]
        if d in table.symbolic_columns:
            member = event.members[d][index, 0]
            kept = table.probs[slot, :, : member.numel()] * member.to(table.dtype)
            mass = kept.sum(-1, keepdim=True)
            probs = probs.clone() if probs is table.probs else probs
            probs[slot, :, : member.numel()] = torch.where(mass > 0, kept / mass.clamp_min(1e-300),
                                                           table.probs[slot, :, : member.numel()])
        elif not bool(table.point[slot]):
            if bounds is table.bounds:
                bounds, bound_cdf = bounds.clone(), bound_cdf.clone()
            bounds[slot], bound_cdf[slot] = sums.truncated_bounds(slot, low[d], high[d])
    child = replace(table, log_weights=log_weights, bounds=bounds, probs=probs)
    child.__dict__["bound_cdf"] = bound_cdf
    return child


class ConditionalBatch(Sequence):
    """The conditionals of a batch of single-box events: item ``i`` is the table conditioned on event ``i``
    (``None`` where the event has probability zero), made on access (its bounds and probabilities are
    computed then, in ``O(C L)``).

    Attributes:
        log_weights: ``[E, L]`` normalised log weights of every conditional (``-inf`` rows where P = 0).
        probability: ``[E]`` P(event).
    """

    def __init__(self, table: LeafTable, event: Event, log_weights: Tensor, probability: Tensor,
                 restricts: np.ndarray) -> None:
        self.table, self.log_weights, self.probability = table, log_weights, probability
        self._event, self._restricts = event, restricts
        self._possible = (probability > 0).tolist()

    def __len__(self) -> int:
        return len(self._possible)

    def __getitem__(self, index):  # noqa: ANN001, ANN204 - int -> LeafTable | None, slice -> list
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        if not self._possible[index]:
            return None
        index = range(len(self))[index]  # negative indices count from the end
        return _truncated(self.table, self.table.component_sums(), self._event, index, self._restricts[index],
                          self.log_weights[index])


def conditional_batch(table: LeafTable, events: Any) -> tuple[ConditionalBatch, Tensor]:
    """One conditional per event of a batch of single-box events, their weights computed at once by the
    table's compiled :class:`~torch_causal_pc.accel.component_sums.ComponentSums` (a
    :class:`ConditionalBatch`; ``None`` marks events of probability zero), and ``[E]`` event probabilities."""
    event = as_event(table.variables, events)
    if event.num_boxes != 1:
        raise EventError("conditional_batch() takes single-box events; condition on unions one at a time")
    log_weights, log_total, restricts = table.component_sums().truncated_log_weights(event)
    probability = log_total.exp().to(table.dtype)
    return ConditionalBatch(table, event, log_weights.to(table.dtype), probability, restricts), probability


def _truncate(table: LeafTable, low: Tensor, high: Tensor, members: dict[int, Tensor],
              restricted: list[int]) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Truncation of each component to its own box (for unions, whose boxes are spread over copies of the
    components, and for boxes after point evidence).

    Args:
        low, high: ``[L, D]`` the box bounds of each component.
        members: per symbolic column, ``[L, V]`` value sets.
    Returns:
        unnormalised log weights ``[L]``, bounds and their cdf ``[C, L, 2]``, probs ``[S, L, V]``.
    """
    component = torch.arange(table.num_components)
    log_weights, bounds, bound_cdf, probs = table.log_weights, table.bounds, table.bound_cdf, table.probs
    for d in restricted:
        slot = table.slot[d]
        if d in table.symbolic_columns:
            mass = symbolic_mass(table, slot, component, members[d])  # [L]
            padding = table.probs.shape[-1] - members[d].shape[-1]  # probs are padded to the widest variable
            kept = table.probs[slot] * torch.nn.functional.pad(members[d], (0, padding)).to(table.dtype)
            probs = probs.clone() if probs is table.probs else probs
            probs[slot] = torch.where(mass.unsqueeze(-1) > 0, kept / mass.unsqueeze(-1).clamp_min(1e-300),
                                      table.probs[slot])
        else:
            mass = continuous_mass(table, slot, component, low[:, d], high[:, d])
            if not bool(table.point[slot]):
                if bounds is table.bounds:
                    bounds, bound_cdf = bounds.clone(), bound_cdf.clone()
                old = table.bounds[slot]
                lo = torch.maximum(old[:, 0], low[:, d])
                hi = torch.maximum(torch.minimum(old[:, 1], high[:, d]), lo)
                bounds[slot] = torch.stack([lo, hi], -1)
                bound_cdf[slot] = torch.stack([
                    torch.where(lo > old[:, 0], _cdf_at(table, slot, lo), table.bound_cdf[slot, :, 0]),
                    torch.where(hi < old[:, 1], _cdf_at(table, slot, hi), table.bound_cdf[slot, :, 1]),
                ], -1)
        log_weights = log_weights + mass.log()
    return log_weights, bounds, bound_cdf, probs


def _cdf_at(table: LeafTable, slot: int, t: Tensor) -> Tensor:
    """Untruncated cdf of every component's factor ``slot`` at ``t [L]``."""
    component = torch.arange(table.num_components)
    return table.cells.cdf_at(torch.full_like(component, slot), component, t)


def _condition_on_points(table: LeafTable, points: dict[int, float]) -> tuple[LeafTable, Tensor]:
    component = torch.arange(table.num_components)
    log_weights = table.log_weights
    point, point_value = table.point.clone(), table.point_value.clone()
    for d, value in points.items():
        slot = table.slot[d]
        at = torch.tensor(value, dtype=table.dtype)  # the point itself, not its float32 rounding
        log_weights = log_weights + continuous_log_density(table, slot, component, at)
        point[slot], point_value[slot] = True, value
    return replace(table, point=point, point_value=point_value), log_weights


def _condition_on_boxes(table: LeafTable, event: Event) -> tuple[LeafTable, Tensor]:
    """Truncation to the event; a union of B boxes turns each component into B (component-major order).
    Returns the truncated table (weights not yet normalised) and its unnormalised log weights."""
    b, l_ = event.num_boxes, table.num_components
    if b > 1:
        table = _repeat_components(table, b)
    box = torch.arange(l_ * b) % b
    members = {d: m[0, box] for d, m in event.members.items()}
    log_weights, bounds, bound_cdf, probs = _truncate(table, event.low[0, box], event.high[0, box], members,
                                                      event.restricted)
    log_weights = torch.where(event.active[0, box], log_weights, -math.inf)
    child = replace(table, log_weights=log_weights, bounds=bounds, probs=probs,
                    routing=table.routing if b == 1 else None)
    child.__dict__["bound_cdf"] = bound_cdf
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
