"""The visibility-graph planner against closed forms and brute force: shortest lengths around a square,
connectivity and lengths against a grid search on random small worlds, paths that enter no obstacle, the
nearest free point, and answers that do not depend on the batch."""

import heapq
import math

import numpy as np
import pytest
import torch
from scipy import ndimage

from robot.geometry.boxes import Box
from robot.geometry.cspace import footprint_obstacles
from robot.geometry.roadmap import Roadmap
from robot.geometry.sweep import Footprint

DTYPE = torch.float64
BOUNDS = ((0.0, 4.0), (0.0, 4.0))
GRID = 0.02  # m


def point_footprint() -> Footprint:
    """A vertical needle: its obstacles are the boxes' own rectangles (inflated by the clearance)."""
    return Footprint.from_poses(torch.eye(4, dtype=DTYPE)[None], torch.tensor([[0.0, 0.0, 1.0]], dtype=DTYPE),
                                torch.tensor([[1e-12, 1e-12, 1.0]], dtype=DTYPE), ["needle"])


def roadmap(boxes, clearance=0.0, anchor=None) -> Roadmap:
    return Roadmap(footprint_obstacles(point_footprint(), boxes, 0.0, BOUNDS, clearance), anchor)


def wall(name, x0, y0, x1, y1) -> Box:
    return Box(name, ((x0 + x1) / 2, (y0 + y1) / 2, 1.0), (x1 - x0, y1 - y0, 2.0))


def _t(points) -> torch.Tensor:
    return torch.tensor(np.asarray(points), dtype=DTYPE).reshape(-1, 2)


def test_shortest_path_around_a_square_has_the_closed_form_length():
    planner = roadmap([wall("square", 1.0, 1.0, 3.0, 3.0)])
    routes = planner.routes(_t([[3.5, 2.0]]), _t([[0.5, 2.0]]))
    assert bool(routes.found[0])
    assert float(routes.length[0]) == pytest.approx(2.0 + 2.0 * math.hypot(0.5, 1.0), abs=1e-9)
    bends = routes.waypoints[0, 1 : int(routes.count[0]) - 1]
    assert torch.allclose(bends[:, 0], torch.tensor([1.0, 3.0], dtype=DTYPE))
    # in the open straight line: the direct segment
    direct = planner.routes(_t([[3.5, 0.5]]), _t([[0.5, 0.5]]))
    assert float(direct.length[0]) == pytest.approx(3.0) and int(direct.count[0]) == 2


def test_a_wall_across_the_world_leaves_no_path_and_its_removal_opens_one():
    planner = roadmap([wall("left", 1.9, -0.5, 2.1, 2.0), wall("right", 1.9, 1.99, 2.1, 4.5)])
    routes = planner.routes(_t([[3.0, 1.0]]), _t([[1.0, 1.0]]))
    assert not bool(routes.found[0]) and math.isinf(float(routes.length[0]))
    assert routes.waypoints[0, :2].tolist() == [[1.0, 1.0], [3.0, 1.0]]  # the straight line, for the report
    assert all(bool(planner.without_box(w).routes(_t([[3.0, 1.0]]), _t([[1.0, 1.0]])).found[0]) for w in (0, 1))


def _random_world(seed: int) -> list[Box]:
    rng = np.random.default_rng(seed)
    boxes = []
    for i in range(rng.integers(3, 7)):
        x, y = rng.uniform(0.2, 3.8, 2)
        sx, sy = rng.uniform(0.1, 1.6, 2)
        boxes.append(wall(f"b{i}", x - sx / 2, y - sy / 2, x + sx / 2, y + sy / 2))
    return boxes


def _free_grid(boxes, grow: float) -> np.ndarray:
    """[n, n] cells whose centre lies outside every box grown by ``grow`` (m; negative: shrunk)."""
    centres = (np.arange(int(4.0 / GRID)) + 0.5) * GRID
    x, y = np.meshgrid(centres, centres, indexing="ij")
    free = np.ones_like(x, dtype=bool)
    for box in boxes:
        (cx, cy, _), (sx, sy, _) = box.center, box.size
        free &= ~((np.abs(x - cx) <= sx / 2 + grow) & (np.abs(y - cy) <= sy / 2 + grow))
    return free


def _cell(point) -> tuple[int, int]:
    return int(point[0] / GRID), int(point[1] / GRID)


def _grid_length(free: np.ndarray, start, goal) -> float:
    """Dijkstra on the 8-connected free cells from the start's cell to the goal's (inf: not connected)."""
    n = free.shape[0]
    distance = np.full(free.shape, np.inf)
    s, g = _cell(start), _cell(goal)
    distance[s] = 0.0
    queue = [(0.0, s)]
    steps = [(dx, dy, GRID * math.hypot(dx, dy)) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy]
    while queue:
        d, (i, j) = heapq.heappop(queue)
        if (i, j) == g:
            return d
        if d > distance[i, j]:
            continue
        for dx, dy, step in steps:
            a, b = i + dx, j + dy
            if 0 <= a < n and 0 <= b < n and free[a, b] and d + step < distance[a, b]:
                distance[a, b] = d + step
                heapq.heappush(queue, (d + step, (a, b)))
    return math.inf


@pytest.mark.parametrize("seed", range(12))
def test_connectivity_and_length_agree_with_a_grid_search(seed):
    """Where a grid search says the same with the boxes grown and shrunk by three cells (a robust answer),
    the planner agrees; its path is no longer than the grid's (which only approximates straight lines) and
    no shorter than the straight line, and it enters no box."""
    boxes = _random_world(seed)
    planner = roadmap(boxes)
    rng = np.random.default_rng(100 + seed)
    liberal, strict = _free_grid(boxes, -3 * GRID), _free_grid(boxes, 3 * GRID)
    labels, _ = ndimage.label(liberal, structure=np.ones((3, 3)))
    strict_labels, _ = ndimage.label(strict, structure=np.ones((3, 3)))
    points = [p for p in rng.uniform(0.05, 3.95, (400, 2)) if strict[_cell(p)]][:60]
    starts, goals = _t(points[0::2]), _t(points[1::2])
    routes = planner.routes(goals, starts)
    compared = 0
    for i in range(len(starts)):
        s, g = starts[i].numpy(), goals[i].numpy()
        joined_liberal = labels[_cell(s)] == labels[_cell(g)]
        joined_strict = strict_labels[_cell(s)] == strict_labels[_cell(g)]
        if joined_liberal != joined_strict:
            continue  # a gap about a grid cell wide: not decided by the grid
        compared += 1
        assert bool(routes.found[i]) == joined_strict, (seed, i)
        if joined_strict:
            length = float(routes.length[i])
            assert np.linalg.norm(g - s) - 1e-9 <= length <= _grid_length(strict, s, g) + 2 * GRID
            _assert_enters_no_box(routes.waypoints[i, : int(routes.count[i])].numpy(), boxes)
    assert compared >= 20


def _assert_enters_no_box(path: np.ndarray, boxes) -> None:
    t = np.linspace(0.0, 1.0, 200)[:, None]
    points = np.concatenate([(1 - t) * a + t * b for a, b in zip(path[:-1], path[1:], strict=True)])
    for box in boxes:
        (cx, cy, _), (sx, sy, _) = box.center, box.size
        inside = (np.abs(points[:, 0] - cx) < sx / 2 - 1e-7) & (np.abs(points[:, 1] - cy) < sy / 2 - 1e-7)
        assert not inside.any(), box.name


@pytest.mark.parametrize("seed", range(4))
def test_end_points_in_an_obstacle_move_to_the_nearest_free_point(seed):
    """The point it moves to is free, no free grid point is nearer, and a dense disc of points nearer than it
    lies entirely in boxes."""
    boxes = _random_world(seed)
    planner = roadmap(boxes)
    free = _free_grid(boxes, 1e-9)
    centres = (np.argwhere(free) + 0.5) * GRID
    rng = np.random.default_rng(seed)
    inside = np.array([p for p in rng.uniform(0.05, 3.95, (300, 2)) if not free[_cell(p)]][:10])
    routes = planner.routes(_t(inside), _t(inside))
    for point, moved in zip(inside, routes.goal.numpy(), strict=True):
        distance = np.linalg.norm(moved - point)
        assert distance <= np.linalg.norm(centres - point, axis=1).min() + 1e-9
        _assert_enters_no_box(np.array([moved, moved]), boxes)
        radius, turn = distance * (1 - 1e-6) * np.sqrt(rng.uniform(size=2000)), rng.uniform(0, 2 * np.pi, 2000)
        disc = point + np.stack([radius * np.cos(turn), radius * np.sin(turn)], 1)
        covered = np.zeros(len(disc), dtype=bool)
        for box in boxes:
            (cx, cy, _), (sx, sy, _) = box.center, box.size
            covered |= (np.abs(disc[:, 0] - cx) <= sx / 2) & (np.abs(disc[:, 1] - cy) <= sy / 2)
        assert covered.all() or distance == 0.0  # (a point in a blocked grid cell may itself be free)
    assert torch.equal(routes.start, routes.goal)


def test_corners_where_two_obstacles_cross_are_nearest_points_too():
    # deep in the corner of an L of two walls, the nearest free point is the L's inner corner
    planner = roadmap([wall("a", 1.0, 1.0, 3.0, 1.5), wall("b", 1.0, 1.0, 1.5, 3.0)])
    moved = planner.routes(_t([[1.45, 1.45]]), _t([[1.45, 1.45]])).goal[0]
    assert moved.tolist() == pytest.approx([1.5, 1.5])


def test_routes_from_an_anchor_match_routes_from_the_same_start():
    boxes = _random_world(3)
    anchored, plain = roadmap(boxes, 0.05, anchor=(0.1, 0.1)), roadmap(boxes, 0.05)
    goals = _t(np.random.default_rng(0).uniform(0.05, 3.95, (40, 2)))
    a, b = anchored.routes(goals), plain.routes(goals, _t([anchored.anchor] * len(goals)))
    assert torch.equal(a.found, b.found)
    assert torch.allclose(a.length[a.found], b.length[b.found], atol=1e-9)


def test_results_do_not_depend_on_the_batch():
    planner = roadmap(_random_world(5), 0.02)
    rng = np.random.default_rng(1)
    starts, goals = _t(rng.uniform(0.05, 3.95, (30, 2))), _t(rng.uniform(0.05, 3.95, (30, 2)))
    whole = planner.routes(goals, starts)
    rows = torch.tensor([3, 17, 29])
    part = planner.routes(goals[rows], starts[rows])
    count = int(part.count.max())
    assert torch.equal(part.found, whole.found[rows]) and torch.equal(part.length, whole.length[rows])
    assert torch.equal(part.waypoints[:, :count], whole.waypoints[rows, :count])
