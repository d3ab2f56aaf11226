"""Configuration-space obstacles of a translating footprint: a base position lies in an obstacle exactly when
the footprint there touches a (clearance-inflated) world box by the boxes' own separating-axis test; the
slab outlines and hulls against brute force and scipy."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from robot.geometry.boxes import Box
from robot.geometry.cspace import BOUNDS, convex_hull, footprint_obstacles, slab_outline
from robot.geometry.sweep import Footprint, PathSweeper

DTYPE = torch.float64
BOUNDS_XY = ((-4.0, 4.0), (-4.0, 4.0))


def _rotation(rx, ry, rz):
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    return (np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]) @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
            @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]))


def _footprint(boxes):
    """Footprint of (centre [3], half [3], rotation [3, 3]) boxes."""
    poses = torch.eye(4, dtype=DTYPE).repeat(len(boxes), 1, 1)
    for k, (center, _, rotation) in enumerate(boxes):
        poses[k, :3, :3], poses[k, :3, 3] = torch.as_tensor(rotation), torch.tensor(center, dtype=DTYPE)
    half = torch.tensor([half for _, half, _ in boxes], dtype=DTYPE)
    links = [f"k{k}" for k in range(len(boxes))]
    return Footprint.from_poses(poses, torch.zeros(len(boxes), 3, dtype=DTYPE), half, links)


def _margin(obstacles, points):
    """[N] per point the largest over polygons of (smallest over edges of offset - normal . x): > 0 inside
    some polygon's interior, < 0 outside all of them, ~0 on a boundary."""
    inside = obstacles.offsets[None] - np.einsum("mvk,nk->nmv", obstacles.normals, points)
    valid = np.arange(obstacles.normals.shape[1])[None, :] < obstacles.sizes[:, None]
    return np.where(valid[None], inside, np.inf).min(2).max(1)


angle = st.floats(-math.pi, math.pi)
footprint_box = st.tuples(
    st.tuples(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4), st.floats(0.1, 1.4)),
    st.tuples(st.floats(0.05, 0.4), st.floats(0.05, 0.4), st.floats(0.05, 0.5)),
    st.tuples(angle, angle, angle),
)
world_box = st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(0.1, 1.5), st.floats(0.1, 1.0),
                      st.floats(0.1, 1.0), st.floats(0.05, 1.0), angle)


@settings(max_examples=40, deadline=None)
@given(st.lists(footprint_box, min_size=1, max_size=3), st.lists(world_box, min_size=1, max_size=3), angle,
       st.sampled_from([0.0, 0.03]))
def test_obstacles_are_exactly_where_the_footprint_touches_a_box(footprint_boxes, world_boxes, heading, clearance):
    footprint = _footprint([(c, h, _rotation(*r)) for c, h, r in footprint_boxes])
    boxes = [Box(f"w{i}", (x, y, z), (sx, sy, sz), yaw) for i, (x, y, z, sx, sy, sz, yaw) in enumerate(world_boxes)]
    obstacles = footprint_obstacles(footprint, boxes, heading, BOUNDS_XY, clearance)
    # the same boxes inflated by the clearance on every side, checked by the sweep's exact static test
    inflated = [Box(b.name, b.center, tuple(s + 2 * clearance for s in b.size), b.yaw) for b in boxes]
    sweeper = PathSweeper(footprint, inflated)
    points = np.random.default_rng(0).uniform(-3.0, 3.0, (400, 2))
    yaw = torch.full((len(points),), heading, dtype=DTYPE)
    report = sweeper.check(torch.as_tensor(points)[:, None], yaw, yaw)
    margin = _margin(obstacles, points)
    decided = (np.abs(margin) > 1e-7) & (report.clearance.abs().numpy() > 1e-7)
    assert decided.mean() > 0.95
    touching = report.clearance.numpy() <= 0.0
    np.testing.assert_array_equal((margin > 0)[decided], touching[decided])


def test_bounds_are_four_rectangles_and_contained_polygons_are_dropped():
    # a small box inside a large one at the same heights: only the large one's obstacle remains
    footprint = _footprint([((0, 0, 0.5), (0.3, 0.3, 0.5), np.eye(3)), ((0, 0, 0.5), (0.1, 0.1, 0.2), np.eye(3))])
    obstacles = footprint_obstacles(footprint, [Box("w", (1.0, 0.0, 0.5), (0.2, 0.2, 1.0))], 0.0, BOUNDS_XY, 0.0)
    assert obstacles.box.tolist() == [0, BOUNDS, BOUNDS, BOUNDS, BOUNDS] and obstacles.link[0] == "k0"
    np.testing.assert_allclose(obstacles.low[0], [0.6, -0.4])
    np.testing.assert_allclose(obstacles.high[0], [1.4, 0.4])
    assert obstacles.without_box(0).box.tolist() == [BOUNDS] * 4


def test_a_box_above_the_footprint_is_no_obstacle_and_one_at_its_height_is():
    low_base = _footprint([((0, 0, 0.35), (0.3, 0.3, 0.35), np.eye(3))])  # up to 0.7 m
    table_top = Box("top", (2.0, 0.0, 0.78), (0.8, 1.2, 0.04))
    assert len(footprint_obstacles(low_base, [table_top], 0.0, BOUNDS_XY, 0.05)) == 4  # the bounds only
    assert len(footprint_obstacles(low_base, [table_top], 0.0, BOUNDS_XY, 0.07)) == 5  # within the clearance


@settings(max_examples=40, deadline=None)
@given(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
       st.tuples(st.floats(0.05, 0.5), st.floats(0.05, 0.5), st.floats(0.05, 0.5)),
       st.tuples(angle, angle, angle), st.floats(-1.5, 1.0), st.floats(0.0, 1.0))
def test_slab_outline_is_the_shadow_of_the_box_part_between_two_heights(center, half, angles, low, thickness):
    center, half, axes = np.array(center), np.array(half), _rotation(*angles).T
    outline = slab_outline(center, axes, half, low, low + thickness)
    local = np.random.default_rng(1).uniform(-1, 1, (20000, 3)) * half
    points = center + local @ axes
    points = points[(points[:, 2] >= low) & (points[:, 2] <= low + thickness)]
    if outline is None:
        assert len(points) == 0
        return
    assert len(points) == 0 or _inside_polygon(outline, points[:, :2], 1e-9).all()
    for x, y in outline:  # every outline vertex is the shadow of a point of the box within the slab
        z_low, z_high = _box_heights_over(center, axes, half, x, y)
        assert max(z_low, low) <= min(z_high, low + thickness) + 1e-9


def _box_heights_over(center, axes, half, x, y):
    """The interval of heights z at which (x, y, z) lies in the box (empty: low > high)."""
    z_low, z_high = -math.inf, math.inf
    offset = np.array([x, y, 0.0]) - center
    for axis, h in zip(axes, half, strict=True):  # |axis . (offset + z e_z)| <= h
        base, rate = axis @ offset, axis[2]
        if abs(rate) < 1e-12:
            if abs(base) > h + 1e-9:
                return math.inf, -math.inf
            continue
        a, b = (-h - base) / rate, (h - base) / rate
        z_low, z_high = max(z_low, min(a, b)), min(z_high, max(a, b))
    return z_low, z_high


def _inside_polygon(polygon, points, tolerance):
    edges = np.roll(polygon, -1, 0) - polygon
    relative = points[:, None] - polygon[None]
    cross = edges[None, :, 0] * relative[..., 1] - edges[None, :, 1] * relative[..., 0]
    return (cross >= -tolerance).all(1)


@pytest.mark.parametrize("seed", range(5))
def test_convex_hull_matches_scipy(seed):
    points = np.random.default_rng(seed).normal(size=(60, 2))
    hull = convex_hull(points)
    expected = points[ConvexHull(points).vertices]
    assert {tuple(p) for p in hull.round(12)} == {tuple(p) for p in expected.round(12)}
    edges = np.roll(hull, -1, 0) - hull
    turns = edges[:, 0] * np.roll(edges, -1, 0)[:, 1] - edges[:, 1] * np.roll(edges, -1, 0)[:, 0]
    assert (turns > 0).all()  # counter-clockwise, no collinear vertex
    assert len(convex_hull(np.array([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]]))) == 2
