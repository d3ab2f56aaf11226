"""Training data in, one float64 matrix out: tensors, numpy arrays and pandas DataFrames, with variable
inference (numeric columns -> Continuous, object / string / category / bool columns -> Symbolic), symbolic
encoding, and the NaN / empty-data checks the learner needs."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
import torch
from torch import Tensor

from ..core.data import as_real_tensor
from ..core.variables import Continuous, Symbolic, Variable, check_unique
from ..errors import InvalidDataError, ShapeError, VariableError


def training_matrix(
    data, variables: Sequence[Variable] | None = None, *, dropna: bool = False
) -> tuple[tuple[Variable, ...], Tensor]:
    """``(variables, x [N, D] float64)``: the rows of ``data`` with symbolic values as codes.

    Args:
        data: a torch tensor or numeric numpy array ``[N, D]`` (symbolic columns hold codes), an object /
            string numpy array, or a pandas DataFrame (columns are matched to ``variables`` by name).
        variables: the variables of the columns; inferred when None (arrays get ``x0, x1, ...``).
        dropna: drop rows holding NaN instead of raising.

    Raises:
        InvalidDataError: empty data, NaN rows (unless ``dropna``), infinite values.
        VariableError: a variable missing from a DataFrame, a value outside a symbolic domain.
        ShapeError: data that is not 2-D or whose width differs from ``len(variables)``.
    """
    if isinstance(data, np.ndarray) and (data.dtype.kind in "OUS"):
        data = _array_frame(data, variables)
    if isinstance(data, pd.DataFrame):
        variables, x = _from_frame(data, variables)
    else:
        variables, x = _from_numeric(data, variables)
    x = _handle_missing(variables, x, dropna)
    _check_finite(variables, x)
    return variables, x


def _array_frame(data: np.ndarray, variables: Sequence[Variable] | None) -> pd.DataFrame:
    if data.ndim != 2:
        raise ShapeError(f"data must be 2-D [N, D], got shape {data.shape}")
    names = [v.name for v in variables] if variables is not None else [f"x{i}" for i in range(data.shape[1])]
    if len(names) != data.shape[1]:
        raise ShapeError(f"data has {data.shape[1]} columns but {len(names)} variables were given")
    return pd.DataFrame(data, columns=names)


def _from_numeric(data, variables: Sequence[Variable] | None) -> tuple[tuple[Variable, ...], Tensor]:
    data = as_real_tensor(data, "a torch.Tensor, numpy array or pandas DataFrame")
    if data.dim() != 2:
        raise ShapeError(f"data must be 2-D [N, D], got shape {tuple(data.shape)}")
    x = data.detach().to(torch.float64).cpu().clone()
    if variables is None:
        variables = tuple(Continuous(f"x{i}") for i in range(x.shape[1]))
    variables = check_unique(variables)
    if len(variables) != x.shape[1]:
        raise ShapeError(f"data has {x.shape[1]} columns but {len(variables)} variables were given")
    _check_empty(x)
    for col, var in enumerate(variables):
        if isinstance(var, Symbolic):
            _check_codes(var, x[:, col])
    return variables, x


def _from_frame(
    frame: pd.DataFrame, variables: Sequence[Variable] | None
) -> tuple[tuple[Variable, ...], Tensor]:
    frame = frame.rename(columns=str)
    if len(set(frame.columns)) != len(frame.columns):
        raise VariableError(f"the DataFrame has duplicate column names: {list(frame.columns)}")
    if variables is None:
        variables = tuple(_infer_variable(name, frame[name]) for name in frame.columns)
    variables = check_unique(variables)
    missing = [v.name for v in variables if v.name not in frame.columns]
    if missing:
        raise VariableError(
            f"variables {missing} are not columns of the DataFrame (columns: {list(frame.columns)})"
        )
    x = torch.empty(len(frame), len(variables), dtype=torch.float64)
    _check_empty(x)
    for col, var in enumerate(variables):
        series = frame[var.name]
        if isinstance(var, Symbolic):
            x[:, col] = torch.from_numpy(_encode(var, series))
        else:
            x[:, col] = torch.from_numpy(_numeric(var, series))
    return variables, x


def _infer_variable(name: str, series: pd.Series) -> Variable:
    if isinstance(series.dtype, pd.CategoricalDtype):
        return Symbolic(name, [str(v) for v in series.cat.categories])
    if pd.api.types.is_bool_dtype(series.dtype):
        return Symbolic(name, ["False", "True"])
    if pd.api.types.is_numeric_dtype(series.dtype):
        return Continuous(name)
    values = sorted(series.dropna().astype(str).unique().tolist())
    if not values:
        raise InvalidDataError(
            f"column {name!r} holds no values (all missing), so its domain cannot be inferred"
        )
    return Symbolic(name, values)


def _encode(var: Symbolic, series: pd.Series) -> np.ndarray:
    """Codes ``[N]`` of a symbolic column (NaN where missing); numeric columns must already hold codes."""
    missing = series.isna().to_numpy()
    if pd.api.types.is_numeric_dtype(series.dtype) and not pd.api.types.is_bool_dtype(series.dtype):
        codes = np.array(series.to_numpy(dtype=np.float64, na_value=np.nan), copy=True)
        _check_codes(var, torch.from_numpy(codes))
        return codes
    found = pd.Index(var.values).get_indexer(series.astype(str).to_numpy(dtype=object))  # -1: not a value
    unknown = np.flatnonzero((found < 0) & ~missing)
    if unknown.size:
        row = int(unknown[0])
        raise VariableError(
            f"row {row}: {series.iloc[row]!r} is not a value of {var.name!r}; its values are {list(var.values)}"
        )
    return np.where(missing, np.nan, found.astype(np.float64))


def _numeric(var: Variable, series: pd.Series) -> np.ndarray:
    try:
        return np.array(series.to_numpy(dtype=np.float64, na_value=np.nan), copy=True)
    except (TypeError, ValueError) as err:
        raise VariableError(f"column {var.name!r} is not numeric, but {var!r} is continuous") from err


def _check_codes(var: Symbolic, codes: Tensor) -> None:
    present = ~torch.isnan(codes)
    invalid = present & ((codes != codes.round()) | (codes < 0) | (codes >= var.size))
    if invalid.any():
        row = int(torch.nonzero(invalid)[0])
        raise VariableError(
            f"row {row}: {float(codes[row])} is not a code of {var.name!r} (codes 0..{var.size - 1})"
        )


def _check_empty(x: Tensor) -> None:
    if x.shape[0] == 0 or x.shape[1] == 0:
        raise InvalidDataError(f"empty data: {x.shape[0]} rows x {x.shape[1]} columns")


def _handle_missing(variables: tuple[Variable, ...], x: Tensor, dropna: bool) -> Tensor:
    nan = torch.isnan(x)
    bad_rows = nan.any(1)
    if not bad_rows.any():
        return x
    if not dropna:
        columns = [variables[c].name for c in torch.nonzero(nan.any(0)).flatten().tolist()]
        raise InvalidDataError(
            f"{int(bad_rows.sum())} of {x.shape[0]} rows hold NaN (in columns {columns}); "
            "drop them first or pass dropna=True (--dropna on the command line)"
        )
    x = x[~bad_rows]
    if x.shape[0] == 0:
        raise InvalidDataError("empty data: every row holds NaN")
    return x


def _check_finite(variables: tuple[Variable, ...], x: Tensor) -> None:
    infinite = torch.isinf(x)
    if infinite.any():
        row, col = (int(i) for i in torch.nonzero(infinite)[0])
        raise InvalidDataError(
            f"{int(infinite.any(1).sum())} rows hold infinite values, first in row {row}, "
            f"variable {variables[col].name!r}"
        )
