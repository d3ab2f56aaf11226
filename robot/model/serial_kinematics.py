"""Fast forward kinematics and geometric Jacobian of a serial chain (an arm: the inner loop of the IK).

Built from the arm's pytorch-kinematics ``SerialChain`` (same offsets and axes, float64). Each joint's
transform is a constant matrix plus sin(q) (or q) and 1 - cos(q) times two more (``_generators``). The chain
is evaluated row by row by a compiled kernel (numba): the IK calls it on a few dozen rows per iteration,
where any array library spends its time dispatching operations rather than computing (a 7-joint pose and
Jacobian is ~600 flops).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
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


@numba.njit(cache=True)
def chain_row(generators, end, axes, prismatic, q, pose, jacobian):
    """One configuration ``q`` [n] -> its end pose into ``pose`` [4, 4] and geometric Jacobian (linear rows
    0-2, angular rows 3-5) into ``jacobian`` [6, n], root frame. ``generators`` [3, n, 4, 4], ``end`` [4, 4],
    ``axes`` [n, 3], ``prismatic`` [n] as in ``SerialKinematics``."""
    n = q.shape[0]
    frame = np.eye(4)  # rows 0-2 of joint i's frame after its motion (row 3 stays 0 0 0 1)
    moved = np.empty((3, 4))
    origin, axis = np.empty((n, 3)), np.empty((n, 3))
    for i in range(n):
        a = q[i] if prismatic[i] else np.sin(q[i])
        b = 0.0 if prismatic[i] else 1.0 - np.cos(q[i])
        for r in range(3):
            for c in range(4):
                total = frame[r, 3] if c == 3 else 0.0
                for k in range(3):
                    local = generators[0, i, k, c] + a * generators[1, i, k, c] + b * generators[2, i, k, c]
                    total += frame[r, k] * local
                moved[r, c] = total
        frame[:3] = moved
        for r in range(3):  # a joint's motion keeps its axis and (revolute) its origin
            origin[i, r] = frame[r, 3]
            axis[i, r] = frame[r, 0] * axes[i, 0] + frame[r, 1] * axes[i, 1] + frame[r, 2] * axes[i, 2]
    for r in range(3):
        for c in range(4):
            total = frame[r, 3] if c == 3 else 0.0
            for k in range(3):
                total += frame[r, k] * end[k, c]
            pose[r, c] = total
    pose[3, :3] = 0.0
    pose[3, 3] = 1.0
    for i in range(n):
        z = axis[i]
        if prismatic[i]:
            jacobian[0:3, i] = z
            jacobian[3:6, i] = 0.0
            continue
        lx, ly, lz = pose[0, 3] - origin[i, 0], pose[1, 3] - origin[i, 1], pose[2, 3] - origin[i, 2]
        jacobian[0, i] = z[1] * lz - z[2] * ly
        jacobian[1, i] = z[2] * lx - z[0] * lz
        jacobian[2, i] = z[0] * ly - z[1] * lx
        jacobian[3:6, i] = z


@numba.njit(cache=True)
def _chain_rows(generators, end, axes, prismatic, q, pose, jacobian):
    for row in range(q.shape[0]):
        chain_row(generators, end, axes, prismatic, q[row], pose[row], jacobian[row])


@dataclass(frozen=True, eq=False)
class SerialKinematics:
    """``offsets[i]`` [4, 4]: fixed transform from joint i-1's moving frame to joint i's frame
    (``offsets[n]``: to the end frame); ``axes[i]`` [3]: joint i's unit axis in its frame;
    ``prismatic[i]``: joint i slides along its axis, else it revolves about it.

    Joint i's transform is affine in two functions of its angle (see ``_generators``); ``generators``
    [3, n, 4, 4] holds the three matrices of every joint, the input of the compiled kernel ``chain_row``."""

    offsets: np.ndarray  # [n + 1, 4, 4]
    axes: np.ndarray  # [n, 3]
    prismatic: np.ndarray  # [n] bool
    generators: np.ndarray = field(init=False, repr=False)  # [3, n, 4, 4]: P, Q, S of every joint

    def __post_init__(self) -> None:
        joints = zip(self.offsets[:-1], self.axes, self.prismatic, strict=True)
        parts = [_generators(offset, axis, bool(sliding)) for offset, axis, sliding in joints]
        generators = np.stack(parts, 1) if parts else np.zeros((3, 0, 4, 4))
        object.__setattr__(self, "generators", np.ascontiguousarray(generators))
        object.__setattr__(self, "axes", np.ascontiguousarray(self.axes, dtype=np.float64))
        object.__setattr__(self, "prismatic", np.ascontiguousarray(self.prismatic, dtype=np.bool_))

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

    @property
    def end(self) -> np.ndarray:
        """[4, 4] the fixed transform from the last joint's moving frame to the end frame."""
        return self.offsets[-1]

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """q [N, n] -> end pose [N, 4, 4] and geometric Jacobian [N, 6, n] (linear; angular), root frame."""
        q = np.ascontiguousarray(q, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != self.n_joints:
            raise RobotModelError(f"q must have shape [N, {self.n_joints}], got {list(q.shape)}")
        pose, jacobian = np.empty((q.shape[0], 4, 4)), np.empty((q.shape[0], 6, self.n_joints))
        _chain_rows(self.generators, self.end, self.axes, self.prismatic, q, pose, jacobian)
        return pose, jacobian
