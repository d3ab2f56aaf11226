"""The learned planner: a JPT over the plan parameters (the causes) and the delivered height (the effect),
its planning distribution p(C | Y >= tau), and the causal diagnosis / correction built on it.

Variables, in column order: ``counter_x, counter_y, table_x, table_y`` (m, planner = open-world frame),
``arm`` (symbolic left / right), ``z`` (the effect). The effect of an attempt is the object's final height
where the plan ran to its end (it passed, or failed only at a stage judged on the delivered object,
``Stage.judges_outcome``: ``placed_height``), and 0 where it stopped at a geometric stage (the object was not
delivered), so that ``z >= tau`` holds exactly for passing plans.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch import Tensor

from robot.tester.stages import STAGES
from torch_causal_pc import CausalCircuit, CausalSamplingCorrection, CircuitError, Continuous, Symbolic, fit_jpt
from torch_causal_pc.causal.correction import support_range

CAUSES = ("counter_x", "counter_y", "table_x", "table_y", "arm")
EFFECT = "z"
APPROACH = CAUSES[:4]


def plan_variables() -> tuple:
    """The JPT's variables: four continuous approach coordinates, the symbolic arm, the effect z."""
    return (*(Continuous(name) for name in APPROACH), Symbolic("arm", ["left", "right"]), Continuous(EFFECT))


def training_data(episodes: pd.DataFrame) -> Tensor:
    """``[N, 6]`` float64 rows (:func:`plan_variables` order) from open-world episode rows."""
    plans = torch.tensor(
        np.stack(
            [
                episodes["pick_approach_x"],
                episodes["pick_approach_y"],
                episodes["place_approach_x"],
                episodes["place_approach_y"],
                (episodes["pick_arm"] == "RIGHT").astype(float),
            ],
            axis=1,
        ),
        dtype=torch.float64,
    )
    outcome_stages = [stage.name for stage in STAGES if stage.judges_outcome]
    completed = (
        episodes["first_failing_stage"].isna().to_numpy()
        | episodes["first_failing_stage"].isin(outcome_stages).to_numpy()
    )
    z = pd.to_numeric(episodes["milk_end_z"], errors="coerce").fillna(0.0).to_numpy()
    effect = torch.tensor(np.where(completed, z, 0.0), dtype=torch.float64)
    return torch.cat([plans, effect[:, None]], dim=1)


@dataclass(frozen=True)
class JptSetting:
    """How one JPT is fitted: leaf precision, minimum leaf size, Gaussian noise (m) on the approach
    coordinates of the training data."""

    precision: float
    min_samples_leaf: int
    noise: float = 0.0


JPT_SETTINGS = {"high": JptSetting(0.005, 25, 0.0), "degraded": JptSetting(0.15, 600, 0.18)}


def fit_planner_jpt(data: Tensor, setting: JptSetting, generator: torch.Generator):
    """A JPT over :func:`plan_variables` that splits on the causes only (so it is marginal-deterministic on
    them); ``setting.noise`` is added to the approach coordinates first."""
    data = data.clone()
    if setting.noise > 0:
        data[:, :4] += setting.noise * torch.randn(len(data), 4, generator=generator, dtype=torch.float64)
    return fit_jpt(
        data,
        plan_variables(),
        features=list(CAUSES),
        min_samples_leaf=setting.min_samples_leaf,
        precision=setting.precision,
    )


class JptPlanner:
    """Samples plans ``[n, 5]`` from p(C | z >= tau) of a circuit over :func:`plan_variables`."""

    def __init__(self, circuit, tau: float):
        names = [v.name for v in circuit.variables]
        self.columns = [names.index(name) for name in CAUSES]
        effect = circuit.variables[names.index(EFFECT)]
        self.distribution, probability = circuit.conditional({effect: (tau, float("inf"))})
        self.success_probability = float(probability)

    def sample(self, n: int, generator: torch.Generator) -> Tensor:
        return self.distribution.sample(n, generator=generator)[:, self.columns]


class Diagnosis:
    """Plan ``index`` of a batched :class:`FailureDiagnosisResult`, as the loop sees it (sliced lazily)."""

    def __init__(self, batch, index: int):
        self.batch, self.index = batch, index
        self.out_of_support = bool(batch.out_of_support_mask[index])

    @property
    def result(self):
        """The single-plan diagnosis."""
        return self.batch[self.index]

    def to_dict(self) -> dict[str, Any]:
        return self.batch.plan_dict(self.index, include_profiles=False)


class CausalDiagnoser:
    """Failure diagnosis of rejected plans on a JPT, and the one-shot causal sampling correction.

    The correction draws the primary cause around the recommended cell and the other causes from the
    planning distribution p(C | z >= tau) given that value, so that the planner's learned correlations
    among successful plans survive; where that conditional has no mass it falls back to the circuit's.
    ``rule`` and ``typicality`` choose the primary cause (see ``torch_causal_pc.causal.diagnosis``)."""

    def __init__(self, circuit, tau: float, rule: str = "paper", typicality: str = "density"):
        self.circuit = circuit
        self.rule, self.typicality = rule, typicality
        names = [v.name for v in circuit.variables]
        self.columns = [names.index(name) for name in CAUSES]
        effect = circuit.variables[names.index(EFFECT)]
        self.effect_event = {effect: (tau, float("inf"))}
        self.causal = CausalCircuit(circuit, list(CAUSES), effect, effect_event=self.effect_event)
        self.planning, _ = circuit.conditional(self.effect_event)
        self._corrections: dict[tuple, Any] = {}

    def verify(self):
        return self.causal.verify()

    def diagnose(self, plans: Tensor) -> list[Diagnosis]:
        batch = self.causal.diagnose(plans, rule=self.rule, typicality=self.typicality)
        return [Diagnosis(batch, k) for k in range(len(plans))]

    def correct(self, diagnosis: Diagnosis, generator: torch.Generator) -> Tensor:
        return self.sampler(diagnosis).sample(1, generator=generator)[0, self.columns]

    def sampler(self, diagnosis: Diagnosis):
        """The correction sampler of a diagnosis. It depends only on the primary cause and its recommended
        cell, so samplers are cached by that key."""
        primary = int(diagnosis.batch.primary_index[diagnosis.index])
        key = (primary, *diagnosis.batch.recommended_bounds[diagnosis.index, primary].tolist())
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
        for k in self.columns:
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
