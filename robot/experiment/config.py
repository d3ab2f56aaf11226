"""What one experiment run is: its settings and defaults, and the two worlds it runs in.

The plans are collected, and the JPTs fitted, in the training world; the methods run in the deployment
world, where plans drawn in the training world's coordinates are carried by the remap the two world files
imply (``robot.worlds.remap``). Both are world names (files in ``robot/worlds``) or world file paths.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from robot.errors import ExperimentError
from robot.experiment.episodes import sqlite_url
from robot.experiment.planner import JPT_SETTINGS

TRAINING_WORLD = "open"
DEPLOYMENT_WORLD = "apartment"
DEFAULT_ITERATIONS = 100
DEFAULT_SEEDS = 5
PAPER_SUCCESSES = 1742
RESUME_KEYS = ("successes", "data_seed", "max_attempts", "tau", "chunk_size", "collect_batch")


@dataclass
class ExperimentConfig:
    """The settings of a run: ``iterations`` per method, JPT and seed; ``seeds`` (0 .. seeds - 1); the
    JPTs (names of ``JPT_SETTINGS``); ``successes`` to collect in the training world; the attempt cap
    ``max_attempts``; the success threshold ``tau`` (m); chunk and collection batch sizes; where to write
    (``out``, ``db_url``); ``resume``, ``progress``, ``plots``, ``workers``.

    Raises:
        ExperimentError: an unknown JPT, a count below 1 or a non-finite tau.
    """

    out: Path
    iterations: int = DEFAULT_ITERATIONS
    seeds: int = DEFAULT_SEEDS
    jpts: tuple[str, ...] = ("high", "degraded")
    successes: int = PAPER_SUCCESSES
    data_seed: int = 0
    max_attempts: int = 10
    tau: float = 0.7
    chunk_size: int = 256
    collect_batch: int = 256
    max_collect_attempts: int = 200_000
    db_url: str | None = None
    resume: bool = False
    progress: bool = True
    plots: bool = True
    workers: int = 1

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        unknown = [name for name in self.jpts if name not in JPT_SETTINGS]
        if unknown or not self.jpts:
            raise ExperimentError(f"unknown JPT {unknown} (choose from {sorted(JPT_SETTINGS)})")
        for name in ("iterations", "seeds", "successes", "max_attempts", "chunk_size", "collect_batch", "workers"):
            if getattr(self, name) < 1:
                raise ExperimentError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not math.isfinite(self.tau):
            raise ExperimentError(f"tau must be finite, got {self.tau}")

    @property
    def url(self) -> str:
        return self.db_url or sqlite_url(self.out / "episodes.sqlite")
