import subprocess
import sys
from pathlib import Path

import pandas as pd
from experiment_fakes import FakeJudge, fake_components

import robot.experiment.pipeline
from robot.__main__ import main
from robot.experiment.plan_file import VERDICT_COLUMNS, check_plan_file

ROOT = Path(__file__).resolve().parents[2]


def test_help_and_usage_errors(capsys):
    run = subprocess.run(
        [sys.executable, "-m", "robot", "experiment", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 0 and "--iterations" in run.stdout and "--resume" in run.stdout
    for argv, message in (
        (["experiment", "--out", "x", "--frobnicate"], "unrecognized arguments: --frobnicate"),
        (["experiment"], "required: --out"),
        (["experiment", "--out", "x", "--seeds", "0"], ">= 1"),
        (["experiment", "--out", "x", "--jpt", "medium"], "invalid choice"),
        (["experiment", "--out", "x", "--correct-when", "sometimes"], "invalid choice"),
        (["experiment", "--out", "x", "--prior-weight", "0"], "must be auto or a number in"),
        (["experiment", "--out", "x", "--prior-weight", "often"], "must be auto or a number in"),
        (["experiment", "--out", "x", "--learn-from", "corrections"], "invalid choice"),
        (["test-plans", "f.csv", "--world", "mars", "--out", "v.csv"], "invalid choice"),
    ):
        try:
            main(argv)
        except SystemExit as exit:
            assert exit.code == 2
        assert message in capsys.readouterr().err


def test_experiment_command_prints_both_tables(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(robot.experiment.pipeline, "default_components", lambda config: fake_components())
    argv = [
        "experiment",
        "--out",
        str(tmp_path),
        "--iterations",
        "8",
        "--seeds",
        "2",
        "--successes",
        "10",
        "--no-progress",
        "--no-plots",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "High-quality JPT" in out and "Degraded JPT" in out and "uniform sampling" in out
    assert main(argv) == 1  # the store holds a run: needs --resume
    assert "--resume" in capsys.readouterr().err
    assert main([*argv, "--resume"]) == 0
    assert "resumed to the stored run's size" not in capsys.readouterr().out
    assert main([*argv, "--resume", "--correct-when", "expected-better"]) == 1  # another setting
    assert "correct_when" in capsys.readouterr().err
    assert main([*argv, "--resume", "--learn-from", "draws"]) == 1  # the option reaches the settings
    assert "learn_from" in capsys.readouterr().err
    assert main([*argv, "--resume", "--correct-after", "any"]) == 1
    assert "correct_after" in capsys.readouterr().err
    assert main([*argv[:4], "4", *argv[5:], "--resume"]) == 0  # fewer iterations: the stored run's size
    assert "resumed to the stored run's size (8 iterations, 2 seeds" in capsys.readouterr().out


def test_test_plans_reports_verdicts(tmp_path, capsys):
    plans = pd.DataFrame(
        {
            "plan_id": ["p1", "p2", "p3"],
            "pick_arm": ["LEFT", "RIGHT", "LEFT"],
            "arm_encoded": [0, 1, 0],
            "pick_approach_x": [1.5, 1.3, 1.5],
            "pick_approach_y": [0.0, 0.0, 0.0],
            "place_approach_x": [3.5, 3.5, 3.5],
            "place_approach_y": [0.0, 0.0, 0.3],
            "milk_end_x": [None] * 3,
            "milk_end_y": [None] * 3,
            "milk_end_z": [None] * 3,
        }
    )
    path, out = tmp_path / "plans.csv", tmp_path / "verdicts.csv"
    plans.to_csv(path, index=False)
    counts = check_plan_file(path, "open", out, batch=2, progress=False, judge=FakeJudge("open"))
    assert counts == {None: 1, "grasp": 1, "path": 1}
    remapped = check_plan_file(
        path, "apartment", out, progress=False, judge=FakeJudge("apartment"), coordinates="open"
    )
    assert remapped == counts  # open-world coordinates, tested in the apartment after the remap
    verdicts = pd.read_csv(out)
    assert verdicts.columns.tolist() == list(VERDICT_COLUMNS) and verdicts["passed"].tolist() == [
        True,
        False,
        False,
    ]
    assert verdicts["milk_end_z"].notna().tolist() == [True, False, False]  # grasp, path: never delivered
    bad = tmp_path / "bad.csv"
    plans.drop(columns="pick_arm").to_csv(bad, index=False)
    assert main(["test-plans", str(bad), "--world", "open", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "missing columns ['pick_arm']" in err and "found ['plan_id', 'arm_encoded'" in err
    before = path.read_bytes()
    assert main(["test-plans", str(path), "--world", "open", "--out", str(path)]) == 2
    assert "is the plans file itself" in capsys.readouterr().err and path.read_bytes() == before
    broken_world = tmp_path / "broken.json"
    broken_world.write_text('{"name": "broken"}')
    assert main(["test-plans", str(path), "--world", str(broken_world), "--out", str(out)]) == 2
    assert "broken.json: field 'bounds': missing" in capsys.readouterr().err
