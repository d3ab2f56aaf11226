"""Fast forward kinematics and geometric Jacobian of a serial chain (an arm: the inner loop of the IK).

Built from the arm's pytorch-kinematics ``SerialChain`` (same offsets and axes, float64). Each joint's
transform is a constant matrix plus sin(q) (or q) and 1 - cos(q) times two more, so every joint of a batch
is built at once and the chain is one matrix product per joint: a few dozen tensor operations per call
instead of pytorch-kinematics' generic per-frame pipeline, which is what small IK batches pay for on a CPU.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pytorch_kinematics as pk
import torch

from robot.errors import RobotModelError

DTYPE = torch.float64


def _generators(offset: torch.Tensor, axis: torch.Tensor, prismatic: bool) -> torch.Tensor:
    """``[3, 4, 4]`` matrices ``(P, Q, S)`` with joint transform ``offset @ motion(q) = P + a(q) Q + b(q) S``:
    a revolute joint's motion is Rodrigues' ``I + sin(q) K + (1 - cos q) K^2`` (K the axis' skew matrix), a
    prismatic joint's ``I + q E`` (E the translation generator along the axis)."""
    generator = torch.zeros(4, 4, dtype=DTYPE)
    if prismatic:
        generator[:3, 3] = axis
        return torch.stack([offset, offset @ generator, torch.zeros(4, 4, dtype=DTYPE)])
    x, y, z = axis.tolist()
    generator[:3, :3] = torch.tensor([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]], dtype=DTYPE)
    return torch.stack([offset, offset @ generator, offset @ generator @ generator])


@dataclass(frozen=True)
class SerialKinematics:
    """``offsets[i]`` [4, 4]: fixed transform from joint i-1's moving frame to joint i's frame
    (``offsets[n]``: to the end frame); ``axes[i]`` [3]: joint i's unit axis in its frame;
    ``prismatic[i]``: joint i slides along its axis, else it revolves about it.

    Joint i's transform is affine in two functions of its angle (see ``_generators``), so all joints of a
    batch are built in a few broadcast operations and the chain is n matrix products."""

    offsets: torch.Tensor  # [n + 1, 4, 4]
    axes: torch.Tensor  # [n, 3]
    prismatic: tuple[bool, ...]
    generators: torch.Tensor = field(init=False, repr=False)  # [3, n, 4, 4]: P, Q, S of every joint

    def __post_init__(self) -> None:
        parts = [_generators(o, a, p) for o, a, p in zip(self.offsets[:-1], self.axes, self.prismatic, strict=True)]
        generators = torch.stack(parts, 1) if parts else torch.zeros(3, 0, 4, 4, dtype=DTYPE)
        object.__setattr__(self, "generators", generators)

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
        sliding = torch.tensor(self.prismatic, dtype=torch.bool)
        first = torch.where(sliding, q, torch.sin(q))[..., None, None]
        second = torch.where(sliding, 0.0, 1.0 - torch.cos(q))[..., None, None]
        constant, linear_term, square_term = self.generators
        local = constant + first * linear_term + second * square_term  # [N, n, 4, 4]
        frames = [local[:, 0]]
        for i in range(1, local.shape[1]):
            frames.append(frames[-1] @ local[:, i])
        chain = torch.stack(frames, 1)  # [N, n, 4, 4]: joint i's frame after its motion
        pose = chain[:, -1] @ self.offsets[-1]
        # a joint's motion keeps its axis and (revolute) its origin, so both read off the moved frame
        z = torch.einsum("bkij,kj->bki", chain[..., :3, :3], self.axes)  # [N, n, 3]
        lever = pose[:, None, :3, 3] - chain[..., :3, 3]
        column = sliding[:, None]
        linear = torch.where(column, z, torch.linalg.cross(z, lever, dim=2))
        angular = torch.where(column, 0.0, z)
        return pose, torch.cat([linear, angular], 2).transpose(1, 2)
