"""The paper's experiment end to end: collect in the training world, fit two JPTs, verify them, transfer to
the deployment world, run every registered method with the same seeds, and compute the metrics.

Every attempt is logged in the episode store; the store holds whole chunks only, so ``resume=True``
continues an interrupted run where it stopped (the random numbers are keyed by seed, chunk, iteration and
attempt, so a resumed run gives the same plans as an uninterrupted one).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator
from contextlib import nullcontext
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import pandas as pd
import torch
from torch import Tensor
from tqdm import tqdm

from robot.errors import ExperimentError, WorldGeometryError
from robot.experiment.adaptive import AdaptiveJpt
from robot.experiment.anatomy import (
    blocks,
    kind_failures,
    own_diagnoses,
    pass_rates,
    plan_tensor,
    predicted_correction_success,
    single_cause,
    stage_failures,
)
from robot.experiment.config import (
    SETTINGS_OF_OLDER_STORES,
    UNRECORDED_IN_OLDER_STORES,
    UNUSED_WITH_TRAIN_LOG,
    ExperimentConfig,
)
from robot.experiment.episodes import ARM_NAMES, PLAN_FIELDS, EpisodeStore, lock_owner, read_csv
from robot.experiment.loop import Attempt, LoopSpec, charge, generator, run_chunks
from robot.experiment.methods import METHODS, Method, reduction_key
from robot.experiment.metrics import (
    REDUCTION_RANGE,
    metric_ranges,
    retry_reduction_pct,
    run_summary,
    seed_metrics,
    summarize,
)
from robot.experiment.planner import CausalDiagnoser, JptPlanner
from robot.experiment.protocol import clamp, clamp_boxes, snap
from robot.experiment.report import write_reports
from robot.experiment.tester_judge import TesterJudge
from robot.experiment.training import CAUSES, JPT_SETTINGS, fit_planner_jpt, plan_variables, training_data
from robot.experiment.training_log import logged_attempts
from robot.experiment.verdicts import Judge, Verdicts, safe_test
from robot.experiment.workers import WorkerPool
from robot.tester.plans import OPEN_PLAN_SPACE, PLAN_SPACE_WORLD, PlanSpace, transfer
from robot.worlds.loader import as_world

COLLECT_RUN = "collect"


def uniform_plans(n: int, gen: torch.Generator) -> Tensor:
    """``[n, 5]`` plans uniform in the sampling box ``OPEN_PLAN_SPACE`` (in ``PLAN_SPACE_WORLD``'s frame), arm
    uniform."""
    return OPEN_PLAN_SPACE.draw(n, gen).to_tensor()


@dataclass
class Components:
    """The parts the pipeline calls (real robot and circuits by default; tests pass fakes).

    ``judge(world, tau)`` the judge of a world (name or path); ``fit(data [N, 6], jpt name, generator,
    recorded=None, targets=None)`` (``recorded [M, 6]``: rows the experiment recorded itself, fitted as they
    are; ``targets``: the variable names the splits are chosen for, None for all);
    ``planner(circuit, tau)``; ``diagnoser(circuit, tau)`` with ``verify()``; ``transfer(source, target)``
    the map of plans [B, 5] from world ``source``'s coordinates (the planner's) into ``target``'s;
    ``uniform(n, generator)`` draws the collection plans; ``learner(circuit, training rows [N, 6], build,
    refit)`` the learning planner of the adaptive methods (``build(circuit)`` gives its planner and
    diagnoser, ``refit(deployment rows)`` a refit on the training rows plus them; its ``weight``, the prior
    weight of its last update, is stored after every chunk)."""

    judge: Callable[[str, float], Judge]
    fit: Callable[..., Any]
    planner: Callable[[Any, float], Any]
    diagnoser: Callable[[Any, float], Any]
    transfer: Callable[[str, str], Callable[[Tensor], Tensor]]
    uniform: Callable[[int, torch.Generator], Tensor] = uniform_plans
    learner: Callable[..., Any] | None = None


def attempt_row(run: str, world: str | Path, method: str, jpt: str | None, seed: int, attempt: Attempt) -> dict:
    """The episode-store row of one attempt."""
    plan = attempt.plan.tolist()
    if plan[4] not in (0.0, 1.0):
        raise ExperimentError(
            f"{run} seed {seed} iteration {attempt.iteration}: arm code {plan[4]} is not 0 or 1"
        )
    return {
        "run": run,
        "plan_id": f"{run}/s{seed}/i{attempt.iteration}/a{attempt.attempt}",
        "world": str(world),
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
        "learn_time_s": attempt.learn_time_s,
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


def open_store(config: ExperimentConfig, owner: str | None = None) -> EpisodeStore:
    """The run's store; refuses to mix runs: an existing store needs ``resume`` and the same settings. With
    ``owner``, the run lock is taken first (a second run on the same store is refused).

    Raises:
        ExperimentError: the output folder cannot be made, or the store holds another run / other settings.
        EpisodeStoreError: the store cannot be opened, or another run holds it.
    """
    try:
        config.out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ExperimentError(f"cannot use {config.out} as the output folder: {error}") from error
    store = EpisodeStore(config.url)
    if owner is not None:
        store.acquire(owner)
    try:
        _check_run(store, config)
    except BaseException:
        if owner is not None:
            store.release(owner)
        store.close()
        raise
    return store


def _check_run(store: EpisodeStore, config: ExperimentConfig) -> None:
    """A new store, or one without episodes (a run refused before it tested anything), takes the run's
    settings; a stored run continues only with ``resume`` and the same settings (a key its settings lack is
    the behaviour of the version that wrote it, ``SETTINGS_OF_OLDER_STORES``)."""
    settings = config.resume_settings()
    episodes = store.count()
    stored = store.get_meta("settings") if episodes else None  # no episode: no run to continue
    if stored is not None:
        stored = {**SETTINGS_OF_OLDER_STORES, **stored}
        stored.update({key: settings[key] for key in UNRECORDED_IN_OLDER_STORES if stored[key] is None})
        if stored["train_log_sha256"] is not None:  # stores written before these were None with a log
            stored.update(dict.fromkeys(UNUSED_WITH_TRAIN_LOG))
    if stored is None:
        if episodes:
            raise ExperimentError(f"{config.url} holds episodes of another run; use a fresh --out")
        store.set_meta("settings", settings)
        store.set_meta("reported", None)
    elif not config.resume:
        raise ExperimentError(
            f"{config.url} already holds a run; pass --resume to continue it or use a new --out"
        )
    elif stored != settings:
        changed = {k: (stored.get(k), settings[k]) for k in settings if stored.get(k) != settings[k]}
        raise ExperimentError(
            f"cannot resume: settings differ from the stored run (stored, given): {changed}"
        )


def _never_shrink(store: EpisodeStore, config: ExperimentConfig) -> None:
    """A resumed run reports at least what the stored run reported: the larger iterations and seeds, and
    every method either ran (so ``--resume`` with fewer never overwrites the reports with a smaller view)."""
    shown = store.get_meta("reported") or {}
    if config.resume:
        config.iterations = max(config.iterations, int(shown.get("iterations", 0)))
        config.seeds = max(config.seeds, int(shown.get("seeds", 0)))
        methods = set(config.methods) | {m for m in shown.get("methods", []) if m in METHODS.names()}
        config.methods = tuple(m for m in METHODS.names() if m in methods)
    store.set_meta("reported", {"iterations": config.iterations, "seeds": config.seeds,
                                "methods": list(config.methods)})


def check_worlds(config: ExperimentConfig) -> None:
    """Before anything runs: WorldGeometryError where an object placed on the target of a world the run tests
    in (the deployment world, and the training world unless a training log replaces the collection) lands
    below ``tau`` (no plan could pass there, and a collection would run to its attempt cap); WorldFileError
    where the protocol clamps plans and the deployment world has no published clamp boxes."""
    if config.protocol.clamp:
        clamp_boxes(config.deploy_world)
    tested = [config.deploy_world] + ([config.train_world] if config.train_log is None else [])
    for world in map(as_world, tested):
        landing = world.landing_height()
        if landing < config.tau:
            raise WorldGeometryError(
                f"{world.source}: field 'target': an object placed on it ends at z = {landing:.3f} m, below the "
                f"success threshold tau = {config.tau:g} m, so no plan could pass; choose a tau at most "
                f"{landing:.3f} m (--tau)"
            )


def collect(store: EpisodeStore, config: ExperimentConfig, parts: Components) -> dict[str, float]:
    """Uniform plans (:func:`collection_space`: the training world's declared ``plan_space``, or the open
    world's box carried in by the remap, so that it keeps its place relative to the object and the target),
    tested in the training world in batches (``config.workers`` at a time), logged, until
    ``config.successes`` passes; the batch that reaches the count is cut after its last needed success (the
    batches tested beyond it are dropped, so the result does not depend on the number of workers). With
    ``config.train_log`` the log's plans are stored instead (:func:`import_log`). Returns the counts."""
    if config.train_log is not None:
        return import_log(store, config)
    done = store.episodes(COLLECT_RUN)
    successes, batch = int(done["passed"].sum()), (int(done["iteration"].max()) + 1 if len(done) else 0)
    attempts = len(done)
    uniform, into_training = collection_space(config, parts)
    state = (parts.judge(config.train_world, config.tau), uniform, into_training, config.data_seed,
             config.collect_batch)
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
                        attempt_row(COLLECT_RUN, config.train_world, "uniform", None, config.data_seed, a)
                        for a in attempts_batch
                    ]
                )
                gained = int(verdicts.passed[:keep].sum())
                successes, attempts, batch = successes + gained, attempts + keep, batch + 1
                bar.update(gained)
                bar.set_postfix_str(f"success rate {successes / attempts:.1%}")
                if successes >= config.successes or attempts >= config.max_collect_attempts:
                    break
    return {"attempts": attempts, "successes": successes, "success_rate": successes / attempts, "source": "uniform"}


def import_log(store: EpisodeStore, config: ExperimentConfig) -> dict[str, float]:
    """The training log's plans as the collection run (once; a resumed run finds them stored, and its
    settings carry the log's SHA-256). Returns the counts.

    Raises:
        EpisodeStoreError: the log is not a valid plans CSV (names the file, column and rows), or none of its
            plans succeeded.
    """
    done = store.episodes(COLLECT_RUN)
    if not len(done):
        log = read_csv(config.train_log)
        attempts = logged_attempts(log, config.tau, config.train_log, as_world(config.train_world))
        store.add([attempt_row(COLLECT_RUN, config.train_world, "log", None, config.data_seed, a) for a in attempts])
        done = store.episodes(COLLECT_RUN)
    successes = int(done["passed"].sum())
    return {"attempts": len(done), "successes": successes, "success_rate": successes / len(done),
            "source": config.train_log}


def collection_space(config: ExperimentConfig, parts: Components) -> tuple[Callable, Callable[[Tensor], Tensor]]:
    """``(draw(n, generator) -> [n, 5], into_training)``: where collection draws its plans. A training world
    whose file declares a ``plan_space`` is drawn from uniformly in its own frame; otherwise ``parts.uniform``
    (the open world's box) is carried from ``PLAN_SPACE_WORLD`` by the remap."""
    declared = as_world(config.train_world).plan_space
    if declared is None:
        return parts.uniform, parts.transfer(PLAN_SPACE_WORLD, config.train_world)
    space = PlanSpace(*declared)
    return (lambda n, gen: space.draw(n, gen).to_tensor()), _unchanged


def _collect_batch(state: tuple, batch: int) -> tuple[Tensor, Verdicts, float]:
    """Collection batch ``batch``: its uniform plans, their verdicts and the tester's wall seconds."""
    judge, uniform, into_training, data_seed, size = state
    plans = into_training(uniform(size, generator(data_seed, batch, 0)))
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
    """Fit each configured JPT on the collected episodes (the successes only, with
    ``config.protocol.successes_only``) and verify it; a failed certificate raises :class:`ExperimentError`
    with the violations. Returns ``{jpt: {circuit, diagnoser, certificate, training}}`` (``training``: the
    rows ``[N, 6]`` it was fitted on, before the setting's noise)."""
    episodes = store.episodes(COLLECT_RUN)
    if config.protocol.successes_only:
        episodes = episodes[episodes["passed"]]
    data = training_data(episodes, config.effect)
    models = {}
    for name in config.jpts:
        circuit = parts.fit(data, name, fit_generator(config, name))
        diagnoser = parts.diagnoser(circuit, config.tau)
        certificate = diagnoser.verify()
        if not certificate.passed:
            raise ExperimentError(f"the {name} JPT fails the support-determinism certificate:\n{certificate}")
        check = getattr(diagnoser, "leaf_success", None)
        models[name] = {"circuit": circuit, "diagnoser": diagnoser, "certificate": certificate.to_dict(),
                        "training": data, "leaves": check(data) if check is not None else None}
    return models


def fit_generator(config: ExperimentConfig, jpt: str) -> torch.Generator:
    """The generator of JPT ``jpt``'s fit (its setting's training noise), keyed by the setting's place among
    all settings, so that a JPT is the same whichever others a run selects; every refit of an adaptive
    method uses it again, so the training log it refits on is the one the first fit saw."""
    return generator(config.data_seed, 1_000 + list(JPT_SETTINGS).index(jpt))


def _chunks(config: ExperimentConfig, done: set[int]) -> Iterator[tuple[int, list[int]]]:
    for chunk in range(math.ceil(config.iterations / config.chunk_size)):
        start = chunk * config.chunk_size
        todo = [i for i in range(start, min(start + config.chunk_size, config.iterations)) if i not in done]
        if todo:
            yield chunk, todo


PRIOR_WEIGHT_META = "prior weight/"  # + "<jpt>/<method>/<seed>/<chunk>": an adaptive planner's a0 after a chunk


def prior_weight_key(jpt: str, method: str, seed: int, chunk: int) -> str:
    """The store's meta key of the prior weight an adaptive run held after chunk ``chunk``'s last update."""
    return f"{PRIOR_WEIGHT_META}{jpt}/{method}/{seed}/{chunk}"


def recorded_prior_weights(store: EpisodeStore, config: ExperimentConfig, jpt: str, method: str) -> list[list]:
    """Per block of ``refit_every`` iterations (the anatomy's blocks), per seed: the prior weight the adaptive
    run of ``jpt``/``method`` held after the chunk holding the block's last iteration (None where the store
    does not say: stores of versions before it was recorded)."""
    held = store.meta_items(f"{PRIOR_WEIGHT_META}{jpt}/{method}/")
    last_chunks = [(min(start + config.refit_every, config.iterations) - 1) // config.chunk_size
                   for start in range(0, config.iterations, config.refit_every)]
    return [[held.get(prior_weight_key(jpt, method, seed, chunk)) for seed in range(config.seeds)]
            for chunk in last_chunks]


def refits_before(chunk: int, config: ExperimentConfig) -> bool:
    """Whether an adaptive run refits before chunk ``chunk``: the chunk starts at a multiple of
    ``refit_every`` (itself a multiple of the chunk size)."""
    return chunk > 0 and (chunk * config.chunk_size) % config.refit_every == 0


def prepare_plans(config: ExperimentConfig, judge: Judge, parts: Components) -> Callable[[Tensor], Tensor]:
    """The protocol's plan fixes as a map of planner-frame plans ``[B, 5]`` (identity for paper-text)."""
    protocol = config.protocol
    if not (protocol.clamp or protocol.snap):
        return _unchanged
    to_world = parts.transfer(config.train_world, config.deploy_world)
    back = parts.transfer(config.deploy_world, config.train_world)
    boxes = clamp_boxes(config.deploy_world) if protocol.clamp else None
    free = getattr(judge, "carry_pose_free", None)
    if protocol.snap and free is None:
        raise ExperimentError("the snap switch needs a judge that checks carry poses (the PR2 tester)")

    def prepare(plans: Tensor) -> Tensor:
        world = to_world(plans)
        if boxes is not None:
            world = clamp(world, boxes)
        if protocol.snap:
            world = snap(world, free)
        return back(world)

    return prepare


def _unchanged(plans: Tensor) -> Tensor:
    return plans


def run_experiment(
    store: EpisodeStore, config: ExperimentConfig, parts: Components, models: dict[str, dict]
) -> None:
    """Every selected method x every JPT x every seed in the deployment world, skipping the iterations
    already stored, on ``config.workers`` processes. The methods that do not adapt run as one task per chunk
    of one JPT and seed, in lockstep; the adaptive ones as one task per JPT and seed (their planners learn
    across its chunks, in order), in lockstep with each other. A task stores each chunk when it is done."""
    methods = config.selected()
    if any(m.adapts for m in methods) and parts.learner is None:
        raise ExperimentError("the adaptive methods need a learner component")
    shared = {}
    for name in config.jpts:
        planner = parts.planner(models[name]["circuit"], config.tau)
        # one untimed call of each part first, so that one-off set-up costs (caches built on first
        # use) are charged to neither method (and forked workers inherit the caches)
        models[name]["diagnoser"].diagnose(planner.sample(2, generator(config.data_seed, 2_000)))
        shared[name] = (planner, models[name]["diagnoser"])
    judge = parts.judge(config.deploy_world, config.tau)
    state = {
        "config": config, "parts": parts, "models": models, "shared": shared, "judge": judge,
        "to_world": parts.transfer(config.train_world, config.deploy_world),
        "from_world": parts.transfer(config.deploy_world, config.train_world),
        "prepare": prepare_plans(config, judge, parts),
    }
    tasks, done_before = _tasks(store, config, methods)
    total = len(config.jpts) * len(methods) * config.seeds * config.iterations
    with (
        _bar(config.progress, total=total, initial=done_before, desc="experiment (iterations)") as bar,
        WorkerPool(max(1, min(config.workers, len(tasks))), state) as pool,
    ):
        for (name, seed, *_), done in zip(tasks, pool.map(_run_task, tasks), strict=True):
            bar.update(done)
            bar.set_postfix_str(f"{name} seed {seed}")


def _tasks(store: EpisodeStore, config: ExperimentConfig, methods: list[Method]) -> tuple[list[tuple], int]:
    """``(tasks, iterations already stored)``: a task is ``(jpt, seed, ((chunk, ((method, iterations),
    ...)), ...), history)``: one chunk of the methods that do not adapt, or every remaining chunk of the
    adaptive ones; ``history``: per adaptive method, its stored episodes (to rebuild its planner)."""
    tasks, done_before = [], 0
    groups = [[m for m in methods if not m.adapts], [m for m in methods if m.adapts]]
    for name in config.jpts:
        for seed in range(config.seeds):
            for group in groups:
                todo = {}
                for method in group:
                    done = store.done_iterations(f"{name}/{method.name}", seed)
                    done_before += len([i for i in done if i < config.iterations])
                    todo[method.name] = dict(_chunks(config, done))
                chunks = [
                    (chunk, tuple((m.name, todo[m.name][chunk]) for m in group if chunk in todo[m.name]))
                    for chunk in sorted(set().union(*todo.values()))
                ] if group else []
                if not chunks:
                    continue
                if group[0].adapts:
                    history = {m.name: store.episodes(f"{name}/{m.name}", seed) for m in group}
                    tasks.append((name, seed, tuple(chunks), history))
                else:
                    tasks.extend((name, seed, (chunk,), {}) for chunk in chunks)
    return tasks, done_before


def _run_task(state: dict, name: str, seed: int, chunks: tuple, history: dict) -> int:
    """Run and store the chunks of one task (JPT ``name``, ``seed``; see :func:`_tasks`), each chunk's
    methods in lockstep (one judge call per attempt for all of them); adaptive runs first rebuild their
    planner from ``history``, then learn across the chunks. Returns the iterations done."""
    config = state["config"]
    specs = {}
    for method_name in {m for _, runs in chunks for m, _ in runs}:
        method = METHODS.get(method_name)
        planner, diagnoser = state["shared"][name]
        learner = None
        if method.adapts:
            learner = _learner(state, name)
            _replay(learner, history[method_name], state, config, chunks[0][0])
            planner = diagnoser = learner
        specs[method_name] = LoopSpec(
            method, seed, planner, state["judge"], diagnoser, state["to_world"], config.max_attempts,
            config.chunk_size, state["prepare"], learner, config.correct_after,
        )
    store, done = EpisodeStore(config.url), 0
    try:
        for chunk, runs in chunks:
            refit_seconds = {}
            for method_name, _ in runs:
                learner = specs[method_name].learner
                if learner is not None and refits_before(chunk, config):
                    start = time.perf_counter()
                    learner.refit()
                    refit_seconds[method_name] = time.perf_counter() - start
            attempts = run_chunks([(specs[method_name], iterations) for method_name, iterations in runs], chunk)
            rows = []
            for (method_name, iterations), run in zip(runs, attempts, strict=True):
                if method_name in refit_seconds and run:
                    run[0].learn_time_s += refit_seconds[method_name]  # a refit is charged to the chunk's first
                rows.extend(attempt_row(f"{name}/{method_name}", config.deploy_world, method_name, name, seed, a)
                            for a in run)
                done += len(iterations)
            held = {prior_weight_key(name, method_name, seed, chunk): float(specs[method_name].learner.weight)
                    for method_name, _ in runs if specs[method_name].learner is not None}
            store.add(rows, held)  # the weights in the same transaction as the chunk's episodes
    finally:
        store.close()
    return done


def _learner(state: dict, name: str):
    """A fresh learning planner for JPT ``name`` (its refits see the first fit's training log, then the
    deployment attempts of its own run, and choose their splits for ``config.refit_targets``)."""
    config, parts, models = state["config"], state["parts"], state["models"]

    def build(circuit):
        return parts.planner(circuit, config.tau), parts.diagnoser(circuit, config.tau)

    training = models[name]["training"]
    targets = (plan_variables(config.effect)[-1].name,) if config.refit_targets == "effect" else None

    def refit(deployed: Tensor):
        return parts.fit(training, name, fit_generator(config, name), recorded=deployed, targets=targets)

    return parts.learner(models[name]["circuit"], training, build, refit)


def _replay(learner, episodes, state: dict, config: ExperimentConfig, first_chunk: int) -> None:
    """Rebuild a learner's state from its run's stored episodes of the chunks before ``first_chunk``."""
    if episodes is None or not len(episodes) or first_chunk == 0:
        return
    rows = training_data(episodes, config.effect)
    rows[:, :5] = state["from_world"](rows[:, :5])
    chunk_of = torch.tensor(episodes["iteration"].to_numpy()) // config.chunk_size
    drawn = ~torch.tensor(episodes["corrected"].to_numpy(dtype=bool))
    learner.replay([rows[chunk_of == c] for c in range(first_chunk)],
                   [refits_before(c, config) for c in range(first_chunk)],
                   [drawn[chunk_of == c] for c in range(first_chunk)])


def summarize_runs(
    store: EpisodeStore, config: ExperimentConfig, collection: dict[str, float], models: dict[str, dict],
    parts: Components,
) -> dict[str, Any]:
    """``summary.json``'s content: per JPT and method every metric's mean, 95% CI and per-seed values, and
    its retry reduction against each of its references that ran (``reduction_vs_<reference>_pct``); per JPT
    the certificate and the anatomy (``robot.experiment.anatomy``); the collection counts and the settings."""
    summary: dict[str, Any] = {}
    methods = config.selected()
    judge = parts.judge(config.deploy_world, config.tau)
    to_world = parts.transfer(config.train_world, config.deploy_world)
    from_world = parts.transfer(config.deploy_world, config.train_world)

    def passes(plans: Tensor) -> Tensor:
        return _test_in_parallel(judge, plans, config.workers)

    for name in config.jpts:
        per_method, runs = {}, {}
        for method in methods:
            episodes = run_episodes(store, config, name, method.name)
            runs[method.name] = episodes
            per_method[method.name] = [seed_metrics(episodes[episodes["seed"] == s]) for s in range(config.seeds)]
        ranges = metric_ranges(config.iterations, config.max_attempts)
        summary[name] = {method: run_summary(runs, ranges) for method, runs in per_method.items()}
        for method in methods:
            for reference in method.references:
                if reference in per_method:
                    reductions = [
                        retry_reduction_pct(ref["total_failed_attempts"], own["total_failed_attempts"])
                        for ref, own in zip(per_method[reference], per_method[method.name], strict=True)
                    ]
                    summary[name][method.name][reduction_key(reference)] = summarize(reductions, REDUCTION_RANGE)
        summary[name]["certificate"] = models[name]["certificate"]
        summary[name]["leaves"] = models[name]["leaves"]
        rejected = unconstrained_rejections(runs[anatomy_reference(config)])
        summary[name]["anatomy"] = {
            "stages": {m: stage_failures(e, config.seeds) for m, e in runs.items()},
            "kinds": {m: kind_failures(e, config.seeds) for m, e in runs.items()},
            "pass_rates": {m: pass_rates(e) for m, e in runs.items()},
            "blocks": {m: blocks(e, config.seeds, config.iterations, config.refit_every) for m, e in runs.items()},
            "prior_weights": {m.name: recorded_prior_weights(store, config, name, m.name)
                              for m in methods if m.adapts},
            "predicted_correction_success": {
                m.name: predicted_correction_success(models[name]["diagnoser"], runs[m.name], from_world)
                for m in methods if m.diagnoses and not m.adapts
            },
            "predicted_fresh_success": getattr(models[name]["diagnoser"], "predicted_fresh_success", None),
            "single_cause": single_cause(models[name]["diagnoser"], passes, from_world(plan_tensor(rejected)),
                                         to_world),
            "own_diagnoses": {m.name: own_diagnoses(runs[m.name], passes, from_world, to_world)
                              for m in methods if m.diagnoses},
        }
    summary["collection"] = collection
    summary["settings"] = {
        k: v for k, v in asdict(config).items() if k not in ("out", "progress", "plots", "db_url", "workers")
    }
    return summary


def run_episodes(store: EpisodeStore, config: ExperimentConfig, jpt: str, method: str) -> pd.DataFrame:
    """The episodes of ``jpt``/``method`` within the run's size (a store can hold more, from a longer run
    that was resumed smaller), in plan order, not the store's (which depends on how workers interleaved):
    the anatomy's evenly spaced subsamples are then the same for every run with the same settings."""
    episodes = store.episodes(f"{jpt}/{method}")
    episodes = episodes[(episodes["iteration"] < config.iterations) & (episodes["seed"] < config.seeds)]
    return episodes.sort_values(["seed", "iteration", "attempt"], kind="stable", ignore_index=True)


def anatomy_reference(config: ExperimentConfig) -> str:
    """The method whose rejected unconstrained plans the single-cause anatomy diagnoses: the baseline where it
    ran (every method shares its first attempts through the common random numbers), else the first method."""
    names = [method.name for method in config.selected()]
    return "baseline" if "baseline" in names else names[0]


def unconstrained_rejections(episodes: pd.DataFrame) -> pd.DataFrame:
    """The failed attempts of ``episodes`` that no correction drew."""
    return episodes[~episodes["passed"] & ~episodes["corrected"]]


def _test_in_parallel(judge: Judge, plans: Tensor, workers: int) -> Tensor:
    """``[N]`` the judge's pass verdicts of ``plans [N, 5]``, in ``workers`` processes."""
    if not len(plans):
        return torch.zeros(0, dtype=torch.bool)
    parts = torch.tensor_split(plans, min(workers, len(plans)))  # none empty
    with WorkerPool(len(parts), judge) as pool:
        return torch.cat(list(pool.map(_passes, [(part,) for part in parts])))


def _passes(judge: Judge, plans: Tensor) -> Tensor:
    return safe_test(judge, plans)[0].passed


def default_components(config: ExperimentConfig) -> Components:
    """The real parts for ``config``: the PR2 tester, fit_jpt with the run's effect, the JPT planner, the
    causal diagnoser with the run's rule, typicality and protocol, the remap of the world files, and the
    adaptive JPT."""
    protocol = config.protocol
    causes = CAUSES if protocol.diagnose_arm else tuple(c for c in CAUSES if c != "arm")
    return Components(
        judge=TesterJudge,
        fit=lambda data, name, gen, recorded=None, targets=None: fit_planner_jpt(
            data, JPT_SETTINGS[name], gen, config.effect, config.tau, causes, recorded, targets),
        planner=JptPlanner,
        diagnoser=lambda circuit, tau: CausalDiagnoser(
            circuit, tau, config.rule, config.typicality, causes, protocol.midpoint, config.correct_when,
            config.correction,
        ),
        transfer=transfer,
        learner=lambda circuit, training, build, refit: AdaptiveJpt(circuit, training, config.tau, build, refit,
                                                                    config.prior_weight, config.learn_from),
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
    check_worlds(config)
    owner = lock_owner()
    store = open_store(config, owner)
    _never_shrink(store, config)
    parts = parts or default_components(config)
    try:
        collection = collect(store, config, parts)
        models = fit_and_certify(store, config, parts)
        run_experiment(store, config, parts, models)
        summary = summarize_runs(store, config, collection, models, parts)
        write_reports(store, config, summary, models)
    finally:
        store.release(owner)
        store.close()
    return summary
