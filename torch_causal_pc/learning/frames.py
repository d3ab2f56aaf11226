"""Training data in, one float64 matrix out: tensors, numpy arrays and pandas DataFrames, with variable
inference (numeric columns, and object columns holding numbers only -> Continuous; other object, string,
category and bool columns -> Symbolic), symbolic encoding, and the NaN / empty-data / magnitude checks the
learner needs.

Two inputs would otherwise go silently wrong, and are refused naming the column and the row:

* **A stray non-number in a numeric column.** An object or string column most of whose values parse as
  numbers, but not all, is a numeric column with a typo (``"abc"`` among 2,000 numbers), not a symbolic
  variable of 2,000 values: :class:`InvalidDataError` names the first row that does not parse. A column of
  names (none, or at most half of its values numbers) is still symbolic.
* **Magnitudes the arithmetic cannot carry.** The fit squares sums of centred values (the impurity of a
  split), takes differences of extremes (ranges, pads, cell widths) and divides masses by widths. With
  ``|value| <= MAX_MAGNITUDE`` (1e100) every such quantity stays far inside float64 for any realistic row
  count (a square of a sum of N values stays below 4e200 N^2, finite up to N ~ 1e53; a width stays below
  3e100, so a density above 1e-100 / N). Beyond it, squares overflow (from ~1.3e154), ``max - min``
  overflows (from ~9e307), and the fit would return a wrong one-leaf model or non-finite edges; so larger
  values are refused with the limit stated: rescale such a column first.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
import torch
from torch import Tensor

from ..core.data import as_real_tensor
from ..core.variables import Continuous, Symbolic, Variable, check_unique
from ..errors import InvalidDataError, ShapeError, VariableError

MAX_MAGNITUDE = 1e100  # largest |value| of a continuous column fit_jpt accepts (see the module docstring)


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
        InvalidDataError: empty data, NaN rows (unless ``dropna``), infinite values, values beyond
            ``MAX_MAGNITUDE`` in a continuous column, a stray non-number in an otherwise numeric object or
            string column (each naming the column and the row).
        VariableError: a variable missing from a DataFrame, a value outside a symbolic domain, a value that is
            not a number for a continuous variable (naming the row).
        ShapeError: data that is not 2-D or whose width differs from ``len(variables)``.
    """
    if isinstance(data, np.ndarray) and (data.dtype.kind in "OUS"):
        data = _array_frame(data, variables)
    if isinstance(data, pd.DataFrame):
        variables, x = _from_frame(data, variables)
    else:
        variables, x = _from_numeric(data, variables)
    x, rows = _handle_missing(variables, x, dropna)
    _check_values(variables, x, rows)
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
    _check_empty(*x.shape)
    for col, var in enumerate(variables):
        if isinstance(var, Symbolic):
            _check_codes(var, x[:, col])
    return variables, x


def _from_frame(
    frame: pd.DataFrame, variables: Sequence[Variable] | None
) -> tuple[tuple[Variable, ...], Tensor]:
    frame = frame.rename(columns=str)
    _check_empty(*frame.shape)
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
    if pd.api.types.is_datetime64_any_dtype(series.dtype) or pd.api.types.is_timedelta64_dtype(series.dtype):
        raise VariableError(
            f"column {name!r} holds {series.dtype} values, which are neither numbers nor names; convert it "
            "(e.g. to seconds: (t - t.min()).dt.total_seconds()), or pass its Variable in `variables`"
        )
    if _holds_only_numbers(series):
        return Continuous(name)
    _refuse_stray_text(name, series)
    values = sorted(series.dropna().astype(str).unique().tolist())
    if not values:
        raise InvalidDataError(
            f"column {name!r} holds no values (all missing), so its domain cannot be inferred"
        )
    return Symbolic(name, values)


def _holds_only_numbers(series: pd.Series) -> bool:
    """Whether an object column holds numbers only (e.g. a column of a mixed numpy object array): it is then
    continuous, as the same numbers in a numeric column. Numbers written as text are not numbers here (a
    column of codes such as "1", "2" stays symbolic)."""
    return pd.api.types.infer_dtype(series, skipna=True) in ("integer", "floating", "mixed-integer-float")


def _refuse_stray_text(name: str, series: pd.Series) -> None:
    """Raises if most present values of an object / string column parse as numbers but some do not (see the
    module docstring). Parses the distinct values only, so a column of a few names costs a few parses."""
    present = series.notna().to_numpy()
    uniques = pd.unique(series[present].to_numpy(dtype=object))
    parsed = pd.to_numeric(pd.Series(uniques, dtype=object), errors="coerce").notna().to_numpy()
    if parsed.all() or not parsed.any():
        return
    bad = series.isin(uniques[~parsed]).to_numpy() & present
    if 2 * int(bad.sum()) < int(present.sum()):  # most values are numbers: the others are strays
        row = int(np.flatnonzero(bad)[0])
        raise InvalidDataError(
            f"column {name!r} holds numbers, but row {row} holds {series.iloc[row]!r}, which is not a number "
            f"({int(bad.sum())} of {int(present.sum())} values do not parse); fix or drop those rows (a column "
            "of names, mostly not numbers, is read as symbolic)"
        )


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
        parsed = pd.to_numeric(series, errors="coerce").notna().to_numpy() | series.isna().to_numpy()
        row = int(np.flatnonzero(~parsed)[0]) if not parsed.all() else 0
        raise VariableError(f"column {var.name!r} is not numeric (row {row} holds {series.iloc[row]!r}), but "
                            f"{var!r} is continuous") from err


def _check_codes(var: Symbolic, codes: Tensor) -> None:
    present = ~torch.isnan(codes)
    invalid = present & ((codes != codes.round()) | (codes < 0) | (codes >= var.size))
    if invalid.any():
        row = int(torch.nonzero(invalid)[0])
        raise VariableError(
            f"row {row}: {float(codes[row])} is not a code of {var.name!r} (codes 0..{var.size - 1})"
        )


def _check_empty(rows: int, columns: int) -> None:
    if rows == 0 or columns == 0:
        raise InvalidDataError(f"empty data: {rows} rows x {columns} columns")


def _handle_missing(variables: tuple[Variable, ...], x: Tensor, dropna: bool) -> tuple[Tensor, Tensor]:
    """``(x without NaN rows, [N'] their row numbers in the input)``."""
    nan = torch.isnan(x)
    bad_rows = nan.any(1)
    if not bad_rows.any():
        return x, torch.arange(x.shape[0])
    if not dropna:
        columns = [variables[c].name for c in torch.nonzero(nan.any(0)).flatten().tolist()]
        row, col = (int(i) for i in torch.nonzero(nan)[0])
        raise InvalidDataError(
            f"{int(bad_rows.sum())} of {x.shape[0]} rows hold NaN (in columns {columns}), first in row {row}, "
            f"variable {variables[col].name!r}; "
            "drop them first or pass dropna=True (--dropna on the command line)"
        )
    x, rows = x[~bad_rows], torch.nonzero(~bad_rows).flatten()
    if x.shape[0] == 0:
        raise InvalidDataError("empty data: every row holds NaN")
    return x, rows


def _check_values(variables: tuple[Variable, ...], x: Tensor, rows: Tensor) -> None:
    """Infinite values anywhere, and continuous values beyond ``MAX_MAGNITUDE``, naming the row (its number in
    the input) and the variable. One reduction when all is well."""
    magnitude = x.abs()
    if float(magnitude.max()) <= MAX_MAGNITUDE:
        return
    infinite = torch.isinf(x)
    if infinite.any():
        row, col = (int(i) for i in torch.nonzero(infinite)[0])
        raise InvalidDataError(
            f"{_rows(int(infinite.any(1).sum()))} hold infinite values, first in row {int(rows[row])}, "
            f"variable {variables[col].name!r}"
        )
    continuous = torch.tensor([not v.is_symbolic for v in variables])
    huge = (magnitude > MAX_MAGNITUDE) & continuous
    if huge.any():
        row, col = (int(i) for i in torch.nonzero(huge)[0])
        raise InvalidDataError(
            f"{_rows(int(huge.any(1).sum()))} hold values beyond +-{MAX_MAGNITUDE:g}, first in row {int(rows[row])}, "
            f"variable {variables[col].name!r}: {float(x[row, col]):g}; fit_jpt accepts |value| <= "
            f"{MAX_MAGNITUDE:g} (its squares, ranges and densities must stay finite): rescale the column"
        )


def _rows(count: int) -> str:
    return f"{count} row" if count == 1 else f"{count} rows"
