"""Fast forward kinematics and geometric Jacobian of a serial chain (an arm: the inner loop of the IK).

Built from the arm's pytorch-kinematics ``SerialChain`` (same offsets and axes, float64), but evaluated as
one rotate-or-slide step per joint on [N, 3, 3] / [N, 3] tensors with broadcast products instead of
pytorch-kinematics' generic per-frame 4x4 pipeline: about 40x faster for the IK's batch sizes on a CPU.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytorch_kinematics as pk
import torch

from robot.errors import RobotModelError

DTYPE = torch.float64


def _skew(axis: torch.Tensor) -> torch.Tensor:
    x, y, z = axis.tolist()
    return torch.tensor([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]], dtype=DTYPE)


def _times(rotation: torch.Tensor, constant: torch.Tensor) -> torch.Tensor:
    """[N, 3, 3] @ a constant [3, 3] or [3], as one matrix product over all N * 3 rows."""
    out = rotation.reshape(-1, 3) @ constant
    return out.reshape(rotation.shape[0], 3, -1).squeeze(-1)


def _rotate_about(rotation: torch.Tensor, skew: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """rotation [N, 3, 3] @ Rodrigues(axis, angle [N]) without building per-sample matrices: the products
    with the constant skew matrix are single matrix multiplications over the whole batch."""
    r_k = _times(rotation, skew)
    sin, cos = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    return rotation + sin * r_k + (1 - cos) * _times(r_k, skew)


@dataclass(frozen=True)
class SerialKinematics:
    """``offsets[i]`` [4, 4]: fixed transform from joint i-1's moving frame to joint i's frame
    (``offsets[n]``: to the end frame); ``axes[i]`` [3]: joint i's unit axis in its frame;
    ``prismatic[i]``: joint i slides along its axis, else it revolves about it."""

    offsets: torch.Tensor  # [n + 1, 4, 4]
    axes: torch.Tensor  # [n, 3]
    prismatic: tuple[bool, ...]

    @classmethod
    def from_serial_chain(cls, serial: pk.SerialChain) -> SerialKinematics:
        pending = torch.eye(4, dtype=DTYPE)
        offsets, axes, prismatic = [], [], []
        frames = serial.get_frame_names(exclude_fixed=False)[1:]  # root to tool, without the root itself
        for joint in (serial.find_frame(name).joint for name in frames):
            pending = pending @ joint.offset.get_matrix()[0].to(DTYPE)
            if joint.joint_type == "fixed":
                continue
            if joint.joint_type not in ("revolute", "prismatic"):
                raise RobotModelError(f"joint '{joint.name}' of type {joint.joint_type} is not supported")
            offsets.append(pending)
            axes.append(joint.axis.to(DTYPE))
            prismatic.append(joint.joint_type == "prismatic")
            pending = torch.eye(4, dtype=DTYPE)
        return cls(torch.stack([*offsets, pending]), torch.stack(axes), tuple(prismatic))

    def forward(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """q [N, n] -> end pose [N, 4, 4] and geometric Jacobian [N, 6, n] (linear; angular), root frame."""
        batch = q.shape[0]
        rotation = torch.eye(3, dtype=DTYPE).repeat(batch, 1, 1)
        position = torch.zeros(batch, 3, dtype=DTYPE)
        origins, directions = [], []
        for i, axis in enumerate(self.axes):
            offset = self.offsets[i]
            position = position + _times(rotation, offset[:3, 3])
            rotation = _times(rotation, offset[:3, :3])
            origins.append(position)
            directions.append(_times(rotation, axis))
            if self.prismatic[i]:
                position = position + directions[-1] * q[:, i : i + 1]
            else:
                rotation = _rotate_about(rotation, _skew(axis), q[:, i])
        tail = self.offsets[-1]
        position = position + _times(rotation, tail[:3, 3])
        rotation = _times(rotation, tail[:3, :3])
        z = torch.stack(directions, dim=2)  # [N, 3, n]
        lever = position.unsqueeze(2) - torch.stack(origins, dim=2)
        sliding = torch.tensor(self.prismatic)
        linear = torch.where(sliding, z, torch.linalg.cross(z, lever, dim=1))
        jacobian = torch.cat([linear, torch.where(sliding, torch.zeros_like(z), z)], dim=1)
        pose = torch.zeros(batch, 4, 4, dtype=DTYPE)
        pose[:, :3, :3], pose[:, :3, 3], pose[:, 3, 3] = rotation, position, 1.0
        return pose, jacobian
