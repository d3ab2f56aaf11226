"""The unit base class: an ``nn.Module`` that is also a circuit."""

from __future__ import annotations

import itertools
import math
import operator
from typing import Any

import torch
from torch import Tensor, nn

from ..circuit import Circuit
from ..core.data import check_rows
from ..core.variables import Variable
from ..errors import InvalidParameterError, NoLeafTableError
from ..lowering.compile import compile_unit
from ..lowering.layered import LayeredCircuit
from ..lowering.nodes import NodeKind
from ..table import LeafTable

_epoch = itertools.count()
_VERSION = operator.attrgetter("_version")
_current_epoch = [next(_epoch)]


def bump_epoch() -> None:
    """Marks every compiled form as stale (a buffer of some unit was replaced)."""
    _current_epoch[0] = next(_epoch)


def current_epoch() -> int:
    return _current_epoch[0]


_MODULE_STATE = nn.Module().__dict__


class Unit(nn.Module, Circuit):
    """A node of a circuit. Every unit is a circuit over its scope: all queries work on any unit.

    Parameters live in buffers, so ``state_dict()``, ``load_state_dict()`` and ``.to(dtype)`` work; the compiled
    form that queries use is rebuilt when a buffer changes (in place or by assignment). ``node_kind`` says what
    lowering reads of the unit (:mod:`torch_causal_pc.lowering.nodes`).
    """

    node_kind: NodeKind

    def __init__(self) -> None:
        # what nn.Module.__init__ sets, copied from a fresh module with new empty containers: one dict update
        # instead of its 17 guarded attribute writes (circuits are made of many small units)
        self.__dict__.update({k: type(v)() if isinstance(v, (dict, set)) else v for k, v in _MODULE_STATE.items()})
        self.set_plain("_compiled", None)  # tuple (fingerprint, LeafTable) | None

    def set_plain(self, name: str, value: Any) -> None:
        """Sets an attribute that is not a parameter, buffer or submodule, skipping nn.Module's registry
        checks (a large share of building a circuit of many small units)."""
        object.__setattr__(self, name, value)

    @property
    def scope(self) -> tuple[Variable, ...]:
        """The variables of this unit, in column order (fixed at construction)."""
        raise NotImplementedError

    @property
    def variables(self) -> tuple[Variable, ...]:
        return self.scope

    def forward(self, x: Tensor, mask: Tensor | None = None) -> Tensor:
        """Reference node-by-node log-likelihood of rows ``x [B, D]`` (D = ``len(self.variables)``); ``mask``
        ``[B, D]`` or ``[D]`` marks entries to marginalise. Queries use the compiled form instead."""
        x, mask = check_rows(self.variables, x, mask)
        columns = {v.name: i for i, v in enumerate(self.variables)}
        return self.log_density(x, mask, columns, {})

    def log_density(self, x: Tensor, mask: Tensor, columns: dict[str, int], memo: dict[int, Tensor]) -> Tensor:
        """Log density ``[B]`` of this unit's scope at rows ``x``; ``memo`` shares results of shared units."""
        raise NotImplementedError

    # -- compiled form ---------------------------------------------------------------------------------
    @property
    def table(self) -> LeafTable:
        """The compiled leaf table (built on first use, rebuilt when any buffer changes).

        Raises:
            NoLeafTableError: the circuit has no leaf table: ``ExpansionTooLargeError``, too large to expand
                (see :meth:`log_likelihood`), or ``MixedPointMassError``, a point mass mixed with other factors
                on one variable.
        """
        compiled = self.evaluator()
        if isinstance(compiled, LayeredCircuit):
            raise compiled.error
        return compiled

    def evaluator(self) -> LeafTable | LayeredCircuit:
        """The compiled form: the leaf table, or for a circuit without one (too large to expand, or a point mass
        mixed with other factors on one variable) its layered form."""
        if self._compiled is not None:
            fingerprint, compiled = self._compiled
            if fingerprint == self._fingerprint(compiled.source_buffers):
                return compiled
        try:
            compiled = compile_unit(self)
        except NoLeafTableError as error:
            compiled = LayeredCircuit(self, error)
        self.set_plain("_compiled", (self._fingerprint(compiled.source_buffers), compiled))
        return compiled

    def invalidate(self) -> None:
        """Forget the compiled form (needed only after editing the structure, e.g. a child list, in place)."""
        self.set_plain("_compiled", None)

    @staticmethod
    def _fingerprint(buffers: list[Tensor]) -> tuple[int, int]:
        # version counters only grow, so their sum changes whenever any buffer is edited in place
        return current_epoch(), sum(map(_VERSION, buffers))

    # -- keep compiled forms honest -------------------------------------------------------------------
    def __setattr__(self, name: str, value: Any) -> None:
        if "_buffers" in self.__dict__ and name in self._buffers:
            bump_epoch()
        super().__setattr__(name, value)

    def register_buffer(self, name: str, tensor: Tensor | None, persistent: bool = True) -> None:
        bump_epoch()
        super().register_buffer(name, tensor, persistent)

    def set_buffers(self, **tensors: Tensor) -> None:
        """Registers a constructor's own persistent buffers (fresh names, no attribute of that name) at once,
        without ``register_buffer``'s per-call name checks: a large share of building many small units."""
        bump_epoch()
        self._buffers.update(tensors)

    def _apply(self, fn, recurse=True):  # noqa: ANN001 - nn.Module's signature
        bump_epoch()
        return super()._apply(fn, recurse)


def as_float_tensor(values: Any, what: str) -> Tensor:
    """``values`` as a floating tensor (float64 unless already floating), checked finite."""
    if isinstance(values, Tensor):
        tensor = values
    else:
        try:
            tensor = torch.as_tensor(values, dtype=torch.float64)
        except (TypeError, ValueError, RuntimeError) as err:
            raise InvalidParameterError(f"{what} must be numbers, got {values!r}") from err
    if not tensor.is_floating_point():
        tensor = tensor.to(torch.float64)
    # x * 0 is 0 for finite x and NaN otherwise: one float reduction instead of a bool pass
    if tensor.numel() and not float((tensor * 0).sum()) == 0:
        raise InvalidParameterError(f"{what} must be finite, got {tensor.tolist()}")
    return tensor.detach().clone()


def batched_weights(values: Tensor, used: Tensor, what: str) -> Tensor:
    """Rows of ``values [N, K]`` (finite) normalised over their ``used [N, K]`` entries, after checking those
    are non-negative with a positive sum; unused entries become 0. A row that sums to 1 up to rounding (K
    ulps) is kept as it is, so that normalised parameters (a saved model's) come back bit for bit. Errors
    name the row when N > 1."""
    weights = torch.where(used, values, 0.0)

    def where(row: int) -> str:
        return f" in row {row}" if weights.shape[0] > 1 else ""

    if bool((weights < 0).any()):
        row = int(torch.nonzero((weights < 0).any(1))[0])
        raise InvalidParameterError(f"{what} has negative entries{where(row)}: {weights[row].tolist()}")
    total = weights.sum(1, keepdim=True)
    if bool((total <= 0).any()):
        row = int(torch.nonzero(total.squeeze(1) <= 0)[0])
        raise InvalidParameterError(f"{what} are all zero{where(row)}")
    if not bool(torch.isfinite(total).all()):
        row = int(torch.nonzero(~torch.isfinite(total.squeeze(1)))[0])
        raise InvalidParameterError(f"{what} sum to a value that is not finite{where(row)}")
    rounding = weights.shape[1] * torch.finfo(weights.dtype).eps
    return weights / torch.where((total - 1).abs() <= rounding, 1.0, total)


def normalized_weights(values: Any, what: str, size: int) -> Tensor:
    """Checks ``values`` are ``size`` non-negative numbers with a positive sum; returns them normalised."""
    if isinstance(values, (list, tuple)) and len(values) == size:  # plain numbers: checked without tensors
        numbers = [float(v) for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
        total = sum(numbers)
        if len(numbers) == size and all(v >= 0 for v in numbers) and 0 < total < math.inf:
            return torch.tensor([v / total for v in numbers], dtype=torch.float64)
    weights = as_float_tensor(values, what)  # the general path, which also names what is wrong
    if weights.dim() != 1 or weights.numel() != size:
        raise InvalidParameterError(f"{what} must have {size} entries, got shape {tuple(weights.shape)}")
    return batched_weights(weights.unsqueeze(0), torch.ones(1, size, dtype=torch.bool), what)[0]
