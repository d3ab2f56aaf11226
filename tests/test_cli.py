"""The command line: fit a CSV, save, summary, exit codes, errors on stderr."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from torch_causal_pc import load
from torch_causal_pc.__main__ import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def csv(tmp_path):
    rng = np.random.default_rng(0)
    arm = rng.choice(["LEFT", "RIGHT"], 200)
    frame = pd.DataFrame(
        {
            "x": np.where(arm == "LEFT", rng.uniform(0, 1, 200), rng.uniform(3, 4, 200)),
            "arm": arm,
            "z": rng.normal(0, 1, 200),
        }
    )
    path = tmp_path / "data.csv"
    frame.to_csv(path, index=False)
    return path, frame


def test_fit_saves_a_loadable_model_and_prints_a_summary(csv, tmp_path, capsys):
    path, frame = csv
    out = tmp_path / "model"
    assert main(["fit", str(path), "--min-samples-leaf", "25", "--out", str(out), "--features", "arm,x"]) == 0
    printed = capsys.readouterr().out
    assert "200 rows x 3 variables" in printed and "leaves:" in printed and "depth:" in printed
    assert "splits per variable: x=" in printed and ", z=0" in printed
    model = load(out)
    assert [v.name for v in model.variables] == ["x", "arm", "z"]
    rows = torch.tensor(np.c_[frame["x"], (frame["arm"] == "RIGHT").astype(float), frame["z"]])
    assert torch.isfinite(model.log_likelihood(rows)).all()
    leaves = int(printed.split("leaves: ")[1].split()[0])
    assert model.table.num_components == leaves


def test_settings_chosen_by_cross_validation(csv, tmp_path, capsys):
    path, _ = csv
    out = tmp_path / "model"
    assert main(["fit", str(path), "--min-samples-leaf", "cv", "--smoothing", "cv", "--out", str(out)]) == 0
    assert load(out).table.routing is not None
    assert main(["fit", str(path), "--smoothing", "0.3", "--out", str(out)]) == 0
    assert main(["fit", str(path), "--smoothing", "1.5", "--out", str(out)]) == 2
    assert "smoothing" in capsys.readouterr().err


def test_bad_input_exits_2_with_message_on_stderr(csv, tmp_path, capsys):
    path, _ = csv
    out = str(tmp_path / "m")
    assert main(["fit", str(tmp_path / "missing.csv"), "--out", out]) == 2
    assert "error:" in capsys.readouterr().err
    assert main(["fit", str(path), "--out", out, "--features", "nope"]) == 2
    assert "unknown variable 'nope'" in capsys.readouterr().err
    nan = tmp_path / "nan.csv"
    nan.write_text("a,b\n1,2\n,3\n4,5\n")
    assert main(["fit", str(nan), "--out", out]) == 2
    assert "1 of 3 rows hold NaN (in columns ['a'])" in capsys.readouterr().err
    assert main(["fit", str(nan), "--out", out, "--dropna"]) == 0


def test_usage_errors_exit_2(csv):
    path, _ = csv
    with pytest.raises(SystemExit) as info:
        main(["fit", str(path)])  # --out missing
    assert info.value.code == 2
    with pytest.raises(SystemExit) as info:
        main(["fit", str(path), "--out", "m", "--min-samples-leaf", "many"])
    assert info.value.code == 2


def test_module_entry_point_help():
    done = subprocess.run(
        [sys.executable, "-m", "torch_causal_pc", "fit", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={"PYTHONPATH": str(ROOT)},
        timeout=120,
    )
    assert done.returncode == 0
    assert "--min-samples-leaf" in done.stdout and "--out" in done.stdout


def test_an_unwritable_model_path_exits_1(csv, tmp_path, capsys):
    path, _ = csv
    assert main(["fit", str(path), "--out", str(tmp_path / "no" / "such" / "dir" / "m")]) == 1
    assert "error:" in capsys.readouterr().err
