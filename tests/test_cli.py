"""The command line: fit a CSV, save, summary, exit codes, errors on stderr."""

import os
import stat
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


def _fifo(tmp_path):
    path = tmp_path / "fifo"
    os.mkfifo(path)
    return path


def _directory(tmp_path):
    path = tmp_path / "a_directory"
    path.mkdir()
    return path


def _device(tmp_path):
    path = tmp_path / "null"  # a copy of /dev/null's node: if it were replaced, nothing of the machine's is lost
    try:
        os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except (PermissionError, OSError):
        pytest.skip("creating a device node needs privileges")
    return path


def _link_to_fifo(tmp_path):
    link = tmp_path / "link"
    link.symlink_to(_fifo(tmp_path))
    return link


@pytest.mark.parametrize("make, kind", [(_fifo, "a FIFO"), (_directory, "a directory"),
                                        (_device, "a character device"), (_link_to_fifo, "a FIFO")])
def test_out_must_be_a_regular_file_or_a_new_path(csv, tmp_path, capsys, make, kind):
    path, _ = csv
    target = make(tmp_path)
    before = os.lstat(target)
    assert main(["fit", str(path), "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and f"is {kind}; refusing to write over it" in err and err.count("\n") == 1
    after = os.lstat(target)
    assert (after.st_ino, after.st_mode) == (before.st_ino, before.st_mode)  # untouched
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file was made


def test_saved_models_get_ordinary_permissions(csv, tmp_path):
    path, _ = csv
    old = os.umask(0o022)
    try:
        out = tmp_path / "new.safetensors"
        assert main(["fit", str(path), "--out", str(out), "--max-depth", "1"]) == 0
        assert stat.S_IMODE(os.stat(out).st_mode) == 0o644
        os.umask(0o077)
        private = tmp_path / "private.safetensors"
        assert main(["fit", str(path), "--out", str(private), "--max-depth", "1"]) == 0
        assert stat.S_IMODE(os.stat(private).st_mode) == 0o600
        os.chmod(out, 0o640)  # replacing a file keeps its permissions
        assert main(["fit", str(path), "--out", str(out), "--max-depth", "1"]) == 0
        assert stat.S_IMODE(os.stat(out).st_mode) == 0o640
        load(out)
    finally:
        os.umask(old)


def test_a_symlink_to_a_file_writes_the_file(csv, tmp_path):
    path, _ = csv
    real = tmp_path / "real.safetensors"
    real.write_bytes(b"old")
    link = tmp_path / "model.safetensors"
    link.symlink_to(real)
    assert main(["fit", str(path), "--out", str(link), "--max-depth", "1"]) == 0
    assert link.is_symlink() and load(real).variables == load(link).variables


@pytest.mark.parametrize("option", [["--min-samples-leaf", "inf"], ["--min-samples-leaf", "1e400"],
                                    ["--min-samples-leaf", "nan"], ["--precision", "nan"], ["--max-depth", "-1"]])
def test_out_of_range_settings_exit_2_without_a_traceback(csv, tmp_path, capsys, option):
    path, _ = csv
    assert main(["fit", str(path), "--out", str(tmp_path / "m"), *option]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err


def test_unreadable_csv_names_the_file(tmp_path, capsys):
    bad = tmp_path / "latin.csv"
    bad.write_bytes(b"a,b\n1,x\n\xff\xfe,y\n")
    assert main(["fit", str(bad), "--out", str(tmp_path / "m")]) == 2
    assert f"error: cannot read {bad}: " in capsys.readouterr().err
