"""Events: batches of unions of disjoint boxes, the one form every query takes.

A box gives each variable a half-open interval ``[low, high)`` (continuous) or a set of values (symbolic: a
value name, or a set or list of names; codes are accepted in their place, tuples are refused as intervals).
Users write events as dicts, ``{x: (0.0, 1.0), arm: {"left"}}`` (variables or their names as keys; a missing
variable is unrestricted), build unions with :func:`union`, or pass batched bound tensors to
:meth:`Event.from_bounds`. Internally an :class:`Event` holds E events of B boxes each.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Union

import numpy as np
import torch
from torch import Tensor

from ..errors import EventError, ShapeError
from .variables import Symbolic, Variable, resolve

BoxSpec = Mapping[Variable | str, Any]


@dataclass(frozen=True)
class Event:
    """E events over ``variables``, each a union of B disjoint boxes.

    Attributes:
        variables: the circuit's variables, in column order.
        low, high: ``[E, B, D]`` float64 interval bounds; entries of symbolic variables are ``-inf/inf``.
        members: for each symbolic column d, a ``[E, B, V_d]`` bool tensor of the values in the box's set.
        active: ``[E, B]`` bool, False for the padding boxes of events that have fewer than B boxes.
    """

    variables: tuple[Variable, ...]
    low: Tensor
    high: Tensor
    members: dict[int, Tensor]
    active: Tensor

    @property
    def num_events(self) -> int:
        return self.low.shape[0]

    @property
    def num_boxes(self) -> int:
        return self.low.shape[1]

    @cached_property
    def restricted(self) -> list[int]:
        """Columns that some active box actually restricts (all others are the whole domain); computed once
        per event, since every query over it asks."""
        cols = []
        for d, var in enumerate(self.variables):
            if var.is_symbolic:
                if not bool(self.members[d][self.active].all()):
                    cols.append(d)
            elif bool(torch.isfinite(self.low[..., d][self.active]).any()) or bool(
                torch.isfinite(self.high[..., d][self.active]).any()
            ):
                cols.append(d)
        return cols

    def __getitem__(self, index: int | slice) -> Event:
        """The sub-batch of events ``index`` (an int keeps a batch of one)."""
        sl = slice(index, index + 1) if isinstance(index, int) else index
        return Event(
            self.variables, self.low[sl], self.high[sl], {d: m[sl] for d, m in self.members.items()}, self.active[sl]
        )

    def to_dicts(self) -> list[list[dict[str, Any]]]:
        """Each event as a list of readable boxes ``{name: (low, high) | {values}}``."""
        events = []
        for e in range(self.num_events):
            boxes = []
            for b in range(self.num_boxes):
                if not bool(self.active[e, b]):
                    continue
                box: dict[str, Any] = {}
                for d, var in enumerate(self.variables):
                    if isinstance(var, Symbolic):
                        box[var.name] = {var.values[i] for i in torch.nonzero(self.members[d][e, b]).flatten().tolist()}
                    else:
                        box[var.name] = (float(self.low[e, b, d]), float(self.high[e, b, d]))
                boxes.append(box)
            events.append(boxes)
        return events

    @staticmethod
    def universe(variables: Sequence[Variable], num_events: int = 1) -> Event:
        """``num_events`` copies of the event that holds everywhere."""
        d = len(variables)
        low = torch.full((num_events, 1, d), -math.inf, dtype=torch.float64)
        members = {
            i: torch.ones(num_events, 1, v.size, dtype=torch.bool)
            for i, v in enumerate(variables)
            if isinstance(v, Symbolic)
        }
        return Event(tuple(variables), low, -low, members, torch.ones(num_events, 1, dtype=torch.bool))

    @staticmethod
    def from_bounds(variables: Sequence[Variable], low: Tensor, high: Tensor) -> Event:
        """Batched boxes from bound tensors ``[E, D]`` (one box per event) or ``[E, B, D]``.

        Symbolic columns take half-open code ranges: ``[1, 3)`` is the set of codes {1, 2}.
        """
        try:
            low = torch.as_tensor(low, dtype=torch.float64).clone()  # symbolic columns are rewritten below
            high = torch.as_tensor(high, dtype=torch.float64).clone()
        except (TypeError, ValueError, RuntimeError) as err:
            raise ShapeError(f"bounds must be numeric tensors [E, D] or [E, B, D], got {low!r} and {high!r}") from err
        if low.shape != high.shape:
            raise ShapeError(f"low {tuple(low.shape)} and high {tuple(high.shape)} differ in shape")
        if low.dim() == 2:
            low, high = low.unsqueeze(1), high.unsqueeze(1)
        if low.dim() != 3 or low.shape[-1] != len(variables):
            raise ShapeError(f"bounds must be [E, D] or [E, B, D] with D={len(variables)}, got {tuple(low.shape)}")
        if torch.isnan(low).any() or torch.isnan(high).any():
            raise EventError("event bounds contain NaN")
        members: dict[int, Tensor] = {}
        for d, var in enumerate(variables):
            if isinstance(var, Symbolic):
                codes = torch.arange(var.size, dtype=torch.float64)
                members[d] = (codes >= low[..., d, None]) & (codes < high[..., d, None])
                low[..., d], high[..., d] = -math.inf, math.inf
        event = Event(tuple(variables), low, high, members, torch.ones(low.shape[:2], dtype=torch.bool))
        _check_nonempty(event)
        return event

    @staticmethod
    def from_boxes(variables: Sequence[Variable], events: Sequence[Sequence[BoxSpec]]) -> Event:
        """E events, each given as a list of disjoint box dicts."""
        if not events:
            raise EventError("no events given")
        variables = tuple(variables)
        num_boxes = max(len(e) for e in events)
        if num_boxes == 0:
            raise EventError("an event needs at least one box")
        # filled as flat Python lists (one tensor per field at the end: element writes into tensors cost more)
        width, shape = len(variables), (len(events), num_boxes)
        low, high = [-math.inf] * (len(events) * num_boxes * width), [math.inf] * (len(events) * num_boxes * width)
        sizes = {d: v.size for d, v in enumerate(variables) if isinstance(v, Symbolic)}
        members = {d: [True] * (len(events) * num_boxes * size) for d, size in sizes.items()}
        restricted: set[int] = set()
        for e, boxes in enumerate(events):
            for b, box in enumerate(boxes):
                restricted |= _fill_box(variables, box, low, high, members, e * num_boxes + b)
        # (through numpy: torch.tensor from a list costs ~3x as much per call, and events are often one box)
        low = torch.from_numpy(np.array(low, dtype=np.float64).reshape(*shape, width))
        high = torch.from_numpy(np.array(high, dtype=np.float64).reshape(*shape, width))
        members = {d: torch.from_numpy(np.array(m, dtype=np.bool_).reshape(*shape, sizes[d]))
                   for d, m in members.items()}
        if all(len(boxes) == num_boxes for boxes in events):
            active = torch.ones(shape, dtype=torch.bool)
        else:
            active = torch.tensor([[b < len(boxes) for b in range(num_boxes)] for boxes in events], dtype=torch.bool)
        event = Event(variables, low, high, members, active)
        event.__dict__["restricted"] = sorted(restricted)  # known from the dicts: the cached property's value
        _check_disjoint(event)  # (every box is non-empty: _fill_box checked each interval and value set)
        return event


def _fill_box(
    variables: tuple[Variable, ...], box: BoxSpec, low: list[float], high: list[float],
    members: dict[int, list[bool]], row: int,
) -> set[int]:
    """Writes one box dict into row ``row`` of the flat bounds (``D`` entries a row) and value sets (the
    variable's size a row), checking each interval is non-empty and each value set holds known values;
    returns the columns it restricts."""
    if not isinstance(box, Mapping):
        raise EventError(f"a box must be a dict {{variable: (low, high) | {{values}}}}, got {box!r}")
    restricted = set()
    for d, spec in zip(resolve(variables, box.keys()), box.values(), strict=True):
        var = variables[d]
        if isinstance(var, Symbolic):
            values = _value_set(var, spec)
            if not values:
                raise EventError(f"the value set of {var.name!r} is empty")
            codes = {var.encode(value) for value in values}
            members[d][row * var.size:(row + 1) * var.size] = [code in codes for code in range(var.size)]
            if len(codes) < var.size:
                restricted.add(d)
        else:
            lo, hi = _interval(var, spec)
            low[row * len(variables) + d], high[row * len(variables) + d] = lo, hi
            if lo > -math.inf or hi < math.inf:
                restricted.add(d)
    return restricted


def _value_set(var: Symbolic, spec: Any) -> list:
    """The values a box gives symbolic ``var``: one value, or a set / list / frozenset of values (names, or
    codes); a tuple is refused, since ``(0, 1)`` reads as an interval, which a symbolic variable has not."""
    if isinstance(spec, (str, int, np.integer)) and not isinstance(spec, (bool, np.bool_)):
        return [spec]
    if isinstance(spec, tuple):
        raise EventError(
            f"{var.name!r} is symbolic: give its values as a set or list of names, e.g. {{{var.values[0]!r}}}, "
            f"not a tuple {spec!r} (an interval has no meaning on its values {list(var.values)})"
        )
    if not isinstance(spec, (set, frozenset, list)):
        raise EventError(
            f"{var.name!r} is symbolic: give a value name or a set or list of them, got {spec!r}"
        )
    return list(spec)


def is_number(value: Any) -> bool:
    """A real number given as a Python or numpy scalar (not a bool)."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _interval(var: Variable, spec: Any) -> tuple[float, float]:
    if is_number(spec) or (isinstance(spec, Tensor) and spec.dim() == 0):
        raise EventError(
            f"{var.name!r}: a point {float(spec)} has probability zero; pass an interval (low, high), "
            "or use it as point evidence in conditional()"
        )
    if isinstance(spec, (set, frozenset, dict)):
        raise EventError(f"{var.name!r} is continuous: give an interval (low, high), not a set {spec!r} "
                         "(sets of values are for symbolic variables)")
    try:
        lo, hi = (float(v) for v in spec)
    except (TypeError, ValueError) as exc:
        raise EventError(f"{var.name!r}: expected an interval (low, high), got {spec!r}") from exc
    if math.isnan(lo) or math.isnan(hi):
        raise EventError(f"{var.name!r}: interval bound is NaN")
    if lo >= hi:
        raise EventError(f"{var.name!r}: empty interval [{lo}, {hi}); low must be below high")
    return lo, hi


def _check_nonempty(event: Event) -> None:
    bad = (event.low >= event.high) & event.active.unsqueeze(-1)
    if bad.any():
        e, b, d = (int(i) for i in torch.nonzero(bad)[0])
        var = event.variables[d]
        raise EventError(
            f"event {e}, box {b}: empty interval for {var.name!r} "
            f"[{float(event.low[e, b, d])}, {float(event.high[e, b, d])})"
        )
    for d, member in event.members.items():
        empty = ~member.any(-1) & event.active
        if empty.any():
            e, b = (int(i) for i in torch.nonzero(empty)[0])
            raise EventError(f"event {e}, box {b}: empty value set for {event.variables[d].name!r}")


def _check_disjoint(event: Event) -> None:
    """Boxes of one event must not overlap (a union of overlapping boxes would be counted twice)."""
    if event.num_boxes == 1:
        return
    overlap = (event.low.unsqueeze(2) < event.high.unsqueeze(1)) & (event.low.unsqueeze(1) < event.high.unsqueeze(2))
    overlap = overlap.all(-1)
    for member in event.members.values():
        overlap &= (member.unsqueeze(2) & member.unsqueeze(1)).any(-1)
    pair_active = event.active.unsqueeze(2) & event.active.unsqueeze(1)
    eye = torch.eye(event.num_boxes, dtype=torch.bool)
    bad = overlap & pair_active & ~eye
    if bad.any():
        e, b1, b2 = (int(i) for i in torch.nonzero(bad)[0])
        raise EventError(f"event {e}: boxes {b1} and {b2} overlap; a union needs disjoint boxes")


EventLike = Union[Event, BoxSpec, Sequence[Union[BoxSpec, Sequence[BoxSpec]]]]  # noqa: UP007 - a runtime alias


def as_event(variables: Sequence[Variable], event: EventLike) -> Event:
    """The one door for events: an Event, a box dict, a union (list of dicts from :func:`union`),
    or a batch: a list whose items are box dicts or unions."""
    if isinstance(event, Event):
        if tuple(event.variables) != tuple(variables):
            raise EventError("the event was built for other variables than this circuit's")
        return event
    if isinstance(event, Mapping):
        return Event.from_boxes(variables, [[event]])
    if isinstance(event, Iterable):
        items = list(event)
        if isinstance(event, _Union):
            return Event.from_boxes(variables, [items])
        return Event.from_boxes(variables, [[i] if isinstance(i, Mapping) else list(i) for i in items])
    raise EventError(f"cannot read {event!r} as an event")


class _Union(list):
    """Marks a list of boxes as one event (a union) rather than a batch of events."""


def union(*boxes: BoxSpec) -> list[BoxSpec]:
    """One event made of several disjoint boxes: ``probability(union({x: (0, 1)}, {x: (2, 3)}))``."""
    return _Union(boxes)
