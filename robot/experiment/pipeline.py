"""The paper's experiment end to end: collect in the training world, fit two JPTs, verify them, transfer to
the deployment world, run every registered method with the same seeds, and compute the metrics.

Every attempt is logged in the episode store; the store holds whole chunks only, so ``resume=True``
continues an interrupted run where it stopped (the random numbers are keyed by seed, chunk, iteration and
attempt, so a resumed run gives the same plans as an uninterrupted one).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from contextlib import nullcontext
from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import Tensor
from tqdm import tqdm

from robot.errors import ExperimentError
from robot.experiment.config import DEPLOYMENT_WORLD, RESUME_KEYS, TRAINING_WORLD, ExperimentConfig
from robot.experiment.episodes import ARM_NAMES, PLAN_FIELDS, EpisodeStore
from robot.experiment.loop import Attempt, LoopSpec, charge, generator, run_chunks
from robot.experiment.methods import METHODS
from robot.experiment.metrics import retry_reduction_pct, run_summary, seed_metrics, summarize
from robot.experiment.planner import JPT_SETTINGS, CausalDiagnoser, JptPlanner, fit_planner_jpt, training_data
from robot.experiment.report import write_reports
from robot.experiment.tester_judge import TesterJudge
from robot.experiment.verdicts import Judge, Verdicts, safe_test
from robot.experiment.workers import WorkerPool
from robot.tester.plans import OPEN_PLAN_SPACE, transfer

COLLECT_RUN = "collect"


def uniform_plans(n: int, gen: torch.Generator) -> Tensor:
    """``[n, 5]`` plans uniform in the training world's sampling box (``OPEN_PLAN_SPACE``), arm uniform."""
    return OPEN_PLAN_SPACE.draw(n, gen).to_tensor()


@dataclass
class Components:
    """The parts the pipeline calls (real robot and circuits by default; tests pass fakes).

    ``judge(world, tau)`` the judge of a world (name or path); ``fit(data [N, 6], jpt name, generator)``;
    ``planner(circuit, tau)``; ``diagnoser(circuit, tau)`` with ``verify()``; ``transfer(source, target)``
    the map of plans [B, 5] from world ``source``'s coordinates (the planner's) into ``target``'s;
    ``uniform(n, generator)`` draws the collection plans."""

    judge: Callable[[str, float], Judge]
    fit: Callable[[Tensor, str, torch.Generator], Any]
    planner: Callable[[Any, float], Any]
    diagnoser: Callable[[Any, float], Any]
    transfer: Callable[[str, str], Callable[[Tensor], Tensor]]
    uniform: Callable[[int, torch.Generator], Tensor] = uniform_plans


def attempt_row(run: str, world: str, method: str, jpt: str | None, seed: int, attempt: Attempt) -> dict:
    """The episode-store row of one attempt."""
    plan = attempt.plan.tolist()
    if plan[4] not in (0.0, 1.0):
        raise ExperimentError(
            f"{run} seed {seed} iteration {attempt.iteration}: arm code {plan[4]} is not 0 or 1"
        )
    return {
        "run": run,
        "plan_id": f"{run}/s{seed}/i{attempt.iteration}/a{attempt.attempt}",
        "world": world,
        "method": method,
        "jpt": jpt,
        "seed": seed,
        "iteration": attempt.iteration,
        "attempt": attempt.attempt,
        "pick_arm": ARM_NAMES[int(plan[4])],
        **dict(zip(PLAN_FIELDS, plan[:4], strict=True)),
        "passed": attempt.passed,
        "first_failing_stage": attempt.stage,
        "milk_end_x": attempt.end_xy[0],
        "milk_end_y": attempt.end_xy[1],
        "milk_end_z": attempt.z,
        "time_s": attempt.time_s,
        "prep_time_s": attempt.prep_time_s,
        "corrected": attempt.corrected,
        "out_of_support": attempt.out_of_support,
        "reason": attempt.reason,
        "diagnosis": None if attempt.diagnosis is None else _json(attempt.diagnosis),
    }


def _json(value: Any) -> str:
    return json.dumps(value, default=float)


def _bar(enabled: bool, **kwargs: Any):
    return tqdm(disable=not enabled, dynamic_ncols=True, **kwargs) if enabled else nullcontext(_NoBar())


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def set_postfix_str(self, text: str) -> None:
        pass


def open_store(config: ExperimentConfig) -> EpisodeStore:
    """The run's store; refuses to mix runs: an existing store needs ``resume`` and the same settings."""
    config.out.mkdir(parents=True, exist_ok=True)
    store = EpisodeStore(config.url)
    settings = {key: getattr(config, key) for key in RESUME_KEYS}
    stored = store.get_meta("settings")
    if stored is None:
        if store.count():
            raise ExperimentError(f"{config.url} holds episodes of another run; use a fresh --out")
        store.set_meta("settings", settings)
    elif not config.resume:
        raise ExperimentError(
            f"{config.url} already holds a run; pass --resume to continue it or use a new --out"
        )
    elif stored != settings:
        changed = {k: (stored.get(k), settings[k]) for k in settings if stored.get(k) != settings[k]}
        raise ExperimentError(
            f"cannot resume: settings differ from the stored run (stored, given): {changed}"
        )
    return store


def collect(store: EpisodeStore, config: ExperimentConfig, parts: Components) -> dict[str, float]:
    """Uniform plans in the training world, tested in batches (``config.workers`` at a time), logged, until
    ``config.successes`` passes; the batch that reaches the count is cut after its last needed success (the
    batches tested beyond it are dropped, so the result does not depend on the number of workers).
    Returns the counts."""
    done = store.episodes(COLLECT_RUN)
    successes, batch = int(done["passed"].sum()), (int(done["iteration"].max()) + 1 if len(done) else 0)
    attempts = len(done)
    state = (parts.judge(TRAINING_WORLD, config.tau), parts.uniform, config.data_seed, config.collect_batch)
    with (
        _bar(config.progress, total=config.successes, desc="collect (successes)", initial=successes) as bar,
        WorkerPool(config.workers, state) as pool,
    ):
        while successes < config.successes:
            if attempts >= config.max_collect_attempts:
                raise ExperimentError(
                    f"collection stopped after {attempts} attempts with only {successes} "
                    f"successes (needs {config.successes})"
                )
            for plans, verdicts, wall in pool.map(_collect_batch, [(b,) for b in range(batch, batch + pool.workers)]):
                keep = _cut_at(verdicts.passed, config.successes - successes)
                attempts_batch = _attempts(plans[:keep], verdicts, wall, batch, keep)
                store.add(
                    [
                        attempt_row(COLLECT_RUN, TRAINING_WORLD, "uniform", None, config.data_seed, a)
                        for a in attempts_batch
                    ]
                )
                gained = int(verdicts.passed[:keep].sum())
                successes, attempts, batch = successes + gained, attempts + keep, batch + 1
                bar.update(gained)
                bar.set_postfix_str(f"success rate {successes / attempts:.1%}")
                if successes >= config.successes or attempts >= config.max_collect_attempts:
                    break
    return {"attempts": attempts, "successes": successes, "success_rate": successes / attempts}


def _collect_batch(state: tuple, batch: int) -> tuple[Tensor, Verdicts, float]:
    """Collection batch ``batch``: its uniform plans, their verdicts and the tester's wall seconds."""
    judge, uniform, data_seed, size = state
    plans = uniform(size, generator(data_seed, batch, 0))
    verdicts, wall = safe_test(judge, plans)
    return plans, verdicts, wall


def _cut_at(passed: Tensor, needed: int) -> int:
    """Rows of a batch to keep: all, or up to and including the ``needed``-th pass."""
    cumulative = passed.to(torch.int64).cumsum(0)
    reached = (cumulative >= needed).nonzero()
    return int(reached[0]) + 1 if len(reached) else len(passed)


def _attempts(plans: Tensor, verdicts: Verdicts, wall: float, batch: int, keep: int) -> list[Attempt]:
    seconds = charge(wall, verdicts.time_s)
    return [
        Attempt(
            iteration=batch,
            attempt=j + 1,
            plan=plans[j],
            time_s=float(seconds[j]),
            prep_time_s=0.0,
            corrected=False,
            out_of_support=False,
            **verdicts.outcome(j),
        )
        for j in range(keep)
    ]


def fit_and_certify(store: EpisodeStore, config: ExperimentConfig, parts: Components) -> dict[str, dict]:
    """Fit each configured JPT on the collected episodes and verify it; a failed certificate raises
    :class:`ExperimentError` with the violations. Returns ``{jpt: {circuit, diagnoser, certificate}}``."""
    data = training_data(store.episodes(COLLECT_RUN))
    models = {}
    for index, name in enumerate(config.jpts):
        circuit = parts.fit(data, name, generator(config.data_seed, 1_000 + index))
        diagnoser = parts.diagnoser(circuit, config.tau)
        certificate = diagnoser.verify()
        if not certificate.passed:
            raise ExperimentError(f"the {name} JPT fails the support-determinism certificate:\n{certificate}")
        models[name] = {"circuit": circuit, "diagnoser": diagnoser, "certificate": certificate.to_dict()}
    return models


def _chunks(config: ExperimentConfig, done: set[int]) -> Iterator[tuple[int, list[int]]]:
    for chunk in range(math.ceil(config.iterations / config.chunk_size)):
        start = chunk * config.chunk_size
        todo = [i for i in range(start, min(start + config.chunk_size, config.iterations)) if i not in done]
        if todo:
            yield chunk, todo


def run_experiment(
    store: EpisodeStore, config: ExperimentConfig, parts: Components, models: dict[str, dict]
) -> None:
    """Every registered method x every JPT x every seed in the deployment world, chunk by chunk on
    ``config.workers`` processes, skipping the iterations already stored. A task is one chunk of one JPT and
    seed, all methods in lockstep; chunks are stored whole, in a fixed order."""
    specs = {}
    for name in config.jpts:
        planner = parts.planner(models[name]["circuit"], config.tau)
        # one untimed call of each part first, so that one-off set-up costs (caches built on first
        # use) are charged to neither method (and forked workers inherit the caches)
        models[name]["diagnoser"].diagnose(planner.sample(2, generator(config.data_seed, 2_000)))
        specs[name] = (planner, models[name]["diagnoser"])
    judge = parts.judge(DEPLOYMENT_WORLD, config.tau)
    to_world = parts.transfer(TRAINING_WORLD, DEPLOYMENT_WORLD)
    state = {
        (name, method.name, seed): LoopSpec(
            method, seed, planner, judge, diagnoser, to_world, config.max_attempts, config.chunk_size
        )
        for name, (planner, diagnoser) in specs.items()
        for method in METHODS
        for seed in range(config.seeds)
    }
    tasks, done_before = _tasks(store, config)
    total = len(config.jpts) * len(METHODS) * config.seeds * config.iterations
    with (
        _bar(config.progress, total=total, initial=done_before, desc="experiment (iterations)") as bar,
        WorkerPool(max(1, min(config.workers, len(tasks))), state) as pool,
    ):
        for (name, seed, _, runs), rows in zip(tasks, pool.map(_run_chunk, tasks), strict=True):
            store.add(rows)
            bar.update(sum(len(iterations) for _, iterations in runs))
            bar.set_postfix_str(f"{name} seed {seed}")


def _tasks(store: EpisodeStore, config: ExperimentConfig) -> tuple[list[tuple], int]:
    """``(tasks, iterations already stored)``: a task ``(jpt, seed, chunk, ((method, iterations), ...))`` per
    chunk with iterations left, in a fixed order."""
    tasks, done_before = [], 0
    for name in config.jpts:
        for seed in range(config.seeds):
            todo = {}
            for method in METHODS.names():
                done = store.done_iterations(f"{name}/{method}", seed)
                done_before += len([i for i in done if i < config.iterations])
                todo[method] = dict(_chunks(config, done))
            for chunk in sorted(set().union(*todo.values())):
                runs = tuple((method, todo[method][chunk]) for method in METHODS.names() if chunk in todo[method])
                tasks.append((name, seed, chunk, runs))
    return tasks, done_before


def _run_chunk(state: dict, name: str, seed: int, chunk: int, runs: tuple) -> list[dict]:
    """The episode rows of one chunk of JPT ``name`` and ``seed`` for the methods in ``runs`` ((method,
    iterations) pairs), run in lockstep (one judge call per attempt for all of them)."""
    attempts = run_chunks([(state[name, method, seed], iterations) for method, iterations in runs], chunk)
    return [
        attempt_row(f"{name}/{method}", DEPLOYMENT_WORLD, method, name, seed, attempt)
        for (method, _), run in zip(runs, attempts, strict=True)
        for attempt in run
    ]


def summarize_runs(
    store: EpisodeStore, config: ExperimentConfig, collection: dict[str, float], models: dict[str, dict]
) -> dict[str, Any]:
    """``summary.json``'s content: per JPT and method every metric's mean, 95% CI and per-seed values, the
    retry reduction of every method with a ``reference`` (under its ``reduction_key``), the certificate;
    plus the collection counts and the settings."""
    summary: dict[str, Any] = {}
    for name in config.jpts:
        per_method = {}
        for method in METHODS.names():
            episodes = store.episodes(f"{name}/{method}")
            episodes = episodes[episodes["iteration"] < config.iterations]
            per_method[method] = [seed_metrics(episodes[episodes["seed"] == s]) for s in range(config.seeds)]
        summary[name] = {method: run_summary(runs) for method, runs in per_method.items()}
        for method in METHODS:
            if method.reference is not None:
                reductions = [
                    retry_reduction_pct(reference["total_failed_attempts"], own["total_failed_attempts"])
                    for reference, own in zip(per_method[method.reference], per_method[method.name], strict=True)
                ]
                summary[name][method.reduction_key] = summarize(reductions)
        summary[name]["certificate"] = models[name]["certificate"]
    summary["collection"] = collection
    summary["settings"] = {
        k: v for k, v in asdict(config).items() if k not in ("out", "progress", "plots", "db_url", "workers")
    }
    return summary


def default_components() -> Components:
    """The real parts: the PR2 tester, fit_jpt, the JPT planner and causal diagnoser, the remap of the world
    files."""
    return Components(
        judge=TesterJudge,
        fit=lambda data, name, gen: fit_planner_jpt(data, JPT_SETTINGS[name], gen),
        planner=JptPlanner,
        diagnoser=CausalDiagnoser,
        transfer=transfer,
    )


def experiment(config: ExperimentConfig, parts: Components | None = None) -> dict[str, Any]:
    """The whole pipeline.

    Args:
        config: the run's settings.
        parts: what the pipeline calls (default: :func:`default_components`, the real robot and circuits).

    Returns:
        The summary (``summary.json``'s content); the reports are written into ``config.out``.

    Raises:
        ExperimentError: a failed certificate, a store holding another run, settings that differ on resume,
            or a collection that cannot reach the successes asked for.
        EpisodeStoreError: the episode store cannot be opened or written.
    """
    parts = parts or default_components()
    store = open_store(config)
    try:
        collection = collect(store, config, parts)
        models = fit_and_certify(store, config, parts)
        run_experiment(store, config, parts, models)
        summary = summarize_runs(store, config, collection, models)
        write_reports(store, config, summary, models)
    finally:
        store.close()
    return summary
