"""The base path check: the robot's footprint in the carry pose swept along a polyline, batched in torch.

The PR2 base is holonomic, so the path model is: translate along straight segments through the waypoints
at the counter heading, then turn in place to the table heading. The footprint is the set of upright boxes
(base frame) enclosing each collision shape of the robot in the carry configuration, so it is conservative
and keeps the robot's height profile (the base may pass under a table top, the torso may not).

Per segment, a footprint box translated along the segment sweeps a prism whose cross-section is the convex
hull of the box's rectangle at both ends; against an upright world box the separating-axis test on the
five edge normals (two of the footprint box, the segment's normal, two of the world box) plus the z
intervals is exact. The reported signed distance is the largest separation over those axes: exact
penetration depth when they overlap, a lower bound on the distance when they do not. A turn in place is
checked at headings at most ``TURN_STEP`` apart, each footprint box inflated to cover the arc between them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from robot.worlds import Box

DTYPE = torch.float64
TURN_STEP = math.radians(5.0)


@dataclass(frozen=True)
class Footprint:
    """Upright boxes in the base frame: centres [K, 3], half extents [K, 3], owning link names [K]."""

    center: torch.Tensor
    half: torch.Tensor
    links: list[str]

    @classmethod
    def from_aabbs(cls, lo: torch.Tensor, hi: torch.Tensor, links: Sequence[str]) -> Footprint:
        """Base-frame AABBs lo, hi [K, 3] -> footprint, dropping boxes contained in another box."""
        inside = (lo[:, None] >= lo[None]).all(-1) & (hi[:, None] <= hi[None]).all(-1)  # [K, K] i in j
        inside.fill_diagonal_(False)
        same = (lo[:, None] == lo[None]).all(-1) & (hi[:, None] == hi[None]).all(-1)
        later_twin = same & torch.ones_like(same).triu(1).T  # drop only the later one of identical twins
        keep = ~(inside & ~same).any(1) & ~later_twin.any(1)
        return cls(((lo + hi) / 2)[keep], ((hi - lo) / 2)[keep], [n for n, k in zip(links, keep.tolist()) if k])


@dataclass(frozen=True)
class SweepReport:
    """Per plan [B]: ``collides``, ``clearance`` (signed, m; see module doc) and ``closest`` ("link/box")."""

    collides: torch.Tensor
    clearance: torch.Tensor
    closest: list[str]


def _rotation_axes(yaw: torch.Tensor) -> torch.Tensor:
    """[...] headings -> [..., 2, 2] rows = the rotated x and y axes."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    return torch.stack([torch.stack([c, s], -1), torch.stack([-s, c], -1)], -2)


class PathSweeper:
    """Checks base paths of a fixed ``Footprint`` against fixed upright world boxes."""

    def __init__(self, footprint: Footprint, boxes: Sequence[Box], *, chunk: int = 256):
        self.footprint, self.boxes, self.chunk = footprint, list(boxes), chunk
        self._box_center = torch.tensor([b.center for b in self.boxes], dtype=DTYPE).reshape(-1, 3)
        self._box_half = torch.tensor([b.size for b in self.boxes], dtype=DTYPE).reshape(-1, 3) / 2
        self._box_axes = _rotation_axes(torch.tensor([b.yaw for b in self.boxes], dtype=DTYPE))  # [W, 2, 2]
        reach = (footprint.center[:, :2].abs() + footprint.half[:, :2]).norm(dim=1)  # [K] farthest corner
        self._turn_inflation = reach * TURN_STEP / 2

    def check(self, waypoints: torch.Tensor, start_yaw: torch.Tensor, end_yaw: torch.Tensor) -> SweepReport:
        """Paths through waypoints [B, P, 2] (P >= 1) at heading start_yaw [B], then a turn in place at the last
        waypoint to end_yaw [B] -> SweepReport."""
        parts = [self._check_chunk(waypoints[i:i + self.chunk], start_yaw[i:i + self.chunk],
                                   end_yaw[i:i + self.chunk]) for i in range(0, len(waypoints), self.chunk)]
        if not parts:
            return SweepReport(torch.zeros(0, dtype=torch.bool), torch.zeros(0, dtype=DTYPE), [])
        clearance = torch.cat([p[0] for p in parts])
        closest = [name for p in parts for name in p[1]]
        return SweepReport(clearance <= 0.0, clearance, closest)

    def _check_chunk(self, waypoints, start_yaw, end_yaw) -> tuple[torch.Tensor, list[str]]:
        start, motion, yaw, inflation = self._motions(waypoints, start_yaw, end_yaw)
        signed = self._signed_separation(start, motion, yaw, inflation)  # [B, G, K, W]
        batch = signed.shape[0]
        flat = signed.permute(0, 2, 3, 1).reshape(batch, -1, signed.shape[1]).amin(-1)  # [B, K*W]
        clearance, where = flat.min(1)
        n_boxes = len(self.boxes)
        names = [f"{self.footprint.links[i // n_boxes]}/{self.boxes[i % n_boxes].name}" for i in where.tolist()]
        return clearance, names

    def _motions(self, waypoints, start_yaw, end_yaw):
        """The path as G motions: start xy [B, G, 2], translation [B, G, 2], heading [B, G], inflation [G, K]."""
        batch = waypoints.shape[0]
        start = waypoints[:, :-1] if waypoints.shape[1] > 1 else waypoints
        motion = waypoints[:, 1:] - waypoints[:, :-1] if waypoints.shape[1] > 1 else torch.zeros_like(waypoints)
        yaw = start_yaw[:, None].expand(-1, start.shape[1])
        turn = torch.remainder(end_yaw - start_yaw + math.pi, 2 * math.pi) - math.pi
        steps = int(math.ceil(turn.abs().max().item() / TURN_STEP)) if batch else 0
        inflation = torch.zeros(start.shape[1] + steps, len(self.footprint.links), dtype=DTYPE)
        if steps:
            fractions = torch.arange(1, steps + 1, dtype=DTYPE) / steps
            turn_yaw = start_yaw[:, None] + turn[:, None] * fractions
            last = waypoints[:, -1:].expand(-1, steps, -1)
            start = torch.cat([start, last], 1)
            motion = torch.cat([motion, torch.zeros_like(last)], 1)
            yaw = torch.cat([yaw, turn_yaw], 1)
            inflation[-steps:] = self._turn_inflation
        return start, motion, yaw, inflation

    def _signed_separation(self, start, motion, yaw, inflation) -> torch.Tensor:
        """Signed separation [B, G, K, W] of each swept footprint box (K) from each world box (W)."""
        fp_axes = _rotation_axes(yaw)  # [B, G, 2, 2] rows u, v
        local = self.footprint.center[:, :2]  # [K, 2]
        fp_center = start[:, :, None] + torch.einsum("kr,bgrd->bgkd", local, fp_axes)  # [B, G, K, 2]
        fp_half = self.footprint.half[:, :2] + inflation[..., None]  # [G, K, 2]
        length = motion.norm(dim=-1, keepdim=True)
        normal = torch.stack([-motion[..., 1], motion[..., 0]], -1) / length.clamp_min(1e-12)
        normal = torch.where(length > 1e-12, normal, fp_axes[..., 0, :])  # [B, G, 2]
        n_boxes = len(self.boxes)
        robot_axes = torch.cat([fp_axes, normal[:, :, None]], 2)[:, :, None].expand(-1, -1, n_boxes, -1, -1)
        box_axes = self._box_axes.expand(*robot_axes.shape[:2], -1, -1, -1)
        axes = torch.cat([robot_axes, box_axes], 3)  # [B, G, W, 5, 2]

        fp_mid = torch.einsum("bgkd,bgwad->bgkwa", fp_center, axes)
        fp_radius = torch.einsum("gkr,bgwar->bgkwa", fp_half, torch.einsum("bgrd,bgwad->bgwar", fp_axes, axes).abs())
        along = torch.einsum("bgd,bgwad->bgwa", motion, axes)[:, :, None]  # [B, G, 1, W, 5]
        box_mid = torch.einsum("wd,bgwad->bgwa", self._box_center[:, :2], axes)[:, :, None]
        box_radius = torch.einsum("wr,bgwar->bgwa", self._box_half[:, :2],
                                  torch.einsum("wrd,bgwad->bgwar", self._box_axes, axes).abs())[:, :, None]
        fp_lo = fp_mid - fp_radius + along.clamp(max=0.0)
        fp_hi = fp_mid + fp_radius + along.clamp(min=0.0)
        separation_xy = torch.maximum(box_mid - box_radius - fp_hi, fp_lo - box_mid - box_radius).amax(-1)

        fz, hz = self.footprint.center[:, 2:3], self.footprint.half[:, 2:3]  # [K, 1]
        bz, bhz = self._box_center[:, 2], self._box_half[:, 2]  # [W]
        separation_z = torch.maximum(bz - bhz - (fz + hz), fz - hz - (bz + bhz))  # [K, W]
        separation_z = separation_z.expand_as(separation_xy)
        apart = (separation_xy > 0) | (separation_z > 0)
        distance = torch.hypot(separation_xy.clamp(min=0.0), separation_z.clamp(min=0.0))
        return torch.where(apart, distance, torch.maximum(separation_xy, separation_z))
