"""Random variables: continuous ones and symbolic ones whose values map to integer codes."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from ..errors import VariableError


@dataclass(frozen=True)
class Variable:
    """A named random variable. Two variables are equal iff their name, kind and domain are."""

    name: str

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise VariableError(f"a variable name must be a non-empty string, got {self.name!r}")

    @property
    def is_symbolic(self) -> bool:
        return isinstance(self, Symbolic)

    def __str__(self) -> str:
        return self.name


@dataclass(frozen=True)
class Continuous(Variable):
    """A real-valued variable."""

    def __repr__(self) -> str:
        return f"Continuous({self.name!r})"


@dataclass(frozen=True)
class Symbolic(Variable):
    """A variable over a finite set of named values; data carry the value's integer code (its index)."""

    values: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "values", tuple(str(v) for v in self.values))
        if not self.values:
            raise VariableError(f"symbolic variable {self.name!r} needs at least one value")
        if len(set(self.values)) != len(self.values):
            raise VariableError(f"symbolic variable {self.name!r} has duplicate values {self.values}")

    @property
    def size(self) -> int:
        return len(self.values)

    def encode(self, value: str | int) -> int:
        """The integer code of `value` (a value name, or an already valid code)."""
        if isinstance(value, str):
            if value not in self.values:
                raise VariableError(f"{value!r} is not a value of {self.name!r}; its values are {self.values}")
            return self.values.index(value)
        number = value.item() if hasattr(value, "item") else value  # a tensor or numpy scalar
        if isinstance(number, bool):
            raise VariableError(f"{value!r} is neither a value nor a code of {self.name!r} (values {self.values})")
        if isinstance(number, float) and not math.isfinite(number):
            raise VariableError(f"code {value!r} is outside the domain of {self.name!r} (0..{self.size - 1})")
        try:
            code = int(number)
        except (TypeError, ValueError, RuntimeError) as err:  # not a number (RuntimeError: a tensor of many)
            raise VariableError(f"{value!r} is neither a value nor a code of {self.name!r}") from err
        if code != number or not 0 <= code < self.size:
            raise VariableError(f"code {value!r} is outside the domain of {self.name!r} (0..{self.size - 1})")
        return code

    def decode(self, code: int) -> str:
        return self.values[self.encode(int(code))]

    def __repr__(self) -> str:
        return f"Symbolic({self.name!r}, {list(self.values)!r})"


def check_unique(variables: Sequence[Variable]) -> tuple[Variable, ...]:
    """`variables` as a tuple, after checking that no name appears twice."""
    seen: dict[str, Variable] = {}
    for var in variables:
        if not isinstance(var, Variable):
            raise VariableError(f"expected a Variable, got {var!r}")
        if var.name in seen:
            raise VariableError(f"variable name {var.name!r} appears twice")
        seen[var.name] = var
    return tuple(variables)


def resolve(variables: Sequence[Variable], names: Iterable[Variable | str]) -> list[int]:
    """Positions in `variables` of the given variables or names; unknown names raise VariableError."""
    index = {v.name: i for i, v in enumerate(variables)}
    positions = []
    for item in names:
        name = item.name if isinstance(item, Variable) else item
        if name not in index:
            raise VariableError(f"unknown variable {name!r}; the circuit has {[v.name for v in variables]}")
        if isinstance(item, Variable) and item != variables[index[name]]:
            raise VariableError(f"variable {item!r} differs from the circuit's {variables[index[name]]!r}")
        positions.append(index[name])
    return positions
