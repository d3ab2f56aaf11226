"""The configuration-space obstacles of a footprint that translates at a fixed heading among upright boxes.

The base is holonomic and, between turns, translates at one heading, so the robot's configurations are the
points of the plane (its base position). The robot's footprint is a set of oriented boxes
(``robot.geometry.sweep.Footprint``); footprint box k at base position t touches world box w iff

    t in R_w (+) -proj(F_k cap S_w),

where R_w is w's xy rectangle, S_w the slab of heights w spans, proj the projection onto the floor and (+)
the Minkowski sum. ``F_k cap S_w`` is a convex polytope, so its projection and the sum are convex polygons,
computed exactly from vertices: this keeps the robot's height profile (the base passes under a table top that
the torso hits) without any approximation of the boxes. Every world box is first inflated by ``clearance`` in
all three axes, so that a base position outside every polygon keeps at least that Euclidean distance from the
world. The outside of the world's bounds (where base positions are invalid) adds four rectangles.
Polygons contained in another one are dropped: the obstacle region, their union, is the same.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robot.geometry.boxes import Box
from robot.geometry.sweep import Footprint

BOUNDS = -1  # the ``box`` of the four rectangles outside the world's bounds
_OUTSIDE = 1.0  # m: how far the rectangles outside the bounds reach (any positive extent does)
_SIGNS = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
_EDGES = [(a, b) for a in range(8) for b in range(a + 1, 8) if np.abs(_SIGNS[a] - _SIGNS[b]).sum() == 2]
_CONTAINED = 1e-9  # m: a polygon whose vertices are all within this of another polygon's closure lies in it


@dataclass(frozen=True)
class Obstacles:
    """M convex polygons (counter-clockwise), padded to V vertices.

    ``vertices`` [M, V, 2] (polygon m has ``sizes[m]`` vertices, the rest repeat its last); ``normals``
    [M, V, 2] and ``offsets`` [M, V]: edge e of polygon m runs from vertex e to vertex e + 1 and bounds the
    half-plane ``normals[m, e] . x <= offsets[m, e]`` (the interior is where every inequality is strict);
    ``low`` / ``high`` [M, 2] the bounding boxes; ``box`` [M] the index of the world box each comes from
    (``BOUNDS`` for the outside of the bounds); ``link`` [M] the footprint link ("" for the bounds); ``bounds``
    ((x0, x1), (y0, y1)) and ``box_names`` [W] of the world."""

    vertices: np.ndarray
    sizes: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    low: np.ndarray
    high: np.ndarray
    box: np.ndarray
    link: list[str]
    bounds: tuple[tuple[float, float], tuple[float, float]]
    box_names: tuple[str, ...]

    @classmethod
    def from_polygons(cls, polygons: Sequence[np.ndarray], box: Sequence[int], link: Sequence[str],
                      bounds, box_names: Sequence[str]) -> Obstacles:
        """Obstacles from counter-clockwise convex polygons [n_m, 2] (n_m >= 3) of boxes ``box`` and links
        ``link``."""
        size = max((len(p) for p in polygons), default=3)
        vertices, normals = np.zeros((len(polygons), size, 2)), np.zeros((len(polygons), size, 2))
        offsets = np.zeros((len(polygons), size))
        for m, polygon in enumerate(polygons):
            n = len(polygon)
            edge = np.roll(polygon, -1, axis=0) - polygon
            normal = np.stack([edge[:, 1], -edge[:, 0]], 1) / np.linalg.norm(edge, axis=1, keepdims=True)
            vertices[m, :n], vertices[m, n:] = polygon, polygon[-1]
            normals[m, :n], normals[m, n:] = normal, normal[-1]  # padding repeats the closing edge
            offsets[m, :n] = (normal * polygon).sum(1)
            offsets[m, n:] = offsets[m, n - 1]
        sizes = np.array([len(p) for p in polygons], dtype=np.int64)
        return cls(vertices, sizes, normals, offsets, vertices.min(1), vertices.max(1),
                   np.asarray(box, dtype=np.int64), list(link), bounds, tuple(box_names))

    def __len__(self) -> int:
        return len(self.sizes)

    def polygon(self, m: int) -> np.ndarray:
        """[n, 2] the vertices of polygon m."""
        return self.vertices[m, : self.sizes[m]]

    def without_box(self, w: int) -> Obstacles:
        """These obstacles less the polygons of world box ``w``."""
        keep = np.flatnonzero(self.box != w)
        return Obstacles.from_polygons([self.polygon(m) for m in keep], self.box[keep],
                                       [self.link[m] for m in keep], self.bounds, self.box_names)


def convex_hull(points: np.ndarray) -> np.ndarray:
    """[N, 2] points -> [H, 2] the vertices of their convex hull, counter-clockwise, without collinear ones
    (Andrew's monotone chain); fewer than three distinct points come back as they are (deduplicated)."""
    points = np.unique(np.asarray(points, dtype=float), axis=0)  # sorted by x, then y
    if len(points) < 3:
        return points

    def chain(sequence):
        out: list[np.ndarray] = []
        for p in sequence:
            while len(out) >= 2 and _cross(out[-1] - out[-2], p - out[-2]) <= 0.0:
                out.pop()
            out.append(p)
        return out

    lower, upper = chain(points), chain(points[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def slab_outline(center: np.ndarray, axes: np.ndarray, half: np.ndarray, low: float, high: float) -> np.ndarray | None:
    """The floor projection of the part of a box (centre [3], axes [3, 3] rows, half extents [3]) between the
    heights ``low`` and ``high`` (inclusive): [n, 2] the hull of its vertices in the slab and of its edges'
    crossings of the two planes, None where the box misses the slab."""
    corners = center + (_SIGNS * half) @ axes
    points = [corner[:2] for corner in corners if low <= corner[2] <= high]
    for a, b in _EDGES:
        za, zb = corners[a, 2], corners[b, 2]
        for plane in (low, high):
            if (za - plane) * (zb - plane) < 0.0:
                t = (plane - za) / (zb - za)
                points.append(corners[a, :2] + t * (corners[b, :2] - corners[a, :2]))
    return convex_hull(np.array(points)) if points else None


def minkowski_difference(rectangle: np.ndarray, outline: np.ndarray) -> np.ndarray:
    """[4, 2] and [n, 2] convex polygons A, B -> A (+) -B, the base positions at which B (given relative to the
    base) touches A: the hull of all vertex differences."""
    return convex_hull((rectangle[:, None] - outline[None]).reshape(-1, 2))


def _rectangle(center: Sequence[float], half: Sequence[float], yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float) * np.asarray(half)
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(center[:2])


def _outside(bounds) -> list[np.ndarray]:
    """The four rectangles around the bounds, counter-clockwise."""
    (x0, x1), (y0, y1) = bounds
    far = _OUTSIDE
    boxes = [(x0 - far, y0 - far, x0, y1 + far), (x1, y0 - far, x1 + far, y1 + far),
             (x0, y0 - far, x1, y0), (x0, y1, x1, y1 + far)]
    return [np.array([[a, b], [c, b], [c, d], [a, d]]) for a, b, c, d in boxes]


def footprint_obstacles(footprint: Footprint, boxes: Sequence[Box], heading: float,
                        bounds: tuple[tuple[float, float], tuple[float, float]], clearance: float) -> Obstacles:
    """The obstacles of ``footprint`` (base frame) turned to ``heading`` (rad) among ``boxes``, each inflated
    by ``clearance`` (m, >= 0), within ``bounds`` ((x0, x1), (y0, y1)); see the module docstring."""
    c, s = math.cos(heading), math.sin(heading)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    centers = footprint.center.numpy() @ turn.T
    axes = footprint.axes.numpy() @ turn.T  # rows = the boxes' axes, turned
    halves = footprint.half.numpy()
    polygons, owners, links = [], [], []
    for w, box in enumerate(boxes):
        rectangle = _rectangle(box.center, np.asarray(box.size[:2]) / 2 + clearance, box.yaw)
        low, high = box.center[2] - box.size[2] / 2 - clearance, box.center[2] + box.size[2] / 2 + clearance
        for k, link in enumerate(footprint.links):
            outline = slab_outline(centers[k], axes[k], halves[k], low, high)
            if outline is not None:
                polygons.append(minkowski_difference(rectangle, outline))
                owners.append(w)
                links.append(link)
    candidates = Obstacles.from_polygons(polygons, owners, links, bounds, [box.name for box in boxes])
    keep = _maximal(candidates)
    polygons = [candidates.polygon(m) for m in keep] + _outside(bounds)
    owners = [owners[m] for m in keep] + [BOUNDS] * 4
    links = [links[m] for m in keep] + [""] * 4
    return Obstacles.from_polygons(polygons, owners, links, bounds, [box.name for box in boxes])


def _maximal(obstacles: Obstacles) -> list[int]:
    """The indices of the polygons not contained in another one (of two equal polygons, the first): a
    polygon lies in another when all its vertices are within ``_CONTAINED`` of every edge of the other,
    tested only for the pairs whose bounding boxes nest."""
    low, high, n = obstacles.low, obstacles.high, len(obstacles)
    nested = ((low[:, None] >= low[None] - _CONTAINED) & (high[:, None] <= high[None] + _CONTAINED)).all(-1)
    nested &= ~np.eye(n, dtype=bool)
    inner, outer = nested.nonzero()  # candidate pairs: polygon inner within polygon outer?
    # [P, V_inner, V_outer]: how far each vertex of inner lies beyond each edge of outer (the padding repeats
    # real vertices and edges, so it changes no maximum)
    beyond = np.einsum("pvk,pek->pve", obstacles.vertices[inner], obstacles.normals[outer]) - obstacles.offsets[outer][
        :, None]
    inside = np.zeros((n, n), dtype=bool)
    inside[inner, outer] = beyond.max((1, 2)) <= _CONTAINED
    first = np.arange(n)[:, None] > np.arange(n)[None]  # [a, b]: b comes before a
    covered = (inside & (first | ~inside.T)).any(1)
    return np.flatnonzero(~covered).tolist()
