"""The base planner in the tester: planned paths keep their clearance (by the exact sweep), the apartment's
paths pass through its doorway, docking collisions are named by the end-pose stages and blocked routes by
the path stage with the blocking object, and bad worlds give a typed error or a "no path" verdict, never a
hang."""

import json
import time
from pathlib import Path

import pytest
import torch
from model_fixtures import bundled_model

from robot.errors import RobotError, WorldGeometryError
from robot.tester.base_planner import PATH_CLEARANCE
from robot.tester.plans import OPEN_PLAN_SPACE, Plans, remap
from robot.tester.scene import PlanBatch
from robot.tester.tester import Tester
from robot.worlds.loader import load_world

WELL_PLACED = {"counter_x": 1.55, "counter_y": 0.1, "arm": "right"}  # passes counter_base and grasp


@pytest.fixture(scope="module")
def model():
    return bundled_model()


@pytest.fixture(scope="module")
def open_tester():
    return Tester("open", bundled_model())


def _world_file(tmp_path: Path, name: str, base: str = "open", boxes=(), drop=(), **changes) -> Path:
    """A bundled world's file with ``boxes`` added, the boxes named in ``drop`` removed and top-level fields
    replaced, written to tmp_path."""
    data = json.loads(Path(load_world(base).source).read_text())
    data["name"] = name
    data["boxes"] = [b for b in data["boxes"] if b["name"] not in drop] + list(boxes)
    data.update(changes)
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(data))
    return path


def _wall(name, x, y, sx, sy):
    return {"name": name, "center": [x, y, 1.0], "size": [sx, sy, 2.0]}


def _plans(*tables):
    return Plans.from_records([{**WELL_PLACED, "table_x": x, "table_y": y} for x, y in tables])


@pytest.mark.parametrize("world", ["open", "apartment"])
def test_planned_paths_keep_their_clearance_by_the_exact_sweep(model, world):
    tester = Tester(world, model)
    plans = remap(OPEN_PLAN_SPACE.sample(300, seed=4), "open", world)
    path = PlanBatch(plans, tester.scene).path
    assert path.found.all()
    assert (path.clearance >= PATH_CLEARANCE - 1e-9).all()
    for leg in path.legs:  # each leg's sweep, not only the smaller of the two
        assert (leg.clearance >= PATH_CLEARANCE - 1e-9).all() and all(b is None for b in leg.blocking)


def test_apartment_paths_cross_the_partition_through_the_doorway(model):
    tester = Tester("apartment", model)
    plans = remap(OPEN_PLAN_SPACE.sample(200, seed=5), "open", "apartment")
    routes = PlanBatch(plans, tester.scene).path.legs[1].routes
    world = tester.world
    south, north = world.box("partition_south"), world.box("partition_north")
    door = (south.center[1] + south.size[1] / 2, north.center[1] - north.size[1] / 2)
    half_width = 0.334 + PATH_CLEARANCE  # the base is 0.668 m wide
    for i in range(len(plans)):
        points = routes.waypoints[i, : int(routes.count[i])]
        crossing = ((points[:-1, 0] - 2.75) * (points[1:, 0] - 2.75) <= 0).nonzero().flatten()
        assert len(crossing) == 1
        a, b = points[crossing[0]], points[crossing[0] + 1]
        y = a[1] + (2.75 - a[0]) / (b[0] - a[0]) * (b[1] - a[1])
        assert door[0] + half_width - 1e-6 <= float(y) <= door[1] - half_width + 1e-6


def test_a_collision_at_docking_is_named_by_the_end_pose_stage_not_the_path(open_tester):
    plans = Plans.from_records([
        {**WELL_PLACED, "table_x": 3.45, "table_y": 0.3},  # a table leg inside the footprint
        {"counter_x": 1.9, "counter_y": 0.0, "arm": "left", "table_x": 3.3, "table_y": 0.0},  # base in the counter
    ])
    report = open_tester.test(plans)
    path = report.stage_names.index("path")
    assert report.first_failing_stage == ["table_base", "counter_base"]
    assert report.stage_passed[:, path].all()  # the paths end at the nearest free points
    closest = report.closest[0][report.clearance_stages.index("table_base")]
    assert closest.startswith("base_link/table_leg")


def test_a_collision_only_en_route_is_named_by_the_path_with_its_blocking_object(model, tmp_path):
    # a wall between counter and table, across the whole world: both end poses are free, no path exists
    world = _world_file(tmp_path, "walled", boxes=[_wall("divider", 2.875, 0.0, 0.05, 7.0)])
    tester = Tester(world, model)
    report = tester.test(_plans((3.25, 0.0), (3.3, -0.2)))
    stage = {name: k for k, name in enumerate(report.stage_names)}
    assert report.stage_passed[:, stage["counter_base"]].all() and report.stage_passed[:, stage["table_base"]].all()
    assert not report.stage_passed[:, stage["path"]].any()
    assert report.first_failing_stage == ["path", "path"]
    closest = [pair[report.clearance_stages.index("path")] for pair in report.closest]
    assert all(pair.endswith("/divider") for pair in closest)
    path = PlanBatch(_plans((3.25, 0.0)), tester.scene).path
    assert path.blocking == ["divider"] and path.leg.tolist() == [2]
    assert float(path.clearance[0]) < 0  # the straight motion would go through it


def test_blocking_object_is_the_box_whose_removal_opens_a_path(model, tmp_path):
    # a zero-size doorway: the two halves of the partition meet; removing either one opens the way
    apartment = json.loads(Path(load_world("apartment").source).read_text())
    boxes = {b["name"]: b for b in apartment["boxes"]}
    north = boxes["partition_north"]
    top = north["center"][1] + north["size"][1] / 2
    closed = dict(north, center=[2.75, (3.575 + top) / 2, 1.25], size=[0.1, top - 3.575, 2.5])
    world = _world_file(tmp_path, "closed_door", "apartment", boxes=[closed], drop=("partition_north",))
    started = time.perf_counter()
    tester = Tester(world, model)
    plans = remap(OPEN_PLAN_SPACE.sample(20, seed=6), "open", "apartment")
    report = tester.test(plans)
    assert time.perf_counter() - started < 60  # bounded work, no search to time out
    assert report.stage_passed[:, report.stage_names.index("path")].sum() == 0
    path = PlanBatch(plans, tester.scene).path
    assert set(path.blocking) <= {"partition_south", "partition_north"} and (path.leg == 2).all()
    leg = tester.scene.base.to_table["left"]
    index = [b.name for b in tester.world.boxes].index(path.blocking[0])
    opened = leg.roadmap.without_box(index).routes(plans.table_xy[:1], plans.counter_xy[:1])
    assert bool(opened.found[0])


def test_an_unreachable_approach_region_is_a_no_path_verdict_naming_a_wall(model, tmp_path):
    # the table in a closed room: every table approach is inside it, the counter outside
    room = [_wall("room_west", 2.8, 0.0, 0.05, 4.0), _wall("room_east", 5.0, 0.0, 0.05, 4.0),
            _wall("room_south", 3.9, -2.0, 2.25, 0.05), _wall("room_north", 3.9, 2.0, 2.25, 0.05)]
    tester = Tester(_world_file(tmp_path, "room", boxes=room), model)
    plans = OPEN_PLAN_SPACE.sample(30, seed=7)
    path = PlanBatch(plans, tester.scene).path
    assert not path.found.any() and (path.leg == 2).all()
    assert set(path.blocking) <= {w["name"] for w in room}


def test_a_start_overlapping_an_obstacle_is_a_typed_error_naming_file_and_box(model, tmp_path):
    crate = {"name": "crate", "center": [0.2, 0.0, 0.2], "size": [0.3, 0.3, 0.4]}
    world = _world_file(tmp_path, "crowded", boxes=[crate])
    with pytest.raises(WorldGeometryError, match=rf"{world}: field 'robot_start': .* overlaps box 'crate'") as error:
        Tester(world, model)
    assert isinstance(error.value, RobotError) and isinstance(error.value, ValueError)


def test_a_start_cut_off_from_the_counter_fails_the_first_leg(model, tmp_path):
    pen = [_wall("pen_east", 0.6, 0.0, 0.05, 1.5), _wall("pen_north", 0.0, 0.7, 1.25, 0.05),
           _wall("pen_south", 0.0, -0.7, 1.25, 0.05), _wall("pen_west", -0.6, 0.0, 0.05, 1.5)]
    tester = Tester(_world_file(tmp_path, "pen", boxes=pen), model)
    path = PlanBatch(_plans((3.3, 0.0)), tester.scene).path
    assert path.leg.tolist() == [1] and path.blocking[0] in {w["name"] for w in pen}


def test_verdicts_are_deterministic_and_do_not_depend_on_the_batch(model, open_tester):
    plans = OPEN_PLAN_SPACE.sample(40, seed=8)
    again = Tester("open", model).test(plans)
    report = open_tester.test(plans)
    assert torch.equal(report.stage_passed, again.stage_passed) and torch.equal(report.clearance, again.clearance)
    rows = torch.tensor([2, 11, 30])
    alone = PlanBatch(plans[rows], open_tester.scene).path
    whole = PlanBatch(plans, open_tester.scene).path
    assert torch.equal(alone.clearance, whole.clearance[rows]) and alone.closest == [whole.closest[i] for i in rows]


def test_the_end_poses_hold_the_object_in_the_plans_arm(model, tmp_path):
    """A 1 cm cube where the left gripper holds the carton at a table approach: it touches the held carton
    only, so a left-arm plan fails table_base (at the carton) and the same plan with the right arm does not."""
    carton = Tester("open", model).scene.held["left"].footprint.center[0]  # base frame, carry pose
    where = [3.3 + float(carton[0]), float(carton[1]), float(carton[2])]
    cube = {"name": "cube", "center": where, "size": [0.01, 0.01, 0.01]}
    tester = Tester(_world_file(tmp_path, "cube", boxes=[cube]), model)
    plans = Plans.from_records(
        [{**WELL_PLACED, "arm": arm, "table_x": 3.3, "table_y": 0.0} for arm in ("left", "right")])
    batch = PlanBatch(plans, tester.scene)
    table = batch.parked.world_collision[batch.table]
    assert table.tolist() == [True, False]
    assert batch.parked.closest[len(plans)] == "milk/cube"
    assert batch.path.found.all()  # the path's end point moves off the cube; the end pose stage judges it
