"""Worlds: the bundled files (every one a world), physical plausibility, the remap computed from two files,
and loader errors."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from robot.errors import WorldFileError, WorldPlausibilityWarning
from robot.geometry.boxes import Box
from robot.worlds.loader import WORLDS_DIR, available_worlds, load_world, world_digest, world_path
from robot.worlds.remap import Remap


@pytest.fixture(scope="module", params=["open", "apartment"])
def world(request):
    return load_world(request.param)


def test_bundled_worlds_are_listed():
    assert {"open", "apartment"} <= set(available_worlds())


@pytest.mark.parametrize("name", available_worlds())
def test_every_bundled_world_file_is_a_world(name):
    """The contract of the worlds folder: each JSON file there loads by its name, calls itself by that name,
    and takes the training world's plans by a remap computed from the two files."""
    world = load_world(name)
    assert world.name == name and world_path(name) == WORLDS_DIR / f"{name}.json" == Path(world.source)
    assert load_world(world.source) == world  # by path too
    remap = Remap.between(load_world("open"), world)
    assert np.allclose(np.add(load_world("open").object.position[:2], remap.counter_offset), world.object.position[:2])


def test_furniture_has_real_world_dimensions(world):
    counter, table = world.box("counter"), world.box("table_top")
    assert 0.9 <= counter.top <= 1.0 and counter.size[0] == pytest.approx(0.6)
    assert 0.75 <= table.top <= 0.8
    assert world.object.size == (0.07, 0.07, 0.2)
    # the carton stands on the counter top and the target lies on the table top
    assert world.object.position[2] - world.object.size[2] / 2 == pytest.approx(counter.top)
    assert world.target[2] == pytest.approx(table.top)
    assert world.support_height(np.array([world.object.position]))[0] == pytest.approx(counter.top)
    legs = [b for b in world.boxes if b.name.startswith("table_leg")]
    assert len(legs) == 4 and all(leg.top == pytest.approx(table.top - table.size[2]) for leg in legs)


def test_open_world_holds_only_counter_and_table():
    world = load_world("open")
    assert {b.name.split("_")[0] for b in world.boxes} == {"counter", "table"}
    assert world.robot_start == (0.0, 0.0, 0.0)
    assert world.object.position == (2.4, 0.0, 1.01) and world.target == (4.1, 0.0, 0.80)


def test_apartment_doorway_is_the_only_passage():
    world = load_world("apartment")
    south, north = world.box("partition_south"), world.box("partition_north")
    door = (north.center[1] - north.size[1] / 2) - (south.center[1] + south.size[1] / 2)
    assert 0.8 <= door <= 0.9 and door > 0.668  # wider than the PR2 base, but not by much
    interior_y = world.bounds[1]
    assert south.center[1] - south.size[1] / 2 <= interior_y[0]
    assert north.center[1] + north.size[1] / 2 >= interior_y[1]
    assert world.robot_start == (1.0, 0.5, 0.0)
    assert world.object.position == (2.4, 2.5, 1.01) and world.target == (5.0, 4.0, 0.80)


def test_remap_follows_from_the_files_exactly():
    open_world, apartment = load_world("open"), load_world("apartment")
    assert Remap.between(open_world, apartment) == Remap((0.0, 2.5), (0.9, 4.0))  # exact, not 5.0 - 4.1
    assert Remap.between(apartment, open_world) == Remap((0.0, -2.5), (-0.9, -4.0))
    assert Remap.between(open_world, open_world).is_identity


def test_remapping_preserves_geometry_around_object_and_target():
    """Transferred plans see the same counter and table relative to the object / target."""
    open_world, apartment = load_world("open"), load_world("apartment")
    remap = Remap.between(open_world, apartment)
    assert (open_world.counter_yaw, open_world.table_yaw) == (apartment.counter_yaw, apartment.table_yaw)
    shift_c = np.r_[remap.counter_offset, 0.0]
    shift_t = np.r_[remap.table_offset, 0.0]
    assert np.allclose(np.add(open_world.object.position, shift_c), apartment.object.position)
    assert np.allclose(np.add(open_world.target, shift_t), apartment.target)
    assert np.allclose(open_world.box("counter").corners() + shift_c, apartment.box("counter").corners())
    for name in ["table_top", "table_leg_sw", "table_leg_nw", "table_leg_se", "table_leg_ne"]:
        assert np.allclose(open_world.box(name).corners() + shift_t, apartment.box(name).corners())


def test_an_approach_heading_that_differs_turns_that_approach_about_its_anchor(tmp_path, open_data):
    open_data["approach_yaw_deg"]["table"] = 90.0
    turned = load_world(_write(tmp_path, open_data))
    motion = Remap.between(load_world("open"), turned)
    assert motion == Remap((0.0, 0.0), (4.1, -4.1), 0.0, math.pi / 2)  # a quarter turn about the target
    table = motion.table(torch.tensor([[3.6, 0.0], [4.1, -0.5]], dtype=torch.float64))
    expected = torch.tensor([[4.1, -0.5], [4.6, 0.0]], dtype=torch.float64)
    assert torch.allclose(table, expected, atol=1e-12)  # 0.5 m in front of the target, now facing +y
    assert motion.counter(torch.tensor([[1.5, 0.25]], dtype=torch.float64)).tolist() == [[1.5, 0.25]]
    back = Remap.between(turned, load_world("open"))
    assert back.table_turn == -math.pi / 2
    assert torch.allclose(back.table(table), torch.tensor([[3.6, 0.0], [4.1, -0.5]], dtype=torch.float64), atol=1e-12)
    assert Remap.between(load_world("open"), turned).counter_turn == 0.0


def test_support_height_lands_on_table_or_floor():
    world = load_world("open")
    points = np.array([[4.1, 0.0, 0.92], [3.6, 0.0, 0.92], [4.1, 0.0, 0.5], [2.4, 0.0, 1.2]])
    assert world.support_height(points).tolist() == pytest.approx([0.80, 0.0, 0.0, 0.91])


def test_a_target_on_a_top_that_rounds_above_it_lands_on_the_top(tmp_path, open_data):
    """0.28 + 0.04 / 2 is 0.30000000000000004 in floating point: the target at z = 0.3 stands on that top."""
    table = next(box for box in open_data["boxes"] if box["name"] == "table_top")
    table.update(center=[table["center"][0], table["center"][1], 0.28], size=[*table["size"][:2], 0.04])
    open_data["target"]["position"][2] = 0.3
    world = load_world(_write(tmp_path, open_data))
    assert world.box("table_top").top > 0.3 and world.landing_height() == pytest.approx(0.3 + 0.1)


@settings(max_examples=60, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-math.pi, math.pi), st.floats(0.1, 2), st.floats(0.1, 2))
def test_contains_xy_matches_rotating_the_point_back(px, py, yaw, sx, sy):
    box = Box("b", (0.5, -0.2, 0.3), (sx, sy, 0.6), yaw)
    local = np.linalg.inv(box.pose()) @ np.array([px, py, 0.3, 1.0])
    margin = np.abs(np.abs(local[:2]) - np.array([sx, sy]) / 2).min()
    if margin > 1e-9:
        expected = bool(np.all(np.abs(local[:2]) <= np.array([sx, sy]) / 2))
        assert box.contains_xy(np.array([[px, py]]))[0] == expected


def _write(tmp_path, data):
    path = tmp_path / "w.json"
    path.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return path


@pytest.fixture()
def open_data():
    return json.loads(Path(load_world("open").source).read_text())


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d.pop("target"), "target"),
        (lambda d: d["boxes"][0].update(size=[0.6, -1.0, 0.9]), "boxes[0].size"),
        (lambda d: d["boxes"][1].update(name="counter"), "boxes"),
        (lambda d: d["object"].update(position=[2.4, "a", 1.0]), "object.position"),
        (lambda d: d["robot_start"].update(x=float("nan")), "robot_start.x"),
        (lambda d: d["robot_start"].update(x=50.0), "robot_start"),
        (lambda d: d["bounds"].update(x=[2.0, 1.0]), "bounds.x"),
        (lambda d: d["approach_yaw_deg"].pop("table"), "approach_yaw_deg.table"),
        (lambda d: d["boxes"][0].update(yaw=90), "boxes[0].yaw"),  # a misspelt yaw_deg is not ignored
        (lambda d: d.update(obstacles=[]), "obstacles"),
        (lambda d: d["robot_start"].update(yaw=0.0), "robot_start.yaw"),
        (lambda d: d["boxes"][0].update(yaw_deg=10**400), "boxes[0].yaw_deg"),
        (lambda d: d["bounds"].update(x=[-1e308, 1e308]), "bounds.x"),
    ],
)
def test_bad_world_files_name_file_and_field(tmp_path, open_data, mutate, field):
    mutate(open_data)
    path = _write(tmp_path, open_data)
    with pytest.raises(WorldFileError, match=f"{path}: field '{field}'".replace("[", r"\[").replace("]", r"\]")):
        load_world(path)


@pytest.mark.parametrize(("mutate", "field", "problem"), [
    (lambda d: d["object"].update(position=[2.4, 0.0, 10.1]), "object.position", "floats 9.090 m above the surface"),
    (lambda d: d["object"].update(position=[2.4, 0.0, 0.5]), "object.position", "lies inside box 'counter'"),
    (lambda d: d["target"].update(position=[4.1, 0.0, 1.3]), "target.position", "floats 0.500 m above the surface"),
    (lambda d: d["target"].update(position=[3.0, 0.0, 0.4]), "target.position",
     r"floats 0.400 m above the surface under it \(z = 0.000 m\)"),
])
def test_an_implausible_placement_loads_with_a_warning(tmp_path, open_data, mutate, field, problem):
    mutate(open_data)
    path = _write(tmp_path, open_data)
    with pytest.warns(WorldPlausibilityWarning, match=f"{path}: field '{field}': .*{problem}"):
        world = load_world(path)
    assert world.name == "open"


def test_the_bundled_worlds_rest_their_object_and_target(recwarn):
    for name in available_worlds():
        load_world(name)
    assert not [w for w in recwarn if issubclass(w.category, WorldPlausibilityWarning)]


def test_a_route_is_refused_since_the_base_path_is_planned(tmp_path, open_data):
    open_data["route"] = [[1.6, 1.3], [3.1, 1.3]]
    path = _write(tmp_path, open_data)
    with pytest.raises(WorldFileError, match=f"{path}: field 'route': world files hold no route any more"):
        load_world(path)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(WorldFileError, match="no such world file"):
        load_world("kitchen_that_does_not_exist")
    with pytest.raises(WorldFileError, match="not valid JSON"):
        load_world(_write(tmp_path, "{ not json"))
    latin = tmp_path / "latin.json"
    latin.write_bytes('{"name": "caf\u00e9"}'.encode("latin-1"))
    with pytest.raises(WorldFileError, match="not UTF-8 text"):
        load_world(latin)


def test_a_byte_order_mark_and_an_upper_case_suffix_are_fine(tmp_path, open_data):
    path = tmp_path / "MINE.JSON"
    path.write_bytes(b"\xef\xbb\xbf" + json.dumps(open_data).encode())
    assert load_world(path).name == load_world("open").name and world_digest(path) == world_digest("open")


def test_a_world_digest_follows_the_content(tmp_path, open_data):
    copy = _write(tmp_path, open_data)
    assert world_digest(copy) == world_digest("open") != world_digest("apartment")
    open_data["boxes"][0]["center"][0] += 0.01
    assert world_digest(_write(tmp_path, open_data)) != world_digest("open")


def test_user_world_file_round_trip(tmp_path, open_data):
    open_data["name"] = "mine"
    open_data["boxes"].append({"name": "stool", "center": [3.0, -1.0, 0.25], "size": [0.3, 0.3, 0.5], "yaw_deg": 30})
    world = load_world(_write(tmp_path, open_data))
    assert world.name == "mine" and world.box("stool").yaw == pytest.approx(math.radians(30))
