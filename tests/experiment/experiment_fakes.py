"""Small fakes of the judge, planner and diagnoser with a known feasible region, for the loop and pipeline
tests. Planner frame = open world; the "apartment" is the open world shifted by SHIFT.

A plan passes iff counter_x > 1.35 and table_y < 0.1 (in planner coordinates); the diagnoser names the
violated cause (table_y first), calls plans with counter_y > 0.35 out of support, and its correction draws
the primary cause uniformly inside its feasible interval, keeping the rest of the plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from robot.experiment.pipeline import Components, uniform_plans
from robot.experiment.verdicts import Verdicts

SHIFT = torch.tensor([0.0, 2.5, 0.9, 4.0, 0.0], dtype=torch.float64)
FEASIBLE = {0: (1.35, 1.8), 3: (-0.4, 0.1)}  # cause column -> feasible interval


def feasible(plans: torch.Tensor) -> torch.Tensor:
    return (plans[:, 0] > FEASIBLE[0][0]) & (plans[:, 3] < FEASIBLE[3][1])


class FakeJudge:
    """Feasibility rule above; ``explode``: a plan whose counter_y exceeds it raises (batch or alone)."""

    def __init__(self, world: str = "apartment", explode: float | None = None):
        self.shift = SHIFT if world == "apartment" else torch.zeros(5, dtype=torch.float64)
        self.explode = explode
        self.calls = 0
        self.tested = 0

    def test(self, plans: torch.Tensor) -> Verdicts:
        self.calls += 1
        local = plans - self.shift
        if self.explode is not None and bool((local[:, 1] > self.explode).any()):
            raise RuntimeError("IK solver crashed")
        self.tested += len(plans)
        passed = feasible(local)
        n = len(plans)
        stage = [
            None if p else ("grasp" if local[j, 0] <= FEASIBLE[0][0] else "path")
            for j, p in enumerate(passed.tolist())
        ]
        z = torch.where(passed, 0.9, 0.1).to(torch.float64)
        return Verdicts(
            passed,
            stage,
            z,
            torch.full((n, 2), math.nan, dtype=torch.float64),
            torch.ones(n, dtype=torch.float64),
            ["passed" if p else "infeasible" for p in passed.tolist()],
        )


class FakePlanner:
    def __init__(self):
        self.calls = 0

    def sample(self, n: int, generator: torch.Generator) -> torch.Tensor:
        self.calls += 1
        return uniform_plans(n, generator)


@dataclass
class FakeDiagnosis:
    plan: torch.Tensor
    primary: int
    out_of_support: bool

    def to_dict(self) -> dict:
        return {
            "primary_cause": self.primary,
            "plan": self.plan.tolist(),
            "out_of_support": self.out_of_support,
        }


@dataclass
class FakeCertificate:
    passed: bool = True

    def to_dict(self) -> dict:
        return {"passed": self.passed, "violations": [] if self.passed else ["root"]}

    def __str__(self) -> str:
        return "violation at SumUnit root: children overlap on counter_x" if not self.passed else "passed"


@dataclass
class FakeDiagnoser:
    certificate: FakeCertificate = field(default_factory=FakeCertificate)
    diagnosed: int = 0
    corrected_from: list = field(default_factory=list)
    predicted_fresh_success: float = 0.25  # what the fake model predicts for a fresh sample

    def predicted_success(self, plans: torch.Tensor, implicated: torch.Tensor | None = None) -> list[float]:
        """The fake model's prediction for each rejected plan's correction: 1 where it would fix table_y."""
        return [1.0 if d.primary == 3 else 0.5 for d in self.diagnose(plans)]

    def verify(self) -> FakeCertificate:
        return self.certificate

    def diagnose(self, plans: torch.Tensor, implicated: torch.Tensor | None = None) -> list[FakeDiagnosis]:
        self.diagnosed += len(plans)
        return [
            FakeDiagnosis(p.clone(), 3 if p[3] >= FEASIBLE[3][1] else 0, bool(p[1] > 0.35)) for p in plans
        ]

    def correct(self, diagnosis: FakeDiagnosis, generator: torch.Generator) -> torch.Tensor:
        assert not diagnosis.out_of_support
        self.corrected_from.append(diagnosis)
        low, high = FEASIBLE[diagnosis.primary]
        plan = diagnosis.plan.clone()
        plan[diagnosis.primary] = low + (high - low) * torch.rand(
            (), generator=generator, dtype=torch.float64
        )
        return plan

    def curves(self) -> dict:
        values = torch.linspace(1.2, 1.8, 7, dtype=torch.float64)
        return {
            "counter_x": (values, (values > 1.35).to(torch.float64), None),
            "arm": (torch.tensor([0.0, 1.0]), torch.tensor([0.5, 0.5]), ["left", "right"]),
        }


class FakeLearner:
    """A learning planner that learns the fake's table_y rule: once it has seen a rejected plan with
    table_y >= 0.1, it draws table_y below 0.1 (uniform in [-0.4, 0.1)). It counts what it observed and how
    often it refitted, and rebuilds both from a replay."""

    def __init__(self, circuit, training, build, refit):
        self.planner, self.diagnoser = build(circuit)
        self.refit_with, self.training = refit, training
        self.observed, self.refits, self.learned = 0, 0, False
        self.weight = 1.0  # the prior weight of its last update (it has no prior to weigh)

    def observe_verdicts(self, plans: torch.Tensor, verdicts: Verdicts, drawn: torch.Tensor) -> None:
        self.observed += len(plans)
        self.learned |= bool(((plans[:, 3] >= FEASIBLE[3][1]) & ~verdicts.passed).any())

    def refit(self) -> None:
        self.refits += 1
        self.refit_with(self.training[:0])

    def replay(self, chunks, refit_at, drawn) -> None:
        for rows, refit in zip(chunks, refit_at, strict=True):
            if refit:
                self.refit()
            self.observed += len(rows)
            self.learned |= bool(((rows[:, 3] >= FEASIBLE[3][1]) & (rows[:, 5] < 0.5)).any())

    def sample(self, n: int, generator: torch.Generator) -> torch.Tensor:
        plans = self.planner.sample(n, generator)
        if self.learned:
            plans[:, 3] = -0.4 + 0.5 * torch.rand(n, generator=generator, dtype=torch.float64)
        return plans

    def diagnose(self, plans, implicated=None):
        return self.diagnoser.diagnose(plans, implicated)

    def correct(self, diagnosis, generator):
        return self.diagnoser.correct(diagnosis, generator)

    def verify(self):
        return self.diagnoser.verify()


def shifted(plans: torch.Tensor) -> torch.Tensor:
    """Planner (open-world) plans in the fake apartment."""
    return plans + SHIFT


def unshifted(plans: torch.Tensor) -> torch.Tensor:
    """Fake-apartment plans in the planner's frame."""
    return plans - SHIFT


def fake_components(certificate_passes: bool = True, explode: float | None = None) -> Components:
    return Components(
        judge=lambda world, tau: FakeJudge(world, explode),
        fit=lambda data, name, gen, recorded=None, targets=None: ("circuit", name, len(data) + len(
            [] if recorded is None else recorded)),
        planner=lambda circuit, tau: FakePlanner(),
        diagnoser=lambda circuit, tau: FakeDiagnoser(FakeCertificate(certificate_passes)),
        transfer=lambda source, target: shifted if target == "apartment" else unshifted,
        learner=FakeLearner,
    )
