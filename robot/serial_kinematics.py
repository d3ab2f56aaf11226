"""Fast forward kinematics and geometric Jacobian of a serial chain (an arm: the inner loop of the IK).

Built from the arm's pytorch-kinematics ``SerialChain`` (same offsets and axes, float64). Each joint's
transform is a constant matrix plus sin(q) (or q) and 1 - cos(q) times two more, so every joint of a batch
is built at once and the chain is one matrix product per joint. It runs on numpy arrays: the IK calls it on
a few dozen rows per iteration, where a numpy operation costs a third of a torch one and the arithmetic is
negligible (on thousands of rows the two are on par).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytorch_kinematics as pk
import torch

from robot.errors import RobotModelError


def _generators(offset: np.ndarray, axis: np.ndarray, prismatic: bool) -> np.ndarray:
    """``[3, 4, 4]`` matrices ``(P, Q, S)`` with joint transform ``offset @ motion(q) = P + a(q) Q + b(q) S``:
    a revolute joint's motion is Rodrigues' ``I + sin(q) K + (1 - cos q) K^2`` (K the axis' skew matrix), a
    prismatic joint's ``I + q E`` (E the translation generator along the axis)."""
    generator = np.zeros((4, 4))
    if prismatic:
        generator[:3, 3] = axis
        return np.stack([offset, offset @ generator, np.zeros((4, 4))])
    x, y, z = axis
    generator[:3, :3] = [[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]
    return np.stack([offset, offset @ generator, offset @ generator @ generator])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products over the last axis (size 3), broadcasting; twice as fast as ``np.cross`` on small
    batches."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        -1,
    )


@dataclass(frozen=True, eq=False)
class SerialKinematics:
    """``offsets[i]`` [4, 4]: fixed transform from joint i-1's moving frame to joint i's frame
    (``offsets[n]``: to the end frame); ``axes[i]`` [3]: joint i's unit axis in its frame;
    ``prismatic[i]``: joint i slides along its axis, else it revolves about it.

    Joint i's transform is affine in two functions of its angle (see ``_generators``), so all joints of a
    batch are built in a few broadcast operations and the chain is n matrix products."""

    offsets: np.ndarray  # [n + 1, 4, 4]
    axes: np.ndarray  # [n, 3]
    prismatic: np.ndarray  # [n] bool
    generators: np.ndarray = field(init=False, repr=False)  # [3, n, 4, 4]: P, Q, S of every joint

    def __post_init__(self) -> None:
        joints = zip(self.offsets[:-1], self.axes, self.prismatic, strict=True)
        parts = [_generators(offset, axis, bool(sliding)) for offset, axis, sliding in joints]
        generators = np.stack(parts, 1) if parts else np.zeros((3, 0, 4, 4))
        object.__setattr__(self, "generators", generators)

    @classmethod
    def from_serial_chain(cls, serial: pk.SerialChain) -> SerialKinematics:
        pending = np.eye(4)
        offsets, axes, prismatic = [], [], []
        frames = serial.get_frame_names(exclude_fixed=False)[1:]  # root to tool, without the root itself
        for joint in (serial.find_frame(name).joint for name in frames):
            pending = pending @ joint.offset.get_matrix()[0].to(torch.float64).numpy()
            if joint.joint_type == "fixed":
                continue
            if joint.joint_type not in ("revolute", "prismatic"):
                raise RobotModelError(f"joint '{joint.name}' of type {joint.joint_type} is not supported")
            offsets.append(pending)
            axes.append(joint.axis.to(torch.float64).numpy())
            prismatic.append(joint.joint_type == "prismatic")
            pending = np.eye(4)
        return cls(np.stack([*offsets, pending]), np.array(axes).reshape(-1, 3), np.array(prismatic, dtype=bool))

    @property
    def n_joints(self) -> int:
        return len(self.axes)

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """q [N, n] -> end pose [N, 4, 4] and geometric Jacobian [N, 6, n] (linear; angular), root frame."""
        q = np.asarray(q, dtype=np.float64)
        if self.n_joints == 0:
            return np.broadcast_to(self.offsets[-1], (q.shape[0], 4, 4)).copy(), np.zeros((q.shape[0], 6, 0))
        sliding = self.prismatic
        if sliding.any():
            first = np.where(sliding, q, np.sin(q))[..., None, None]
            second = np.where(sliding, 0.0, 1.0 - np.cos(q))[..., None, None]
        else:  # an arm: revolute joints only
            first, second = np.sin(q)[..., None, None], (1.0 - np.cos(q))[..., None, None]
        constant, linear_term, square_term = self.generators
        local = constant + first * linear_term + second * square_term  # [N, n, 4, 4]
        chain = np.empty_like(local)  # joint i's frame after its motion
        chain[:, 0] = local[:, 0]
        for i in range(1, self.n_joints):
            np.matmul(chain[:, i - 1], local[:, i], out=chain[:, i])
        pose = chain[:, -1] @ self.offsets[-1]
        # a joint's motion keeps its axis and (revolute) its origin, so both read off the moved frame
        z = (chain[..., :3, :3] @ self.axes[:, :, None])[..., 0]  # [N, n, 3]
        lever = pose[:, None, :3, 3] - chain[..., :3, 3]
        linear, angular = cross(z, lever), z
        if sliding.any():
            linear, angular = np.where(sliding[:, None], z, linear), np.where(sliding[:, None], 0.0, z)
        return pose, np.concatenate([linear, angular], 2).transpose(0, 2, 1)
