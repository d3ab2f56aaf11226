"""Validation of user input to causal queries: values of one variable, plans (rows of cause values), and
effect events."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ..compiled.factors import continuous_mass, symbolic_mass
from ..core.events import as_event
from ..core.variables import Symbolic, Variable
from ..errors import CausalQueryError, InvalidDataError, ShapeError, VariableError
from ..table import LeafTable


def as_values(variable: Variable, values: Any, what: str = "value") -> Tensor:
    """``[N]`` float64 values of ``variable`` (symbolic ones as codes; names or codes accepted)."""
    if isinstance(variable, Symbolic):
        items = [values] if isinstance(values, (str, int, float)) else list(_flat(values))
        codes = []
        for item in items:
            if isinstance(item, float) and math.isnan(item):
                raise InvalidDataError(f"{what} {variable.name!r} is NaN; one of {list(variable.values)} is required")
            codes.append(variable.encode(item if isinstance(item, str) else _exact_int(item, variable)))
        return torch.tensor(codes, dtype=torch.float64)
    try:
        tensor = torch.as_tensor(values, dtype=torch.float64).reshape(-1)
    except (TypeError, ValueError, RuntimeError) as err:
        raise InvalidDataError(f"{what} {variable.name!r}: {values!r} is not a number") from err
    bad = ~torch.isfinite(tensor)
    if bad.any():
        i = int(torch.nonzero(bad)[0])
        which = f"{what} {variable.name!r}" if tensor.numel() == 1 else f"{what} {i} of {variable.name!r}"
        raise InvalidDataError(f"{which} is {float(tensor[i])}; a finite number is required")
    return tensor


def _flat(values: Any) -> list:
    if isinstance(values, Tensor):
        return values.reshape(-1).tolist()
    if isinstance(values, np.ndarray):
        return values.reshape(-1).tolist()
    return list(values)


def _exact_int(item: Any, variable: Symbolic) -> int:
    value = float(item)
    if value != round(value):
        raise VariableError(f"{item!r} is not a code of {variable.name!r} (codes 0..{variable.size - 1})")
    return int(value)


def as_plans(
    causes: Sequence[Variable], plans: Any, columns: Sequence[int] | None = None, num_variables: int = 0
) -> Tensor:
    """``[B, C]`` float64 plans in ``causes`` order from a dict (one plan), a list of dicts, a pandas
    DataFrame, a ``[C]`` / ``[B, C]`` tensor or array (symbolic causes as codes), or full circuit rows
    ``[B, num_variables]`` (more than C columns; ``columns`` are the causes' positions in a row)."""
    if isinstance(plans, Mapping):
        plans = [plans]
    if hasattr(plans, "to_dict") and hasattr(plans, "columns"):  # a pandas DataFrame
        plans = plans.to_dict("records")
    if isinstance(plans, list) and plans and isinstance(plans[0], Mapping):
        return torch.stack([_plan_from_dict(causes, p, row) for row, p in enumerate(plans)])
    tensor = torch.as_tensor(np.asarray(plans, dtype=np.float64) if not isinstance(plans, Tensor) else plans)
    tensor = tensor.to(torch.float64)
    if tensor.dim() == 1:
        tensor = tensor.unsqueeze(0)
    if columns is not None and tensor.dim() == 2 and tensor.shape[1] == num_variables > len(causes):
        tensor = tensor[:, list(columns)]
    if tensor.dim() != 2 or tensor.shape[1] != len(causes):
        raise ShapeError(
            f"plans must be [B, {len(causes)}] (columns {[c.name for c in causes]}), "
            f"got {tuple(tensor.shape)}"
        )
    for c, cause in enumerate(causes):
        column = tensor[:, c]
        bad = ~torch.isfinite(column)
        if bad.any():
            raise InvalidDataError(
                f"plan {int(torch.nonzero(bad)[0])}: {cause.name!r} is {float(column[bad][0])}"
            )
        if isinstance(cause, Symbolic):
            wrong = (column != column.round()) | (column < 0) | (column >= cause.size)
            if wrong.any():
                row = int(torch.nonzero(wrong)[0])
                raise VariableError(
                    f"plan {row}: {float(column[row])} is not a code of {cause.name!r} "
                    f"(values {list(cause.values)})"
                )
    return tensor


def _plan_from_dict(causes: Sequence[Variable], plan: Mapping, row: int) -> Tensor:
    by_name = {(k.name if isinstance(k, Variable) else k): v for k, v in plan.items()}
    missing = [c.name for c in causes if c.name not in by_name]
    if missing:
        raise VariableError(f"plan {row} lacks the causes {missing}")
    values = []
    for cause in causes:
        try:
            values.append(as_values(cause, by_name[cause.name], what=f"plan {row}:"))
        except VariableError as err:  # a value outside a symbolic domain: say which plan holds it
            raise VariableError(f"plan {row}: {err}") from err
    return torch.cat(values)


def effect_masses(table: LeafTable, effect: int, event: Any) -> Tensor:
    """``[L]`` probability of ``event`` under each component's effect factor; the event may restrict only
    the effect variable."""
    if isinstance(event, Mapping) and not event:
        raise CausalQueryError("the effect event is empty; give e.g. {effect: (tau, inf)}")
    parsed = as_event(table.variables, event)
    if parsed.num_events != 1:
        raise CausalQueryError("give one effect event (a box dict or a union), not a batch")
    others = [table.variables[d].name for d in parsed.restricted if d != effect]
    if others:
        raise CausalQueryError(
            f"the effect event may restrict only the effect {table.variables[effect].name!r}, not {others}"
        )
    slot, component = table.slot[effect], torch.arange(table.num_components).unsqueeze(0)
    if effect in table.symbolic_columns:
        members = parsed.members[effect][0]  # [boxes, V], padded to the table's widest symbolic variable
        members = torch.nn.functional.pad(members, (0, table.probs.shape[-1] - members.shape[-1]))
        mass = symbolic_mass(table, slot, component, members.unsqueeze(1))
    else:
        low, high = parsed.low[0, :, effect].unsqueeze(1), parsed.high[0, :, effect].unsqueeze(1)
        mass = continuous_mass(table, slot, component, low, high)
    return (mass * parsed.active[0].unsqueeze(1)).sum(0).clamp(0, 1)


def as_suspects(causes: tuple[Variable, ...], suspects: Any, plans: int) -> Tensor | None:
    """``[plans, C]`` bool: the causes each plan's primary cause may be, from ``suspects``: None (every cause),
    a ``[plans, C]`` bool tensor or array in ``causes`` order, or a collection of causes (names or variables)
    for every plan.

    Raises:
        VariableError: a name that is not a cause.
        CausalQueryError: a mask of another shape or type, an empty collection, or a plan without a suspect
            (:func:`check_suspects`).
    """
    if suspects is None:
        return None
    if isinstance(suspects, (Tensor, np.ndarray)):
        mask = torch.as_tensor(suspects)
    else:
        items = [suspects] if isinstance(suspects, (str, Variable)) else list(suspects)
        names = {c.name: i for i, c in enumerate(causes)}
        mask = torch.zeros(plans, len(causes), dtype=torch.bool)
        for item in items:
            name = item.name if isinstance(item, Variable) else item
            if name not in names:
                raise VariableError(f"suspect {name!r} is not a cause; the causes are {list(names)}")
            mask[:, names[name]] = True
        if not items:
            raise CausalQueryError("suspects names no cause; give at least one (or None for every cause)")
    check_suspects(mask, (plans, len(causes)), [c.name for c in causes])
    return mask


def check_suspects(mask: Tensor, shape: tuple[int, int], causes: list[str] | None = None) -> None:
    """Checks a suspect mask: bool, of ``shape`` (plans x causes, named ``causes`` in the message where given),
    at least one suspect per plan.

    Raises:
        CausalQueryError: a mask of another type or shape, or a plan without a suspect (names the plan).
    """
    if mask.dtype != torch.bool or tuple(mask.shape) != tuple(shape):
        named = "" if causes is None else f" {causes}"
        raise CausalQueryError(f"suspects must be a bool mask of shape {list(shape)} (plans x causes{named}), "
                               f"got {mask.dtype} of shape {list(mask.shape)}")
    empty = ~mask.any(1)
    if bool(empty.any()):
        raise CausalQueryError(f"plan {int(empty.nonzero()[0, 0])} has no suspect cause; give it at least one")
