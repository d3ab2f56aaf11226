"""The hypothesize-test-debug loop: sample a plan, test it, and on rejection retry (baseline) or diagnose
and retry from a one-shot causal correction (causal), at most ``max_attempts`` times per iteration.

The loop runs a chunk of iterations in lockstep (attempt 1 of every iteration as one batch, attempt 2 of
those still failing, ...), so that the tester and the diagnosis are called on batches; ``run_chunks`` runs
the same chunk of several runs (both methods of a seed) in lockstep too, one tester call per attempt. Its random numbers
are common to both methods: attempt ``k`` of every iteration draws its unconstrained candidate from one
generator keyed by (seed, chunk, k) over the whole chunk, so baseline and causal see the same candidate
whenever both draw one unconstrained (in particular the same first candidate), and a correction draws from
a generator keyed by (seed, iteration, k). The difference between the methods is then the recovery alone.

Time is measured with one clock (``time.perf_counter``) for both methods: each attempt is charged its
share of the batched tester call, of the planner's sampling, and (causal only) of the diagnosis of the
rejection before it and of its correction.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch
from torch import Tensor

METHODS = ("baseline", "causal")
TESTER_ERROR = "tester_error"


@dataclass
class Verdicts:
    """The tester's answer for a batch of B plans. ``z`` / ``end_xy``: NaN where unknown."""

    passed: Tensor  # [B] bool
    stage: list[str | None]  # first failing stage, None where passed
    z: Tensor  # [B] float64 final height of the object
    end_xy: Tensor  # [B, 2] float64 final xy of the object
    time_s: Tensor  # [B] float64 tester's time per plan (relative weights of the batch time)
    reason: list[str]

    def rows(self, start: int, stop: int) -> Verdicts:
        """The verdicts of plans ``start`` .. ``stop - 1``."""
        return Verdicts(
            self.passed[start:stop],
            self.stage[start:stop],
            self.z[start:stop],
            self.end_xy[start:stop],
            self.time_s[start:stop],
            self.reason[start:stop],
        )

    def outcome(self, j: int) -> dict[str, Any]:
        """Plan ``j``'s verdict as the matching :class:`Attempt` fields."""
        return {
            "passed": bool(self.passed[j]),
            "stage": self.stage[j],
            "z": float(self.z[j]),
            "end_xy": (float(self.end_xy[j, 0]), float(self.end_xy[j, 1])),
            "reason": self.reason[j],
        }


class PlanTester(Protocol):
    def test(self, plans: Tensor) -> Verdicts:
        """Verdicts for plans ``[B, D]`` in world coordinates."""


class Planner(Protocol):
    def sample(self, n: int, generator: torch.Generator) -> Tensor:
        """``[n, D]`` plans (planner coordinates) from the planning distribution."""


class Diagnosis(Protocol):
    out_of_support: bool

    def to_dict(self) -> dict[str, Any]: ...


class Diagnoser(Protocol):
    def diagnose(self, plans: Tensor) -> list[Diagnosis]:
        """One diagnosis per rejected plan ``[B, D]`` (planner coordinates)."""

    def correct(self, diagnosis: Diagnosis, generator: torch.Generator) -> Tensor:
        """``[D]`` one plan from the one-shot correction of ``diagnosis``."""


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


@dataclass
class LoopSpec:
    """What a run needs: the method, its seed and the parts it calls."""

    method: str
    seed: int
    planner: Planner
    tester: PlanTester
    diagnoser: Diagnoser | None
    to_world: Callable[[Tensor], Tensor] = field(default=lambda plans: plans)
    max_attempts: int = 10
    chunk_size: int = 256

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method {self.method!r} is not one of {METHODS}")
        if self.method == "causal" and self.diagnoser is None:
            raise ValueError("the causal method needs a diagnoser")
        if self.max_attempts < 1 or self.chunk_size < 1:
            raise ValueError(
                f"max_attempts ({self.max_attempts}) and chunk_size ({self.chunk_size}) must be >= 1"
            )


def generator(*key: int) -> torch.Generator:
    """A torch generator seeded from an integer key, well mixed (numpy SeedSequence)."""
    state = np.random.SeedSequence([int(k) for k in key]).generate_state(2, dtype=np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


def safe_test(tester: PlanTester, plans: Tensor) -> tuple[Verdicts, float]:
    """``(verdicts, wall seconds)``. A tester exception fails the plans it concerns (found by retesting one
    by one) with stage ``tester_error`` and the exception as reason; it never propagates."""
    start = time.perf_counter()
    try:
        verdicts = tester.test(plans)
        _check_length(verdicts, len(plans))
    except Exception:  # noqa: BLE001 - any tester fault becomes a failed attempt
        verdicts = _concat([_test_one(tester, plan) for plan in plans])
    return verdicts, time.perf_counter() - start


def _test_one(tester: PlanTester, plan: Tensor) -> Verdicts:
    try:
        verdicts = tester.test(plan[None])
        _check_length(verdicts, 1)
        return verdicts
    except Exception as error:  # noqa: BLE001
        nan = torch.tensor([float("nan")], dtype=torch.float64)
        return Verdicts(
            torch.tensor([False]),
            [TESTER_ERROR],
            nan,
            nan.repeat(1, 2),
            torch.zeros(1, dtype=torch.float64),
            [f"{type(error).__name__}: {error}"],
        )


def _check_length(verdicts: Verdicts, n: int) -> None:
    sizes = {
        len(verdicts.passed),
        len(verdicts.stage),
        len(verdicts.z),
        len(verdicts.end_xy),
        len(verdicts.time_s),
        len(verdicts.reason),
    }
    if sizes != {n}:
        raise ValueError(f"tester returned verdicts of sizes {sorted(sizes)} for {n} plans")


def _concat(parts: Sequence[Verdicts]) -> Verdicts:
    return Verdicts(
        torch.cat([p.passed for p in parts]),
        [s for p in parts for s in p.stage],
        torch.cat([p.z for p in parts]),
        torch.cat([p.end_xy for p in parts]),
        torch.cat([p.time_s for p in parts]),
        [r for p in parts for r in p.reason],
    )


def charge(wall: float, weights: Tensor) -> Tensor:
    """``[B]`` shares of ``wall`` seconds in proportion to ``weights`` (equal shares where they sum to 0)."""
    weights = torch.nan_to_num(weights.to(torch.float64).clamp_min(0.0))
    total = float(weights.sum())
    return weights * (wall / total) if total > 0 else torch.full_like(weights, wall / max(len(weights), 1))


def safe_diagnose(diagnoser: Diagnoser, plans: Tensor) -> tuple[list[Diagnosis | None], float]:
    """``(diagnoses, wall seconds)``; a plan whose diagnosis raises gets None (no correction)."""
    start = time.perf_counter()
    try:
        diagnoses: list[Diagnosis | None] = list(diagnoser.diagnose(plans))
        if len(diagnoses) != len(plans):
            raise ValueError(f"diagnoser returned {len(diagnoses)} results for {len(plans)} plans")
    except Exception:  # noqa: BLE001
        diagnoses = [_diagnose_one(diagnoser, plan) for plan in plans]
    return diagnoses, time.perf_counter() - start


def _diagnose_one(diagnoser: Diagnoser, plan: Tensor) -> Diagnosis | None:
    try:
        return diagnoser.diagnose(plan[None])[0]
    except Exception:  # noqa: BLE001
        return None


def run_chunk(spec: LoopSpec, chunk: int, iterations: Sequence[int]) -> list[Attempt]:
    """Run ``iterations`` (global indices of chunk ``chunk``, at most ``chunk_size``) to a pass or the cap."""
    return run_chunks([(spec, iterations)], chunk)[0]


def run_chunks(runs: Sequence[tuple[LoopSpec, Sequence[int]]], chunk: int) -> list[list[Attempt]]:
    """Chunk ``chunk`` of several runs (each a spec and its iterations) in lockstep: attempt k of every run
    is one call of their common tester, so both methods of a seed share each batch (and its per-plan cost).
    Returns each run's attempts; the same as running them one by one, times aside."""
    specs = [spec for spec, _ in runs]
    if len({id(spec.tester) for spec in specs}) > 1 or len({(s.max_attempts, s.chunk_size) for s in specs}) > 1:
        raise ValueError("runs in lockstep need one tester, attempt cap and chunk size")
    states = [_ChunkRun(spec, chunk, iterations) for spec, iterations in runs]
    for k in range(1, specs[0].max_attempts + 1):
        live = [(state, drawn) for state in states if (drawn := state.draw(k)) is not None]
        if not live:
            break
        verdicts, wall = safe_test(specs[0].tester, torch.cat([state.spec.to_world(d.plans) for state, d in live]))
        shares = charge(wall, verdicts.time_s)
        start = 0
        for state, drawn in live:
            stop = start + len(drawn.rows)
            state.settle(k, drawn, verdicts.rows(start, stop), shares[start:stop])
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
        self.carried = torch.zeros(n, dtype=torch.float64)  # diagnosis time charged to the next attempt
        self.attempts: list[Attempt] = []

    def draw(self, k: int) -> _Drawn | None:
        """Attempt ``k``'s plans for the rows still failing (None: none is): the common unconstrained
        candidates (row ``positions`` of the chunk's sample), or the correction where one is pending."""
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
            diagnosis = self.pending.pop(row, None)
            if diagnosis is None:
                continue
            start = time.perf_counter()
            try:
                plans[j] = spec.diagnoser.correct(diagnosis, generator(spec.seed, self.iterations[row], k, 1))
                corrected[j] = True
            except Exception:  # noqa: BLE001 - no correction to offer: the common unconstrained candidate
                pass
            prep[j] += time.perf_counter() - start
        return _Drawn(rows, plans, prep, corrected)

    def settle(self, k: int, drawn: _Drawn, verdicts: Verdicts, tested: Tensor) -> None:
        """Record attempt ``k`` from its ``verdicts`` and tester seconds ``tested`` [R]; diagnose the
        rejections and, for the causal method, queue their corrections."""
        spec = self.spec
        rejected = (~verdicts.passed).nonzero().flatten().tolist()
        diagnoses: list[Diagnosis | None] = [None] * len(drawn.rows)
        diagnosis_share = 0.0
        if rejected and spec.diagnoser is not None:
            found, diagnosis_wall = safe_diagnose(spec.diagnoser, drawn.plans[rejected])
            diagnosis_share = diagnosis_wall / len(rejected)
            for j, found_j in zip(rejected, found, strict=True):
                diagnoses[j] = found_j
        world = spec.to_world(drawn.plans)
        for j, row in enumerate(drawn.rows):
            diagnosis = diagnoses[j]
            uses = (
                spec.method == "causal"
                and not verdicts.passed[j]
                and not drawn.corrected[j]
                and k < spec.max_attempts
            )
            if uses:
                self.carried[row] = diagnosis_share
                if diagnosis is not None and not diagnosis.out_of_support:
                    self.pending[row] = diagnosis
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
