"""Validation of data rows handed to queries: shape, dtype, NaN/inf, symbolic codes."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from .errors import InvalidDataError, ShapeError, VariableError
from .variables import Symbolic, Variable


def as_real_tensor(data, accepted: str) -> Tensor:
    """``data`` (a tensor or numpy array) as a tensor of real numbers; ``accepted`` names what the caller
    takes, for the error raised on anything else."""
    if isinstance(data, np.ndarray):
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
    bad = ~torch.isfinite(x) & ~mask
    if bad.any():
        row, col = (int(i) for i in torch.nonzero(bad)[0])
        raise InvalidDataError(
            f"{int(bad.sum())} non-finite value(s) in unmasked data, "
            f"first in row {row}, variable {variables[col].name!r}"
        )
    for col, var in enumerate(variables):
        if isinstance(var, Symbolic):
            values = x[:, col]
            invalid = ((values != values.round()) | (values < 0) | (values >= var.size)) & ~mask[:, col]
            if invalid.any():
                row = int(torch.nonzero(invalid)[0])
                raise VariableError(
                    f"row {row}: {float(values[row])} is not a code of {var.name!r} (codes 0..{var.size - 1})"
                )
    return x, mask


def _check_mask(mask, shape: torch.Size) -> Tensor:
    if mask is None:
        return torch.zeros(shape, dtype=torch.bool)
    mask = torch.as_tensor(mask)
    if mask.dtype != torch.bool:
        raise ShapeError(f"mask must be a bool tensor, got {mask.dtype}")
    if mask.shape == shape[1:]:
        mask = mask.expand(shape)
    if mask.shape != shape:
        raise ShapeError(f"mask must have shape [{shape[1]}] or {list(shape)}, got {list(mask.shape)}")
    return mask
