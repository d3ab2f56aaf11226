"""What one experiment run is: its settings and defaults, the two worlds it runs in, and its protocol.

The plans are collected, and the JPTs fitted, in the training world; the methods run in the deployment
world, where plans drawn in the training world's coordinates are carried by the remap the two world files
imply (``robot.worlds.remap``). Both are world names (files in ``robot/worlds``) or world file paths.

The protocol (:class:`Protocol`) says which of the paper's published code's choices the run makes, each a
switch: ``paper-text`` (the pipeline the paper's text describes) makes none, ``paper-code`` all of them.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from robot.errors import EpisodeStoreError, ExperimentError
from robot.experiment.adaptive import LEARN_FROM, check_prior_weight
from robot.experiment.episodes import sqlite_url
from robot.experiment.loop import CORRECT_AFTER
from robot.experiment.methods import METHODS
from robot.experiment.planner import CORRECT_WHEN, CORRECTIONS
from robot.experiment.training import EFFECTS, JPT_SETTINGS
from robot.worlds.loader import world_digest

TRAINING_WORLD = "open"
DEPLOYMENT_WORLD = "apartment"
DEFAULT_ITERATIONS = 100
DEFAULT_SEEDS = 5
CHUNK_SIZE = 256  # iterations run as one batch (and stored as one unit)
PAPER_SUCCESSES = 1742
RULES = ("paper", "gain")
TYPICALITIES = ("density", "window")
RESUME_KEYS = (
    "successes", "data_seed", "max_attempts", "tau", "chunk_size", "collect_batch", "train_world", "deploy_world",
    "protocol", "effect", "rule", "typicality", "correct_when", "correction", "correct_after", "refit_every",
    "refit_targets", "prior_weight", "learn_from", "train_log_sha256", "worlds_sha256",
)
REFIT_TARGETS = ("effect", "all")
# what a store written before a setting existed ran with (its resume settings lack the key)
SETTINGS_OF_OLDER_STORES = {"correct_when": "always", "correction": "cell", "correct_after": "drawn",
                            "refit_targets": "all",
                            "prior_weight": 1.0, "learn_from": "all", "train_log_sha256": None,
                            "worlds_sha256": None}
UNRECORDED_IN_OLDER_STORES = ("worlds_sha256",)  # None there: not recorded, so not compared
UNUSED_WITH_TRAIN_LOG = ("successes", "collect_batch")  # collection settings: None where a log replaces it


@dataclass(frozen=True)
class Protocol:
    """Which choices of the paper's published code a run makes (all off: the paper's text).

    Attributes:
        successes_only: fit the JPTs on the collected successes only (not on every attempt).
        clamp: clamp every plan into the hand-set feasible boxes of the deployment world before testing
            (``robot.experiment.protocol.CLAMP_BOXES``).
        snap: move an approach point whose base footprint collides to the nearest free point (radial
            search, ``robot.experiment.protocol``).
        midpoint: the correction sets the primary cause to the midpoint of its recommended region (at most
            0.05 from the observed value, inside the boxes) and draws the rest as an unconditioned JPT sample,
            instead of drawing around the region with the rest conditioned on it.
        diagnose_arm: the arm is among the diagnosed causes (the published code never diagnoses it; the JPTs
            then split on the four approach coordinates only, so that they stay marginal-deterministic on
            the diagnosed causes).
    """

    successes_only: bool = False
    clamp: bool = False
    snap: bool = False
    midpoint: bool = False
    diagnose_arm: bool = True


PROTOCOLS = {
    "paper-text": Protocol(),
    "paper-code": Protocol(successes_only=True, clamp=True, snap=True, midpoint=True, diagnose_arm=False),
}


@dataclass
class ExperimentConfig:
    """The settings of a run: ``iterations`` per method, JPT and seed; ``seeds`` (0 .. seeds - 1); the
    JPTs (names of ``JPT_SETTINGS``); the ``methods`` (names of registered methods, default all);
    ``successes`` to collect in the training world, or a ``train_log`` (a CSV path, paper column format,
    ``robot.experiment.training_log``) whose plans are the training data instead (its content's SHA-256,
    ``train_log_sha256``, is a resume setting, its path is not); the attempt cap ``max_attempts``; the success threshold
    ``tau`` (m); the worlds (names or paths); the ``protocol``; the planner's ``effect`` (``EFFECTS``); the
    diagnosis' primary-cause ``rule`` and ``typicality``; when a correction is issued (``correct_when``,
    ``robot.experiment.planner.CORRECT_WHEN``) and how it is drawn (``correction``, ``CORRECTIONS``:
    ``cell``, the paper's; ``verified``, which keeps what the verdict vouched for; ``named``, which moves
    the cause named among those the verdict implicates alone; or ``predicted``, whichever of the two the
    circuit predicts to pass more often) and after which
    rejections (``correct_after``, ``robot.experiment.loop.CORRECT_AFTER``: ``drawn``, the paper's one-shot
    correction, or ``any``, a corrected attempt's rejection too); how often adaptive methods refit
    (``refit_every`` iterations) and which variables their refits' splits are chosen for (``refit_targets``:
    ``effect``, the default, or ``all``, the first fit's joint criterion) and the weight of a training row in
    their leaves' prior (``prior_weight``: a number in (0, 1], default 1, or ``"auto"``,
    ``robot.experiment.adaptive``) and which verdicts they learn from (``learn_from``: ``all``, the default,
    or ``draws``, those of the planner's own draws, ``LEARN_FROM``); chunk and collection batch sizes;
    where to write (``out``, ``db_url``); ``resume``, ``progress``, ``plots``, ``workers``.

    Raises:
        ExperimentError: an unknown JPT, method, effect, rule, typicality, correct_when, correction,
            correct_after, refit_targets or learn_from, a prior_weight that is neither "auto" nor in (0, 1], a
            count below 1, a ``refit_every`` that is not a multiple of ``chunk_size`` or a non-finite tau.
        EpisodeStoreError: a ``train_log`` that cannot be read.
    """

    out: Path
    iterations: int = DEFAULT_ITERATIONS
    seeds: int = DEFAULT_SEEDS
    jpts: tuple[str, ...] = ("high", "degraded")
    methods: tuple[str, ...] = field(default_factory=lambda: METHODS.names())
    successes: int = PAPER_SUCCESSES
    data_seed: int = 0
    max_attempts: int = 10
    tau: float = 0.7
    train_log: str | None = None
    train_world: str = TRAINING_WORLD
    deploy_world: str = DEPLOYMENT_WORLD
    protocol: Protocol = field(default_factory=Protocol)
    effect: str = "z"
    rule: str = "paper"
    typicality: str = "density"
    correct_when: str = "always"
    correction: str = "cell"
    correct_after: str = "drawn"
    refit_every: int = 1024
    refit_targets: str = "effect"
    prior_weight: float | str = 1.0
    learn_from: str = "all"
    chunk_size: int = CHUNK_SIZE
    collect_batch: int = 256
    max_collect_attempts: int = 200_000
    db_url: str | None = None
    resume: bool = False
    progress: bool = True
    plots: bool = True
    workers: int = 1
    train_log_sha256: str | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        if self.train_log is not None:
            self.train_log = str(self.train_log)
            try:
                self.train_log_sha256 = hashlib.sha256(Path(self.train_log).read_bytes()).hexdigest()
            except OSError as error:
                raise EpisodeStoreError(f"{self.train_log}: cannot read the training log: {error}") from error
        unknown = [name for name in self.jpts if name not in JPT_SETTINGS]
        if unknown or not self.jpts:
            raise ExperimentError(f"unknown JPT {unknown} (choose from {sorted(JPT_SETTINGS)})")
        self.methods = tuple(self.methods)
        unknown = [name for name in self.methods if name not in METHODS.names()]
        if unknown or not self.methods:
            raise ExperimentError(f"unknown method {unknown} (choose from {list(METHODS.names())})")
        for name, value, allowed in (("effect", self.effect, EFFECTS), ("rule", self.rule, RULES),
                                     ("typicality", self.typicality, TYPICALITIES),
                                     ("correct_when", self.correct_when, CORRECT_WHEN),
                                     ("correction", self.correction, CORRECTIONS),
                                     ("correct_after", self.correct_after, CORRECT_AFTER),
                                     ("refit_targets", self.refit_targets, REFIT_TARGETS),
                                     ("learn_from", self.learn_from, LEARN_FROM)):
            if value not in allowed:
                raise ExperimentError(f"{name} must be one of {allowed}, got {value!r}")
        try:
            check_prior_weight(self.prior_weight)
        except ValueError as error:
            raise ExperimentError(str(error)) from error
        for name in ("iterations", "seeds", "successes", "max_attempts", "chunk_size", "collect_batch", "workers",
                     "refit_every"):
            if getattr(self, name) < 1:
                raise ExperimentError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.refit_every % self.chunk_size:
            raise ExperimentError(
                f"refit_every ({self.refit_every}) must be a multiple of the chunk size ({self.chunk_size}): "
                "adaptive methods refit between chunks"
            )
        if not math.isfinite(self.tau):
            raise ExperimentError(f"tau must be finite, got {self.tau}")

    @classmethod
    def of_run(cls, folder: str | Path, db_url: str | None = None) -> ExperimentConfig:
        """The settings of the finished run in ``folder`` (its ``summary.json``), with its store at ``db_url``
        (default: the folder's sqlite file); a setting the run's summary lacks (written before the setting
        existed) takes what such runs ran with (``SETTINGS_OF_OLDER_STORES``), else its default.

        Raises:
            ExperimentError: ``folder`` holds no readable ``summary.json`` with settings.
        """
        folder = Path(folder)
        try:
            stored = json.loads((folder / "summary.json").read_text())["settings"]
        except (OSError, ValueError, KeyError, TypeError) as error:
            raise ExperimentError(f"{folder}: no finished run's summary.json with settings ({error})") from error
        names = {f.name for f in fields(cls) if f.init} - {"out", "db_url"}
        settings = {**{k: v for k, v in SETTINGS_OF_OLDER_STORES.items() if k in names}, **stored}
        settings = {k: tuple(v) if isinstance(v, list) else v for k, v in settings.items() if k in names}
        if isinstance(settings.get("protocol"), dict):
            settings["protocol"] = Protocol(**settings["protocol"])
        return cls(out=folder, db_url=db_url, **settings)

    @property
    def worlds_sha256(self) -> str:
        """SHA-256 of the training and deployment worlds' content (``world_digest``): a resumed run must
        run in the same worlds, not only in files of the same names."""
        digests = f"{world_digest(self.train_world)} {world_digest(self.deploy_world)}"
        return hashlib.sha256(digests.encode()).hexdigest()

    def resume_settings(self) -> dict:
        """The settings a resumed run must share with the stored one (JSON-ready); the collection's settings
        are None where a training log replaces the collection (``UNUSED_WITH_TRAIN_LOG``)."""
        unused = UNUSED_WITH_TRAIN_LOG if self.train_log is not None else ()
        return {key: None if key in unused else asdict(value) if key == "protocol" else value
                for key, value in ((key, getattr(self, key)) for key in RESUME_KEYS)}

    def selected(self) -> list:
        """The run's methods, in registry order."""
        return [method for method in METHODS if method.name in self.methods]

    @property
    def url(self) -> str:
        return self.db_url or sqlite_url(self.out / "episodes.sqlite")
