"""The published code's choices: clamping into the feasible boxes, snapping colliding approach points to the
nearest free point, the midpoint correction, and the protocol switches on the command line."""

import json
import math
import time
from pathlib import Path

import pytest
import torch
from experiment_fakes import fake_components
from test_experiment import config

from robot.__main__ import main, parser, protocol
from robot.errors import ExperimentError, WorldFileError
from robot.experiment.config import PROTOCOLS, Protocol
from robot.experiment.loop import generator
from robot.experiment.pipeline import experiment, uniform_plans
from robot.experiment.planner import MIDPOINT_STEP, CausalDiagnoser
from robot.experiment.protocol import CLAMP_BOXES, SNAP_STEP, clamp, clamp_boxes, snap
from robot.experiment.training import JPT_SETTINGS, fit_planner_jpt


def test_clamp_into_the_published_boxes():
    plans = torch.tensor([[0.0, 9.0, 4.3, 3.0, 1.0], [1.5, 2.5, 4.2, 4.0, 0.0]], dtype=torch.float64)
    clamped = clamp(plans, clamp_boxes("apartment"))
    assert clamped.tolist() == [[1.2, 2.7, 4.3, 3.95, 1.0], [1.5, 2.5, 4.2, 4.0, 0.0]]
    assert clamp_boxes("robot/worlds/apartment.json") == CLAMP_BOXES["apartment"]
    with pytest.raises(WorldFileError, match="no clamp boxes"):
        clamp_boxes("open")


def test_clamp_boxes_follow_the_world_content_not_its_name(tmp_path):
    """A reformatted copy of the apartment anywhere has its boxes; a moved apartment named apartment.json has
    none, and a paper-code run in it is refused before anything is collected (exit 2)."""
    data = json.loads(Path("robot/worlds/apartment.json").read_text())
    copy = tmp_path / "mine.json"
    copy.write_text(json.dumps(data, indent=1, sort_keys=True))
    assert clamp_boxes(copy) == CLAMP_BOXES["apartment"]
    data["object"]["position"][0] += 1.0
    (tmp_path / "moved").mkdir()
    moved = tmp_path / "moved" / "apartment.json"
    moved.write_text(json.dumps(data))
    with pytest.raises(WorldFileError, match="another world, so it has no clamp boxes"):
        clamp_boxes(moved)
    started = time.perf_counter()
    code = main(["experiment", "--protocol", "paper-code", "--deploy-world", str(moved), "--out",
                 str(tmp_path / "run"), "--no-progress", "--workers", "1"])
    assert code == 2 and time.perf_counter() - started < 30


def test_snap_moves_a_colliding_point_to_the_first_free_point_of_the_smallest_ring():
    def free(xy, approach):  # free right of x = 1.0 at the counter; everything free at the table
        return xy[:, 0] > 1.0 if approach == "counter" else torch.ones(len(xy), dtype=torch.bool)

    plans = torch.tensor([[0.92, 0.5, 3.0, 0.0, 0.0], [1.5, 0.5, 3.0, 0.0, 1.0], [-5.0, 0.0, 3.0, 0.0, 0.0]],
                         dtype=torch.float64)
    snapped = snap(plans, free)
    # 0.92 + 0.05 is still blocked, 0.92 + 0.10 is free: ring 2, direction 0 (along +x)
    assert snapped[0, :2].tolist() == pytest.approx([0.92 + 2 * SNAP_STEP, 0.5])
    assert torch.equal(snapped[1], plans[1])  # free already
    assert torch.equal(snapped[2], plans[2])  # nothing free within 0.8 m: kept
    assert torch.equal(snapped[:, 2:], plans[:, 2:])


def test_the_midpoint_correction():
    plans = uniform_plans(2000, generator(0))
    z = torch.where((plans[:, 0] > 1.35) & (plans[:, 3] < 0.1), 0.9, 0.0).to(torch.float64)
    circuit = fit_planner_jpt(torch.cat([plans, z[:, None]], 1), JPT_SETTINGS["high"], generator(1))
    diagnoser = CausalDiagnoser(circuit, 0.7, midpoint=True)
    rejected = plans[z == 0][:20]
    for k, diagnosis in enumerate(diagnoser.diagnose(rejected)):
        batch, b = diagnosis.batch, diagnosis.index
        primary = int(batch.primary_index[b])
        corrected = diagnoser.correct(diagnosis, generator(2, k))
        column = diagnoser.diagnosed[primary]
        low, high = batch.recommended_bounds[b, primary].tolist()
        if batch.causes[primary].name == "arm":
            assert corrected[column] == low
        else:
            observed = float(rejected[k, column])
            expected = min(max((low + high) / 2, observed - MIDPOINT_STEP), observed + MIDPOINT_STEP)
            assert math.isclose(float(corrected[column]), expected, abs_tol=1e-12)
        if k < 3:  # its predicted success is the exact mean over the plans it draws
            plans = circuit.sample(20000, generator=generator(3, k))[:, diagnoser.columns]
            plans[:, column] = corrected[column]
            sampled = diagnoser.causal.success_probability(plans).nan_to_num(0.0)
            assert abs(diagnoser.predicted_correction_success(diagnosis) - float(sampled.mean())) < (
                4.5 * float(sampled.std()) / math.sqrt(len(sampled)) + 1e-12)


def test_protocol_switches_on_the_command_line():
    args = parser().parse_args(["experiment", "--out", "x", "--protocol", "paper-code", "--no-snap"])
    assert protocol(args) == Protocol(successes_only=True, clamp=True, snap=False, midpoint=True, diagnose_arm=False)
    args = parser().parse_args(["experiment", "--out", "x", "--clamp"])
    assert protocol(args) == Protocol(clamp=True)
    assert PROTOCOLS["paper-text"] == Protocol()


def test_snap_needs_a_judge_that_checks_carry_poses(tmp_path):
    with pytest.raises(ExperimentError, match="carry poses"):
        experiment(config(tmp_path, jpts=("high",), protocol=Protocol(snap=True), methods=("baseline",)),
                   fake_components())


def test_successes_only_fits_on_the_passes(tmp_path):
    fitted = []
    parts = fake_components()
    parts.fit = lambda data, name, gen: fitted.append(data) or ("circuit", name, len(data))
    experiment(config(tmp_path, jpts=("high",), protocol=Protocol(successes_only=True), methods=("baseline",)),
               parts)
    assert len(fitted[0]) == 30 and bool((fitted[0][:, 5] > 0).all())  # the fake judge's z of a pass is 0.9
