"""Full-robot collision checking: batched torch AABB broad phase, python-fcl narrow phase.

``CollisionChecker(model, boxes)`` works with any ``RobotModel`` (bundled primitives or real meshes).
For a batch of configurations it reports, per configuration, whether the robot touches a world box or
itself, and its clearance to the world:

- broad phase (torch, batched): every collision shape's world AABB against every box's AABB; the
  Euclidean gap between two AABBs is a lower bound on the distance between what they enclose.
- mid phase (torch, batched), for pairs whose AABB gap is below ``margin``: a separating-axis test of the
  oriented boxes around the shapes, a tighter lower bound, and their overlap depth where they overlap.
- narrow phase (fcl), for pairs still below ``margin``: fcl's collision test decides contact (for meshes the
  convex hull, then the exact BVH); a free pair gets fcl's distance, a pair in contact the oriented boxes'
  overlap depth (negative; exact for box shapes). fcl's penetration depths are never used (wrong on
  touching faces, and EPA can crash the process on deep symmetric overlaps). Per configuration the pairs
  run in increasing order of their bounds, until the next bound exceeds the smallest clearance found.
- clearance = min over pairs of (narrow-phase value, bound of the other pairs): exact whenever the robot is
  free and it is below ``margin``, a lower bound (>= margin) otherwise; negative in contact (a penetration
  depth found, not necessarily the deepest).
- self-collision: shape pairs on links that are neither adjacent (nearest geometric ancestor) nor in
  contact in the model's default configuration; AABB overlap then an exact fcl collision test.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cache, cached_property
from pathlib import Path

import fcl
import numpy as np
import torch
import trimesh

from robot.errors import CollisionGeometryError
from robot.geometry.boxes import Box
from robot.geometry.separation import aabb_gap, aabb_overlaps, oriented_boxes, sat_separation
from robot.model.kinematics import base_transform, link_poses

DTYPE = torch.float64
_DISTANCE = fcl.DistanceRequest()
_COLLIDE = fcl.CollisionRequest()


@dataclass(frozen=True)
class CollisionReport:
    """Per configuration [B]: ``in_collision`` (world or self), ``world_collision``, ``self_collision``,
    ``clearance`` (m, signed, robot vs world; exact below the checker's margin, else a lower bound) and
    ``closest`` ("link/box" of the pair attaining the clearance)."""

    in_collision: torch.Tensor
    world_collision: torch.Tensor
    self_collision: torch.Tensor
    clearance: torch.Tensor
    closest: list[str]


@dataclass(frozen=True)
class _Shape:
    link: str
    origin: np.ndarray  # [4, 4] in the link frame
    half_extent: np.ndarray  # [3] of the shape-frame AABB
    center: np.ndarray  # [3] of the shape-frame AABB
    convex: fcl.CollisionObject  # the shape itself, or a mesh's convex hull
    mesh: fcl.CollisionObject | None  # exact BVH for meshes


@cache
def _load_mesh(path: str, scale: tuple[float, ...]) -> trimesh.Trimesh:
    mesh = trimesh.load(path, force="mesh")
    mesh.apply_scale(np.asarray(scale, dtype=float))
    return mesh


def _fcl_mesh(mesh: trimesh.Trimesh) -> tuple[fcl.CollisionObject, fcl.CollisionObject]:
    """(convex hull, BVH) collision objects of a mesh."""
    hull = mesh.convex_hull
    faces = np.hstack([np.full((len(hull.faces), 1), 3), hull.faces]).ravel().astype(np.int32)
    convex = fcl.Convex(np.asarray(hull.vertices, dtype=float), len(hull.faces), faces)
    bvh = fcl.BVHModel()
    bvh.beginModel(len(mesh.vertices), len(mesh.faces))
    bvh.addSubModel(np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int32))
    bvh.endModel()
    return fcl.CollisionObject(convex), fcl.CollisionObject(bvh)


def _make_shape(link: str, shape, index: int) -> _Shape:
    kind, size = shape.kind, tuple(float(v) for v in shape.size)
    where = f"link '{link}' collision shape {index} ({kind}, size {size})"
    mesh = None
    if kind == "box" and len(size) == 3 and min(size) > 0:
        convex, half, center = fcl.CollisionObject(fcl.Box(*size)), np.asarray(size) / 2, np.zeros(3)
    elif kind == "cylinder" and len(size) == 2 and min(size) > 0:
        convex = fcl.CollisionObject(fcl.Cylinder(size[0], size[1]))
        half, center = np.array([size[0], size[0], size[1] / 2]), np.zeros(3)
    elif kind == "sphere" and len(size) == 1 and size[0] > 0:
        convex, half, center = fcl.CollisionObject(fcl.Sphere(size[0])), np.full(3, size[0]), np.zeros(3)
    elif kind == "mesh":
        path = Path(shape.mesh_path) if shape.mesh_path is not None else None
        if path is None or not path.is_file():
            raise CollisionGeometryError(f"{where}: mesh file {path} not found")
        loaded = _load_mesh(str(path), size if len(size) == 3 else (1.0, 1.0, 1.0))
        convex, mesh = _fcl_mesh(loaded)
        lo, hi = loaded.bounds
        half, center = (hi - lo) / 2, (hi + lo) / 2
    else:
        raise CollisionGeometryError(f"{where}: unsupported kind or bad size")
    return _Shape(link, np.asarray(shape.origin, dtype=float), half, center, convex, mesh)


def _transform(pose: np.ndarray) -> fcl.Transform:
    return fcl.Transform(pose[:3, :3], pose[:3, 3])


class _Placement:
    """Puts each shape's fcl objects at its pose in configuration b, once per (shape, b) in one check."""

    def __init__(self, shapes: Sequence[_Shape], poses: np.ndarray):
        self.shapes, self.poses, self.at = shapes, poses, {}

    def place(self, s: int, b: int) -> _Shape:
        shape = self.shapes[s]
        if self.at.get(s) != b:
            transform = _transform(self.poses[b, s])
            shape.convex.setTransform(transform)
            if shape.mesh is not None:
                shape.mesh.setTransform(transform)
            self.at[s] = b
        return shape


def _clearance(shape: _Shape, other: fcl.CollisionObject, depth: float) -> tuple[float, bool]:
    """(clearance, in contact) of a placed shape and a placed fcl object whose enclosing oriented boxes
    overlap by ``depth`` (<= 0; 0 where they do not overlap).

    fcl's collision test decides contact (for a mesh: its hull, then its BVH); a free pair gets fcl's
    distance (GJK), a pair in contact the enclosing boxes' penetration depth ``depth`` (exact for boxes).
    fcl's own penetration depths (EPA) are never asked for: they disagree with the geometry (touching faces
    read -0.12 m) and crash the process on some deep, symmetric overlaps."""
    if fcl.collide(shape.convex, other, _COLLIDE, fcl.CollisionResult()):
        if shape.mesh is None or fcl.collide(shape.mesh, other, _COLLIDE, fcl.CollisionResult()):
            return depth, True
        return 0.0, False  # the hull touches, the mesh is free: clearance 0, a lower bound
    # free by the collision test; at exact touching fcl's distance may still answer its "colliding" -1
    return max(fcl.distance(shape.convex, other, _DISTANCE, fcl.DistanceResult()), 0.0), False


def _shapes_touch(first: _Shape, second: _Shape) -> bool:
    """Exact contact test of two placed shapes: convex hulls first, meshes only where the hulls touch."""
    if not fcl.collide(first.convex, second.convex, _COLLIDE, fcl.CollisionResult()):
        return False
    if first.mesh is None and second.mesh is None:
        return True
    exact = [shape.mesh if shape.mesh is not None else shape.convex for shape in (first, second)]
    return fcl.collide(*exact, _COLLIDE, fcl.CollisionResult()) > 0


class CollisionChecker:
    """Robot (any ``RobotModel``) against a fixed set of world boxes, batched over configurations.

    Args:
        model: the robot; its collision shapes are turned into fcl geometry once.
        boxes: the world's upright boxes.
        margin: pairs closer than this (m) get exact distances; farther ones a lower bound.
        allowed_pairs: link pairs never tested for self-collision (default: adjacent links and links in
            contact in the default configuration).

    Raises:
        ValueError: ``margin`` < 0.
        CollisionGeometryError: a collision shape cannot be built (names the link and the shape).
    """

    def __init__(
        self,
        model,
        boxes: Sequence[Box],
        *,
        margin: float = 0.05,
        allowed_pairs: Iterable[tuple[str, str]] | None = None,
    ):
        if not margin >= 0:
            raise ValueError(f"margin must be >= 0 m, got {margin}")
        self.model, self.margin = model, float(margin)
        self.shapes = [
            _make_shape(link, s, i) for link, shapes in model.collision_shapes.items() for i, s in enumerate(shapes)
        ]
        self.links = list(dict.fromkeys(s.link for s in self.shapes))
        self._shape_link = torch.tensor([self.links.index(s.link) for s in self.shapes])
        self._origins = torch.stack([torch.as_tensor(s.origin, dtype=DTYPE) for s in self.shapes])
        self.boxes = list(boxes)
        self._box_objects = [fcl.CollisionObject(fcl.Box(*b.size), _transform(b.pose())) for b in self.boxes]
        corners = torch.as_tensor(np.array([b.corners() for b in self.boxes]).reshape(-1, 8, 3), dtype=DTYPE)
        self._box_lo, self._box_hi = corners.amin(1), corners.amax(1)  # [W, 3]
        self._box_center = torch.tensor([b.center for b in self.boxes], dtype=DTYPE).reshape(-1, 3)
        self._box_axes = torch.as_tensor(np.array([b.pose()[:3, :3].T for b in self.boxes]), dtype=DTYPE).reshape(
            -1, 3, 3
        )
        self._box_half = torch.tensor([b.size for b in self.boxes], dtype=DTYPE).reshape(-1, 3) / 2
        self._shape_center = torch.as_tensor(np.array([s.center for s in self.shapes]), dtype=DTYPE)
        self._shape_half = torch.as_tensor(np.array([s.half_extent for s in self.shapes]), dtype=DTYPE)
        if allowed_pairs is None:
            allowed_pairs = adjacent_link_pairs(model, self.links) | self._pairs_in_default_contact(model)
        self.allowed_pairs = frozenset(_ordered(a, b) for a, b in allowed_pairs)
        self._self_pairs = self._checked_self_pairs(self.allowed_pairs)
        self._rigid: dict[bytes, tuple[dict[str, torch.Tensor], torch.Tensor]] = {}  # check_rigid's cache

    # ------------------------------------------------------------------ public API
    def check(self, q: torch.Tensor, base: torch.Tensor) -> CollisionReport:
        """Configurations q [B, n_joints] with the base at (x, y, yaw) [B, 3] -> CollisionReport of B rows
        (RobotModelError for a bad shape or a non-finite value).

        A self-collision pair is only tested where some joint between the two shapes in the kinematic tree
        differs from the default configuration: otherwise the two keep their default relative pose, in which
        they are free or allowed.
        """
        poses = link_poses(self.model, q, base, frames=self.links)  # validates q and base
        return self.check_link_poses(poses, pair_mask=self._moved_pairs(torch.as_tensor(q, dtype=DTYPE)))

    def check_rigid(self, q: torch.Tensor, base: torch.Tensor) -> CollisionReport:
        """One configuration q [n_joints] at B base poses (x, y, yaw) [B, 3]: ``check(q.expand(B, -1), base)``
        with the robot's link poses computed once per configuration (cached) and only moved by the base."""
        q = torch.as_tensor(q, dtype=DTYPE)
        key = q.numpy().tobytes()
        if key not in self._rigid:
            if len(self._rigid) >= 8:
                self._rigid.clear()
            local = link_poses(self.model, q[None], torch.zeros(1, 3, dtype=DTYPE), frames=self.links)
            self._rigid[key] = (local, self._moved_pairs(q[None]))
        local, pair_mask = self._rigid[key]
        world = base_transform(base)
        poses = {link: world @ pose for link, pose in local.items()}
        return self.check_link_poses(poses, pair_mask=pair_mask.expand(world.shape[0], -1))

    def _moved_pairs(self, q: torch.Tensor) -> torch.Tensor:
        """[B, P] the self pairs of configurations q [B, n] whose relative pose differs from the default."""
        default_q, separating = self._motion
        changed = (q - default_q).abs() > 1e-12
        return (changed.to(DTYPE) @ separating) > 0

    @cached_property
    def _motion(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The default configuration [n] and [n, P] 1.0 where the joint moves one shape of a self pair but not
        the other."""
        moves = _joint_moves_shape(self.model, self.shapes)  # [n, S]
        pairs = self._self_pairs
        return self.model.default_configuration().to(DTYPE), (moves[:, pairs[:, 0]] != moves[:, pairs[:, 1]]).to(DTYPE)

    def check_link_poses(
        self, poses: dict[str, torch.Tensor], *, pair_mask: torch.Tensor | None = None
    ) -> CollisionReport:
        """World link poses {link: [B, 4, 4]} (every link with shapes) -> CollisionReport. ``pair_mask``
        [B, P]: the self pairs that need testing (None: all)."""
        shape_poses = self.shape_poses(poses)
        lo, hi = self.shape_aabbs(shape_poses)
        world_hit, clearance, closest = self._world_phase(shape_poses, lo, hi)
        self_hit = self._self_phase(shape_poses, lo, hi, pair_mask)
        return CollisionReport(world_hit | self_hit, world_hit, self_hit, clearance, closest)

    def shape_poses(self, poses: dict[str, torch.Tensor]) -> torch.Tensor:
        """{link: [B, 4, 4]} -> [B, S, 4, 4] world poses of every collision shape."""
        missing = [link for link in self.links if link not in poses]
        if missing:
            raise KeyError(f"link poses lack links with collision shapes: {missing}")
        links = torch.stack([torch.as_tensor(poses[link], dtype=DTYPE) for link in self.links], dim=1)
        return links[:, self._shape_link] @ self._origins

    def shape_aabbs(self, shape_poses: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """[B, S, 4, 4] shape poses -> world AABB corners lo, hi [B, S, 3] (enclosing each shape): those of its
        shape-frame box, centre R c + t, half extents |R| h."""
        rotation = shape_poses[..., :3, :3]
        center = (rotation @ self._shape_center[:, :, None])[..., 0] + shape_poses[..., :3, 3]
        half = (rotation.abs() @ self._shape_half[:, :, None])[..., 0]
        return center - half, center + half

    # ------------------------------------------------------------------ phases
    def _world_phase(self, shape_poses, lo, hi) -> tuple[torch.Tensor, torch.Tensor, list[str]]:
        batch = shape_poses.shape[0]
        if not self.boxes:
            return (
                torch.zeros(batch, dtype=torch.bool),
                torch.full((batch,), torch.inf, dtype=DTYPE),
                [""] * batch,
            )
        distance = aabb_gap(lo[:, :, None], hi[:, :, None], self._box_lo, self._box_hi)  # [B, S, W]
        depth = torch.zeros_like(distance)  # overlap of the oriented boxes (<= 0) where they overlap
        near = (distance < self.margin).nonzero(as_tuple=True)
        if near[0].numel():  # mid phase: oriented boxes, a tighter lower bound than the AABB gap
            b, s, w = near
            center, axes = oriented_boxes(shape_poses[b, s], self._shape_center[s])
            separation = sat_separation(
                center,
                axes,
                self._shape_half[s],
                self._box_center[w],
                self._box_axes[w],
                self._box_half[w],
            )
            distance[near] = torch.maximum(distance[near], separation)
            depth[near] = separation.clamp(max=0.0)
        flat = distance.reshape(batch, -1)
        hit = self._narrow_phase(shape_poses, flat, depth.reshape(batch, -1))
        clearance, where = flat.min(dim=1)
        n_boxes = len(self.boxes)
        closest = [f"{self.shapes[i // n_boxes].link}/{self.boxes[i % n_boxes].name}" for i in where.tolist()]
        return torch.from_numpy(hit), clearance, closest

    def _narrow_phase(self, shape_poses: torch.Tensor, bounds: torch.Tensor, depth: torch.Tensor) -> np.ndarray:
        """Clearances (:func:`_clearance`) into ``bounds`` [B, S * W] (lower bounds, updated in place) where
        they can decide the minimum; ``depth`` [B, S * W] the oriented boxes' overlaps. Returns [B] world
        contact.

        Per configuration the pairs below ``margin`` are visited in increasing order of their bound; a pair
        whose bound exceeds the smallest clearance found so far cannot attain the minimum (nor touch), so it
        is skipped and keeps its bound. Where the robot is free, the row minimum is then the exact minimum over
        all pairs; in contact it is the (negative) depth of the first pair found in contact."""
        batch = bounds.shape[0]
        hit = np.zeros(batch, dtype=bool)
        config, column = (bounds < self.margin).nonzero(as_tuple=True)
        if config.numel() == 0:
            return hit
        order = bounds[config, column].argsort(stable=True)
        order = order[config[order].argsort(stable=True)]  # by configuration, then by bound
        placement, values, depths = _Placement(self.shapes, shape_poses.numpy()), bounds.numpy(), depth.numpy()
        best = np.full(batch, np.inf)
        n_boxes = len(self.boxes)
        for b, k in zip(config[order].tolist(), column[order].tolist(), strict=True):
            if values[b, k] > best[b]:
                continue
            shape = placement.place(k // n_boxes, b)
            value, contact = _clearance(shape, self._box_objects[k % n_boxes], float(depths[b, k]))
            values[b, k], hit[b] = value, hit[b] or contact
            best[b] = min(best[b], value)
        return hit

    def _self_phase(self, shape_poses, lo, hi, pair_mask: torch.Tensor | None) -> torch.Tensor:
        hit = torch.zeros(shape_poses.shape[0], dtype=torch.bool)
        for b, _ in self._contacts(shape_poses, lo, hi, self._self_pairs, pair_mask, first_per_configuration=True):
            hit[b] = True
        return hit

    def _contacts(
        self,
        shape_poses,
        lo,
        hi,
        pairs: torch.Tensor,
        mask: torch.Tensor | None,
        *,
        first_per_configuration: bool,
    ) -> list[tuple[int, int]]:
        """(configuration, pair row) for shape pairs [P, 2] in exact contact (AABB overlap, then fcl),
        among those with ``mask`` [B, P] set (None: all)."""
        if pairs.numel() == 0 or (mask is not None and not mask.any()):
            return []
        i, j = pairs[:, 0], pairs[:, 1]
        overlapping = aabb_overlaps(lo, hi, i, j)  # [B, P]
        if mask is not None:
            overlapping &= mask
        b, p = overlapping.nonzero(as_tuple=True)
        if b.numel():  # mid phase: oriented boxes
            first_center, first_axes = oriented_boxes(shape_poses[b, i[p]], self._shape_center[i[p]])
            second_center, second_axes = oriented_boxes(shape_poses[b, j[p]], self._shape_center[j[p]])
            separation = sat_separation(
                first_center,
                first_axes,
                self._shape_half[i[p]],
                second_center,
                second_axes,
                self._shape_half[j[p]],
            )
            keep = separation <= 0.0
            b, p = b[keep], p[keep]
        placement, first, second = _Placement(self.shapes, shape_poses.numpy()), i.tolist(), j.tolist()
        found, done = [], set()
        for config, pair in zip(b.tolist(), p.tolist(), strict=True):
            if config in done:
                continue
            if _shapes_touch(placement.place(first[pair], config), placement.place(second[pair], config)):
                found.append((config, pair))
                if first_per_configuration:
                    done.add(config)
        return found

    # ------------------------------------------------------------------ allowed pairs
    def _checked_self_pairs(self, allowed: frozenset[tuple[str, str]]) -> torch.Tensor:
        pairs = [
            (a, b)
            for a in range(len(self.shapes))
            for b in range(a + 1, len(self.shapes))
            if self.shapes[a].link != self.shapes[b].link
            and _ordered(self.shapes[a].link, self.shapes[b].link) not in allowed
        ]
        return torch.tensor(pairs, dtype=torch.long).reshape(-1, 2)

    def _pairs_in_default_contact(self, model) -> set[tuple[str, str]]:
        """Link pairs whose shapes touch in the model's default configuration (base at the origin)."""
        q = model.default_configuration().reshape(1, -1)
        shape_poses = self.shape_poses(link_poses(model, q, torch.zeros(1, 3, dtype=DTYPE), frames=self.links))
        lo, hi = self.shape_aabbs(shape_poses)
        pairs = self._checked_self_pairs(frozenset())
        contacts = self._contacts(shape_poses, lo, hi, pairs, None, first_per_configuration=False)
        return {_ordered(self.shapes[int(pairs[p, 0])].link, self.shapes[int(pairs[p, 1])].link) for _, p in contacts}


def _joint_moves_shape(model, shapes: Sequence[_Shape]) -> torch.Tensor:
    """[n_joints, S] float: 1 where the joint lies between the kinematic root and the shape's link."""
    chain = model.chain
    out = torch.zeros(len(model.joint_names), len(shapes), dtype=DTYPE)
    column = {name: k for k, name in enumerate(model.joint_names)}
    for s, shape in enumerate(shapes):
        for index in chain.parents_indices[chain.frame_to_idx[shape.link]].tolist():
            joint = chain.find_frame(chain.idx_to_frame[index]).joint.name
            if joint in column:
                out[column[joint], s] = 1.0
    return out


def _ordered(a: str, b: str) -> tuple[str, str]:
    return (a, b) if a <= b else (b, a)


def adjacent_link_pairs(model, links: Sequence[str]) -> set[tuple[str, str]]:
    """Pairs (link, nearest ancestor among ``links``) in the model's kinematic tree: links joined directly
    or only through links without collision geometry."""
    chain = model.chain
    geometric = set(links)
    pairs = set()
    for link in links:
        ancestry = chain.parents_indices[chain.frame_to_idx[link]].tolist()[:-1]  # root .. parent
        for index in reversed(ancestry):
            name = chain.idx_to_frame[index]
            if name in geometric:
                pairs.add(_ordered(link, name))
                break
    return pairs
