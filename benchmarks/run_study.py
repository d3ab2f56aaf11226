"""What the studies of a finished ``python -m robot experiment`` run share: their command line (the run's
folder, ``--jpts``, ``--db``, ``--results``), the run's settings and the JPTs studied, an adaptive method's
attempts of the first refit block in the leaves of the first fit, and the results files
(``<study>_data_seed_<N>.{json,md}``, N the run's data seed)."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
from torch import Tensor

from robot.errors import ExperimentError
from robot.experiment.config import ExperimentConfig
from robot.experiment.episodes import EpisodeStore
from robot.experiment.pipeline import COLLECT_RUN, default_components, fit_generator, run_episodes
from robot.experiment.training import leaf_of, passed_rows, training_data

RESULTS = Path(__file__).resolve().parent / "results"


def study_parser(description: str) -> argparse.ArgumentParser:
    """A parser with the arguments every study of a finished run takes; a study adds its own."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("run", type=Path, help="a finished experiment's output folder (summary.json, store)")
    parser.add_argument("--jpts", default=None, help="comma-separated JPTs (default: the run's)")
    parser.add_argument("--db", default=None, help="the run's store, where it ran with --db (default: the "
                        "folder's episodes.sqlite)")
    parser.add_argument("--results", type=Path, default=RESULTS, help="where the json and md go")
    return parser


def finished_run(args: argparse.Namespace) -> tuple[ExperimentConfig, list[str]]:
    """The settings of the run ``args`` name and the JPTs to study (``--jpts``, else all of the run's).

    Raises:
        ExperimentError: the folder holds no finished run, or the run has no such JPT (named).
    """
    config = ExperimentConfig.of_run(args.run, args.db)
    jpts = args.jpts.split(",") if args.jpts else list(config.jpts)
    unknown = [jpt for jpt in jpts if jpt not in config.jpts]
    if unknown:
        raise ExperimentError(f"the run has no JPT {unknown} (it has {list(config.jpts)})")
    return config, jpts


def adaptive_methods(config: ExperimentConfig, wanted: str | None = None) -> list[str]:
    """The run's adaptive methods, in registry order, or ``[wanted]`` where it is one of them.

    Raises:
        ExperimentError: the run has no adaptive method, or not ``wanted`` (named).
    """
    adaptive = [m.name for m in config.selected() if m.adapts]
    if wanted is not None and wanted not in adaptive:
        raise ExperimentError(f"the run has no adaptive method {wanted!r} (it has {adaptive})")
    if not adaptive:
        raise ExperimentError(f"the run has no adaptive method (it has {list(config.methods)})")
    return adaptive if wanted is None else [wanted]


@dataclass(frozen=True)
class FirstBlock:
    """A method's attempts of a run's first refit block (iterations below ``block``), seeds pooled, in the
    leaves of the first fit: the table an adaptive planner starts from and keeps until its first refit.

    Attributes:
        table: the first fit's leaf table (refitted from the run's training data with its settings).
        training_rows: how many rows it was fitted on.
        block: the block's length in iterations (``refit_every``, or the run's iterations if fewer).
        episodes: the block's attempts (store rows), ``[N]`` of them.
        leaf: ``[N]`` the leaf holding each attempt's plan (planner frame).
        passed: ``[N]`` float64, 1 where the attempt passed.
    """

    table: Any
    training_rows: int
    block: int
    episodes: pd.DataFrame
    leaf: Tensor
    passed: Tensor


def first_block(config: ExperimentConfig, jpt: str, method: str) -> FirstBlock:
    """The :class:`FirstBlock` of ``method`` on ``jpt`` in the run of ``config``."""
    parts = default_components(config)
    store = EpisodeStore(config.url)
    try:
        collected = store.episodes(COLLECT_RUN)
        episodes = run_episodes(store, config, jpt, method)
    finally:
        store.close()
    if config.protocol.successes_only:
        collected = collected[collected["passed"]]
    training = training_data(collected, config.effect)
    table = parts.fit(training, jpt, fit_generator(config, jpt)).table
    block = min(config.refit_every, config.iterations)
    episodes = episodes[episodes["iteration"] < block]
    rows = training_data(episodes, config.effect)
    rows[:, :5] = parts.transfer(config.deploy_world, config.train_world)(rows[:, :5])
    passed = passed_rows(table.variables[-1], rows[:, -1], config.tau).double()
    return FirstBlock(table, len(training), block, episodes, leaf_of(table, rows), passed)


def write_results(args: argparse.Namespace, study: str, config: ExperimentConfig, content: dict[str, Any],
                  text: str) -> None:
    """Write ``content`` (with the run's folder) as ``<study>_data_seed_<N>.json`` and ``text`` as its
    ``.md`` under ``--results``, and print ``text``."""
    args.results.mkdir(parents=True, exist_ok=True)
    stem = args.results / f"{study}_data_seed_{config.data_seed}"
    stem.with_suffix(".json").write_text(json.dumps({"run": str(args.run), **content}, indent=1, default=str))
    stem.with_suffix(".md").write_text(text)
    print(text)
