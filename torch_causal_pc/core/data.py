"""Validation of data rows handed to queries: shape, dtype, NaN/inf, symbolic codes."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from ..errors import InvalidDataError, ShapeError, VariableError
from .variables import Symbolic, Variable


def as_real_tensor(data, accepted: str) -> Tensor:
    """``data`` (a tensor or numpy array) as a tensor of real numbers; ``accepted`` names what the caller
    takes, for the error raised on anything else."""
    if isinstance(data, np.ndarray):
        if not (np.issubdtype(data.dtype, np.number) or data.dtype == np.bool_):
            raise ShapeError(f"data must hold real numbers, got a numpy array of dtype {data.dtype} "
                             "(convert it, e.g. with .astype(float))")
        data = torch.from_numpy(data)
    if not isinstance(data, Tensor):
        raise ShapeError(f"data must be {accepted}, got {type(data).__name__}")
    if data.dtype == torch.bool or data.is_complex():
        raise ShapeError(f"data must hold real numbers, got dtype {data.dtype}")
    return data


def check_rows(variables: Sequence[Variable], x, mask=None) -> tuple[Tensor, Tensor]:
    """``x`` as float64 ``[B, D]`` and ``mask`` as bool ``[B, D]`` (True = marginalised), after checking that
    every unmasked entry is finite and every unmasked symbolic entry is a valid code."""
    x = as_real_tensor(x, "a torch.Tensor or numpy array")
    d = len(variables)
    if x.dim() == 1 and x.numel() == d:
        x = x.unsqueeze(0)
    if x.dim() != 2 or x.shape[1] != d:
        names = [v.name for v in variables]
        raise ShapeError(f"data must have shape [B, {d}] (columns {names}), got {tuple(x.shape)}")
    x = x.to(torch.float64)
    mask = _check_mask(mask, x.shape)
    checked = x if mask is None else x.masked_fill(mask, 0.0)
    if not _quick_valid(variables, checked):
        low, high, symbolic = _ranges(variables)
        valid = torch.isfinite(checked) & (checked >= low) & (checked <= high) & ((checked.frac() == 0) | ~symbolic)
        if not bool(valid.all()):  # (the quick test also fails on a sum that overflows: then all is well)
            _raise_invalid(variables, x, valid)
    if mask is None:
        mask = torch.zeros(x.shape, dtype=torch.bool)
    return x, mask


def _quick_valid(variables: Sequence[Variable], x: Tensor) -> bool:
    """True if every entry is finite and every symbolic entry an integer code in range, by float reductions
    (bool tensor passes cost several times more here); False means "look closer": some entry is invalid, or
    the sum of the finite entries overflowed."""
    if not math.isfinite(float(x.sum())):  # a NaN or infinity anywhere makes the sum non-finite
        return False
    columns = [d for d, v in enumerate(variables) if isinstance(v, Symbolic)]
    if not columns:
        return True
    codes = x.index_select(1, torch.tensor(columns))
    top = torch.tensor([variables[d].size - 1.0 for d in columns], dtype=torch.float64)
    return float((codes - codes.round().clamp(torch.zeros_like(top), top)).abs().sum()) == 0


def _ranges(variables: Sequence[Variable]) -> tuple[Tensor, Tensor, Tensor]:
    """``[D]`` the smallest and largest valid entry (codes ``0..size-1``; the real line), and which columns are
    symbolic."""
    symbolic = torch.tensor([isinstance(v, Symbolic) for v in variables])
    low = torch.where(symbolic, 0.0, -math.inf).to(torch.float64)
    high = torch.tensor([v.size - 1.0 if isinstance(v, Symbolic) else math.inf for v in variables],
                        dtype=torch.float64)
    return low, high, symbolic


def _raise_invalid(variables: Sequence[Variable], x: Tensor, valid: Tensor) -> None:
    """The error for the first invalid entry: a non-finite value, or a value that is not a code."""
    row, col = (int(i) for i in torch.nonzero(~valid)[0])
    var = variables[col]
    if isinstance(var, Symbolic):
        raise VariableError(f"row {row}: {float(x[row, col])} is not a code of {var.name!r} "
                            f"(codes 0..{var.size - 1})")
    raise InvalidDataError(
        f"{int((~valid).sum())} invalid value(s) in unmasked data, first in row {row}, variable {var.name!r}: "
        f"{float(x[row, col])} is not finite"
    )


def _check_mask(mask, shape: torch.Size) -> Tensor | None:
    if mask is None:
        return None
    try:
        mask = torch.as_tensor(mask)
    except (TypeError, ValueError, RuntimeError) as err:
        raise ShapeError(f"mask must be a bool tensor, got {mask!r}") from err
    if mask.dtype != torch.bool:
        raise ShapeError(f"mask must be a bool tensor, got {mask.dtype}")
    if mask.shape == shape[1:]:
        mask = mask.expand(shape)
    if mask.shape != shape:
        raise ShapeError(f"mask must have shape [{shape[1]}] or {list(shape)}, got {list(mask.shape)}")
    return mask
