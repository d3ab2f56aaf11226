"""The robot command line and the episode store under bad input: one line on stderr, exit 2 for bad input
or usage, 1 when the work cannot go on; no traceback, nothing half written, one run per store."""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import pytest
from experiment_fakes import FakeJudge, fake_components
from test_experiment import config

import robot.experiment.pipeline
from robot.__main__ import main
from robot.errors import EpisodeStoreError, StoreInUseError
from robot.experiment.episodes import EpisodeStore, sqlite_url
from robot.experiment.pipeline import experiment, open_store
from robot.worlds.loader import load_world

PLANS = "plan_id,pick_arm,arm_encoded,pick_approach_x,pick_approach_y,place_approach_x,place_approach_y,milk_end_x,milk_end_y,milk_end_z\n"  # noqa: E501


def run(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse
        code = exit_.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def test_test_plans_input_and_output_errors(tmp_path, capsys, monkeypatch):
    tested = []
    monkeypatch.setattr(robot.experiment.plan_file, "TesterJudge", lambda world, tau: tested.append(1) or FakeJudge())
    good = tmp_path / "plans.csv"
    good.write_text(PLANS + "p1,LEFT,0,1.5,0.0,3.5,0.0,,,\n")
    binary = tmp_path / "binary.csv"
    binary.write_bytes(b"\xff\xfe\x00bad")
    code, err = run(["test-plans", str(binary), "--world", "open", "--out", str(tmp_path / "v.csv")], capsys)
    assert code == 2 and "binary.csv" in err and err.count("\n") == 1
    code, err = run(["test-plans", str(good), "--world", "open", "--out", str(tmp_path)], capsys)
    assert code == 2 and "is a directory" in err and not tested  # refused before any plan is tested
    code, err = run(["test-plans", str(good), "--world", "open", "--out", str(tmp_path / "no" / "v.csv")], capsys)
    assert code == 1 and "error:" in err
    code, _ = run(["test-plans", str(good), "--world", "open", "--out", str(tmp_path / "v.csv")], capsys)
    assert code == 0 and (tmp_path / "v.csv").read_text().startswith("plan_id")


def test_a_world_warning_is_one_line_on_stderr_and_the_command_goes_on(tmp_path, capsys):
    world = json.loads(Path(load_world("open").source).read_text())
    world["target"]["position"] = [4.1, 0.0, 1.3]  # 0.5 m above the table
    path = tmp_path / "floating.json"
    path.write_text(json.dumps(world))
    plans = tmp_path / "plans.csv"
    plans.write_text(PLANS + "p1,LEFT,0,1.5,0.0,3.5,0.0,,,\n")
    code, err = run(["test-plans", str(plans), "--world", str(path), "--out", str(tmp_path / "v.csv"),
                     "--no-progress"], capsys)
    assert code == 0 and (tmp_path / "v.csv").is_file()
    assert err == (f"warning: {path}: field 'target.position': the target (z = 1.300 m) floats 0.500 m above the "
                   "surface under it (z = 0.800 m)\n")


@pytest.mark.parametrize("argv, message", [
    (["--data-seed", "-5"], ">= 0"),
    (["--tau", "nan"], "finite"),
    (["--methods", "baseline,nope"], "unknown methods"),
    (["--refit-every", "300"], "multiple of the chunk size (256)"),
])
def test_experiment_usage_errors(tmp_path, capsys, argv, message):
    code, err = run(["experiment", "--out", str(tmp_path), *argv], capsys)
    assert code == 2 and message in err


def test_experiment_store_and_output_errors(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(robot.experiment.pipeline, "default_components", lambda config: fake_components())
    base = ["experiment", "--iterations", "4", "--seeds", "1", "--successes", "5", "--no-progress", "--no-plots"]
    a_file = tmp_path / "file"
    a_file.write_text("x")
    code, err = run([*base, "--out", str(a_file)], capsys)
    assert code == 1 and "output folder" in err
    not_a_db = tmp_path / "db.sqlite"
    not_a_db.write_bytes(b"this is not a database" * 100)
    code, err = run([*base, "--out", str(tmp_path / "o1"), "--db", sqlite_url(not_a_db)], capsys)
    assert code == 2 and "cannot open episode store" in err
    code, err = run([*base, "--out", str(tmp_path / "o2"), "--db", "postgresql+nosuchdriver://u@localhost/x"],
                    capsys)
    assert code == 2 and "cannot open episode store" in err


def test_one_run_per_store_and_a_dead_runs_lock_is_taken_over(tmp_path):
    store = EpisodeStore(sqlite_url(tmp_path / "e.sqlite"))
    store.acquire("me:1")
    with pytest.raises(StoreInUseError, match="in use by another run"):
        store.acquire(f"{socket.gethostname()}:{os.getpid()}")
    store.release("me:1")
    store.acquire("host-elsewhere:2")
    with pytest.raises(StoreInUseError):
        store.acquire("me:3")
    store.release("host-elsewhere:2")
    # a lock left by a process of this host that is gone is taken over
    dead = os.fork()
    if dead == 0:
        os._exit(0)
    os.waitpid(dead, 0)
    store.acquire(f"{socket.gethostname()}:{dead}")
    store.acquire(f"{socket.gethostname()}:{os.getpid()}")
    store.close()
    assert issubclass(StoreInUseError, EpisodeStoreError)


def test_a_second_run_is_refused_while_the_first_holds_the_store(tmp_path):
    first = open_store(config(tmp_path, jpts=("high",)), owner="elsewhere:1")
    with pytest.raises(StoreInUseError):
        experiment(config(tmp_path, jpts=("high",), resume=True), fake_components())
    first.release("elsewhere:1")
    first.close()


def test_resume_never_shrinks_the_reported_run(tmp_path):
    experiment(config(tmp_path, jpts=("high",), iterations=24, seeds=3), fake_components())
    summary = experiment(config(tmp_path, jpts=("high",), iterations=8, seeds=1, methods=("baseline",),
                                resume=True), fake_components())
    assert summary["settings"]["iterations"] == 24 and summary["settings"]["seeds"] == 3
    assert summary["high"]["baseline"]["tester_calls"]["n_seeds"] == 3
    assert "causal" in summary["high"]  # every method of the stored run is reported again
