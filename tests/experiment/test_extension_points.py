"""Adding a stage, a world or a method, each in this one file and run end to end: a toy stage that rejects
table approaches beyond x = 3.5 m, run by the tester; a toy world written to a file, used by its path by the
tester and the command line, with its remap computed from the files; a toy method that chains corrections,
run by the loop and by the whole pipeline (with the fakes). Each registration is undone when its test ends."""

import json
import math
from pathlib import Path

import pandas as pd
import pytest
import torch
from experiment_fakes import fake_components
from test_experiment import config
from test_loop import assert_common_random_numbers, by_iteration, spec

from robot.__main__ import main
from robot.experiment.loop import run_chunk
from robot.experiment.methods import METHODS, Method
from robot.experiment.pipeline import experiment
from robot.model.pr2 import load_robot
from robot.tester.plans import OPEN_PLAN_SPACE, remap
from robot.tester.render import render
from robot.tester.scene import PlanBatch
from robot.tester.stages import STAGES, Stage, StageResult
from robot.tester.tester import Tester
from robot.worlds.loader import load_world
from robot.worlds.remap import Remap


class TableXLimit(Stage):
    """Rejects plans whose table approach lies beyond x = ``LIMIT``; clearance = LIMIT - x."""

    name, approach = "table_x_limit", "table"
    LIMIT = 3.5

    def check(self, batch: PlanBatch) -> StageResult:
        room = self.LIMIT - batch.plans.table_xy[:, 0]
        return StageResult(room >= 0, room, ["table approach/x limit"] * len(batch.plans))


@pytest.fixture(scope="module")
def model():
    return load_robot()


@pytest.fixture(scope="module")
def plans():
    return OPEN_PLAN_SPACE.sample(24, seed=8)


def test_a_toy_stage_is_one_class_and_one_registration(model, plans, tmp_path):
    plain = Tester("open", model).test(plans)
    with STAGES.registered(TableXLimit(), before="counter_base"):
        report = Tester("open", model).test(plans)
    assert STAGES.names()[0] == "counter_base"  # undone
    beyond = plans.table_xy[:, 0] > TableXLimit.LIMIT
    assert beyond.any() and (~beyond).any()
    assert report.stage_names == ("table_x_limit", *plain.stage_names)
    assert report.clearance_stages == ("table_x_limit", *plain.clearance_stages)
    assert torch.equal(report.stage_passed[:, 0], ~beyond)
    assert torch.equal(report.stage_passed[:, 1:], plain.stage_passed)  # the other stages judge as before
    assert torch.equal(report.clearance[:, 0], TableXLimit.LIMIT - plans.table_xy[:, 0])
    assert torch.equal(report.passed, plain.passed & ~beyond)
    for i in range(len(plans)):
        expected = "table_x_limit" if beyond[i] else plain.first_failing_stage[i]
        assert report.first_failing_stage[i] == expected
    assert report.to_records()[0]["clearance_table_x_limit"] == pytest.approx(float(report.clearance[0, 0]))
    assert render(load_world("open"), tmp_path / "toy_stage.png", plans, report).stat().st_size > 10_000


def turned_world(path, degrees, pivot=(1.0, -0.5), shift=(0.3, 0.2)):
    """The open world turned by ``degrees`` about ``pivot`` and moved by ``shift`` (everything in it: boxes,
    object, target, start, approach headings, the bounds' bounding box), written to ``path``."""
    data = json.loads(Path(load_world("open").source).read_text())
    data["name"] = "turned"
    cos, sin = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))

    def moved(point):
        x, y = point[0] - pivot[0], point[1] - pivot[1]
        return [cos * x - sin * y + pivot[0] + shift[0], sin * x + cos * y + pivot[1] + shift[1], *point[2:]]

    for box in data["boxes"]:
        box["center"], box["yaw_deg"] = moved(box["center"]), box.get("yaw_deg", 0.0) + degrees
    for key in ("object", "target"):
        data[key]["position"] = moved(data[key]["position"])
    start = data["robot_start"]
    (start["x"], start["y"]), start["yaw_deg"] = moved([start["x"], start["y"]]), start["yaw_deg"] + degrees
    data["approach_yaw_deg"] = {key: yaw + degrees for key, yaw in data["approach_yaw_deg"].items()}
    corners = [moved([x, y]) for x in data["bounds"]["x"] for y in data["bounds"]["y"]]
    data["bounds"] = {axis: [min(c[i] for c in corners), max(c[i] for c in corners)] for i, axis in enumerate("xy")}
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("degrees", [90.0, 30.0, -135.0])
def test_a_turned_world_judges_remapped_plans_as_the_original(model, plans, tmp_path, degrees):
    """A plan means where the base stands relative to what it faces: in the open world turned and moved, the
    remapped plans meet the same stages with the same outcome, and the remap back returns them."""
    path = turned_world(tmp_path / "turned.json", degrees)
    motion = Remap.between(load_world("open"), load_world(path))
    assert motion.counter_turn == motion.table_turn == pytest.approx(math.radians(degrees))
    moved = remap(plans, "open", path)
    object_xy = torch.tensor(load_world(path).object.position[:2], dtype=torch.float64)
    before = torch.tensor(load_world("open").object.position[:2], dtype=torch.float64)
    assert torch.allclose((moved.counter_xy - object_xy).norm(dim=1), (plans.counter_xy - before).norm(dim=1))
    assert torch.allclose(remap(moved, path, "open").to_tensor(), plans.to_tensor(), atol=1e-12)
    report, plain = Tester(path, model).test(moved), Tester("open", model).test(plans)
    assert report.first_failing_stage == plain.first_failing_stage
    assert torch.equal(report.passed, plain.passed) and plain.passed.any() and not plain.passed.all()
    assert torch.allclose(report.z, plain.z, equal_nan=True)


def shifted_world(path, dx, dy):
    """The open world moved by (dx, dy), written to ``path`` as a world file."""
    data = json.loads(Path(load_world("open").source).read_text())
    data["name"] = "toy"
    data["bounds"] = {"x": [v + dx for v in data["bounds"]["x"]], "y": [v + dy for v in data["bounds"]["y"]]}
    data["robot_start"].update(x=data["robot_start"]["x"] + dx, y=data["robot_start"]["y"] + dy)
    points = [(data["object"], "position"), (data["target"], "position"), *((b, "center") for b in data["boxes"])]
    for entry, key in points:
        entry[key] = [entry[key][0] + dx, entry[key][1] + dy, *entry[key][2:]]
    path.write_text(json.dumps(data))
    return path


def test_a_toy_world_is_one_file_used_by_its_path(model, plans, tmp_path):
    path = shifted_world(tmp_path / "toy.json", 1.0, 0.5)
    assert Remap.between(load_world("open"), load_world(path)) == Remap((1.0, 0.5), (1.0, 0.5))
    moved = remap(plans, "open", path)
    assert torch.allclose(moved.counter_xy, plans.counter_xy + torch.tensor([1.0, 0.5], dtype=torch.float64))
    report = Tester(path, model).test(moved)
    plain = Tester("open", model).test(plans)
    assert all(reason is None for reason in report.reason)
    assert report.first_failing_stage == plain.first_failing_stage  # the same world, moved
    assert torch.allclose(report.z, plain.z)
    # and on the command line, as a path: open-world plans tested in the toy world
    frame = pd.DataFrame(
        {
            "plan_id": [f"p{i}" for i in range(4)],
            "pick_arm": ["LEFT" if code == 0 else "RIGHT" for code in plans.arm[:4].tolist()],
            "arm_encoded": plans.arm[:4].tolist(),
            "pick_approach_x": plans.counter_xy[:4, 0].tolist(),
            "pick_approach_y": plans.counter_xy[:4, 1].tolist(),
            "place_approach_x": plans.table_xy[:4, 0].tolist(),
            "place_approach_y": plans.table_xy[:4, 1].tolist(),
            "milk_end_x": [math.nan] * 4,
            "milk_end_y": [math.nan] * 4,
            "milk_end_z": [math.nan] * 4,
        }
    )
    frame.to_csv(tmp_path / "plans.csv", index=False)
    argv = ["test-plans", str(tmp_path / "plans.csv"), "--world", str(path), "--coordinates", "open",
            "--out", str(tmp_path / "verdicts.csv"), "--no-progress"]
    assert main(argv) == 0
    verdicts = pd.read_csv(tmp_path / "verdicts.csv")
    assert verdicts["passed"].tolist() == plain.passed[:4].tolist()


class Chained(Method):
    """Acts on every rejection, corrected or not: corrections refine each other."""

    name, label, diagnoses = "chained", "Chained", True
    references = ("baseline",)

    def acts_on(self, corrected: bool) -> bool:
        return True


def test_a_toy_method_is_one_class_and_one_registration(tmp_path):
    without = experiment(config(tmp_path / "two", jpts=("high",)), fake_components())
    with METHODS.registered(Chained()):
        assert_common_random_numbers("chained")  # the contract of every method
        runs = by_iteration(run_chunk(spec("chained"), 0, list(range(64))))
        chained = [b for a in runs.values() for b, c in zip(a, a[1:], strict=False) if b.corrected and c.corrected]
        assert chained  # a corrected rejection was corrected again
        summary = experiment(config(tmp_path / "three", jpts=("high",)), fake_components())
    assert "chained" not in METHODS.names()  # undone
    assert list(summary["high"]) == [*METHODS.names(), "chained", "certificate", "leaves", "anatomy"]
    assert "reduction_vs_baseline_pct" in summary["high"]["chained"]
    for method in ("baseline", "causal"):  # the same common random numbers: the other methods are unchanged
        for metric in ("total_failed_attempts", "corrected_attempts", "successful_plans"):
            assert summary["high"][method][metric] == without["high"][method][metric]
    assert summary["high"]["chained"]["corrected_attempts"]["mean"] > 0
    table = (tmp_path / "three" / "tables.md").read_text()
    assert "| Chained |" in table and "| Retry-attempt reduction vs Baseline (%) |" in table
    assert (tmp_path / "three" / "chained_report_high.jsonl").read_text().count("\n") > 0


def test_collection_keeps_its_box_where_the_training_world_puts_object_and_target(tmp_path):
    """In a training world turned and moved, collection draws the same plans relative to the object and the
    target as in the open world, and so logs the same verdicts."""
    from robot.experiment.episodes import PLAN_FIELDS
    from robot.experiment.pipeline import collect, default_components, open_store
    from robot.tester.plans import Plans

    path = turned_world(tmp_path / "turned.json", 90.0)
    logs = {}
    for name, world in (("open", "open"), ("turned", str(path))):
        settings = config(tmp_path / name, train_world=world, successes=3, collect_batch=24)
        store = open_store(settings)
        try:
            logs[name] = (collect(store, settings, default_components(settings)), store.episodes("collect"))
        finally:
            store.close()
    (open_counts, open_log), (turned_counts, turned_log) = logs["open"], logs["turned"]
    assert open_counts == turned_counts
    assert open_log["passed"].tolist() == turned_log["passed"].tolist()
    assert open_log["pick_arm"].tolist() == turned_log["pick_arm"].tolist()
    xy = {name: torch.tensor(log[list(PLAN_FIELDS)].to_numpy(dtype=float)) for name, (_, log) in logs.items()}
    carried = remap(Plans(xy["open"][:, :2], xy["open"][:, 2:], torch.zeros(len(open_log), dtype=torch.long)),
                    "open", path)
    assert torch.allclose(torch.cat([carried.counter_xy, carried.table_xy], 1), xy["turned"])


def test_a_training_world_may_declare_where_collection_draws(tmp_path):
    """A world file's ``plan_space`` replaces the open world's box (in the world's own frame); a bad one is
    refused naming the field."""
    from robot.errors import WorldFileError
    from robot.experiment.pipeline import collection_space, default_components

    data = json.loads(Path(load_world("open").source).read_text())
    data["plan_space"] = {"counter_x": [1.6, 1.7], "counter_y": [-0.1, 0.1], "table_x": [3.5, 3.6],
                          "table_y": [-0.2, 0.0]}
    path = tmp_path / "boxed.json"
    path.write_text(json.dumps(data))
    settings = config(tmp_path / "run", train_world=str(path))
    draw, into_training = collection_space(settings, default_components(settings))
    plans = into_training(draw(400, torch.Generator().manual_seed(0)))
    low = torch.tensor([1.6, -0.1, 3.5, -0.2], dtype=torch.float64)
    high = torch.tensor([1.7, 0.1, 3.6, 0.0], dtype=torch.float64)
    assert bool(((plans[:, :4] >= low) & (plans[:, :4] <= high)).all()) and set(plans[:, 4].tolist()) == {0.0, 1.0}
    plain, identity = collection_space(config(tmp_path / "open"), default_components(settings))
    assert torch.equal(identity(plain(8, torch.Generator().manual_seed(0))),
                       OPEN_PLAN_SPACE.draw(8, torch.Generator().manual_seed(0)).to_tensor())
    for space, message in (({**data["plan_space"], "arm": [0, 1]}, "plan_space.arm': unknown field"),
                           ({**data["plan_space"], "table_x": [3.6, 3.5]}, "plan_space.table_x': expected"),
                           ({**data["plan_space"], "counter_y": [-4.0, 0.0]}, "reaches outside the world's bounds y")):
        path.write_text(json.dumps({**data, "plan_space": space}))
        with pytest.raises(WorldFileError, match=message):
            load_world(path)
