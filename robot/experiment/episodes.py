"""The robot's memory: every executed attempt as one episode row, in a SQL database via SQLAlchemy.

SQLite by default (``sqlite:///DIR/episodes.sqlite``); any SQLAlchemy URL works with the same code (tested
on PostgreSQL through ``postgresql+pg8000://``). Rows are written in transactions, one per completed chunk of
work, so an interrupted run leaves only whole chunks behind and can be resumed from them.

The CSV exchange format is the column layout of the paper's published data (:data:`PAPER_COLUMNS`).
"""

from __future__ import annotations

import json
import math
import os
import socket
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import sqlalchemy as sa

from robot.errors import EpisodeStoreError, StoreInUseError
from robot.tester.stages import STAGES
from torch_causal_pc.core.files import atomic_write

PAPER_COLUMNS = (
    "plan_id",
    "pick_arm",
    "arm_encoded",
    "pick_approach_x",
    "pick_approach_y",
    "place_approach_x",
    "place_approach_y",
    "milk_end_x",
    "milk_end_y",
    "milk_end_z",
)
ARM_NAMES = ("LEFT", "RIGHT")  # arm_encoded 0 / 1, the order of the planner's arm variable
PLAN_FIELDS = ("pick_approach_x", "pick_approach_y", "place_approach_x", "place_approach_y")

_metadata = sa.MetaData()
EPISODES = sa.Table(
    "episodes",
    _metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("run", sa.String(64), nullable=False, index=True),  # "collect" or "<jpt>/<method>"
    sa.Column("plan_id", sa.String(128), nullable=False, unique=True),
    sa.Column("world", sa.String(64), nullable=False),
    sa.Column("method", sa.String(32), nullable=False),  # uniform | baseline | causal | csv
    sa.Column("jpt", sa.String(32)),
    sa.Column("seed", sa.Integer, nullable=False),
    sa.Column("iteration", sa.Integer, nullable=False),
    sa.Column("attempt", sa.Integer, nullable=False),
    sa.Column("pick_arm", sa.String(8), nullable=False),
    *(sa.Column(name, sa.Float, nullable=False) for name in PLAN_FIELDS),
    sa.Column("passed", sa.Boolean, nullable=False),
    sa.Column("first_failing_stage", sa.String(64)),
    sa.Column("milk_end_x", sa.Float),
    sa.Column("milk_end_y", sa.Float),
    sa.Column("milk_end_z", sa.Float),
    sa.Column("time_s", sa.Float, nullable=False),  # tester time charged to this attempt
    sa.Column("prep_time_s", sa.Float, nullable=False),  # sampling + diagnosis + correction before it
    sa.Column("learn_time_s", sa.Float, nullable=False),  # an adaptive planner learning from this verdict
    sa.Column("corrected", sa.Boolean, nullable=False),
    sa.Column("out_of_support", sa.Boolean, nullable=False),
    sa.Column("reason", sa.Text, nullable=False),
    sa.Column("diagnosis", sa.Text),  # JSON, for rejections the causal loop diagnosed
)
META = sa.Table(
    "meta",
    _metadata,
    sa.Column("key", sa.String(128), primary_key=True),
    sa.Column("value", sa.Text, nullable=False),
)
COLUMNS = tuple(c.name for c in EPISODES.columns if c.name != "id")
LOCK = "run lock"  # the meta key a running experiment holds


def sqlite_url(path: str | Path) -> str:
    """The SQLAlchemy URL of a SQLite database file."""
    return f"sqlite:///{Path(path).resolve()}"


class EpisodeStore:
    """Episodes and run metadata in one database. ``url``: any SQLAlchemy URL (the tables are created)."""

    def __init__(self, url: str):
        try:
            self.engine = sa.create_engine(url, future=True)
            _metadata.create_all(self.engine)
            stored = {column["name"] for column in sa.inspect(self.engine).get_columns("episodes")}
        except (sa.exc.SQLAlchemyError, ImportError) as error:  # bad URL, missing driver, no server, not a DB
            reason = str(error).splitlines()[0]
            raise EpisodeStoreError(f"cannot open episode store {url!r}: {type(error).__name__}: {reason}") from error
        missing = [name for name in COLUMNS if name not in stored]
        if missing:
            raise EpisodeStoreError(
                f"episode store {url!r} was written by an older version (no columns {missing}); use a new --out"
            )
        self.url = url

    def close(self) -> None:
        self.engine.dispose()

    def add(self, rows: Iterable[Mapping[str, Any]], meta: Mapping[str, Any] | None = None) -> int:
        """Insert episode ``rows`` (and set ``meta`` keys) in one transaction; returns the row count."""
        records = [_checked(row, k) for k, row in enumerate(rows)]
        try:
            with self.engine.begin() as connection:
                if records:
                    connection.execute(EPISODES.insert(), records)
                for key, value in (meta or {}).items():
                    _put_meta(connection, key, value)
        except sa.exc.IntegrityError as error:
            raise EpisodeStoreError(
                f"episodes not stored (nothing of this batch was kept): {error.orig}"
            ) from error
        return len(records)

    def episodes(self, run: str | None = None, seed: int | None = None) -> pd.DataFrame:
        """All episodes (of one ``run`` / ``seed`` when given) in insertion order, one column per field."""
        query = sa.select(*(EPISODES.c[name] for name in COLUMNS)).order_by(EPISODES.c.id)
        if run is not None:
            query = query.where(EPISODES.c.run == run)
        if seed is not None:
            query = query.where(EPISODES.c.seed == seed)
        with self.engine.connect() as connection:
            frame = pd.DataFrame(connection.execute(query).fetchall(), columns=list(COLUMNS))
        return frame.astype({"passed": bool, "corrected": bool, "out_of_support": bool})

    def done_iterations(self, run: str, seed: int) -> set[int]:
        """The iterations of ``run`` and ``seed`` already stored (each chunk is stored whole)."""
        query = (
            sa.select(EPISODES.c.iteration).where(EPISODES.c.run == run, EPISODES.c.seed == seed).distinct()
        )
        with self.engine.connect() as connection:
            return {int(value) for (value,) in connection.execute(query)}

    def count(self, run: str | None = None) -> int:
        query = sa.select(sa.func.count()).select_from(EPISODES)
        if run is not None:
            query = query.where(EPISODES.c.run == run)
        with self.engine.connect() as connection:
            return int(connection.execute(query).scalar_one())

    def acquire(self, owner: str) -> None:
        """Take the store's run lock for ``owner`` (one run at a time writes a store).

        Raises:
            StoreInUseError: another run holds the lock (names it); a lock left by a run that died on this
                host (its process is gone) is taken over.
        """
        try:
            with self.engine.begin() as connection:
                connection.execute(META.insert(), {"key": LOCK, "value": json.dumps(owner)})
            return
        except sa.exc.IntegrityError:
            holder = self.get_meta(LOCK)
        if _process_gone(holder):
            with self.engine.begin() as connection:
                updated = connection.execute(
                    META.update().where(META.c.key == LOCK, META.c.value == json.dumps(holder)),
                    {"value": json.dumps(owner)},
                ).rowcount
            if updated == 1:
                return
            holder = self.get_meta(LOCK)
        raise StoreInUseError(
            f"{self.url} is in use by another run ({holder}); wait for it to finish, or use another --out / --db"
        )

    def release(self, owner: str) -> None:
        """Give the run lock back (only if ``owner`` holds it)."""
        with self.engine.begin() as connection:
            connection.execute(META.delete().where(META.c.key == LOCK, META.c.value == json.dumps(owner)))

    def get_meta(self, key: str, default: Any = None) -> Any:
        with self.engine.connect() as connection:
            value = connection.execute(sa.select(META.c.value).where(META.c.key == key)).scalar_one_or_none()
        return default if value is None else json.loads(value)

    def meta_items(self, prefix: str) -> dict[str, Any]:
        """Every meta key that starts with ``prefix`` and its value."""
        with self.engine.connect() as connection:
            matching = META.c.key.startswith(prefix, autoescape=True)
            found = connection.execute(sa.select(META.c.key, META.c.value).where(matching))
            return {key: json.loads(value) for key, value in found}

    def set_meta(self, key: str, value: Any) -> None:
        with self.engine.begin() as connection:
            _put_meta(connection, key, value)


def lock_owner() -> str:
    """This process as a lock holder: ``host:pid``."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _process_gone(holder: Any) -> bool:
    """The lock holder ``host:pid`` is a process of this host that no longer runs."""
    host, _, pid = str(holder).rpartition(":")
    if host != socket.gethostname() or not pid.isdigit():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # it exists, as another user's process
        return False
    return False


def _put_meta(connection: sa.Connection, key: str, value: Any) -> None:
    connection.execute(META.delete().where(META.c.key == key))
    connection.execute(META.insert(), {"key": key, "value": json.dumps(value)})


def _checked(row: Mapping[str, Any], k: int) -> dict[str, Any]:
    """One episode row with every column present and typed (EpisodeStoreError naming row and column)."""
    missing = [name for name in COLUMNS if name not in row]
    if missing:
        raise EpisodeStoreError(f"episode row {k}: missing columns {missing}")
    record = dict(row)
    if record["pick_arm"] not in ARM_NAMES:
        raise EpisodeStoreError(f"episode row {k}: pick_arm {record['pick_arm']!r} is not one of {ARM_NAMES}")
    for name in PLAN_FIELDS:
        value = float(record[name])
        if not math.isfinite(value):
            raise EpisodeStoreError(f"episode row {k}: {name} = {value} is not finite")
        record[name] = value
    for name in ("milk_end_x", "milk_end_y", "milk_end_z"):
        value = record[name]
        record[name] = None if value is None or not math.isfinite(float(value)) else float(value)
    for name in ("passed", "corrected", "out_of_support"):
        record[name] = bool(record[name])
    for name in ("seed", "iteration", "attempt"):
        record[name] = int(record[name])
    for name in ("time_s", "prep_time_s", "learn_time_s"):
        record[name] = float(record[name])
    return record


def completed(passed: np.ndarray, stages: list[str | None]) -> np.ndarray:
    """``[N]`` bool: the attempt ran to its end (it passed, or failed at a stage judged on the delivered
    object, ``Stage.judges_outcome``)."""
    outcome = {stage.name for stage in STAGES if stage.judges_outcome}
    return passed | np.array([stage in outcome for stage in stages], dtype=bool)


def export_csv(episodes: pd.DataFrame, path: str | Path) -> int:
    """Write episodes in the paper's column format (:data:`PAPER_COLUMNS`); returns the row count. The final
    position (milk_end_*) is left empty where the attempt did not run to its end (it stopped at a geometric
    stage, so the carton was never delivered), as a log of executions would record it; ``read_csv`` and a
    training log (``robot.experiment.training_log``) read it back with the same verdicts and effects."""
    frame = episodes.loc[:, ["plan_id", "pick_arm", *PLAN_FIELDS, "milk_end_x", "milk_end_y", "milk_end_z"]].copy()
    delivered = completed(episodes["passed"].to_numpy(dtype=bool), episodes["first_failing_stage"].tolist())
    frame.loc[~delivered, ["milk_end_x", "milk_end_y", "milk_end_z"]] = np.nan
    frame.insert(2, "arm_encoded", frame["pick_arm"].map(ARM_NAMES.index))
    columns = frame.loc[:, list(PAPER_COLUMNS)]
    atomic_write(path, lambda temporary: columns.to_csv(temporary, index=False))
    return len(frame)


def read_csv(path: str | Path) -> pd.DataFrame:
    """Plans in the paper's column format, validated. The milk_end_* columns may be empty (untested plans).

    Raises :class:`EpisodeStoreError` naming the file, row (1-based, after the header) and column."""
    path = Path(path)
    try:
        frame = pd.read_csv(path, dtype={"plan_id": str, "pick_arm": str})
    except (OSError, UnicodeDecodeError, pd.errors.ParserError, pd.errors.EmptyDataError) as error:
        raise EpisodeStoreError(f"{path}: cannot read CSV: {error}") from error
    missing = [name for name in PAPER_COLUMNS if name not in frame.columns]
    if missing:
        raise EpisodeStoreError(f"{path}: missing columns {missing} (expected {list(PAPER_COLUMNS)}, found "
                                f"{[str(c) for c in frame.columns][:12]}; comma-separated, names as given)")
    if frame.empty:
        raise EpisodeStoreError(f"{path}: no rows")
    arm = frame["pick_arm"].astype(str).str.strip().str.upper()
    bad = ~arm.isin(ARM_NAMES)
    _fail_rows(path, bad, "pick_arm", f"not one of {ARM_NAMES}")
    encoded = pd.to_numeric(frame["arm_encoded"], errors="coerce")
    _fail_rows(
        path, encoded != arm.map(ARM_NAMES.index), "arm_encoded", "does not match pick_arm (LEFT=0, RIGHT=1)"
    )
    for name in (*PLAN_FIELDS, "milk_end_x", "milk_end_y", "milk_end_z"):
        values = pd.to_numeric(frame[name], errors="coerce")
        nonnumeric = values.isna() & frame[name].notna()
        required = name in PLAN_FIELDS
        _fail_rows(
            path,
            nonnumeric | (values.isna() if required else False) | values.isin([math.inf, -math.inf]),
            name,
            "is not a finite number",
        )
        frame[name] = values.astype(float)
    _fail_rows(path, frame["plan_id"].isna(), "plan_id", "is empty")
    _fail_rows(path, frame["plan_id"].duplicated(), "plan_id", "is a duplicate")
    frame["pick_arm"] = arm
    frame["arm_encoded"] = encoded.astype(int)
    return frame.loc[:, list(PAPER_COLUMNS)].reset_index(drop=True)


def _fail_rows(path: Path, bad: pd.Series, column: str, problem: str) -> None:
    if bool(bad.any()):
        rows = [int(k) + 1 for k in bad.to_numpy().nonzero()[0][:5]]
        raise EpisodeStoreError(f"{path}: column {column!r} {problem} in rows {rows} ({int(bad.sum())} rows; "
                                "row 1 is the first below the header)")
