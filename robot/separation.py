"""Batched lower bounds on the distance between boxes (torch): AABB gaps and separating-axis tests.

Used by the collision checker's broad and mid phases and by the path sweep. Boxes are given by centre [N, 3],
axes [N, 3, 3] (row i = unit axis i) and half extents [N, 3].
"""

from __future__ import annotations

import math

import torch


def oriented_boxes(poses: torch.Tensor, local_center: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Boxes centred at ``local_center`` [N, 3] in frames at ``poses`` [N, 4, 4] -> centres [N, 3], axes [N, 3, 3]."""
    rotation = poses[:, :3, :3]
    return (rotation @ local_center[..., None]).squeeze(-1) + poses[:, :3, 3], rotation.transpose(1, 2)


def aabb_gap(lo_a: torch.Tensor, hi_a: torch.Tensor, lo_b: torch.Tensor, hi_b: torch.Tensor) -> torch.Tensor:
    """Euclidean distance between axis-aligned boxes (0 when they overlap); broadcasts over [..., 3]."""
    gap = torch.clamp(torch.maximum(lo_b - hi_a, lo_a - hi_b), min=0.0)
    return gap.norm(dim=-1)


def sat_separation(center, axes, half, motion, box_center, box_axes, box_half) -> torch.Tensor:
    """[N]: largest separation over the 21 SAT axes between boxes (centre [N, 3], axes [N, 3, 3] rows,
    half extents [N, 3]) swept by ``motion`` [N, 3] and static boxes (``box_*``, same layout)."""
    n = center.shape[0]
    d = motion[:, None, :]
    candidates = torch.cat(
        [
            axes,
            box_axes,
            torch.cross(axes, d.expand_as(axes), dim=-1),
            torch.cross(axes[:, :, None].expand(n, 3, 3, 3), box_axes[:, None].expand(n, 3, 3, 3), dim=-1).reshape(
                n, 9, 3
            ),
            torch.cross(d.expand_as(box_axes), box_axes, dim=-1),
        ],
        1,
    )  # [N, 21, 3]
    norm = candidates.norm(dim=-1)
    unit = candidates / norm.clamp_min(1e-12)[..., None]
    mid = (unit @ center[..., None]).squeeze(-1)
    radius = ((unit @ axes.transpose(1, 2)).abs() * half[:, None]).sum(-1)
    along = (unit @ motion[..., None]).squeeze(-1)
    box_mid = (unit @ box_center[..., None]).squeeze(-1)
    box_radius = ((unit @ box_axes.transpose(1, 2)).abs() * box_half[:, None]).sum(-1)
    low, high = mid - radius + along.clamp(max=0.0), mid + radius + along.clamp(min=0.0)
    separation = torch.maximum(box_mid - box_radius - high, low - box_mid - box_radius)
    return torch.where(norm > 1e-9, separation, -math.inf).amax(-1)
