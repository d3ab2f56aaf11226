"""What the studies of a finished ``python -m robot experiment`` run share: their command line (the run's
folder, ``--jpts``, ``--db``, ``--results``), the run's settings and the JPTs studied, and the results files
(``<study>_data_seed_<N>.{json,md}``, N the run's data seed)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from robot.errors import ExperimentError
from robot.experiment.config import ExperimentConfig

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


def write_results(args: argparse.Namespace, study: str, config: ExperimentConfig, content: dict[str, Any],
                  text: str) -> None:
    """Write ``content`` (with the run's folder) as ``<study>_data_seed_<N>.json`` and ``text`` as its
    ``.md`` under ``--results``, and print ``text``."""
    args.results.mkdir(parents=True, exist_ok=True)
    stem = args.results / f"{study}_data_seed_{config.data_seed}"
    stem.with_suffix(".json").write_text(json.dumps({"run": str(args.run), **content}, indent=1, default=str))
    stem.with_suffix(".md").write_text(text)
    print(text)
