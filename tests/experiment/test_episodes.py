import math
import os
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path

import pandas as pd
import pytest

from robot.experiment.episodes import (
    COLUMNS,
    PAPER_COLUMNS,
    EpisodeStore,
    EpisodeStoreError,
    export_csv,
    read_csv,
    sqlite_url,
)


def row(k, **overrides):
    base = {
        "run": "collect",
        "plan_id": f"collect/s0/i0/a{k}",
        "world": "open",
        "method": "uniform",
        "jpt": None,
        "seed": 0,
        "iteration": 0,
        "attempt": k,
        "pick_arm": "LEFT" if k % 2 else "RIGHT",
        "pick_approach_x": 1.2 + k / 100,
        "pick_approach_y": -0.1,
        "place_approach_x": 3.5,
        "place_approach_y": 0.05 * k,
        "passed": k % 3 == 0,
        "first_failing_stage": None if k % 3 == 0 else "grasp",
        "milk_end_x": math.nan,
        "milk_end_y": None,
        "milk_end_z": 0.9 if k % 3 == 0 else 0.1,
        "time_s": 0.01,
        "prep_time_s": 0.0,
        "learn_time_s": 0.0,
        "corrected": False,
        "out_of_support": False,
        "reason": "r",
        "diagnosis": None,
    }
    base.update(overrides)
    return base


def exercise(store):
    assert store.add([row(k) for k in range(1, 7)], meta={"settings": {"a": 1}}) == 6
    store.add(
        [
            row(
                k,
                run="high/causal",
                plan_id=f"x{k}",
                seed=1,
                iteration=k // 2,
                corrected=True,
                diagnosis='{"primary": "table_y"}',
            )
            for k in range(4)
        ]
    )
    frame = store.episodes("collect")
    assert list(frame.columns) == list(COLUMNS) and len(frame) == 6 and store.count() == 10
    assert frame["passed"].tolist() == [k % 3 == 0 for k in range(1, 7)]
    assert frame["milk_end_x"].isna().all() and frame["first_failing_stage"].iloc[0] == "grasp"
    assert (
        store.done_iterations("high/causal", 1) == {0, 1} and store.done_iterations("high/causal", 0) == set()
    )
    assert store.get_meta("settings") == {"a": 1} and store.get_meta("missing", 7) == 7
    store.set_meta("settings", {"a": 2})
    assert store.get_meta("settings") == {"a": 2}
    with pytest.raises(EpisodeStoreError, match="nothing of this batch"):  # a duplicate plan id
        store.add([row(10, plan_id="fresh"), row(11, plan_id="x1")])
    assert store.count() == 10


def test_sqlite_store_round_trip(tmp_path):
    path = tmp_path / "episodes.sqlite"
    exercise(EpisodeStore(sqlite_url(path)))
    assert path.exists() and EpisodeStore(sqlite_url(path)).count() == 10  # a real file, reopened


def test_bad_rows_name_row_and_column(tmp_path):
    store = EpisodeStore(sqlite_url(tmp_path / "e.sqlite"))
    with pytest.raises(EpisodeStoreError, match="row 1: pick_arm 'UP'"):
        store.add([row(1), row(2, pick_arm="UP")])
    with pytest.raises(EpisodeStoreError, match="row 0: place_approach_y = nan"):
        store.add([row(1, place_approach_y=math.nan)])
    bad = row(1)
    del bad["seed"]
    with pytest.raises(EpisodeStoreError, match=r"missing columns \['seed'\]"):
        store.add([bad])
    assert store.count() == 0
    with pytest.raises(EpisodeStoreError, match="cannot open"):
        EpisodeStore("nosuchdb://x")


def test_csv_round_trip_in_the_paper_format(tmp_path):
    store = EpisodeStore(sqlite_url(tmp_path / "e.sqlite"))
    store.add([row(k) for k in range(1, 7)])
    path = tmp_path / "plans.csv"
    assert export_csv(store.episodes(), path) == 6
    assert pd.read_csv(path).columns.tolist() == list(PAPER_COLUMNS)
    back = read_csv(path)
    original = store.episodes()
    assert back["plan_id"].tolist() == original["plan_id"].tolist()
    assert back["arm_encoded"].tolist() == [0 if a == "LEFT" else 1 for a in original["pick_arm"]]
    for name in ("pick_approach_x", "place_approach_y"):
        assert back[name].tolist() == pytest.approx(original[name].tolist())
    # a grasp failure never delivered the carton: the log records no final position for it
    delivered = original["passed"].to_numpy()
    assert back["milk_end_z"][delivered].tolist() == pytest.approx(original["milk_end_z"][delivered].tolist())
    assert back["milk_end_z"][~delivered].isna().all()


def test_arm_names_are_read_whatever_their_case_and_padding(tmp_path):
    path = tmp_path / "plans.csv"
    pd.DataFrame({"plan_id": ["a", "b", "c"], "pick_arm": [" left", "Right ", "LEFT"], "arm_encoded": [0, 1, 0],
                  "pick_approach_x": [1.5] * 3, "pick_approach_y": [0.0] * 3, "place_approach_x": [3.5] * 3,
                  "place_approach_y": [0.0] * 3, "milk_end_x": [None] * 3, "milk_end_y": [None] * 3,
                  "milk_end_z": [None] * 3}).to_csv(path, index=False)
    assert read_csv(path)["pick_arm"].tolist() == ["LEFT", "RIGHT", "LEFT"]


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda f: f.drop(columns="milk_end_z"), "missing columns"),
        (lambda f: f.assign(pick_arm=["LEFT", "UP"]), r"'pick_arm' not one of .* rows \[2\]"),
        (lambda f: f.assign(arm_encoded=[1, 1]), r"'arm_encoded' does not match .* rows \[1\]"),
        (
            lambda f: f.assign(place_approach_x=["3.5", "abc"]),
            r"'place_approach_x' is not a finite .* rows \[2\]",
        ),
        (
            lambda f: f.assign(pick_approach_y=[math.nan, 0.1]),
            r"'pick_approach_y' is not a finite .* rows \[1\]",
        ),
        (lambda f: f.assign(plan_id=["a", "a"]), "duplicate"),
        (lambda f: f.iloc[:0], "no rows"),
    ],
)
def test_bad_csv_names_file_row_and_column(tmp_path, edit, message):
    good = pd.DataFrame(
        {
            "plan_id": ["a", "b"],
            "pick_arm": ["LEFT", "RIGHT"],
            "arm_encoded": [0, 1],
            "pick_approach_x": [1.5, 1.6],
            "pick_approach_y": [0.0, 0.1],
            "place_approach_x": [3.5, 3.4],
            "place_approach_y": [0.0, 0.2],
            "milk_end_x": [None, None],
            "milk_end_y": [None, None],
            "milk_end_z": [None, 0.9],
        }
    )
    assert len(read_csv(_write(tmp_path, good))) == 2  # empty milk_end_* are allowed
    with pytest.raises(EpisodeStoreError, match=message):
        read_csv(_write(tmp_path, edit(good)))
    with pytest.raises(EpisodeStoreError, match="cannot read"):
        read_csv(tmp_path / "missing.csv")


def _write(tmp_path, frame):
    path = tmp_path / "plans.csv"
    frame.to_csv(path, index=False)
    return path


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def postgres_url():
    """A throwaway local PostgreSQL server (initdb + pg_ctl, as user postgres when run as root); skips when
    no driver, no server binaries or no way to start one."""
    pytest.importorskip("pg8000")
    initdb, pg_ctl = shutil.which("initdb"), shutil.which("pg_ctl")
    if not (initdb and pg_ctl):
        pytest.skip("no PostgreSQL server binaries (initdb, pg_ctl)")
    prefix = ["runuser", "-u", "postgres", "--"] if os.geteuid() == 0 else []
    if prefix and not shutil.which("runuser"):
        pytest.skip("running as root without runuser")
    tmp_path = Path(tempfile.mkdtemp(prefix="episodes-pg-"))  # world-accessible, unlike pytest's tmp_path
    os.chmod(tmp_path, 0o777)
    data = tmp_path / "pgdata"
    port = _free_port()
    try:
        subprocess.run(
            [*prefix, initdb, "--no-sync", "-D", str(data), "-A", "trust", "-U", "postgres"],
            check=True,
            capture_output=True,
            timeout=60,
        )
        subprocess.run(
            [
                *prefix,
                pg_ctl,
                "-D",
                str(data),
                "-w",
                "-l",
                str(tmp_path / "pg.log"),
                "-o",
                f"-p {port} -k {tmp_path} -h 127.0.0.1",
                "start",
            ],
            check=True,
            capture_output=True,
            timeout=60,
        )
    except (subprocess.SubprocessError, OSError) as error:
        shutil.rmtree(tmp_path, ignore_errors=True)
        pytest.skip(f"cannot start a local PostgreSQL server: {error}")
    yield f"postgresql+pg8000://postgres@127.0.0.1:{port}/postgres"
    subprocess.run(
        [*prefix, pg_ctl, "-D", str(data), "-m", "immediate", "-w", "stop"], capture_output=True, timeout=60
    )
    shutil.rmtree(tmp_path, ignore_errors=True)


def test_postgresql_store_with_the_same_code(postgres_url):
    store = EpisodeStore(postgres_url)
    exercise(store)
    store.close()
