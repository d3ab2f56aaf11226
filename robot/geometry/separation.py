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


def aabb_overlaps(lo: torch.Tensor, hi: torch.Tensor, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
    """[B, P]: whether boxes ``first[p]`` and ``second[p]`` (touching counts) overlap, of B sets of N
    axis-aligned boxes ``lo``, ``hi`` [B, N, 3]. Compares all N x N pairs by broadcasting (no gathers of
    [B, P, 3]), then picks the P asked for."""
    n = lo.shape[1]
    overlap = torch.ones(lo.shape[0], n, n, dtype=torch.bool)
    for axis in range(3):
        below = lo[:, :, None, axis] <= hi[:, None, :, axis]  # [B, N, N]: box i starts below box j's end
        overlap &= below & below.transpose(1, 2)
    return overlap.reshape(lo.shape[0], n * n)[:, first * n + second]


def sat_separation(center, axes, half, box_center, box_axes, box_half, motion=None) -> torch.Tensor:
    """[N]: largest separation over the separating axes between boxes (centre [N, 3], axes [N, 3, 3] rows,
    half extents [N, 3]) and static boxes (``box_*``, same layout): the 15 axes of two boxes, plus the 6 of
    the sweep where the first boxes move by ``motion`` [N, 3] (None: static)."""
    n = center.shape[0]
    parts = [
        axes,
        box_axes,
        torch.cross(axes[:, :, None].expand(n, 3, 3, 3), box_axes[:, None].expand(n, 3, 3, 3), dim=-1).reshape(n, 9, 3),
    ]
    if motion is not None:
        d = motion[:, None, :]
        parts += [torch.cross(axes, d.expand_as(axes), dim=-1), torch.cross(d.expand_as(box_axes), box_axes, dim=-1)]
    candidates = torch.cat(parts, 1)  # [N, 15 or 21, 3]
    norm = candidates.norm(dim=-1)
    unit = candidates / norm.clamp_min(1e-12)[..., None]
    gap = (unit @ (box_center - center)[..., None]).squeeze(-1)  # static box's mid minus the moving box's
    reach = ((unit @ axes.transpose(1, 2)).abs() * half[:, None]).sum(-1) + (
        (unit @ box_axes.transpose(1, 2)).abs() * box_half[:, None]
    ).sum(-1)
    if motion is None:
        separation = gap.abs() - reach
    else:
        along = (unit @ motion[..., None]).squeeze(-1)
        separation = torch.maximum(gap - along.clamp(min=0.0), along.clamp(max=0.0) - gap) - reach
    return torch.where(norm > 1e-9, separation, -math.inf).amax(-1)
