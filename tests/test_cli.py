"""The command line: fit a CSV, save, summary, exit codes, errors on stderr."""

import json
import os
import re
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


@pytest.mark.parametrize(("text", "message"), [
    ("x;y\n0.1;1\n0.2;2\n", "its header 'x;y' is one column; the file is read as comma-separated"),
    ("x,y\n0.1,1,9\n0.2,2,9\n", r"its rows have more fields than its header \(2 columns"),
])
def test_a_csv_that_pandas_would_misread_is_refused(tmp_path, capsys, text, message):
    bad = tmp_path / "bad.csv"
    bad.write_text(text)
    assert main(["fit", str(bad), "--out", str(tmp_path / "m")]) == 2
    assert re.search(message, capsys.readouterr().err) and not (tmp_path / "m").exists()


@pytest.fixture
def pick_log(tmp_path):
    """A log where z >= 0.7 iff x > 0.5 and arm = LEFT, and three rejected plans (one out of support)."""
    rng = np.random.default_rng(0)
    log = pd.DataFrame({"x": rng.uniform(0, 1, 2000), "arm": rng.choice(["LEFT", "RIGHT"], 2000)})
    log["z"] = np.where((log.x > 0.5) & (log.arm == "LEFT"), 0.9, 0.0) + rng.normal(0, 0.01, 2000)
    log.to_csv(tmp_path / "log.csv", index=False)
    pd.DataFrame({"note": ["a", "b", "c"], "arm": ["LEFT", "RIGHT", "LEFT"], "x": [0.2, 0.7, 1.5]}).to_csv(
        tmp_path / "rejected.csv", index=False)
    return tmp_path / "log.csv", tmp_path / "rejected.csv"


def _fitted(log, tmp_path, *options):
    model = tmp_path / "model.safetensors"
    assert main(["fit", str(log), "--min-samples-leaf", "25", "--effect-event", "z=0.7", *options,
                 "--out", str(model)]) == 0
    return model


def test_diagnose_certifies_then_reports_every_plan(pick_log, tmp_path, capsys):
    log, rejected = pick_log
    model = _fitted(log, tmp_path, "--features", "x,arm")
    capsys.readouterr()
    out = tmp_path / "report.jsonl"
    assert main(["diagnose", str(model), str(rejected), "--causes", "x,arm", "--effect", "z", "--success", "0.7",
                 "--rule", "gain", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "support determinism on ['x', 'arm'] PASSED; 3 plans" in printed
    assert printed.count("Failure diagnosis for z in [0.7, inf)") == 3 and "OUT OF SUPPORT" in printed
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert [line["row"] for line in lines] == [0, 1, 2]
    assert lines[1]["plan"] == {"x": 0.7, "arm": "RIGHT"}
    assert [line["diagnosis"]["primary_cause"] for line in lines] == ["x", "arm", "x"]
    assert [line["diagnosis"]["out_of_support"] for line in lines] == [False, False, True]
    low, high = lines[0]["diagnosis"]["causes"][0]["recommended_region"]["x"]
    assert 0.5 <= low < high <= 1.0  # where x succeeds with the left arm
    span_low, span_high = lines[0]["diagnosis"]["causes"][0]["best_pi_region"]["x"]
    assert span_low <= low < high <= span_high  # the span holds the cell (the JPT is deterministic)
    assert "same P(success) on" in printed
    assert lines[1]["diagnosis"]["causes"][1]["recommended_region"] == {"arm": ["LEFT"]}
    assert lines[0]["diagnosis"]["causes"][0]["recommended_probability"] > 0.9


def test_diagnose_stops_on_a_failed_certificate(pick_log, tmp_path, capsys):
    log, rejected = pick_log
    model = _fitted(log, tmp_path)  # the tree may split on z too: children that differ only in z overlap on x
    capsys.readouterr()
    out = tmp_path / "report.jsonl"
    assert main(["diagnose", str(model), str(rejected), "--causes", "x,arm", "--effect", "z", "--success", "0.7",
                 "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "fails the support-determinism certificate on ['x', 'arm']" in err and "overlap jointly" in err
    assert not out.exists()


def test_diagnose_refuses_bad_input_naming_it(pick_log, tmp_path, capsys):
    log, rejected = pick_log
    model = _fitted(log, tmp_path, "--features", "x,arm")
    plans = tmp_path / "plans.csv"

    def run(*argv, csv=rejected):
        capsys.readouterr()
        code = main(["diagnose", str(model), str(csv), "--causes", "x,arm", "--effect", "z", "--success", "0.7",
                     *argv])
        return code, capsys.readouterr().err

    assert run("--causes", "x,nope") == (2, "error: unknown variable 'nope'; the circuit has ['x', 'arm', 'z']\n")
    code, err = run("--success", "LEFT")
    assert code == 2 and "'z' is continuous" in err
    code, err = run("--effect", "arm", "--causes", "x", "--success", "UP")
    assert code == 2 and "['UP'] are not values of 'arm'" in err
    pd.DataFrame({"x": [0.3, 0.4], "arm": ["LEFT", "MID"]}).to_csv(plans, index=False)
    code, err = run(csv=plans)
    assert code == 2 and "plan 1: 'MID' is not a value of 'arm'" in err and "plans.csv" in err
    pd.DataFrame({"x": [0.3, np.nan], "arm": ["LEFT", "LEFT"]}).to_csv(plans, index=False)
    code, err = run(csv=plans)
    assert code == 2 and "plan 1: 'x' is nan" in err
    pd.DataFrame({"x": [0.3]}).to_csv(plans, index=False)
    code, err = run(csv=plans)
    assert code == 2 and "no column for the causes ['arm']" in err
    pd.DataFrame({"x": [], "arm": []}).to_csv(plans, index=False)
    assert run(csv=plans) == (2, f"error: {plans}: no plans (a header row only)\n")
    code, err = run(csv=tmp_path / "missing.csv")
    assert code == 2 and "cannot read" in err
    code, err = run("--out", str(tmp_path))  # a directory: refused before any work
    assert code == 2 and "directory" in err
    model.write_bytes(b"not a model")
    code, err = run()
    assert code == 2 and "model.safetensors" in err


def test_diagnose_reads_a_symbolic_value_that_looks_like_a_number_as_its_name(tmp_path, capsys):
    """Domain {"1", "A", "B"}: a plan's "1" is the value named "1" (not code 1, "A"); a code that is no name
    still works."""
    rng = np.random.default_rng(1)
    log = pd.DataFrame({"x": rng.uniform(0, 1, 600), "tool": rng.choice(["1", "A", "B"], 600)})
    log["z"] = np.where(log.tool == "1", 0.9, 0.0) + rng.normal(0, 0.01, 600)
    log.to_csv(tmp_path / "log.csv", index=False)
    model = _fitted(tmp_path / "log.csv", tmp_path, "--features", "x,tool")
    variable = next(v for v in load(model).variables if v.name == "tool")
    assert set(variable.values) == {"1", "A", "B"}
    pd.DataFrame({"x": [0.5, 0.5], "tool": ["1", str(variable.values.index("B"))]}).to_csv(
        tmp_path / "plans.csv", index=False)
    out = tmp_path / "report.jsonl"
    assert main(["diagnose", str(model), str(tmp_path / "plans.csv"), "--causes", "x,tool", "--effect", "z",
                 "--success", "0.7", "--out", str(out)]) == 0
    plans = [json.loads(line)["plan"]["tool"] for line in out.read_text().splitlines()]
    assert plans == ["1", variable.values.index("B")]
    observed = [json.loads(line)["diagnosis"]["causes"][1]["observed_value"] for line in out.read_text().splitlines()]
    assert observed == ["1", "B"]
