"""Likelihoods and probabilities: one function, :func:`log_joint`, behind every point and event query."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from ..compiled.factors import continuous_log_density, continuous_mass, symbolic_log_prob, symbolic_mass
from ..core.events import Event

if TYPE_CHECKING:  # annotations only: the table module sits above this one
    from ..table import LeafTable

MAX_TERMS = 1 << 22  # rows x components evaluated at once on the dense path
TABLE_BOXES = 1 << 13  # likewise for the marginal tables of event queries (~5 ms to build at 80 components)
INDEX_ROWS = 1 << 14  # a table builds its point index once it has answered this many routed rows: the build
# (~10 ms at 80 components) costs about what the index then saves on 20k rows


def log_joint(table: LeafTable, x: Tensor | None = None, observed: Tensor | None = None,
              event: Event | None = None) -> Tensor:
    """``[N]`` log of (density of the observed entries of ``x``) x (probability of ``event`` on the rest).

    Args:
        x: ``[N, D]`` float64 rows (validated by the caller); unobserved entries are ignored.
        observed: ``[N, D]`` bool, the entries of ``x`` that are evidence.
        event: N events (or one, broadcast) restricting only unobserved columns (checked by the caller).
    """
    n = x.shape[0] if x is not None else event.num_events
    if x is None:
        return _event_only(table, event)
    every = bool(observed.all())
    routed = table.routing is not None and (every or bool(observed[:, table.routing.columns].all()))
    if routed:
        index = table.point_index(build=table.count_uses("routed rows", n) >= INDEX_ROWS)
        if index is not None and event is None:
            return index.log_density(x, None if every else observed)
        component = table.routing.lookup(x).unsqueeze(1)
        return _log_terms(table, component, x, observed, event)
    return _dense(table, x, observed, event)


def _event_only(table: LeafTable, event: Event) -> Tensor:
    """``[E]`` log P(event): each box from the marginal tables, else from the component sums, where they
    certify it; events with a box neither does go dense."""
    boxes = event.num_events * event.num_boxes
    tables = table.marginal_tables(build=table.count_uses("event boxes", boxes) >= TABLE_BOXES)
    if tables is None:
        probability = torch.zeros(event.active.shape, dtype=torch.float64)
        done = torch.zeros(event.active.shape, dtype=torch.bool)
    else:
        probability, done = tables.box_probability(event)
    if not bool(done.all()):  # built on first use: it costs about what a dense query of a dozen boxes does
        summed, certified = table.component_sums().box_probability(event, ~done)
        probability, done = torch.where(done, probability, summed), done | certified
    result = probability.sum(1).log().to(table.dtype)
    rest = torch.nonzero(~done.all(1)).flatten()
    if rest.numel():
        result[rest] = _dense_event(table, event[rest])
    return result


def _dense_event(table: LeafTable, event: Event) -> Tensor:
    x = torch.zeros(event.num_events, len(table.variables), dtype=torch.float64)
    return _dense(table, x, torch.zeros_like(x, dtype=torch.bool), event)


def _dense(table: LeafTable, x: Tensor, observed: Tensor, event: Event | None) -> Tensor:
    boxes = event.num_boxes if event is not None else 1
    step = max(1, MAX_TERMS // (table.num_components * boxes))
    parts = []
    for start in range(0, x.shape[0], step):
        rows = slice(start, start + step)
        sub_event = event if event is None or event.num_events == 1 else event[rows]
        parts.append(_log_terms(table, None, x[rows], observed[rows], sub_event))
    return torch.cat(parts) if parts else torch.zeros(0, dtype=table.dtype)


def _log_terms(table: LeafTable, component: Tensor | None, x: Tensor, observed: Tensor,
               event: Event | None) -> Tensor:
    """``component`` is ``[N, 1]`` (routed) or None (all components)."""
    weights = table.log_weights if component is None else table.log_weights[component]
    terms = weights.expand(x.shape[0], -1)
    for d in torch.nonzero(observed.any(0)).flatten().tolist():
        slot, seen = table.slot[d], observed[:, d].unsqueeze(1)
        value = x[:, d] if component is None else x[:, d].unsqueeze(1)
        if d in table.symbolic_columns:
            factor = symbolic_log_prob(table, slot, component, value)
        else:
            factor = continuous_log_density(table, slot, component, value)
        terms = terms + torch.where(seen, factor, 0.0)
    if event is None:
        return torch.logsumexp(terms, dim=1)
    if component is None:
        return _log_dense_event(table, terms, event)
    return torch.logsumexp(terms.unsqueeze(1) + _log_event_mass(table, component, event), dim=(1, 2))


def _log_dense_event(table: LeafTable, terms: Tensor, event: Event) -> Tensor:
    """``[N]`` log sum over boxes and components of exp(terms) x box mass, all components at once.

    The masses of a box's factors are multiplied in linear space (one log per row, not one per column and
    component), and a column enters only the boxes that restrict it. Rows whose linear sum is 0 (no mass, or
    an underflow of tiny masses) are redone in log space, so nothing is lost.
    """
    mass = _event_mass(table, event)  # [E, B, L]
    top = terms.max(1, keepdim=True).values
    scale = torch.where(torch.isfinite(top), (terms - top).exp(), 0.0)  # [N, L]
    total = torch.where(event.active, (mass * scale.unsqueeze(1)).sum(-1), 0.0).sum(1)  # [N]
    result = total.log() + top.squeeze(1)
    redo = torch.nonzero((total == 0) & torch.isfinite(top.squeeze(1))).flatten()
    if redo.numel():
        sub = event if event.num_events == 1 else event[redo]
        log_mass = _log_event_mass(table, None, sub)
        result[redo] = torch.logsumexp(terms[redo].unsqueeze(1) + log_mass, dim=(1, 2))
    return result


def _event_mass(table: LeafTable, event: Event) -> Tensor:
    """``[E, B, L]`` product of each box's masses under every component's factors."""
    mass = torch.ones(event.num_events * event.num_boxes, table.num_components, dtype=table.dtype)
    for d in event.restricted:
        slot = table.slot[d]
        if d in table.symbolic_columns:
            members = event.members[d].reshape(mass.shape[0], -1)
            boxes = torch.nonzero(~members.all(-1)).flatten()
            factor = symbolic_mass(table, slot, None, members[boxes])
        else:
            low, high = event.low[..., d].reshape(-1), event.high[..., d].reshape(-1)
            boxes = torch.nonzero(torch.isfinite(low) | torch.isfinite(high)).flatten()
            factor = continuous_mass(table, slot, None, low[boxes], high[boxes])
        mass.index_copy_(0, boxes, mass.index_select(0, boxes) * factor)
    return mass.reshape(*event.low.shape[:2], -1)


def _log_event_mass(table: LeafTable, component: Tensor | None, event: Event) -> Tensor:
    """``[N or 1, B, Lc]`` log mass of each box under each component's unobserved factors."""
    comp = None if component is None else component.unsqueeze(1)  # [N, 1, 1]
    total = torch.where(event.active, 0.0, -math.inf).to(table.dtype).unsqueeze(-1)  # [E, B, 1]
    for d in event.restricted:
        slot = table.slot[d]
        if d in table.symbolic_columns:
            members = event.members[d] if comp is None else event.members[d].unsqueeze(2)
            mass = symbolic_mass(table, slot, comp, members)
        else:
            low, high = event.low[..., d], event.high[..., d]
            if comp is not None:
                low, high = low.unsqueeze(-1), high.unsqueeze(-1)
            mass = continuous_mass(table, slot, comp, low, high)
        total = total + mass.log()
    return total
