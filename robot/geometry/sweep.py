"""The base path check: the robot in the carry pose swept along a polyline, batched in torch.

The PR2 base is holonomic, so the path model is: translate along straight segments through the waypoints
at the counter heading, then turn in place to the table heading. The robot is represented by its
footprint: one oriented box (OBB, base frame) per collision shape in the carry configuration, each
enclosing its shape (exact for box shapes; the bounding box of cylinders, spheres and meshes).

A box translated along a segment sweeps a convex polytope (the Minkowski sum of box and segment). Against
an upright world box, the separating-axis test on its 21 candidate axes (the box's 3 face normals, the
world box's 3, the 3 side normals e_i x d of the sweep, and the edge-pair crosses e_i x f_j and d x f_j)
is exact. The reported signed distance is the largest separation over those axes: the exact penetration
depth when the two overlap, a lower bound on the distance when they do not. A turn in place is checked at
headings at most ``TURN_STEP`` apart, each box inflated to cover the arc between two of them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from robot.geometry.boxes import Box
from robot.geometry.separation import aabb_gap, oriented_boxes, sat_separation

DTYPE = torch.float64
TURN_STEP = math.radians(5.0)
BROAD_MARGIN = 0.05  # m: pairs whose AABBs are closer get the exact separating-axis test


@dataclass(frozen=True)
class Footprint:
    """Oriented boxes in the base frame: centres [K, 3], axes [K, 3, 3] (row i = box axis i),
    half extents [K, 3] and the owning link of each [K]."""

    center: torch.Tensor
    axes: torch.Tensor
    half: torch.Tensor
    links: list[str]

    @classmethod
    def from_poses(
        cls, poses: torch.Tensor, center: torch.Tensor, half: torch.Tensor, links: Sequence[str]
    ) -> Footprint:
        """Boxes of local centre [K, 3], half extents [K, 3] in frames at base-frame ``poses`` [K, 4, 4]."""
        center, axes = oriented_boxes(poses, center)
        return cls(center, axes, half.clone(), list(links))


    def joined(self, other: Footprint) -> Footprint:
        """This footprint's boxes followed by ``other``'s."""
        return Footprint(torch.cat([self.center, other.center]), torch.cat([self.axes, other.axes]),
                         torch.cat([self.half, other.half]), [*self.links, *other.links])


@dataclass(frozen=True)
class SweepReport:
    """Per plan [B]: ``collides``, ``clearance`` (signed, m; see module doc) and ``closest`` ("link/box");
    per plan and world box [B, W]: ``box_clearance`` (the same, against that box alone; inf for a world
    without boxes) and ``box_link`` (index into the footprint's links of the box's closest link)."""

    collides: torch.Tensor
    clearance: torch.Tensor
    closest: list[str]
    box_clearance: torch.Tensor
    box_link: torch.Tensor


def _yaw_rotation(yaw: torch.Tensor) -> torch.Tensor:
    """[...] headings -> [..., 3, 3] rotations about z."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    zero, one = torch.zeros_like(yaw), torch.ones_like(yaw)
    return torch.stack(
        [torch.stack([c, -s, zero], -1), torch.stack([s, c, zero], -1), torch.stack([zero, zero, one], -1)],
        -2,
    )


class PathSweeper:
    """Checks base paths of a fixed ``Footprint`` against fixed upright world boxes."""

    def __init__(self, footprint: Footprint, boxes: Sequence[Box], *, chunk: int = 256):
        self.footprint, self.boxes, self.chunk = footprint, list(boxes), chunk
        self._box_center = torch.tensor([b.center for b in self.boxes], dtype=DTYPE).reshape(-1, 3)
        self._box_half = torch.tensor([b.size for b in self.boxes], dtype=DTYPE).reshape(-1, 3) / 2
        yaws = torch.tensor([b.yaw for b in self.boxes], dtype=DTYPE)
        self._box_axes = _yaw_rotation(yaws).transpose(1, 2)  # [W, 3, 3] rows = box axes
        corners = torch.tensor(np.array([b.corners() for b in self.boxes]), dtype=DTYPE).reshape(-1, 8, 3)
        self._box_low, self._box_high = corners.amin(1), corners.amax(1)
        aabb_half = torch.einsum("ki,kij->kj", footprint.half, footprint.axes.abs())  # [K, 3]
        reach = footprint.center[:, :2].norm(dim=1) + aabb_half[:, :2].norm(dim=1)  # [K] farthest xy point
        self._turn_inflation = reach * TURN_STEP / 2

    def check(self, waypoints: torch.Tensor, start_yaw: torch.Tensor, end_yaw: torch.Tensor) -> SweepReport:
        """Paths through waypoints [B, P, 2] (P >= 1) at heading start_yaw [B], then a turn in place at the
        last waypoint to end_yaw [B] -> SweepReport of B rows.

        A segment of zero length after the first adds nothing (its pose ends the segment before it), so a
        path may be padded to P by repeating its last waypoint without changing its result."""
        n = len(waypoints)
        box_clearance = torch.full((n, len(self.boxes)), math.inf, dtype=DTYPE)
        box_link = torch.zeros((n, len(self.boxes)), dtype=torch.long)
        for i in range(0, n if self.boxes else 0, self.chunk):
            part = slice(i, i + self.chunk)
            box_clearance[part], box_link[part] = self._check_chunk(waypoints[part], start_yaw[part], end_yaw[part])
        if not self.boxes:  # nothing to touch (as the collision checker reports it)
            return SweepReport(torch.zeros(n, dtype=torch.bool), torch.full((n,), math.inf, dtype=DTYPE), [""] * n,
                               box_clearance, box_link)
        clearance, where = box_clearance.min(1)
        closest = [f"{self.footprint.links[int(box_link[row, w])]}/{self.boxes[w].name}"
                   for row, w in enumerate(where.tolist())]
        return SweepReport(clearance <= 0.0, clearance, closest, box_clearance, box_link)

    def _check_chunk(self, waypoints, start_yaw, end_yaw) -> tuple[torch.Tensor, torch.Tensor]:
        """[b, W] signed clearance to each world box and the index of its closest footprint link."""
        start, motion, yaw, inflation, padding = self._motions(waypoints, start_yaw, end_yaw)
        signed = self._signed_separation(start, motion, yaw, inflation)  # [B, G, K, W]
        signed[padding] = math.inf
        return signed.amin(1).min(1)

    def _motions(self, waypoints, start_yaw, end_yaw):
        """The path as G motions: start [B, G, 2], translation [B, G, 2], heading [B, G], inflation [G, K],
        and [B, G] the zero-length translations after the first (which add nothing)."""
        if waypoints.shape[1] > 1:
            start, motion = waypoints[:, :-1], waypoints[:, 1:] - waypoints[:, :-1]
        else:
            start, motion = waypoints, torch.zeros_like(waypoints)
        padding = (motion == 0.0).all(-1)
        padding[:, 0] = False
        yaw = start_yaw[:, None].expand(-1, start.shape[1])
        turn = torch.remainder(end_yaw - start_yaw + math.pi, 2 * math.pi) - math.pi
        steps = int(math.ceil(turn.abs().max().item() / TURN_STEP)) if len(turn) else 0
        inflation = torch.zeros(start.shape[1] + steps, len(self.footprint.links), dtype=DTYPE)
        if steps:
            fractions = torch.arange(1, steps + 1, dtype=DTYPE) / steps
            last = waypoints[:, -1:].expand(-1, steps, -1)
            start = torch.cat([start, last], 1)
            motion = torch.cat([motion, torch.zeros_like(last)], 1)
            yaw = torch.cat([yaw, start_yaw[:, None] + turn[:, None] * fractions], 1)
            inflation[-steps:] = self._turn_inflation
            padding = torch.cat([padding, torch.zeros(len(start), steps, dtype=torch.bool)], 1)
        return start, motion, yaw, inflation, padding

    def _signed_separation(self, start, motion, yaw, inflation) -> torch.Tensor:
        """Signed separation [B, G, K, W] of each swept box from each world box: SAT where the AABBs of both
        are closer than BROAD_MARGIN, else the AABB gap (also a lower bound on the distance)."""
        rotation = _yaw_rotation(yaw)  # [B, G, 3, 3]
        center = torch.einsum("bgij,kj->bgki", rotation, self.footprint.center)
        center = center + torch.nn.functional.pad(start, (0, 1))[:, :, None]  # [B, G, K, 3]
        axes = torch.einsum("bgij,kaj->bgkai", rotation, self.footprint.axes)  # [B, G, K, 3, 3] rows = axes
        half = (self.footprint.half + inflation[..., None]).expand(center.shape)  # [B, G, K, 3]
        d = torch.nn.functional.pad(motion, (0, 1))[:, :, None].expand(center.shape)  # [B, G, K, 3]
        reach = torch.einsum("bgki,bgkij->bgkj", half, axes.abs())
        low, high = center - reach + d.clamp(max=0.0), center + reach + d.clamp(min=0.0)
        out = aabb_gap(low[:, :, :, None], high[:, :, :, None], self._box_low, self._box_high)  # [B, G, K, W]
        near = (out < BROAD_MARGIN).nonzero(as_tuple=True)
        if near[0].numel():
            fp, box = near[:3], near[3]
            out[near] = sat_separation(
                center[fp],
                axes[fp],
                half[fp],
                self._box_center[box],
                self._box_axes[box],
                self._box_half[box],
                motion=d[fp],
            )
        return out
