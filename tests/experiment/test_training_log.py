"""A log of executed plans as the training data (``--train-log``): the same rows as the collection it records,
its verdicts read off the final height, resumable, bad logs refused naming the file."""

import numpy as np
import pandas as pd
import pytest
import torch
from test_experiment import config

from robot.__main__ import main
from robot.errors import EpisodeStoreError, ExperimentError
from robot.experiment.episodes import PAPER_COLUMNS, export_csv
from robot.experiment.pipeline import COLLECT_RUN, collect, default_components, import_log, open_store
from robot.experiment.training import training_data
from robot.experiment.training_log import LOGGED_FAILURE


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    """A small collection in the open world with the PR2 tester, and its export in the paper's format."""
    folder = tmp_path_factory.mktemp("collected")
    settings = config(folder / "run", successes=6, collect_batch=32)
    store = open_store(settings)
    try:
        counts = collect(store, settings, default_components(settings))
        episodes = store.episodes(COLLECT_RUN)
    finally:
        store.close()
    export_csv(episodes, folder / "log.csv")
    return counts, episodes, folder / "log.csv"


def _imported(folder, log, **overrides):
    settings = config(folder, train_log=str(log), **overrides)
    store = open_store(settings)
    try:
        return import_log(store, settings), store.episodes(COLLECT_RUN)
    finally:
        store.close()


@pytest.mark.parametrize("effect", ["z", "success"])
def test_the_log_of_a_collection_trains_on_the_same_rows(collected, tmp_path, effect):
    counts, episodes, log = collected
    imported_counts, imported = _imported(tmp_path, log)
    for key in ("attempts", "successes"):
        assert imported_counts[key] == counts[key]
    assert imported_counts["source"] == str(log) and counts["source"] == "uniform"
    assert torch.equal(training_data(imported, effect), training_data(episodes, effect))
    assert imported["passed"].tolist() == episodes["passed"].tolist()
    failed = ~episodes["passed"]
    assert failed.any() and (imported["first_failing_stage"][failed] == LOGGED_FAILURE).all()  # geometric failures
    assert imported["reason"].iloc[0] == f"logged as plan {episodes['plan_id'].iloc[0]}"


def test_a_final_height_below_tau_is_an_outcome_failure_with_its_height(tmp_path):
    log = tmp_path / "log.csv"
    pd.DataFrame({
        "plan_id": ["a", "b", "c"], "pick_arm": ["LEFT", "RIGHT", "left"], "arm_encoded": [0, 1, 0],
        "pick_approach_x": [1.5, 1.6, 1.4], "pick_approach_y": [0.0, 0.1, -0.1],
        "place_approach_x": [3.6, 3.5, 3.4], "place_approach_y": [0.0, 0.2, 0.1],
        "milk_end_x": [4.1, 3.9, None], "milk_end_y": [0.0, 0.5, None], "milk_end_z": [0.9, 0.1, None],
    }).to_csv(log, index=False)
    counts, imported = _imported(tmp_path / "run", log)
    assert (counts["attempts"], counts["successes"]) == (3, 1)
    assert imported["first_failing_stage"].fillna("passed").tolist() == ["passed", "placed_height", LOGGED_FAILURE]
    data = training_data(imported, "z")
    assert data[:, 5].tolist() == [0.9, 0.1, 0.0]
    assert data[:, 4].tolist() == [0.0, 1.0, 0.0]  # RIGHT = 1
    assert np.allclose(data[:, :4].numpy(), [[1.5, 0.0, 3.6, 0.0], [1.6, 0.1, 3.5, 0.2], [1.4, -0.1, 3.4, 0.1]])


def test_a_log_in_another_frame_is_refused_naming_the_row(tmp_path, collected):
    """Approaches outside the training world's bounds (a log in the apartment's frame, or in cm) are no plans
    of that world."""
    _, episodes, log = collected
    frame = pd.read_csv(log)
    frame.loc[3:, "place_approach_y"] += 4.0  # the apartment's frame: the table 4 m further in y
    shifted = tmp_path / "shifted.csv"
    frame.to_csv(shifted, index=False)
    outside = rf"the training world 'open' .*as do {len(frame) - 3} of {len(frame)} rows"
    row = rf"{shifted}: row 4 \(plan .*; row 1 is the first below the header\): the table approach .* lies outside "
    with pytest.raises(EpisodeStoreError, match=row + outside):
        _imported(tmp_path / "run", shifted)


def test_a_log_without_a_success_or_a_file_is_refused_naming_it(tmp_path, collected):
    _, episodes, _ = collected
    failures = tmp_path / "failures.csv"
    export_csv(episodes[~episodes["passed"]], failures)
    with pytest.raises(EpisodeStoreError, match=rf"{failures}: no plan of the log succeeded .*no final height"):
        _imported(tmp_path / "a", failures)
    with pytest.raises(EpisodeStoreError, match="missing.csv: cannot read the training log"):
        config(tmp_path / "b", train_log=str(tmp_path / "missing.csv"))
    broken = tmp_path / "broken.csv"
    pd.DataFrame({name: [1.0] for name in PAPER_COLUMNS if name != "milk_end_z"}).to_csv(broken, index=False)
    with pytest.raises(EpisodeStoreError, match=r"broken.csv: missing columns \['milk_end_z'\]"):
        _imported(tmp_path / "c", broken)


def test_a_resumed_run_keeps_its_log_and_refuses_another(tmp_path, collected):
    _, episodes, log = collected
    copy = tmp_path / "log.csv"
    copy.write_bytes(log.read_bytes())
    first, _ = _imported(tmp_path / "run", copy)
    again, stored = _imported(tmp_path / "run", copy, resume=True)
    assert again == first and len(stored) == len(episodes)  # stored once
    frame = pd.read_csv(copy)
    frame.loc[0, "pick_approach_x"] += 0.01
    frame.to_csv(copy, index=False)
    with pytest.raises(ExperimentError, match="settings differ.*train_log_sha256"):
        _imported(tmp_path / "run", copy, resume=True)


def test_a_run_on_a_log_resumes_whatever_the_unused_collection_settings(tmp_path, collected):
    """``successes`` and ``collect_batch`` say how a collection runs; a log replaces it, so they are no
    resume settings there, also for a store written when they were recorded."""
    _, episodes, log = collected
    _imported(tmp_path / "run", log, successes=6)
    _, stored = _imported(tmp_path / "run", log, successes=1742, collect_batch=64, resume=True)
    assert len(stored) == len(episodes)
    store = open_store(config(tmp_path / "run", train_log=str(log), resume=True))
    assert store.get_meta("settings")["successes"] is None
    store.set_meta("settings", {**store.get_meta("settings"), "successes": 6, "collect_batch": 16})  # older
    store.close()
    _imported(tmp_path / "run", log, resume=True)
    with pytest.raises(ExperimentError, match="settings differ.*tau"):
        _imported(tmp_path / "run", log, tau=0.5, resume=True)


@pytest.mark.filterwarnings("ignore:.*rows are fewer than 2 x min_samples_leaf")  # a small log: one leaf
def test_the_command_line_trains_on_a_log(tmp_path, collected, capsys):
    _, _, log = collected
    argv = ["experiment", "--train-log", str(log), "--iterations", "3", "--seeds", "1", "--jpt", "high",
            "--methods", "baseline,causal", "--out", str(tmp_path / "run"), "--no-progress", "--no-plots"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert f"training log {log} (open frame):" in out and "High-quality JPT" in out
    assert main([*argv[:2], str(tmp_path / "nope.csv"), *argv[3:-4], "--out", str(tmp_path / "other")]) == 2
    assert "nope.csv: cannot read the training log" in capsys.readouterr().err
