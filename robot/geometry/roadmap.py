"""Shortest base paths among convex obstacles in the plane: an exact visibility graph.

The free space is the plane less the interiors of the polygons of an ``Obstacles`` (``robot.geometry.cspace``).
A shortest path between two free points is a polyline that bends only at convex corners of the obstacle
region, which are vertices of the polygons lying in no polygon's interior. So the visibility graph of those
vertices (an edge wherever the segment between two of them enters no polygon's interior), with the shortest
paths between all its pairs of nodes (Floyd-Warshall, once), and the visibility of a query's two end points
from the nodes, gives the shortest path exactly, or proves that none exists: the planner is complete and
needs no random sampling, no seed and no time limit. Building costs O(N^2 M V) for N nodes and M polygons of
at most V vertices, a query O(N M V + N^2) (N = 20, M = 14 in the open world; every loop is bounded).

An end point inside an obstacle (a pose that collides, which the end-pose checks judge) is first moved to
the nearest free point: the nearest point of the free space's boundary, which is the nearest point of some
polygon edge or a corner where two edges cross. Geometry tolerance: a point counts as inside a polygon when
it lies more than ``EPS`` inside every edge, and a segment enters a polygon when part of it does.

The kernels are compiled (numba, cached on disk) and run plan by plan: per query they touch a few thousand
numbers, far below what dispatching batched array operations costs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import torch

from robot.geometry.cspace import Obstacles

EPS = 1e-9  # m
DTYPE = torch.float64


@numba.njit(cache=True)
def _inside(x, y, normals, offsets, sizes, low, high, m):
    """Whether (x, y) lies more than EPS inside polygon m."""
    if x <= low[m, 0] or x >= high[m, 0] or y <= low[m, 1] or y >= high[m, 1]:
        return False
    for e in range(sizes[m]):  # noqa: SIM110 (a loop: numba compiles no generator into all())
        if normals[m, e, 0] * x + normals[m, e, 1] * y >= offsets[m, e] - EPS:
            return False
    return True


@numba.njit(cache=True)
def _free(x, y, normals, offsets, sizes, low, high):
    """Whether (x, y) lies inside no polygon."""
    for m in range(sizes.shape[0]):  # noqa: SIM110 (numba)
        if _inside(x, y, normals, offsets, sizes, low, high, m):
            return False
    return True


@numba.njit(cache=True)
def _enters(ax, ay, bx, by, normals, offsets, sizes, low, high, m):
    """Whether the segment a-b enters polygon m (shrunk by EPS): Cyrus-Beck clipping against its edges."""
    if max(ax, bx) <= low[m, 0] or min(ax, bx) >= high[m, 0] or max(ay, by) <= low[m, 1] or min(ay, by) >= high[m, 1]:
        return False
    dx, dy = bx - ax, by - ay
    t0, t1 = 0.0, 1.0
    for e in range(sizes[m]):
        start = normals[m, e, 0] * ax + normals[m, e, 1] * ay - offsets[m, e] + EPS  # < 0: a inside this edge
        rate = normals[m, e, 0] * dx + normals[m, e, 1] * dy
        if rate > 0.0:
            t1 = min(t1, -start / rate)
        elif rate < 0.0:
            t0 = max(t0, -start / rate)
        elif start >= 0.0:
            return False
        if t0 >= t1:
            return False
    return True


@numba.njit(cache=True)
def _visible(ax, ay, bx, by, normals, offsets, sizes, low, high):
    """Whether the segment a-b enters no polygon."""
    for m in range(sizes.shape[0]):  # noqa: SIM110 (numba)
        if _enters(ax, ay, bx, by, normals, offsets, sizes, low, high, m):
            return False
    return True


@numba.njit(cache=True)
def _nearest_free(x, y, vertices, sizes, normals, offsets, low, high, corners, out):
    """``out`` [2] = the nearest free point to (x, y): the point itself when free, else the nearest of the
    edges' closest points and the crossing ``corners`` [C, 2] that is free (the point itself if none is)."""
    if _free(x, y, normals, offsets, sizes, low, high):
        out[0], out[1] = x, y
        return
    count = sizes.sum() + corners.shape[0]
    candidate, distance = np.empty((count, 2)), np.empty(count)
    k = 0
    for m in range(sizes.shape[0]):
        n = sizes[m]
        for e in range(n):
            ax, ay = vertices[m, e, 0], vertices[m, e, 1]
            dx, dy = vertices[m, (e + 1) % n, 0] - ax, vertices[m, (e + 1) % n, 1] - ay
            t = min(max(((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy), 0.0), 1.0)
            candidate[k, 0], candidate[k, 1] = ax + t * dx, ay + t * dy
            k += 1
    for c in range(corners.shape[0]):
        candidate[k] = corners[c]
        k += 1
    for i in range(count):
        distance[i] = (candidate[i, 0] - x) ** 2 + (candidate[i, 1] - y) ** 2
    for i in np.argsort(distance, kind="mergesort"):
        if _free(candidate[i, 0], candidate[i, 1], normals, offsets, sizes, low, high):
            out[0], out[1] = candidate[i, 0], candidate[i, 1]
            return
    out[0], out[1] = x, y


@numba.njit(cache=True)
def _crossings(vertices, sizes, normals, offsets, low, high):
    """[C, 2] the free points where edges of two different polygons cross (corners of the obstacle union
    that are no polygon's vertex)."""
    points = []
    for m1 in range(sizes.shape[0]):
        for m2 in range(m1 + 1, sizes.shape[0]):
            if low[m1, 0] > high[m2, 0] or low[m2, 0] > high[m1, 0] or low[m1, 1] > high[m2, 1] or (
                    low[m2, 1] > high[m1, 1]):
                continue
            for e1 in range(sizes[m1]):
                ax, ay = vertices[m1, e1, 0], vertices[m1, e1, 1]
                rx = vertices[m1, (e1 + 1) % sizes[m1], 0] - ax
                ry = vertices[m1, (e1 + 1) % sizes[m1], 1] - ay
                for e2 in range(sizes[m2]):
                    bx, by = vertices[m2, e2, 0], vertices[m2, e2, 1]
                    sx = vertices[m2, (e2 + 1) % sizes[m2], 0] - bx
                    sy = vertices[m2, (e2 + 1) % sizes[m2], 1] - by
                    denominator = rx * sy - ry * sx
                    if denominator == 0.0:
                        continue
                    t = ((bx - ax) * sy - (by - ay) * sx) / denominator
                    u = ((bx - ax) * ry - (by - ay) * rx) / denominator
                    if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0:
                        px, py = ax + t * rx, ay + t * ry
                        if _free(px, py, normals, offsets, sizes, low, high):
                            points.append((px, py))
    out = np.empty((len(points), 2))
    for i in range(len(points)):
        out[i, 0], out[i, 1] = points[i]
    return out


@numba.njit(cache=True)
def _graph(nodes, normals, offsets, sizes, low, high, distance, next_hop):
    """The visibility graph of ``nodes`` [N, 2] and all its shortest paths, in place: ``distance`` [N, N]
    (inf: not connected) and ``next_hop`` [N, N] (the node after i on the way from i to j; -1: none)."""
    n = nodes.shape[0]
    for i in range(n):
        distance[i, i], next_hop[i, i] = 0.0, i
        for j in range(i + 1, n):
            if _visible(nodes[i, 0], nodes[i, 1], nodes[j, 0], nodes[j, 1], normals, offsets, sizes, low, high):
                d = math.hypot(nodes[j, 0] - nodes[i, 0], nodes[j, 1] - nodes[i, 1])
                distance[i, j] = distance[j, i] = d
                next_hop[i, j], next_hop[j, i] = j, i
            else:
                distance[i, j] = distance[j, i] = np.inf
                next_hop[i, j] = next_hop[j, i] = -1
    for k in range(n):  # Floyd-Warshall
        for i in range(n):
            if distance[i, k] == np.inf:
                continue
            for j in range(n):
                through = distance[i, k] + distance[k, j]
                if through < distance[i, j]:
                    distance[i, j], next_hop[i, j] = through, next_hop[i, k]


@numba.njit(cache=True)
def _routes(starts, goals, anchor, nodes, distance, next_hop, vertices, sizes, normals, offsets, low, high,
            corners, found, start_out, goal_out, length, waypoints, count):
    """Shortest paths from ``starts`` [B, 2] (or, where ``anchor`` >= 0, from that node) to ``goals`` [B, 2],
    into ``found`` [B], ``start_out`` / ``goal_out`` [B, 2] (end points moved to the nearest free point),
    ``length`` [B], ``waypoints`` [B, N + 2, 2] (padded with the goal) and ``count`` [B]."""
    n = nodes.shape[0]
    reach, first = np.empty(n), np.empty(n, np.int64)  # cost from the start to node j, and the node entered first
    for b in range(starts.shape[0]):
        if anchor >= 0:
            start_out[b] = nodes[anchor]
        else:
            _nearest_free(starts[b, 0], starts[b, 1], vertices, sizes, normals, offsets, low, high, corners,
                          start_out[b])
        _nearest_free(goals[b, 0], goals[b, 1], vertices, sizes, normals, offsets, low, high, corners, goal_out[b])
        sx, sy, gx, gy = start_out[b, 0], start_out[b, 1], goal_out[b, 0], goal_out[b, 1]
        best, last = np.inf, -2  # last: the node before the goal (-1: straight from the start)
        if anchor >= 0:
            reach[:] = distance[anchor]
            first[:] = anchor
        else:
            reach[:], first[:] = np.inf, -1
            for i in range(n):
                if _visible(sx, sy, nodes[i, 0], nodes[i, 1], normals, offsets, sizes, low, high):
                    entry = math.hypot(nodes[i, 0] - sx, nodes[i, 1] - sy)
                    for j in range(n):
                        if entry + distance[i, j] < reach[j]:
                            reach[j], first[j] = entry + distance[i, j], i
            if _visible(sx, sy, gx, gy, normals, offsets, sizes, low, high):
                best, last = math.hypot(gx - sx, gy - sy), -1
        for j in range(n):
            if reach[j] < best and _visible(nodes[j, 0], nodes[j, 1], gx, gy, normals, offsets, sizes, low, high):
                total = reach[j] + math.hypot(gx - nodes[j, 0], gy - nodes[j, 1])
                if total < best:
                    best, last = total, j
        found[b], length[b] = last != -2, best
        waypoints[b, 0] = start_out[b]
        k = 1
        if last >= 0:
            node = first[last]
            if anchor < 0 or node != anchor:
                waypoints[b, k] = nodes[node]
                k += 1
            while node != last:
                node = next_hop[node, last]
                waypoints[b, k] = nodes[node]
                k += 1
        for p in range(k, waypoints.shape[1]):
            waypoints[b, p] = goal_out[b]
        count[b] = k + 1


@dataclass(frozen=True)
class Routes:
    """B paths of a :class:`Roadmap`: ``found`` [B] bool; ``start`` / ``goal`` [B, 2] the end points used (a
    point inside an obstacle moved to the nearest free point, kept where the free space is empty); ``length``
    [B] (m; inf where none was found); ``waypoints`` [B, P, 2] start, bends and goal, padded by repeating the
    goal (``[start, goal]`` where none was found); ``count`` [B] the real waypoints of each. Float64 / int64
    / bool tensors."""

    found: torch.Tensor
    start: torch.Tensor
    goal: torch.Tensor
    length: torch.Tensor
    waypoints: torch.Tensor
    count: torch.Tensor

    def __len__(self) -> int:
        return self.found.shape[0]

    def __getitem__(self, rows: torch.Tensor) -> Routes:
        """The routes of ``rows`` (an index tensor)."""
        return Routes(self.found[rows], self.start[rows], self.goal[rows], self.length[rows], self.waypoints[rows],
                      self.count[rows])


class Roadmap:
    """The visibility graph of the free space among ``obstacles``, with the shortest paths between all its
    nodes, built once; ``routes`` answers queries.

    Args:
        obstacles: the configuration-space obstacles (``robot.geometry.cspace.footprint_obstacles``).
        anchor: a fixed start (x, y), e.g. the robot's start, added as a node so that routes from it cost O(N)
            (moved to the nearest free point if it lies in an obstacle; see :attr:`anchor`).
    """

    def __init__(self, obstacles: Obstacles, anchor: tuple[float, float] | None = None):
        self.obstacles = obstacles
        o = obstacles
        self._polygons = (o.vertices, o.sizes, o.normals, o.offsets, o.low, o.high)
        self.corners = _crossings(o.vertices, o.sizes, o.normals, o.offsets, o.low, o.high)
        (x0, x1), (y0, y1) = o.bounds
        corners = o.vertices.reshape(-1, 2)[(np.arange(o.vertices.shape[1]) < o.sizes[:, None]).reshape(-1)]
        inside = (corners[:, 0] >= x0) & (corners[:, 0] <= x1) & (corners[:, 1] >= y0) & (corners[:, 1] <= y1)
        free = [_free(x, y, o.normals, o.offsets, o.sizes, o.low, o.high) for x, y in corners[inside]]
        nodes = np.unique(corners[inside][np.array(free, dtype=bool)], axis=0).reshape(-1, 2)
        self.anchor = None
        if anchor is not None:
            point = np.empty(2)
            _nearest_free(float(anchor[0]), float(anchor[1]), *self._polygons[:6], self.corners, point)
            self.anchor = (float(point[0]), float(point[1]))
            nodes = np.concatenate([point[None], nodes])
        self.nodes = np.ascontiguousarray(nodes)
        n = len(self.nodes)
        self.distance, self.next_hop = np.empty((n, n)), np.empty((n, n), dtype=np.int64)
        _graph(self.nodes, o.normals, o.offsets, o.sizes, o.low, o.high, self.distance, self.next_hop)
        self._without: dict[int, Roadmap] = {}

    def routes(self, goals: torch.Tensor, starts: torch.Tensor | None = None) -> Routes:
        """Shortest paths to ``goals`` [B, 2] from ``starts`` [B, 2], or from the anchor where ``starts`` is
        None (a roadmap built with one) -> :class:`Routes` of B rows. Each row is solved on its own."""
        goals = np.ascontiguousarray(torch.as_tensor(goals, dtype=DTYPE).numpy()).reshape(-1, 2)
        b = goals.shape[0]
        if starts is None:
            if self.anchor is None:
                raise ValueError("this roadmap has no anchor: routes need starts")
            starts_array, anchor = np.zeros((b, 2)), 0
        else:
            starts_array, anchor = np.ascontiguousarray(torch.as_tensor(starts, dtype=DTYPE).numpy()), -1
        found, length, count = np.empty(b, np.bool_), np.empty(b), np.empty(b, np.int64)
        start, goal = np.empty((b, 2)), np.empty((b, 2))
        waypoints = np.empty((b, len(self.nodes) + 2, 2))
        vertices, sizes, normals, offsets, low, high = self._polygons
        _routes(starts_array, goals, anchor, self.nodes, self.distance, self.next_hop, vertices, sizes, normals,
                offsets, low, high, self.corners, found, start, goal, length, waypoints, count)
        used = int(count.max()) if b else 2
        return Routes(torch.from_numpy(found), torch.from_numpy(start), torch.from_numpy(goal),
                      torch.from_numpy(length), torch.from_numpy(np.ascontiguousarray(waypoints[:, :used])),
                      torch.from_numpy(count))

    def without_box(self, w: int) -> Roadmap:
        """The roadmap of the same obstacles less world box ``w``'s polygons (same anchor; built once)."""
        if w not in self._without:
            self._without[w] = Roadmap(self.obstacles.without_box(w), self.anchor)
        return self._without[w]
