"""The experiment's methods: how a method draws its next attempt after a rejection, and whether it learns
from the tester. Each is a ``Method`` subclass plus one registration in ``METHODS``, whose order is the order
of the methods in the episode store, the summary and the report's columns.

Every method draws the same unconstrained candidates (common random numbers, ``robot.experiment.loop``);
methods differ in whether the diagnosis of a rejection draws the next attempt instead, and in whether the
planner learns from the verdicts:

- ``baseline``: never diagnoses; the next attempt is the next unconstrained candidate.
- ``causal``: the rejection of an unconstrained attempt is diagnosed and, where the diagnosis finds the plan
  in the planner's support, the next attempt is drawn once from its correction. A corrected attempt's
  rejection is not acted on (corrections do not refine each other): the attempt after it is unconstrained.
- ``adaptive-baseline``: the baseline with a planner that learns from every verdict
  (``robot.experiment.adaptive``).
- ``adaptive-causal``: the causal method on that learning planner (the diagnosis and correction are
  computed on the updated circuit).

Every rejection of every method is diagnosed when a diagnoser is given (the out-of-support count is the same
measurement for all); a method that does not act on the diagnosis is neither charged for it nor stores it.

A method's retry-attempt reduction is measured against each of its ``references``, by choice: the causal
method against the baseline (does the correction beat resampling?), the adaptive ones against the baseline
and, for adaptive-causal, against adaptive-baseline too (the causal part's own contribution).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, Protocol

import torch
from torch import Tensor

from robot.errors import RegistryError
from robot.registry import Registry


class Diagnosis(Protocol):
    """The diagnosis of one rejected plan, as the loop sees it."""

    out_of_support: bool

    def to_dict(self) -> dict[str, Any]: ...


class Diagnoser(Protocol):
    def diagnose(self, plans: Tensor, implicated: Tensor | None = None) -> list[Diagnosis]:
        """One diagnosis per rejected plan ``[B, D]`` (planner coordinates); ``implicated [B, D]`` (None
        where the judge does not say) the plan columns each verdict implicates (``Verdicts.implicated``)."""

    def correct(self, diagnosis: Diagnosis, generator: torch.Generator) -> Tensor | None:
        """``[D]`` one plan from the one-shot correction of ``diagnosis``, or None where the diagnoser
        declines it (the next attempt is then the common unconstrained candidate)."""


class Method(ABC):
    """An experiment method. Attributes: ``name`` (unique; the episode store's ``method``), ``label``
    (the report's column header), ``diagnoses`` (whether it acts on diagnoses: it then needs a diagnoser,
    and the rejections it acted on are written to ``<name>_report_<jpt>.jsonl``), ``adapts`` (whether its
    planner learns from its verdicts), and ``references``: the names of the registered methods its
    retry-attempt reduction is measured against (summary key ``reduction_vs_<reference>_pct``)."""

    name: str
    label: str
    diagnoses: bool = False
    adapts: bool = False
    references: tuple[str, ...] = ()

    @abstractmethod
    def acts_on(self, corrected: bool) -> bool:
        """Whether the method acts on the diagnosis of a rejected attempt that has a next attempt
        (``corrected``: the rejected attempt was drawn from a correction). Acting means: the diagnosis time
        is charged to the next attempt, the diagnosis is stored with the rejected attempt, and
        :meth:`correction` says how the next attempt is drawn."""

    def correction(self, diagnosis: Diagnosis | None) -> Diagnosis | None:
        """The diagnosis whose one-shot correction draws the next attempt, or None for the common
        unconstrained candidate. ``diagnosis`` is None where the diagnoser failed on the plan. Default: the
        diagnosis, unless it calls the plan out of support."""
        return diagnosis if diagnosis is not None and not diagnosis.out_of_support else None


def _declared(method: Method) -> None:
    if not isinstance(method, Method):
        raise RegistryError(f"an experiment method must be a Method instance, got {type(method).__name__}")
    name = getattr(method, "name", None)
    if not isinstance(getattr(method, "label", None), str) or not method.label:
        raise RegistryError(f"method {name!r} needs a non-empty string label")
    unknown = [r for r in method.references if r not in METHODS.names()]
    if unknown:
        raise RegistryError(f"method {name!r}: references {unknown} are not registered ({METHODS.names()})")


METHODS: Registry[Method] = Registry("experiment method", _declared)


class Baseline(Method):
    """Resample: every attempt is the common unconstrained candidate."""

    name, label = "baseline", "Baseline"

    def acts_on(self, corrected: bool) -> bool:
        return False


class Causal(Method):
    """Diagnose an unconstrained rejection and draw the next attempt once from its correction."""

    name, label, diagnoses = "causal", "Causal", True
    references = ("baseline",)

    def acts_on(self, corrected: bool) -> bool:
        return not corrected


class AdaptiveBaseline(Baseline):
    """Resample from a planner that learns from every verdict."""

    name, label, adapts = "adaptive-baseline", "Adaptive baseline", True
    references = ("baseline",)


class AdaptiveCausal(Causal):
    """The causal correction, on a planner that learns from every verdict."""

    name, label, adapts = "adaptive-causal", "Adaptive causal", True
    references = ("baseline", "adaptive-baseline")


def reduction_key(reference: str) -> str:
    """The summary key of a method's retry-attempt reduction against ``reference``."""
    return f"reduction_vs_{reference}_pct"


METHODS.register(Baseline())
METHODS.register(Causal())
METHODS.register(AdaptiveBaseline())
METHODS.register(AdaptiveCausal())
