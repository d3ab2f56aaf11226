"""The learned planner: the planning distribution p(C | success) of a JPT, and the causal diagnosis and
one-shot correction built on it (the JPT's variables and fitting: ``robot.experiment.training``)."""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

from robot.experiment.training import CAUSES, leaf_success, success_event
from robot.experiment.verdicts import vouched_columns
from torch_causal_pc import (
    CausalCircuit,
    CausalSamplingCorrection,
    CircuitError,
    PartialResampling,
    Symbolic,
    ZeroProbabilityError,
)
from torch_causal_pc.causal.correction import support_range

MIDPOINT_STEP = 0.05  # m: how far the paper's published correction moves the primary cause at most
CORRECT_WHEN = ("always", "expected-better")  # when a diagnoser issues the correction of a diagnosis
CORRECTIONS = ("cell", "verified", "named", "predicted")  # how a correction is drawn (see CausalDiagnoser)
KEPT = {"verified": ("verified",), "named": ("named",), "predicted": ("verified", "named")}  # the corrections
# that keep what a verdict vouched for, which each setting offers


def implicated_suspects(implicated: Tensor | None, diagnosed: list[int]) -> Tensor | None:
    """``[B, C]`` bool: the diagnosed causes (plan columns ``diagnosed``) each verdict implicates
    (``implicated [B, 5]``), every diagnosed cause where it implicates none of them; None where the verdicts
    do not say (``implicated`` None)."""
    if implicated is None:
        return None
    suspects = implicated[:, diagnosed].clone()
    suspects[~suspects.any(1)] = True
    return suspects


class JptPlanner:
    """Samples plans ``[n, 5]`` from p(C | success) of a circuit over :func:`plan_variables`."""

    def __init__(self, circuit, tau: float):
        names = [v.name for v in circuit.variables]
        self.columns = [names.index(name) for name in CAUSES]
        self.distribution, probability = circuit.conditional(success_event(circuit, tau))
        self.success_probability = float(probability)

    def sample(self, n: int, generator: torch.Generator) -> Tensor:
        return self.distribution.sample(n, generator=generator)[:, self.columns]


class Diagnosis:
    """Plan ``index`` of a batched :class:`FailureDiagnosisResult`, as the loop sees it (sliced lazily), with
    the plan ``[5]`` and what its verdict implicates (``implicated [5]`` bool over the plan columns, None
    where the judge did not say; ``Verdicts.implicated``)."""

    def __init__(self, batch, index: int, plan: Tensor, implicated: Tensor | None = None):
        self.batch, self.index, self.plan, self.implicated = batch, index, plan, implicated
        self.out_of_support = bool(batch.out_of_support_mask[index])
        self.resampling: tuple[Any, Any] | None = None  # (diagnoser, its verified correction), made once
        self.kept: tuple[Any, str | None, float | None] | None = None  # (diagnoser, its kept correction, the
        # prediction it was chosen by or None), chosen once

    @property
    def vouched(self) -> list[int] | None:
        """The plan columns a passing check vouched for, where the verdict implicates only some columns
        (None where it says nothing, or implicates all or none of them)."""
        return None if self.implicated is None else vouched_columns(self.implicated)

    @property
    def result(self):
        """The single-plan diagnosis."""
        return self.batch[self.index]

    def to_dict(self) -> dict[str, Any]:
        out = self.batch.plan_dict(self.index, include_profiles=False)
        if self.implicated is not None:
            out["implicated"] = [name for name, hit in zip(CAUSES, self.implicated.tolist(), strict=True) if hit]
        return out


class CausalDiagnoser:
    """Failure diagnosis of rejected plans on a JPT, and the one-shot causal sampling correction.

    ``correction`` says how a correction is drawn:

    * ``"cell"`` (the paper's): the primary cause around its recommended cell and the other causes from the
      planning distribution p(C | success) given that value, so that the planner's learned correlations
      among successful plans survive; where that conditional has no mass it falls back to the circuit's.
      With ``midpoint`` (the paper's published code) it sets the primary cause to the midpoint of the
      recommended cell, moved at most ``MIDPOINT_STEP`` from the observed value, and draws the other causes
      as one unconditioned sample of the circuit.
    * ``"verified"``: where the rejection's verdict implicates only some of the plan's columns (the checks
      that depend on the others passed: ``Diagnosis.vouched``), the vouched columns are kept and the
      implicated ones drawn from the planning distribution given them, p(C_R | C_K = c_K, success)
      (``PartialResampling``); elsewhere (the verdict says nothing, or implicates every column; or the kept
      values have no successful plan) the ``"cell"`` correction.
    * ``"named"``: the diagnosis names its primary cause among the diagnosed causes the verdict implicates
      (``CausalCircuit.diagnose``'s ``suspects``; every diagnosed cause where it implicates none of them or
      says nothing), and where the verdict vouched for part of the plan that cause alone is moved: drawn
      uniformly on its recommended cell (the recommended value if symbolic), the rest of the plan kept, what
      the tester passed and what it did not; elsewhere (no vouched part, a plan out of support, or no
      recommended cell) the ``"cell"`` correction. The verdict says which parameters are to blame, the
      circuit which of them and where to: measured on adaptive-causal's own diagnoses (anatomy
      ``own_diagnoses``, 5,000 iterations, three training logs, rejections with a vouched part), moving the
      cause the paper's rule names among the implicated fixed 72-76% of the degraded planner's rejections,
      where the verified correction that followed passed 50-55%; on the high-quality planner 65-68% (77-79%
      with the gain rule) against 84-89%. In the loop (5,000 iterations, adaptive-causal, gated) it fails
      19-24% fewer attempts than the verdict alone on the degraded planner, and with the gain rule 3-7% fewer
      on the high-quality one (docs/experiment.md).
    * ``"predicted"``: where the verdict vouched for part of the plan, whichever of the verified and the
      named correction the circuit predicts to pass more often (:meth:`predicted_correction_success`, exact
      for both; the verified one on a tie), the diagnosis naming its cause among the implicated as for
      ``"named"``; elsewhere the cell correction. Both keep what the tester passed, so what the circuit
      cannot see of the verdict's evidence it misses in both predictions alike (unlike the gate's comparison
      with a fresh sample, below). Measured with the gain rule, gated, on three training logs: adaptive-causal
      fails 5.7-7.5% (high-quality) and 21.5-27.8% (degraded) fewer attempts than the verdict alone, more
      than with the verified correction or the named one of the same rule (docs/experiment.md).

    ``rule`` and ``typicality`` choose the primary cause (see ``torch_causal_pc.causal.diagnosis``);
    ``causes`` are the diagnosed causes.

    ``correct_when`` says when a correction is issued: ``"always"`` (the paper's loop), or
    ``"expected-better"``: only where the circuit predicts that the correction passes more often than a fresh
    sample of the planning distribution (:meth:`predicted_correction_success` against
    :attr:`predicted_fresh_success`, exact means of P(success | plan) over the two distributions);
    elsewhere :meth:`correct` returns None and the loop draws the common unconstrained candidate. Both
    predictions come from the same circuit, so what it cannot see (a deployment-only failure) biases both.
    The gate applies to the cell correction only, whose premise is the circuit's belief alone: a verified
    correction keeps what the tester has just passed in the deployment world, and the circuit's prediction
    of it cannot see that (it gives the kept values their training-world success), so comparing two of its
    predictions would weigh the verdict's evidence with a model blind to it. Measured on the rejections of a
    5,000-iteration run whose verified correction the model had declined (training JPTs): the verified
    correction would have passed 56.6% (high-quality) and 30.7% (degraded), the fresh candidates drawn
    instead passed 46.0% and 11.2%; the model had predicted 61.7% and 17.6% for it, against 74.0% and 30.8%
    for a fresh sample.
    """

    def __init__(self, circuit, tau: float, rule: str = "paper", typicality: str = "density",
                 causes: tuple[str, ...] = CAUSES, midpoint: bool = False, correct_when: str = "always",
                 correction: str = "cell"):
        if correct_when not in CORRECT_WHEN:
            raise ValueError(f"correct_when must be one of {CORRECT_WHEN}, got {correct_when!r}")
        if correction not in CORRECTIONS:
            raise ValueError(f"correction must be one of {CORRECTIONS}, got {correction!r}")
        self.circuit, self.tau = circuit, tau
        self.rule, self.typicality, self.midpoint, self.correct_when = rule, typicality, midpoint, correct_when
        self.correction = correction
        self.keeping = KEPT.get(correction, ())
        names = [v.name for v in circuit.variables]
        self.columns = [names.index(name) for name in CAUSES]
        self.effect_event = success_event(circuit, tau)
        self.causal = CausalCircuit(circuit, list(causes), circuit.variables[-1], effect_event=self.effect_event)
        self.diagnosed = [CAUSES.index(cause) for cause in causes]  # plan columns of the diagnosed causes
        self.planning, _ = circuit.conditional(self.effect_event)
        self._corrections: dict[tuple, Any] = {}
        self._predictions: dict[tuple, float] = {}
        self._fresh: float | None = None

    def verify(self):
        return self.causal.verify()

    def reverify(self, certified: CausalDiagnoser, certificate):
        """This diagnoser's certificate from ``certified``'s, where only the effect changed
        (``CausalCircuit.reverify``)."""
        return self.causal.reverify(certified.causal, certificate)

    def leaf_success(self, data: Tensor) -> dict[str, float | int]:
        """:func:`leaf_success` of this diagnoser's circuit against its training rows ``data [N, 6]``."""
        return leaf_success(self.circuit, data, self.tau)

    def diagnose(self, plans: Tensor, implicated: Tensor | None = None) -> list[Diagnosis]:
        """One diagnosis per rejected plan ``[B, 5]``; ``implicated [B, 5]`` (optional) what each verdict
        implicates (``Verdicts.implicated``), among which the ``"named"`` correction's diagnosis names the
        primary cause."""
        suspects = implicated_suspects(implicated, self.diagnosed) if "named" in self.keeping else None
        batch = self.causal.diagnose(plans[:, self.diagnosed], rule=self.rule, typicality=self.typicality,
                                     suspects=suspects)
        return [Diagnosis(batch, k, plans[k], None if implicated is None else implicated[k])
                for k in range(len(plans))]

    def correct(self, diagnosis: Diagnosis, generator: torch.Generator) -> Tensor | None:
        """``[5]`` one plan from the correction of ``diagnosis``, or None where ``correct_when`` declines it
        (the correction is not expected to beat a fresh sample)."""
        if self._declines(diagnosis):
            return None
        kept = self._kept(diagnosis)
        if kept == "verified":
            return self._resampling(diagnosis).sample(1, generator=generator)[0, self.columns]
        if kept == "named":
            column, (low, high) = self._named_move(diagnosis)
            plan = diagnosis.plan.to(torch.float64).clone()
            plan[column] = low + float(torch.rand(1, generator=generator, dtype=torch.float64)) * (high - low)
            return plan
        if self.midpoint:
            return self._midpoint(diagnosis, generator)
        return self.sampler(diagnosis).sample(1, generator=generator)[0, self.columns]

    def _resampling(self, diagnosis: Diagnosis) -> PartialResampling | None:
        """The ``"verified"`` correction of ``diagnosis`` on this diagnoser's planning distribution, or None
        where it does not apply (see the class). Made once per diagnosis and diagnoser (predicting a
        correction and drawing it both need it)."""
        if diagnosis.resampling is None or diagnosis.resampling[0] is not self:
            diagnosis.resampling = (self, self._new_resampling(diagnosis))
        return diagnosis.resampling[1]

    def _new_resampling(self, diagnosis: Diagnosis) -> PartialResampling | None:
        vouched = diagnosis.vouched if "verified" in self.keeping else None
        if vouched is None:
            return None
        row = torch.zeros(len(self.circuit.variables), dtype=torch.float64)
        row[self.columns] = diagnosis.plan.to(torch.float64)
        try:
            return PartialResampling(self.planning, row, [self.circuit.variables[self.columns[c]] for c in vouched])
        except ZeroProbabilityError:  # no successful plan keeps the vouched values
            return None

    def _named_move(self, diagnosis: Diagnosis) -> tuple[int, tuple[float, float]] | None:
        """The ``"named"`` correction of ``diagnosis``: the plan column of its primary cause and the range
        ``(low, high)`` it is drawn from (its recommended cell; ``(code, code)`` for a symbolic cause), or
        None where it does not apply (see the class)."""
        if "named" not in self.keeping or diagnosis.vouched is None or diagnosis.out_of_support:
            return None
        batch, b = diagnosis.batch, diagnosis.index
        primary = int(batch.primary_index[b])
        low, high = batch.recommended_bounds[b, primary].tolist()
        if math.isnan(low):
            return None
        return self.diagnosed[primary], (low, low) if isinstance(batch.causes[primary], Symbolic) else (low, high)

    def _kept(self, diagnosis: Diagnosis) -> str | None:
        """The correction of ``diagnosis`` that keeps what its verdict vouched for: ``"verified"``,
        ``"named"`` or None (none applies); where the setting offers both, the one of higher predicted success
        (the verified one on a tie). Chosen once per diagnosis and diagnoser."""
        if diagnosis.kept is None or diagnosis.kept[0] is not self:
            offered = [kind for kind, made in (("verified", self._resampling(diagnosis)),
                                               ("named", self._named_move(diagnosis))) if made is not None]
            predictions = {kind: self._kept_prediction(diagnosis, kind) for kind in offered} if len(offered) > 1 \
                else {}
            choice = max(offered, key=lambda kind: predictions.get(kind, 0.0)) if offered else None
            diagnosis.kept = (self, choice, predictions.get(choice))
        return diagnosis.kept[1]

    def _kept_prediction(self, diagnosis: Diagnosis, kind: str) -> float:
        """The exact predicted success of the ``kind`` correction of ``diagnosis`` (see
        :meth:`predicted_correction_success`)."""
        if kind == "verified":
            return self._resampling(diagnosis).expected_success(self.causal)
        return _mean_over_cell(diagnosis, *self._named_move(diagnosis)[1])

    def _declines(self, diagnosis: Diagnosis) -> bool:
        """``correct_when`` declines the correction of ``diagnosis``: with ``"expected-better"``, a cell
        correction whose predicted success is not above a fresh sample's (NaN, no correction to draw, is
        declined too). A verified or named correction is never declined: what it keeps, the tester has just
        passed, which the circuit's predictions cannot see (see the class)."""
        return (self.correct_when == "expected-better" and self._kept(diagnosis) is None
                and not self.predicted_correction_success(diagnosis) > self.predicted_fresh_success)

    @property
    def predicted_fresh_success(self) -> float:
        """The circuit's predicted success of a fresh sample of the planning distribution: the mean of
        P(success | plan) over it, exactly (``CausalCircuit.expected_success``; computed once)."""
        if self._fresh is None:
            self._fresh = self.causal.expected_success(self.planning)
        return self._fresh

    def predicted_correction_success(self, diagnosis: Diagnosis) -> float:
        """The circuit's predicted success of the correction of ``diagnosis`` as it is drawn: the mean of
        P(success | plan) over the correction's distribution, exactly (``expected_success`` of the verified
        correction's conditional, of pi over the named correction's cell given the rest of the plan, of the
        cell correction's sampler, or of the circuit with the midpoint correction's value); NaN where none can
        be drawn. Cached by the cell correction's key."""
        kept = self._kept(diagnosis)
        if kept is not None:
            known = diagnosis.kept[2]
            return self._kept_prediction(diagnosis, kept) if known is None else known
        if self.midpoint:
            cause, value = self._midpoint_value(diagnosis)
            return self.causal.expected_success(self.circuit, replace={cause: value})
        key = self._key(diagnosis)
        if key not in self._predictions:
            try:
                self._predictions[key] = self.sampler(diagnosis).expected_success(self.causal)
            except CircuitError:
                self._predictions[key] = math.nan
        return self._predictions[key]

    def _midpoint(self, diagnosis: Diagnosis, generator: torch.Generator) -> Tensor:
        """The paper's published correction: one unconditioned sample of the circuit, the primary cause set
        to :meth:`_midpoint_value`."""
        cause, value = self._midpoint_value(diagnosis)
        plan = self.circuit.sample(1, generator=generator)[0, self.columns]
        plan[CAUSES.index(cause.name)] = value
        return plan

    def _midpoint_value(self, diagnosis: Diagnosis) -> tuple[Any, float]:
        """The primary cause of ``diagnosis`` and its published-code value: the midpoint of the recommended
        cell, moved at most ``MIDPOINT_STEP`` from the observed value (the recommended value if symbolic).

        Raises:
            CircuitError: the primary cause has no recommended region.
        """
        batch, b = diagnosis.batch, diagnosis.index
        primary = int(batch.primary_index[b])
        cause = batch.causes[primary]
        low, high = batch.recommended_bounds[b, primary].tolist()
        if math.isnan(low):
            raise CircuitError(f"no recommended region for {cause.name!r}")
        if isinstance(cause, Symbolic):
            return cause, low
        observed = float(batch.plans[b, primary])
        return cause, min(max((low + high) / 2, observed - MIDPOINT_STEP), observed + MIDPOINT_STEP)

    def single_cause_moves(self, plans: Tensor) -> dict[str, Tensor]:
        """What moving one diagnosed cause alone would do, for rejected plans ``[B, 5]``: ``moved [B, C, 5]``
        (plan b with cause i at the centre of its recommended cell, the recommended value if symbolic;
        ``valid [B, C]`` False where cause i has none), the repair gains ``[B, C]``, and the primary cause
        ``[B]`` by each rule (``primary_paper``, ``primary_gain``); ``causes`` names the C diagnosed causes."""
        rows = plans[:, self.diagnosed]
        by_rule = {rule: self.causal.diagnose(rows, rule=rule, typicality=self.typicality)
                   for rule in ("paper", "gain")}
        result = by_rule["paper"]
        bounds = result.recommended_bounds
        moved = plans[:, None].repeat(1, len(self.diagnosed), 1)
        for i, column in enumerate(self.diagnosed):
            low, high = bounds[:, i, 0], bounds[:, i, 1]
            moved[:, i, column] = low if isinstance(result.causes[i], Symbolic) else (low + high) / 2
        return {
            "causes": [cause.name for cause in result.causes],
            "moved": moved,
            "valid": ~torch.isnan(bounds[..., 0]),
            "gains": result.repair_gains,
            **{f"primary_{rule}": r.primary_index for rule, r in by_rule.items()},
        }

    def predicted_success(self, plans: Tensor, implicated: Tensor | None = None) -> list[float]:
        """The circuit's predicted success of the correction of each rejected plan ``[B, 5]`` (``implicated
        [B, 5]``: what its verdict implicated, optional), as the correction is sampled
        (:meth:`predicted_correction_success`); NaN where no correction is issued (out of support, or
        declined by ``correct_when``)."""
        return [math.nan if diagnosis.out_of_support or self._declines(diagnosis)
                else self.predicted_correction_success(diagnosis) for diagnosis in self.diagnose(plans, implicated)]

    @staticmethod
    def _key(diagnosis: Diagnosis) -> tuple:
        primary = int(diagnosis.batch.primary_index[diagnosis.index])
        return (primary, *diagnosis.batch.recommended_bounds[diagnosis.index, primary].tolist())

    def sampler(self, diagnosis: Diagnosis):
        """The correction sampler of a diagnosis. It depends only on the primary cause and its recommended
        cell, so samplers are cached by that key."""
        key = self._key(diagnosis)
        if key not in self._corrections:
            result = diagnosis.result
            try:
                self._corrections[key] = CausalSamplingCorrection(result, self.planning)
            except CircuitError:  # no successful plan at the recommended value: the circuit's conditional
                self._corrections[key] = CausalSamplingCorrection(result, self.circuit)
        return self._corrections[key]

    def curves(self, points: int = 101) -> dict[str, tuple[Tensor, Tensor, list[str] | None]]:
        """Population-level pi_i(v) = P(z >= tau | do(cause_i = v)) on a grid over each cause's support:
        ``{cause: (values [V], probabilities [V], value names or None)}``."""
        out = {}
        for k in [self.columns[i] for i in self.diagnosed]:
            variable = self.circuit.variables[k]
            names = list(variable.values) if isinstance(variable, Symbolic) else None
            if names is not None:
                values = torch.arange(len(names), dtype=torch.float64)
            else:
                low, high = support_range(self.circuit.table, k)
                values = torch.linspace(low, high, points, dtype=torch.float64)[:-1]
            probability = self.causal.interventional_probability(self.effect_event, do={variable: values})
            out[variable.name] = (values, probability, names)
        return out


def _mean_over_cell(diagnosis: Diagnosis, low: float, high: float) -> float:
    """The mean of the primary cause's pi (given the rest of the plan) over ``[low, high)`` under a uniform
    draw, exactly from its step function (undefined pi counts as failure; for a symbolic cause, ``low = high``,
    pi at that value)."""
    result = diagnosis.result
    profile = result.profile[result.primary_cause.name]
    if high <= low:
        return float(profile.at(int(low))[0].nan_to_num(0.0))
    edges, pi = profile.edges, profile.values[0].nan_to_num(0.0)
    overlap = (edges[1:].clamp(max=high) - edges[:-1].clamp(min=low)).clamp_min(0.0)
    return float((pi * overlap).sum() / (high - low))
