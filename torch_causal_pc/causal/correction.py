"""Corrections: samplers of the next attempt after a rejected plan.

``CausalSamplingCorrection`` follows the diagnosis (below); ``PartialResampling`` keeps the values of the plan
that something else vouches for (e.g. the checks of a tester that passed) and redraws the others from the
circuit given them. Both predict their own success the same two ways: from draws (``predicted_success``, Monte
Carlo) and exactly (``expected_success``, :meth:`CausalCircuit.expected_success` of the distribution they
sample).

CausalSamplingCorrection:

The primary cause is drawn uniformly from [v* - delta, v* + delta] (v* the centre of the recommended leaf
cell, delta its width), cut to the range the circuit supports for that cause; every other variable is
drawn from the circuit's conditional p(x_-i | x_i = v*), so the planner's learned correlations survive.
One-shot and non-chaining: it corrects one diagnosed plan and is not itself diagnosed or corrected again.

What a corrected plan achieves is not pi at v*: the primary cause is drawn around v*, and the other causes are
redrawn too. :meth:`CausalSamplingCorrection.expected_success` is the circuit's own prediction for the
corrected plans as they are sampled: the mean of P(E | plan) over the correction's distribution, exactly
(``predicted_success`` estimates it from draws).

A plan out of support (its causes have density zero) is corrected the same way: its primary cause is then one
whose value the circuit does not support given the rest (an undefined pi ranks lowest), and redrawing it
around its recommended cell, with the rest from p(x_-i | x_i = v*), gives plans inside the support. A
correction is only ever issued from a defined recommendation: where the primary cause's recommended region
or its probability is undefined (NaN), the constructor raises ``CausalQueryError``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from ..circuit import Circuit
from ..core.variables import Symbolic, Variable, resolve
from ..errors import CausalQueryError, InvalidDataError, ShapeError, VariableError
from ..table import LeafTable
from .diagnosis_result import FailureDiagnosisResult

if TYPE_CHECKING:  # the causal circuit builds corrections' inputs; annotations only
    from .circuit import CausalCircuit

PREDICTION_DRAWS = 4096  # corrected plans averaged by predicted_success by default


@dataclass(frozen=True)
class PredictedSuccess:
    """The circuit's prediction for corrected plans: ``mean`` P(E | plan) over ``draws`` corrected plans
    (plans of zero density count as failures), its Monte Carlo standard error, and the share of plans of
    zero density (the circuit cannot predict those)."""

    mean: float
    stderr: float
    undefined_share: float
    draws: int


class _PlanSampler(ABC):
    """What every correction offers: ``variables`` (the columns of its samples), ``sample(n, generator)`` and
    the prediction of its success as it is sampled, estimated from draws (``predicted_success``) or exact
    (``expected_success``)."""

    variables: tuple[Variable, ...]

    @abstractmethod
    def sample(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """``[n, D]`` plans over ``variables`` (symbolic values as codes)."""

    @abstractmethod
    def expected_success(self, causal: CausalCircuit, effect_event=None) -> float:  # noqa: ANN001 - an event
        """The exact mean of P(effect_event | plan) under ``causal`` over plans drawn by :meth:`sample`, what
        :meth:`predicted_success` estimates (:meth:`CausalCircuit.expected_success`)."""

    def predicted_success(
        self, causal: CausalCircuit, n: int = PREDICTION_DRAWS, generator: torch.Generator | None = None,
        effect_event=None,  # noqa: ANN001 - an event, as for CausalCircuit
    ) -> PredictedSuccess:
        """The circuit's predicted success of this correction as it is sampled: the mean over ``n`` draws of
        :meth:`sample` of P(effect_event | plan) under ``causal`` (its effect event by default).

        Raises:
            CausalQueryError: ``causal`` is over other variables than this correction's circuit.
        """
        if tuple(causal.variables) != tuple(self.variables):
            raise CausalQueryError("predicted_success needs the CausalCircuit over this correction's circuit")
        p = causal.success_probability(self.sample(n, generator), effect_event)
        undefined = torch.isnan(p)
        p = torch.where(undefined, 0.0, p)
        return PredictedSuccess(float(p.mean()), float(p.std() / math.sqrt(n)) if n > 1 else math.nan,
                                float(undefined.double().mean()), n)


def _base_circuit(circuit) -> Circuit:  # noqa: ANN001 - Circuit-like
    base = getattr(circuit, "circuit", circuit)
    if not isinstance(base, Circuit):
        raise CausalQueryError(f"a correction needs a circuit, got {type(circuit).__name__}")
    return base


class CausalSamplingCorrection(_PlanSampler):
    """Sampler of corrected plans for one diagnosed plan.

    Args:
        diagnosis: a single-plan :class:`FailureDiagnosisResult` (index a batch: ``diagnosis[b]``).
        circuit: the planner's circuit (a core circuit or the :class:`CausalCircuit` that diagnosed).
    Attributes:
        cause: the primary cause; ``center`` v*; ``window`` the (low, high) the cause is drawn from
            (low = high = the value's code for a symbolic cause); ``variables`` the columns of samples.
    """

    def __init__(self, diagnosis: FailureDiagnosisResult, circuit) -> None:  # noqa: ANN001 - Circuit-like
        if len(diagnosis) != 1:
            raise CausalQueryError(
                f"a correction is for one plan; this diagnosis holds {len(diagnosis)} "
                "(index it: diagnosis[b])"
            )
        base = _base_circuit(circuit)
        self.cause = diagnosis.primary_cause
        (self.column,) = resolve(base.variables, [self.cause])
        low, high = (float(t) for t in diagnosis.recommended_bounds[0, diagnosis.primary_index[0]])
        if not (math.isfinite(low) and math.isfinite(high) and math.isfinite(diagnosis.recommended_probability)):
            raise CausalQueryError(
                f"no recommended region for {self.cause.name!r}: its success probability is nowhere defined"
            )
        self.variables = base.variables
        if isinstance(self.cause, Symbolic):
            self.center = low
            self.window = (low, low)
            evidence = {self.cause: {self.cause.values[int(low)]}}
        else:
            self.center = (low + high) / 2
            delta = high - low
            support = support_range(base.table, self.column)
            self.window = (max(self.center - delta, support[0]), min(self.center + delta, support[1]))
            evidence = {self.cause: self.center}
        self.conditional, _ = base.conditional(evidence)

    def sample(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """``[n, D]`` corrected plans over ``variables`` (all the circuit's columns, symbolic as codes)."""
        rows = self.conditional.sample(n, generator)
        low, high = self.window
        if high > low:
            u = torch.rand(n, generator=generator, dtype=torch.float64)
            rows[:, self.column] = low + u * (high - low)
        return rows

    def expected_success(self, causal: CausalCircuit, effect_event=None) -> float:  # noqa: ANN001 - an event
        """The exact mean of P(effect_event | plan) under ``causal`` over plans drawn by :meth:`sample`: the
        conditional's other variables with the primary cause uniform on ``window`` (a point where the window
        is one), :meth:`CausalCircuit.expected_success` with that replacement."""
        low, high = self.window
        return causal.expected_success(self.conditional, effect_event,
                                       replace={self.cause: (low, high) if high > low else self.center})


class PartialResampling(_PlanSampler):
    """Sampler of plans that keep some values of one plan and redraw the others from the circuit given them:
    exactly ``p(x_R | x_K = x_hat_K)`` of ``circuit``, ``K`` the ``keep`` variables, ``R`` the rest. Where the
    kept variables are causes without parents among the variables (the planner's own choices) and ``circuit``
    is the planning distribution p(C | E), this is p(x_R | do(x_K = x_hat_K), E): the successful plans that
    keep ``x_hat_K``. For a rejected plan whose failure is known to involve only ``R`` (the checks that depend
    on ``K`` passed), it keeps what was vouched for and redraws what was not.

    Args:
        circuit: the circuit to draw from (a core circuit or a :class:`CausalCircuit`).
        plan: ``[D]`` one row over the circuit's variables (symbolic values as codes); only the kept
            variables' values are read.
        keep: the variables (or names) to keep; at least one.

    Attributes:
        variables: the columns of samples; ``kept`` the kept columns; ``density``: p(x_K = x_hat_K) under
            ``circuit`` (a 0-d tensor; a density for continuous kept variables).

    Raises:
        CausalQueryError: ``keep`` is empty, or ``circuit`` is not a circuit.
        VariableError: ``keep`` names an unknown variable, or a kept symbolic value is not one of its codes.
        ShapeError: ``plan`` is not ``[D]``.
        InvalidDataError: a kept continuous value that is not finite (names the variable).
        ZeroProbabilityError: the kept values have density zero under ``circuit``.
    """

    def __init__(self, circuit, plan: Tensor, keep) -> None:  # noqa: ANN001 - Circuit-like, variables
        base = _base_circuit(circuit)
        self.variables = base.variables
        self.kept = resolve(self.variables, keep)
        if not self.kept:
            raise CausalQueryError("PartialResampling needs at least one variable to keep")
        plan = torch.as_tensor(plan, dtype=torch.float64)
        if plan.shape != (len(self.variables),):
            raise ShapeError(f"the plan must be [{len(self.variables)}] over {[v.name for v in self.variables]}, "
                                   f"got shape {list(plan.shape)}")
        evidence = {}
        for column in self.kept:
            variable, value = self.variables[column], float(plan[column])
            if isinstance(variable, Symbolic):
                if value not in range(len(variable.values)):
                    raise VariableError(f"{variable.name!r}: {value} is not the code of one of {variable.values}")
                evidence[variable] = {variable.values[int(value)]}
            elif not math.isfinite(value):
                raise InvalidDataError(f"{variable.name!r}: the kept value {value} is not finite")
            else:
                evidence[variable] = value
        self.conditional, self.density = base.conditional(evidence)

    def sample(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """``[n, D]`` plans over ``variables``: the kept values, and the rest drawn given them."""
        return self.conditional.sample(n, generator)

    def expected_success(self, causal: CausalCircuit, effect_event=None) -> float:  # noqa: ANN001 - an event
        """The exact mean of P(effect_event | plan) under ``causal`` over plans drawn by :meth:`sample`
        (:meth:`CausalCircuit.expected_success` of this sampler's conditional)."""
        return causal.expected_success(self.conditional, effect_event)


def support_range(table: LeafTable, column: int) -> tuple[float, float]:
    """The smallest interval holding the positive mass of ``column`` under the circuit."""
    slot = table.slot[column]
    hull = table.cells.hulls()[slot]
    alive = torch.isfinite(table.log_weights)
    low = torch.maximum(hull[:, 0], table.bounds[slot, :, 0])[alive].min()
    high = torch.minimum(hull[:, 1], table.bounds[slot, :, 1])[alive].max()
    return float(low), float(high)
