"""The experiment's methods: how a method draws its next attempt after a rejection, and whether it learns
from the tester. Each is a ``Method`` subclass plus one registration in ``METHODS``, whose order is the order
of the methods in the episode store, the summary and the report's columns.

Every method draws the same unconstrained candidates (common random numbers, ``robot.experiment.loop``);
methods differ in whether the diagnosis of a rejection draws the next attempt instead, and in whether the
planner learns from the verdicts:

- ``baseline``: never diagnoses; the next attempt is the next unconstrained candidate.
- ``resample-implicated``: the baseline, except that after an unconstrained rejection whose verdict
  implicates only some of the plan's parameters (``Verdicts.implicated``), the next attempt keeps the
  parameters the verdict vouched for and takes the implicated ones from the next unconstrained candidate. No
  circuit is involved: it is what the verdict alone gives, the counterpart of the causal method's
  ``--correction verified`` (which draws the implicated parameters from the planning distribution given the
  kept ones).
- ``causal``: the rejection of an unconstrained attempt is diagnosed and, where the diagnosis finds the plan
  in the planner's support, the next attempt is drawn once from its correction. A corrected attempt's
  rejection is not acted on (corrections do not refine each other): the attempt after it is unconstrained,
  unless the loop tells every method that each rejection is a drawn attempt's (``correct_after="any"``,
  ``robot.experiment.loop``).
- ``adaptive-baseline``: the baseline with a planner that learns from every verdict
  (``robot.experiment.adaptive``).
- ``adaptive-resample-implicated``: resample-implicated on that learning planner.
- ``adaptive-causal``: the causal method on that learning planner (the diagnosis and correction are
  computed on the updated circuit).

Every rejection of every method is diagnosed when a diagnoser is given (the out-of-support count is the same
measurement for all); a method that does not act on the diagnosis is neither charged for it nor stores it.

A method's retry-attempt reduction is measured against each of its ``references``, by choice: the causal
method against the baseline (does the correction beat resampling?) and against resample-implicated (does
the circuit add to what the verdict says?), the adaptive ones against the baseline and their non-causal
adaptive counterparts (for adaptive-causal: the causal part's own contribution).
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
    retry-attempt reduction is measured against (summary key ``reduction_vs_<reference>_pct``). A method
    that does not diagnose may keep what a rejection's verdict vouched for (:meth:`keeps_vouched`)."""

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

    def keeps_vouched(self, corrected: bool) -> bool:
        """Whether, after a rejected attempt (``corrected``: drawn from a correction) whose verdict implicates
        only some plan parameters, the next attempt keeps the vouched ones and takes the others from the
        common unconstrained candidate (it then counts as corrected). Default: never."""
        return False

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
    if method.diagnoses and method.keeps_vouched(False):
        raise RegistryError(f"method {name!r}: a method that diagnoses draws its next attempts from corrections; "
                            "it cannot keep vouched parameters too")


METHODS: Registry[Method] = Registry("experiment method", _declared)


class Baseline(Method):
    """Resample: every attempt is the common unconstrained candidate."""

    name, label = "baseline", "Baseline"

    def acts_on(self, corrected: bool) -> bool:
        return False


class ResampleImplicated(Baseline):
    """Resample only what the verdict implicates: after an unconstrained rejection, keep the parameters its
    verdict vouched for (one-shot, as a correction)."""

    name, label = "resample-implicated", "Resample implicated"
    references = ("baseline",)

    def keeps_vouched(self, corrected: bool) -> bool:
        return not corrected


class Causal(Method):
    """Diagnose an unconstrained rejection and draw the next attempt once from its correction."""

    name, label, diagnoses = "causal", "Causal", True
    references = ("baseline", "resample-implicated")

    def acts_on(self, corrected: bool) -> bool:
        return not corrected


class AdaptiveBaseline(Baseline):
    """Resample from a planner that learns from every verdict."""

    name, label, adapts = "adaptive-baseline", "Adaptive baseline", True
    references = ("baseline",)


class AdaptiveResampleImplicated(ResampleImplicated):
    """Resample only what the verdict implicates, on a planner that learns from every verdict."""

    name, label, adapts = "adaptive-resample-implicated", "Adaptive resample implicated", True
    references = ("baseline", "adaptive-baseline")


class AdaptiveCausal(Causal):
    """The causal correction, on a planner that learns from every verdict."""

    name, label, adapts = "adaptive-causal", "Adaptive causal", True
    references = ("baseline", "adaptive-baseline", "adaptive-resample-implicated")


def reduction_key(reference: str) -> str:
    """The summary key of a method's retry-attempt reduction against ``reference``."""
    return f"reduction_vs_{reference}_pct"


METHODS.register(Baseline())
METHODS.register(ResampleImplicated())
METHODS.register(Causal())
METHODS.register(AdaptiveBaseline())
METHODS.register(AdaptiveResampleImplicated())
METHODS.register(AdaptiveCausal())
