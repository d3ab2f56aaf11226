"""FailureDiagnosisResult: what diagnose() found for a batch of rejected plans, as tensors, a readable
operator report and JSON."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import torch
from torch import Tensor

from ..core.variables import Symbolic, Variable
from ..errors import CausalQueryError
from .profile import Profile


@dataclass(frozen=True, eq=False)
class FailureDiagnosisResult:
    """Diagnosis of B plans over C causes (causes in ``causes`` order).

    Attributes:
        plans: ``[B, C]`` the diagnosed plans (symbolic causes as codes).
        primary_index: ``[B]`` index of each plan's primary cause.
        probabilities: ``[B, C]`` pi_i at the observed value of cause i (NaN: undefined, no support).
        rho: ``[B, C]`` population mass of cause i in [x_i - eps_i, x_i + eps_i] (P(x_i) if symbolic).
        eps: ``[C]`` the half-widths used for rho.
        rest_in_support: ``[B, C]`` False where the rest of the plan has zero density, so pi_i is the
            population-level interventional probability.
        recommended_bounds: ``[B, C, 2]`` the leaf cell [low, high) of cause i with the highest pi_i
            (a code range [c, c+1) for a symbolic cause; NaN if pi_i is nowhere defined).
        recommended_probabilities: ``[B, C]`` pi_i on that cell.
        plan_probability: ``[B]`` P(E | plan) (NaN where the plan has zero density: out of support).
        profile: per cause name, its :class:`Profile` (the pi_i curves).
        rule: how the primary cause was chosen (``"paper"`` or ``"gain"``, see :mod:`.diagnosis`).
        typicality: what rho is (``"density"`` or ``"window"``, see :mod:`.diagnosis`).
        suspects: ``[B, C]`` bool, the causes each plan's primary cause was chosen among (None: all of them).
    """

    causes: tuple[Variable, ...]
    effect_event: str
    plans: Tensor
    primary_index: Tensor
    probabilities: Tensor
    rho: Tensor
    eps: Tensor
    rest_in_support: Tensor
    recommended_bounds: Tensor
    recommended_probabilities: Tensor
    plan_probability: Tensor
    profile: dict[str, Profile]
    rule: str = "paper"
    typicality: str = "density"
    suspects: Tensor | None = None

    def __len__(self) -> int:
        return self.plans.shape[0]

    def __getitem__(self, plan: int) -> FailureDiagnosisResult:
        """The diagnosis of plan ``plan`` alone."""
        if not -len(self) <= plan < len(self):
            raise IndexError(f"plan {plan} of a diagnosis of {len(self)} plans")
        sl = slice(plan % len(self), plan % len(self) + 1)
        return FailureDiagnosisResult(
            self.causes,
            self.effect_event,
            self.plans[sl],
            self.primary_index[sl],
            self.probabilities[sl],
            self.rho[sl],
            self.eps,
            self.rest_in_support[sl],
            self.recommended_bounds[sl],
            self.recommended_probabilities[sl],
            self.plan_probability[sl],
            {k: p[plan % len(self)] for k, p in self.profile.items()},
            self.rule,
            self.typicality,
            None if self.suspects is None else self.suspects[sl],
        )

    @cached_property
    def best_pi_bounds(self) -> Tensor:
        """``[B, C, 2]`` each cause's best-pi span: the widest interval [low, high) on which pi_i keeps the
        recommended value (within 1e-12 in float64) and is defined, around the atom the recommended cell was
        chosen by (on a circuit deterministic on the causes the span holds the whole cell; the cell itself
        for a symbolic cause; NaN where no cell is recommended). Computed on first use."""
        return torch.stack([
            self.profile[cause.name].best_span(self.recommended_bounds[:, i], self.recommended_probabilities[:, i])
            for i, cause in enumerate(self.causes)
        ], 1)

    @property
    def repair_gains(self) -> Tensor:
        """``[B, C]`` pi_i on the recommended cell minus pi_i at the observed value (an undefined observed
        pi counts as 0; NaN where no cell is recommended)."""
        return self.recommended_probabilities - self.probabilities.nan_to_num(0.0)

    @property
    def out_of_support_mask(self) -> Tensor:
        """``[B]`` True where the plan lies outside the circuit's support: its causes have density zero (no
        component covers the plan), so P(success | plan) is undefined (``plan_probability`` is NaN)."""
        return torch.isnan(self.plan_probability)

    # -- single-plan view ------------------------------------------------------------------------------
    def _single(self) -> None:
        if len(self) != 1:
            raise CausalQueryError(f"this diagnosis holds {len(self)} plans; index it first (diagnosis[b])")

    @property
    def primary_cause(self) -> Variable:
        self._single()
        return self.causes[int(self.primary_index[0])]

    @property
    def observed_value(self) -> float | str:
        """The primary cause's value in the plan (a value name if symbolic)."""
        self._single()
        return self._value(int(self.primary_index[0]), float(self.plans[0, self.primary_index[0]]))

    @property
    def observed_probability(self) -> float:
        """pi of the primary cause at its observed value (NaN: undefined)."""
        self._single()
        return float(self.probabilities[0, self.primary_index[0]])

    @property
    def recommended_region(self) -> dict[str, Any] | None:
        """``{cause: (low, high)}`` or ``{cause: {value}}`` for the primary cause; None if undefined."""
        self._single()
        return self.region(int(self.primary_index[0]))

    @property
    def recommended_probability(self) -> float:
        self._single()
        return float(self.recommended_probabilities[0, self.primary_index[0]])

    @property
    def out_of_support(self) -> bool:
        self._single()
        return bool(self.out_of_support_mask[0])

    def region(self, cause: int, plan: int = 0) -> dict[str, Any] | None:
        """Cause ``cause``'s recommended cell in plan ``plan``, as :attr:`recommended_region`."""
        return self._as_region(cause, self.recommended_bounds[plan, cause])

    def best_pi_region(self, cause: int, plan: int = 0) -> dict[str, Any] | None:
        """Where cause ``cause``'s pi keeps its best value around the recommended cell (``best_pi_bounds``),
        as :attr:`recommended_region`."""
        return self._as_region(cause, self.best_pi_bounds[plan, cause])

    def _as_region(self, cause: int, bounds: Tensor) -> dict[str, Any] | None:
        low, high = (float(t) for t in bounds)
        if math.isnan(low):
            return None
        var = self.causes[cause]
        if isinstance(var, Symbolic):
            return {var.name: {var.values[int(low)]}}
        return {var.name: (low, high)}

    def _value(self, cause: int, value: float) -> float | str:
        var = self.causes[cause]
        return var.values[int(value)] if isinstance(var, Symbolic) else value

    # -- reports ---------------------------------------------------------------------------------------
    def plan_dict(self, plan: int = 0, include_profiles: bool = True) -> dict[str, Any]:
        """Plan ``plan``'s diagnosis as JSON-ready data (NaN as None)."""
        primary = int(self.primary_index[plan])
        per_cause = []
        for i, var in enumerate(self.causes):
            region, span = self.region(i, plan), self.best_pi_region(i, plan)
            per_cause.append(
                {
                    "cause": var.name,
                    "observed_value": self._value(i, float(self.plans[plan, i])),
                    "probability": _num(self.probabilities[plan, i]),
                    "rho": _num(self.rho[plan, i]),
                    "eps": _num(self.eps[i]),
                    "rest_in_support": bool(self.rest_in_support[plan, i]),
                    "recommended_region": _region_json(region),
                    "recommended_probability": _num(self.recommended_probabilities[plan, i]),
                    "best_pi_region": _region_json(span),
                    "repair_gain": _num(self.repair_gains[plan, i]),
                    **({"profile": self.profile[var.name].to_dict(plan)} if include_profiles else {}),
                }
            )
        return {
            "effect_event": self.effect_event,
            "rule": self.rule,
            "typicality": self.typicality,
            "plan_probability": _num(self.plan_probability[plan]),
            "primary_cause": self.causes[primary].name,
            "out_of_support": bool(self.out_of_support_mask[plan]),
            **({} if self.suspects is None else {"suspects": self.suspect_names(plan)}),
            "causes": per_cause,
        }

    def suspect_names(self, plan: int = 0) -> list[str]:
        """The names of the causes plan ``plan``'s primary cause was chosen among (every cause where
        ``suspects`` is None)."""
        return [cause.name for i, cause in enumerate(self.causes)
                if self.suspects is None or bool(self.suspects[plan, i])]

    def to_dict(self, include_profiles: bool = True) -> dict[str, Any]:
        """JSON-ready: ``{"effect_event", "plans": [one dict per plan]}``."""
        return {
            "effect_event": self.effect_event,
            "plans": [self.plan_dict(b, include_profiles) for b in range(len(self))],
        }

    def __str__(self) -> str:
        if len(self) != 1:
            lines = [f"Failure diagnosis of {len(self)} plans for {self.effect_event}"]
            for b in range(min(len(self), 10)):
                lines.append(
                    f"  plan {b}: primary cause {self.causes[int(self.primary_index[b])].name}, "
                    f"P(success | plan) = {_fmt(self.plan_probability[b])}"
                    + (", OUT OF SUPPORT" if bool(self.out_of_support_mask[b]) else "")
                )
            return "\n".join(lines + ([f"  ... {len(self) - 10} more"] if len(self) > 10 else []))
        return self._report()

    def _report(self) -> str:
        d = self.plan_dict(0, include_profiles=False)
        primary = int(self.primary_index[0])
        digits = _digits(self._pairs_to_tell_apart(primary))
        texts = [self._region_text(self.region(i), digits) for i in range(len(self.causes))]
        width = max(26, *(len(text) + 2 for text in texts))
        outside = "   (plan OUT OF SUPPORT: the correction redraws it)" if self.recommended_region is not None \
            else "   (plan OUT OF SUPPORT: no correction)"
        plan_probability = ("undefined: the plan lies outside the circuit's support" if d["out_of_support"]
                            else _fmt(self.plan_probability[0]))
        lines = [
            f"Failure diagnosis for {self.effect_event}",
            f"  P(success | plan)      {plan_probability}",
            f"  primary cause          {d['primary_cause']}" + (outside if d["out_of_support"] else ""),
            f"  observed value         {_show(self.observed_value)}",
            f"  P(success | do(obs))   {_fmt(self.observed_probability)}",
            f"  recommended region     {self._region_text(self.region(primary), digits)}",
            f"  P(success | do(rec))   {_fmt(self.recommended_probability)}",
            f"  same P(success) on     {self._region_text(self.best_pi_region(primary), digits)}",
            "",
            f"  primary-cause rule     {self.rule} (rho: {self.typicality})"
            + ("" if self.suspects is None else f", among {', '.join(self.suspect_names())}"),
            "",
            f"  {'cause':<24}{'observed':>12}{'pi(obs)':>10}{'rho':>10}  {'best cell':<{width}}{'pi(best)':>9}"
            f"{'gain':>9}",
        ]
        for i, c in enumerate(d["causes"]):
            mark = " <- PRIMARY" if i == primary else ""
            note = "" if c["rest_in_support"] else " (rest out of support: population level)"
            lines.append(
                f"  {c['cause']:<24}{_show(c['observed_value']):>12}{_fmt(self.probabilities[0, i]):>10}"
                f"{_fmt(self.rho[0, i]):>10}  {texts[i]:<{width}}"
                f"{_fmt(self.recommended_probabilities[0, i]):>9}{_fmt(self.repair_gains[0, i]):>9}{mark}{note}"
            )
        return "\n".join(lines)

    def _pairs_to_tell_apart(self, primary: int) -> list[tuple[float, float]]:
        """The numbers the report must print apart: the two ends of every continuous cause's cell and of
        the primary cause's span, and the span's ends from the cell's where they differ."""
        pairs = []
        for i, cause in enumerate(self.causes):
            if not isinstance(cause, Symbolic) and not bool(torch.isnan(self.recommended_bounds[0, i]).any()):
                pairs.append(tuple(self.recommended_bounds[0, i].tolist()))
        if not isinstance(self.causes[primary], Symbolic):
            cell, span = self.recommended_bounds[0, primary].tolist(), self.best_pi_bounds[0, primary].tolist()
            if not any(math.isnan(v) for v in cell + span):
                pairs += [tuple(span)] + [(a, b) for a, b in zip(cell, span, strict=True) if a != b]
        return pairs

    @staticmethod
    def _region_text(region: dict[str, Any] | None, digits: int) -> str:
        if region is None:
            return "none (no support)"
        (value,) = region.values()
        return "{" + ", ".join(sorted(value)) + "}" if isinstance(value, set) else \
            f"[{value[0]:.{digits}g}, {value[1]:.{digits}g})"


def _region_json(region: dict[str, Any] | None) -> dict[str, list] | None:
    """A region as JSON: ``{cause: [low, high]}`` or ``{cause: [values, sorted]}``; None stays None."""
    if region is None:
        return None
    return {k: sorted(v) if isinstance(v, set) else list(v) for k, v in region.items()}


def _digits(pairs: list[tuple[float, float]]) -> int:
    """The significant digits that print the two numbers of every pair apart: 4, more for narrow cells."""
    for digits in range(4, 18):
        if all(f"{a:.{digits}g}" != f"{b:.{digits}g}" for a, b in pairs):
            return digits
    return 17


def _num(t: Tensor | float) -> float | None:
    value = float(t)
    return None if math.isnan(value) else value


def _fmt(t: Tensor | float) -> str:
    value = float(t)
    return "undef." if math.isnan(value) else f"{value:.4f}"


def _show(value: float | str) -> str:
    return value if isinstance(value, str) else f"{value:.4g}"
