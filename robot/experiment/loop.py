"""The hypothesize-test-debug loop: sample a plan, test it, and on rejection retry, as the run's method
(``robot.experiment.methods``) says: from the next unconstrained candidate, or once from the causal
correction of the rejection's diagnosis; at most ``max_attempts`` times per iteration.

The loop runs a chunk of iterations in lockstep (attempt 1 of every iteration as one batch, attempt 2 of
those still failing, ...), so that the judge and the diagnosis are called on batches; ``run_chunks`` runs the
same chunk of several runs (every method of a seed) in lockstep too, one judge call per attempt. Its random
numbers are common to all methods: attempt ``k`` of every iteration draws its unconstrained candidate from
one generator keyed by (seed, chunk, k) over the whole chunk, so every method sees the same candidate
whenever it draws one unconstrained (in particular the same first candidate), and a correction draws from
a generator keyed by (seed, iteration, k). The difference between the methods is then the recovery alone.

Time is measured with one clock (``time.perf_counter``) for all methods: each attempt is charged its share
of the batched judge call, of the planner's sampling, and (for a method that acts on diagnoses) of the
diagnosis of the rejection before it and of its correction. A run with a ``learner`` (an adaptive method's
planner) lets it learn from every batch of verdicts before its next draw; the learning time is charged to
the attempts it learned from (``learn_time_s``).

A run's ``prepare`` (the protocol's plan fixes, ``robot.experiment.protocol``) turns every drawn plan into
the plan that is tested; the tested plan is what is diagnosed, learned from and stored.

Which rejections a method acts on (``correct_after``, ``CORRECT_AFTER``): ``"drawn"``, the paper's loop,
tells the method whether the rejected attempt was drawn from a correction, and the correcting methods act
only on those they drew themselves, so that a correction is one-shot; ``"any"`` treats every rejection as
that of a drawn attempt, so that a corrected attempt's rejection is acted on (diagnosed and corrected, or
its vouched part kept) like any other. Its verdict vouches for its passing stages as much as a drawn
attempt's does.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch
from torch import Tensor

from robot.experiment.methods import Diagnoser, Diagnosis, Method
from robot.experiment.verdicts import Judge, Verdicts, safe_test, vouched_columns

CORRECT_AFTER = ("drawn", "any")  # which rejections a method is told are of attempts it drew (see above)


class Planner(Protocol):
    def sample(self, n: int, generator: torch.Generator) -> Tensor:
        """``[n, D]`` plans (planner coordinates) from the planning distribution."""


class Learner(Protocol):
    def observe_verdicts(self, plans: Tensor, verdicts: Verdicts, drawn: Tensor) -> None:
        """Learn from tested plans ``[B, D]`` (planner coordinates) and their verdicts; ``drawn [B]`` (bool)
        marks the plans the planner drew itself (not drawn from a correction)."""


@dataclass
class Attempt:
    """One executed attempt of one iteration (plan in world coordinates)."""

    iteration: int
    attempt: int
    plan: Tensor  # [D]
    passed: bool
    stage: str | None
    z: float
    end_xy: tuple[float, float]
    time_s: float
    prep_time_s: float
    corrected: bool
    out_of_support: bool
    reason: str
    diagnosis: dict[str, Any] | None = None
    learn_time_s: float = 0.0


@dataclass
class LoopSpec:
    """What a run needs: the method (a registered :class:`Method`), its seed and the parts it calls. Plans
    are drawn in planner coordinates, turned into the tested plans by ``prepare`` (planner coordinates too)
    and judged after ``to_world``; a ``learner`` learns from every batch of verdicts."""

    method: Method
    seed: int
    planner: Planner
    judge: Judge
    diagnoser: Diagnoser | None
    to_world: Callable[[Tensor], Tensor] = field(default=lambda plans: plans)
    max_attempts: int = 10
    chunk_size: int = 256
    prepare: Callable[[Tensor], Tensor] = field(default=lambda plans: plans)
    learner: Learner | None = None
    correct_after: str = "drawn"

    def __post_init__(self) -> None:
        if self.method.diagnoses and self.diagnoser is None:
            raise ValueError(f"the {self.method.name} method needs a diagnoser")
        if self.correct_after not in CORRECT_AFTER:
            raise ValueError(f"correct_after must be one of {CORRECT_AFTER}, got {self.correct_after!r}")
        if self.max_attempts < 1 or self.chunk_size < 1:
            raise ValueError(
                f"max_attempts ({self.max_attempts}) and chunk_size ({self.chunk_size}) must be >= 1"
            )


def generator(*key: int) -> torch.Generator:
    """A torch generator seeded from an integer key, well mixed (numpy SeedSequence)."""
    state = np.random.SeedSequence([int(k) for k in key]).generate_state(2, dtype=np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


def charge(wall: float, weights: Tensor) -> Tensor:
    """``[B]`` shares of ``wall`` seconds in proportion to ``weights`` (equal shares where they sum to 0)."""
    weights = torch.nan_to_num(weights.to(torch.float64).clamp_min(0.0))
    total = float(weights.sum())
    return weights * (wall / total) if total > 0 else torch.full_like(weights, wall / max(len(weights), 1))


def safe_diagnose(diagnoser: Diagnoser, plans: Tensor, implicated: Tensor | None = None
                  ) -> tuple[list[Diagnosis | None], float]:
    """``(diagnoses, wall seconds)`` of rejected ``plans [B, D]`` (``implicated [B, D]``: what their verdicts
    implicate, or None); a plan whose diagnosis raises gets None (no correction)."""
    start = time.perf_counter()
    try:
        diagnoses: list[Diagnosis | None] = list(diagnoser.diagnose(plans, implicated))
        if len(diagnoses) != len(plans):
            raise ValueError(f"diagnoser returned {len(diagnoses)} results for {len(plans)} plans")
    except Exception:  # noqa: BLE001
        diagnoses = [_diagnose_one(diagnoser, plans[b], None if implicated is None else implicated[b])
                     for b in range(len(plans))]
    return diagnoses, time.perf_counter() - start


def _diagnose_one(diagnoser: Diagnoser, plan: Tensor, implicated: Tensor | None) -> Diagnosis | None:
    try:
        return diagnoser.diagnose(plan[None], None if implicated is None else implicated[None])[0]
    except Exception:  # noqa: BLE001
        return None


def run_chunk(spec: LoopSpec, chunk: int, iterations: Sequence[int]) -> list[Attempt]:
    """Run ``iterations`` (global indices of chunk ``chunk``, at most ``chunk_size``) to a pass or the cap."""
    return run_chunks([(spec, iterations)], chunk)[0]


def run_chunks(runs: Sequence[tuple[LoopSpec, Sequence[int]]], chunk: int) -> list[list[Attempt]]:
    """Chunk ``chunk`` of several runs in lockstep: attempt k of every run is one call of their common judge,
    so all methods of a seed share each batch (and its per-plan cost).

    Args:
        runs: (spec, iterations) per run; the specs share one judge, attempt cap and chunk size, and the
            iterations (global indices) of each lie in chunk ``chunk``.
        chunk: the chunk's index (keys the common random numbers).

    Returns:
        Each run's attempts; the same as running the runs one by one, times aside.

    Raises:
        ValueError: the specs differ in judge, cap or chunk size, or iterations lie outside the chunk.
    """
    specs = [spec for spec, _ in runs]
    if len({id(spec.judge) for spec in specs}) > 1 or len({(s.max_attempts, s.chunk_size) for s in specs}) > 1:
        raise ValueError("runs in lockstep need one judge, attempt cap and chunk size")
    states = [_ChunkRun(spec, chunk, iterations) for spec, iterations in runs]
    for k in range(1, specs[0].max_attempts + 1):
        live = [(state, drawn) for state in states if (drawn := state.draw(k)) is not None]
        if not live:
            break
        verdicts, wall = safe_test(specs[0].judge, torch.cat([state.spec.to_world(d.plans) for state, d in live]))
        shares = charge(wall, verdicts.time_s)
        start = 0
        for state, drawn in live:
            stop = start + len(drawn.rows)
            state.settle(k, drawn, verdicts.rows(start, stop), shares[start:stop])
            state.learn(drawn, verdicts.rows(start, stop))
            start = stop
    return [state.attempts for state in states]


@dataclass
class _Drawn:
    """Attempt k's candidates of one run: its active ``rows``, plans ``[R, D]`` (planner coordinates), prep
    seconds ``[R]`` and corrected ``[R]`` bool."""

    rows: list[int]
    plans: Tensor
    prep: Tensor
    corrected: Tensor


class _ChunkRun:
    """One run's state over the attempts of a chunk: iterations still failing, pending corrections, the
    diagnosis time carried to the next attempt, and the attempts so far."""

    def __init__(self, spec: LoopSpec, chunk: int, iterations: Sequence[int]):
        n = len(iterations)
        if not 0 < n <= spec.chunk_size:
            raise ValueError(f"chunk {chunk} has {n} iterations; expected 1..{spec.chunk_size}")
        self.positions = [int(i) - chunk * spec.chunk_size for i in iterations]
        if not all(0 <= p < spec.chunk_size for p in self.positions):
            raise ValueError(
                f"iterations {list(iterations)} do not all belong to chunk {chunk} (chunk size {spec.chunk_size})"
            )
        self.spec, self.chunk, self.iterations = spec, chunk, list(iterations)
        self.active = torch.ones(n, dtype=torch.bool)
        self.pending: dict[int, Diagnosis] = {}  # row -> diagnosis whose correction the next attempt uses
        self.kept: dict[int, tuple[Tensor, list[int]]] = {}  # row -> (rejected plan, vouched columns) to keep
        self.carried = torch.zeros(n, dtype=torch.float64)  # diagnosis time charged to the next attempt
        self.attempts: list[Attempt] = []

    def draw(self, k: int) -> _Drawn | None:
        """Attempt ``k``'s plans for the rows still failing (None: none is): the common unconstrained
        candidates (row ``positions`` of the chunk's sample), or the correction where one is pending, or the
        candidate with the rejected plan's vouched columns where the method keeps them."""
        rows = self.active.nonzero().flatten().tolist()
        if not rows:
            return None
        spec = self.spec
        start = time.perf_counter()
        fresh = spec.planner.sample(spec.chunk_size, generator(spec.seed, self.chunk, k))
        per_row = (time.perf_counter() - start) / spec.chunk_size
        plans = fresh[[self.positions[row] for row in rows]].clone()
        prep = torch.full((len(rows),), per_row, dtype=torch.float64) + self.carried[rows]
        self.carried.zero_()
        corrected = torch.zeros(len(rows), dtype=torch.bool)
        for j, row in enumerate(rows):
            kept = self.kept.pop(row, None)
            if kept is not None:
                rejected, vouched = kept
                plans[j, vouched], corrected[j] = rejected[vouched], True
            diagnosis = self.pending.pop(row, None)
            if diagnosis is None:
                continue
            start = time.perf_counter()
            try:
                plan = spec.diagnoser.correct(diagnosis, generator(spec.seed, self.iterations[row], k, 1))
            except Exception:  # noqa: BLE001 - no correction to offer: the common unconstrained candidate
                plan = None
            if plan is not None:  # None: the diagnoser declined the correction
                plans[j], corrected[j] = plan, True
            prep[j] += time.perf_counter() - start
        start = time.perf_counter()
        plans = spec.prepare(plans)
        prep += (time.perf_counter() - start) / len(rows)
        return _Drawn(rows, plans, prep, corrected)

    def settle(self, k: int, drawn: _Drawn, verdicts: Verdicts, tested: Tensor) -> None:
        """Record attempt ``k`` from its ``verdicts`` and judge seconds ``tested`` [R]; diagnose the
        rejections and, where the method acts on a diagnosis, queue the correction it chooses."""
        spec = self.spec
        rejected = (~verdicts.passed).nonzero().flatten().tolist()
        diagnoses: list[Diagnosis | None] = [None] * len(drawn.rows)
        diagnosis_share = 0.0
        if rejected and spec.diagnoser is not None:
            implicated = None if verdicts.implicated is None else verdicts.implicated[rejected]
            found, diagnosis_wall = safe_diagnose(spec.diagnoser, drawn.plans[rejected], implicated)
            diagnosis_share = diagnosis_wall / len(rejected)
            for j, found_j in zip(rejected, found, strict=True):
                diagnoses[j] = found_j
        world = spec.to_world(drawn.plans)
        for j, row in enumerate(drawn.rows):
            diagnosis = diagnoses[j]
            retried = not verdicts.passed[j] and k < spec.max_attempts
            corrected = bool(drawn.corrected[j]) and spec.correct_after == "drawn"  # as the method is told
            uses = retried and spec.method.acts_on(corrected)
            if retried and verdicts.implicated is not None and spec.method.keeps_vouched(corrected):
                vouched = vouched_columns(verdicts.implicated[j])
                if vouched is not None:
                    self.kept[row] = (drawn.plans[j].clone(), vouched)
            if uses:
                self.carried[row] = diagnosis_share
                correction = spec.method.correction(diagnosis)
                if correction is not None:
                    self.pending[row] = correction
            self.attempts.append(
                Attempt(
                    iteration=int(self.iterations[row]),
                    attempt=k,
                    plan=world[j],
                    time_s=float(tested[j]),
                    prep_time_s=float(drawn.prep[j]),
                    corrected=bool(drawn.corrected[j]),
                    out_of_support=bool(diagnosis is not None and diagnosis.out_of_support),
                    diagnosis=diagnosis.to_dict() if uses and diagnosis is not None else None,
                    **verdicts.outcome(j),
                )
            )
        self.active[[row for j, row in enumerate(drawn.rows) if verdicts.passed[j]]] = False

    def learn(self, drawn: _Drawn, verdicts: Verdicts) -> None:
        """Let the run's learner learn from attempt ``drawn``'s verdicts; its time is shared by those
        attempts (the last ``len(drawn.rows)`` recorded)."""
        if self.spec.learner is None:
            return
        start = time.perf_counter()
        self.spec.learner.observe_verdicts(drawn.plans, verdicts, ~drawn.corrected)
        share = (time.perf_counter() - start) / len(drawn.rows)
        for attempt in self.attempts[-len(drawn.rows):]:
            attempt.learn_time_s = share
