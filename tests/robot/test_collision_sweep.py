"""Path sweep: exact SAT for translated footprints, checked against fcl at densely sampled poses."""

import math

import fcl
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from robot.geometry.boxes import Box
from robot.geometry.separation import sat_separation
from robot.geometry.sweep import TURN_STEP, Footprint, PathSweeper

DTYPE = torch.float64
IDENTITY = np.eye(3)


def _footprint(center, half, tilt=IDENTITY):
    """One box at ``center`` (base frame) with rotation ``tilt`` [3, 3] and half extents ``half``."""
    pose = torch.eye(4, dtype=DTYPE)[None].clone()
    pose[0, :3, :3] = torch.as_tensor(tilt)
    pose[0, :3, 3] = torch.tensor(center, dtype=DTYPE)
    return Footprint.from_poses(pose, torch.zeros(1, 3, dtype=DTYPE), torch.tensor([half], dtype=DTYPE), ["body"])


def _fcl_poses(center, half, box, positions, yaws, tilt):
    """``(robot, world, rotation, centre)``: fcl objects with the footprint box at each base pose (x, y, yaw),
    and the footprint box's world rotation [3, 3] and centre [3] there."""
    world = fcl.CollisionObject(fcl.Box(*box.size), fcl.Transform(box.pose()[:3, :3], box.pose()[:3, 3]))
    robot = fcl.CollisionObject(fcl.Box(*(2 * np.asarray(half))))
    for (x, y), yaw in zip(positions, yaws, strict=True):
        c, s = math.cos(yaw), math.sin(yaw)
        rotation = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        where = np.array([x, y, 0.0]) + rotation @ np.asarray(center)
        robot.setTransform(fcl.Transform(rotation @ tilt, where))
        yield robot, world, rotation @ tilt, where


def _fcl_min_distance(center, half, box, positions, yaws, tilt=IDENTITY):
    """Per base pose, fcl's distance of the footprint box to the world box where they are apart, else minus
    their penetration depth: the static separating-axis value, exact for two boxes (checked in closed form in
    test_collision). fcl's own depths (EPA) are not asked for: they crash on some deep overlaps."""
    t = lambda v: torch.as_tensor(np.asarray(v, dtype=float))[None]  # noqa: E731
    out = []
    for robot, world, rotation, where in _fcl_poses(center, half, box, positions, yaws, tilt):
        if fcl.collide(robot, world, fcl.CollisionRequest(), fcl.CollisionResult()):
            pose = box.pose()
            depth = sat_separation(t(where), t(rotation.T), t(half), t(pose[:3, 3]), t(pose[:3, :3].T),
                                   t(np.asarray(box.size) / 2))
            out.append(min(float(depth[0]), 0.0))
        else:  # (at exact touching fcl's distance may answer its "colliding" -1)
            out.append(max(fcl.distance(robot, world, fcl.DistanceRequest(), fcl.DistanceResult()), 0.0))
    return np.array(out)


def _fcl_collides(center, half, box, positions, yaws, tilt=IDENTITY) -> bool:
    """Whether the footprint box collides with the world box at any of the base poses (fcl, boolean)."""
    return any(fcl.collide(robot, world, fcl.CollisionRequest(), fcl.CollisionResult())
               for robot, world, _, _ in _fcl_poses(center, half, box, positions, yaws, tilt))


def _rotation(rx, ry, rz):
    cx, sx, cy, sy, cz, sz = (
        math.cos(rx),
        math.sin(rx),
        math.cos(ry),
        math.sin(ry),
        math.cos(rz),
        math.sin(rz),
    )
    x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return z @ y @ x


angle = st.floats(-math.pi, math.pi)


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-1, 1),
    st.floats(-1, 1),
    st.floats(-1.5, 1.5),
    st.floats(-1.5, 1.5),
    angle,
    angle,
    st.floats(0.0, 1.2),
    st.tuples(angle, angle, angle),
)
def test_translation_sweep_matches_dense_sampling(x0, y0, x1, y1, yaw, box_yaw, box_z, tilt_angles):
    center, half, tilt = (0.1, -0.05, 0.4), (0.3, 0.2, 0.1), _rotation(*tilt_angles)
    box = Box("b", (0.2, 0.3, box_z), (0.5, 0.3, 0.4), box_yaw)
    sweeper = PathSweeper(_footprint(center, half, tilt), [box])
    waypoints = torch.tensor([[[x0, y0], [x1, y1]]], dtype=DTYPE)
    report = sweeper.check(waypoints, torch.tensor([yaw], dtype=DTYPE), torch.tensor([yaw], dtype=DTYPE))
    t = np.linspace(0, 1, 801)[:, None]
    positions = (1 - t) * np.array([x0, y0]) + t * np.array([x1, y1])
    sampled = _fcl_min_distance(center, half, box, positions, [yaw] * len(t), tilt).min()
    resolution = math.hypot(x1 - x0, y1 - y0) / 800
    clearance = float(report.clearance[0])
    if abs(clearance) <= 1e-9:
        # touching: fcl's verdicts at zero depth can go either way, so check instead that a slightly shrunk
        # footprint never collides
        shrunk = tuple(h - 1e-4 for h in half)
        assert not _fcl_collides(center, shrunk, box, positions, [yaw] * len(t), tilt)
        return
    assert clearance <= sampled + resolution + 1e-6  # a lower bound on the true distance
    if sampled < -resolution - 1e-6:  # clearly penetrating somewhere along the way
        assert bool(report.collides[0])
        # penetration depth: exact for the swept prism, so at least what any sampled pose shows
        assert -clearance >= -sampled - 1e-6
    if sampled > resolution + 1e-6 and clearance <= 0:
        pytest.fail(f"sweep reports contact but the sampled path is {sampled:.4f} m clear")


def test_axis_aligned_translation_distance_is_exact():
    sweeper = PathSweeper(_footprint((0, 0, 0.5), (0.5, 0.5, 0.5)), [Box("w", (3.0, 0.0, 0.5), (1.0, 1.0, 1.0))])
    waypoints = torch.tensor(
        [[[0, 0], [1.0, 0]], [[0, 0], [2.0, 0]], [[0, 0], [0, 3.0]], [[0, 0], [1.5, 1.5]]], dtype=DTYPE
    )
    zero = torch.zeros(4, dtype=DTYPE)
    report = sweeper.check(waypoints, zero, zero)
    assert report.clearance[:3].tolist() == pytest.approx([1.0, 0.0, 2.0])
    assert 0.05 <= report.clearance[3] <= math.sqrt(0.5) + 1e-12  # far diagonal: a lower bound
    assert report.collides.tolist() == [False, True, False, False]


def test_height_profile_lets_a_low_base_pass_under_a_table_top():
    poses = torch.eye(4, dtype=DTYPE).repeat(2, 1, 1)
    center = torch.tensor([[0.0, 0.0, 0.35], [-0.15, 0.0, 0.7]], dtype=DTYPE)  # low base, tall torso at the back
    half = torch.tensor([[0.3, 0.3, 0.35], [0.15, 0.2, 0.7]], dtype=DTYPE)
    footprint = Footprint.from_poses(poses, center, half, ["base", "torso"])
    sweeper = PathSweeper(footprint, [Box("top", (1.5, 0, 0.78), (0.8, 1.2, 0.04))])
    zero = torch.zeros(2, dtype=DTYPE)
    report = sweeper.check(torch.tensor([[[0, 0], [1.0, 0]], [[0, 0], [1.2, 0]]], dtype=DTYPE), zero, zero)
    assert report.collides.tolist() == [False, True]
    assert report.closest[1] == "torso/top"


def test_turn_in_place_is_conservative():
    box = Box("w", (0.75, 0.0, 0.5), (0.2, 2.0, 1.0))
    center, half = (0.0, 0.0, 0.5), (0.6, 0.2, 0.5)
    sweeper = PathSweeper(_footprint(center, half), [box])
    for turn in [0.3, 1.0, math.pi / 2, -2.5]:
        report = sweeper.check(
            torch.zeros(1, 1, 2, dtype=DTYPE), torch.zeros(1, dtype=DTYPE), torch.tensor([turn], dtype=DTYPE)
        )
        yaws = np.linspace(0, turn, 400)
        sampled = _fcl_min_distance(center, half, box, np.zeros((400, 2)), yaws).min()
        assert float(report.clearance[0]) <= sampled + 1e-9
        inflation = math.hypot(0.6, 0.2) * TURN_STEP / 2
        assert float(report.clearance[0]) >= sampled - 2 * inflation - 1e-9 or bool(report.collides[0])


def test_chunking_does_not_change_results():
    sweeper = PathSweeper(
        _footprint((0, 0, 0.5), (0.3, 0.3, 0.5)), [Box("w", (2.0, 0.5, 0.5), (0.4, 0.4, 1.0))], chunk=3
    )
    generator = torch.Generator().manual_seed(0)
    waypoints = torch.rand(10, 3, 2, generator=generator, dtype=DTYPE) * 4
    yaw = torch.rand(10, generator=generator, dtype=DTYPE)
    chunked = sweeper.check(waypoints, yaw, yaw + 0.5)
    whole = PathSweeper(sweeper.footprint, sweeper.boxes, chunk=100).check(waypoints, yaw, yaw + 0.5)
    assert torch.equal(chunked.clearance, whole.clearance) and chunked.closest == whole.closest


def test_per_box_clearances_give_the_clearance_and_padding_changes_nothing():
    boxes = [Box("w", (2.0, 0.5, 0.5), (0.4, 0.4, 1.0)), Box("v", (0.5, 2.0, 0.5), (0.6, 0.2, 1.0), 0.3)]
    sweeper = PathSweeper(_footprint((0, 0, 0.5), (0.3, 0.2, 0.5)), boxes)
    generator = torch.Generator().manual_seed(1)
    waypoints = torch.rand(12, 3, 2, generator=generator, dtype=DTYPE) * 3
    yaw = torch.rand(12, generator=generator, dtype=DTYPE)
    report = sweeper.check(waypoints, yaw, yaw + 0.4)
    assert report.box_clearance.shape == (12, 2) and torch.equal(report.box_clearance.min(1).values, report.clearance)
    for row, pair in enumerate(report.closest):
        w = int(report.box_clearance[row].argmin())
        assert pair == f"body/{boxes[w].name}" and int(report.box_link[row, w]) == 0
    padded = torch.cat([waypoints, waypoints[:, -1:].expand(-1, 4, -1)], 1)  # the last waypoint repeated
    again = sweeper.check(padded, yaw, yaw + 0.4)
    assert torch.equal(again.box_clearance, report.box_clearance) and again.closest == report.closest
    single = sweeper.check(waypoints[:, :1].expand(-1, 3, -1), yaw, yaw)  # a path that never moves: its pose
    assert torch.equal(single.clearance, sweeper.check(waypoints[:, :1], yaw, yaw).clearance)


def test_a_world_without_boxes_is_clear_everywhere():
    report = PathSweeper(_footprint((0, 0, 0.5), (0.3, 0.2, 0.5)), []).check(
        torch.zeros(3, 2, 2, dtype=DTYPE), torch.zeros(3, dtype=DTYPE), torch.zeros(3, dtype=DTYPE))
    assert not report.collides.any() and torch.isinf(report.clearance).all() and report.closest == [""] * 3
