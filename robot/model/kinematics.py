"""Batched PR2 kinematics (float64): world-frame link poses and side-grasp poses (the arm IK: ``robot.model.ik``).

The base pose is ``(x, y, yaw)`` of ``base_footprint`` on the floor (z = 0). All functions take batches:
``q`` is ``[B, n_joints]`` ordered as ``model.joint_names``.
"""

from __future__ import annotations

import torch

from robot.errors import RobotModelError
from robot.model.pr2 import RobotModel

DTYPE = torch.float64


def check_batch(name: str, value: torch.Tensor, trailing: tuple[int, ...],
                batch: int | None = None) -> torch.Tensor:
    """``value`` as float64 with shape [B, *trailing] (B = ``batch`` when given), else a RobotModelError."""
    value = torch.as_tensor(value, dtype=DTYPE)
    if value.dim() != 1 + len(trailing) or tuple(value.shape[1:]) != trailing or (
            batch is not None and value.shape[0] != batch):
        want = f"[{batch if batch is not None else 'B'}, {', '.join(map(str, trailing))}]".replace(", ]", "]")
        raise RobotModelError(f"{name} must have shape {want}, got {list(value.shape)}")
    if not torch.isfinite(value).all():
        raise RobotModelError(f"{name} contains non-finite values")
    return value


def base_transform(base: torch.Tensor) -> torch.Tensor:
    """[B, 3] (x, y, yaw) -> [B, 4, 4] world pose of base_footprint."""
    base = check_batch("base", base, (3,))
    out = torch.zeros(base.shape[0], 4, 4, dtype=DTYPE)
    cos, sin = torch.cos(base[:, 2]), torch.sin(base[:, 2])
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = cos, -sin, sin, cos
    out[:, 0, 3], out[:, 1, 3] = base[:, 0], base[:, 1]
    out[:, 2, 2] = out[:, 3, 3] = 1.0
    return out


def pose_frames(model: RobotModel) -> list[str]:
    """The frames ``link_poses`` reports: every link with collision shapes, then the tool frames."""
    tools = [f for f in model.tool_frames.values() if f not in model.collision_shapes]
    return [*model.collision_shapes, *tools]


def link_poses(model: RobotModel, q: torch.Tensor, base: torch.Tensor,
               frames: list[str] | None = None) -> dict[str, torch.Tensor]:
    """Forward kinematics of the whole robot.

    Args:
        model: the robot.
        q: ``[B, n_joints]`` configurations (``model.joint_names`` order).
        base: ``[B, 3]`` base poses (x, y, yaw).
        frames: the frames to report (default: ``pose_frames(model)``).

    Returns:
        ``{frame: [B, 4, 4]}`` world poses.

    Raises:
        RobotModelError: a shape is wrong, a value is not finite, or a frame is not one of the model's.
    """
    q = check_batch("q", q, (model.n_joints,))
    world_base = base_transform(check_batch("base", base, (3,), q.shape[0]))
    frames = pose_frames(model) if frames is None else frames
    unknown = [f for f in frames if f not in model.chain.frame_to_idx]
    if unknown:
        raise RobotModelError(f"frames {unknown} are not frames of {model.urdf_path}")
    indices = torch.tensor([model.chain.frame_to_idx[f] for f in frames])
    local = model.chain.forward_kinematics_tensor(q)[indices]  # [F, B, 4, 4] relative to the root link
    world = world_base.unsqueeze(0) @ local
    return dict(zip(frames, world.unbind(0), strict=True))


def side_grasp_pose(object_xyz: torch.Tensor, approach_yaw: torch.Tensor) -> torch.Tensor:
    """[B, 3], [B] -> [B, 4, 4] tool-frame pose for a side grasp: the tool frame sits at ``object_xyz`` with
    its x axis (the approach direction) horizontal at heading ``approach_yaw`` and its z axis vertical, so the
    fingers close horizontally around the object."""
    object_xyz = check_batch("object_xyz", object_xyz, (3,))
    yaw = torch.as_tensor(approach_yaw, dtype=DTYPE)
    if yaw.shape != (object_xyz.shape[0],):
        raise RobotModelError(f"approach_yaw must have shape [{object_xyz.shape[0]}], got {list(yaw.shape)}")
    out = base_transform(torch.stack([object_xyz[:, 0], object_xyz[:, 1], yaw], dim=1))
    out[:, 2, 3] = object_xyz[:, 2]
    return out


def approach_yaw_towards(base: torch.Tensor, object_xyz: torch.Tensor) -> torch.Tensor:
    """[B, 3], [B, 3] -> [B] heading of the horizontal line from the base origin to the object."""
    base = check_batch("base", base, (3,))
    object_xyz = check_batch("object_xyz", object_xyz, (3,), base.shape[0])
    delta = object_xyz[:, :2] - base[:, :2]
    return torch.atan2(delta[:, 1], delta[:, 0])
