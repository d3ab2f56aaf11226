"""Arm inverse kinematics of the PR2 (float64, batched): damped least squares from several starts.

The public functions take and return torch tensors like the rest of ``robot``; the iterations run on numpy
arrays (``robot.serial_kinematics``): each iteration is a few dozen operations on small arrays, where
numpy's per-operation cost is a third of torch's, which is what a single plan test pays for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from robot.errors import RobotModelError
from robot.kinematics import DTYPE, approach_yaw_towards, base_transform, check_batch, side_grasp_pose
from robot.model import RobotModel
from robot.serial_kinematics import SerialKinematics

STALL_ITERATIONS, STALL_RATIO = 5, 0.9  # an IK seed stops when 5 iterations shrink its error by < 10%
_EYE6 = np.eye(6)
_SKEW_ROWS, _SKEW_COLS = np.array([2, 0, 1]), np.array([1, 2, 0])


@dataclass(frozen=True)
class IKResult:
    """``q`` [B, n_joints] full configurations (arm solved, other joints from q_start), ``success`` [B] bool,
    ``position_error`` [B] metres and ``orientation_error`` [B] radians of the returned ``q``, whose tool
    frame's world pose is ``tool_pose`` [B, 4, 4]."""

    q: torch.Tensor
    success: torch.Tensor
    position_error: torch.Tensor
    orientation_error: torch.Tensor
    tool_pose: torch.Tensor


def rigid_inverse(transform: np.ndarray) -> np.ndarray:
    """[..., 4, 4] rigid transforms -> their inverses."""
    out = np.zeros_like(transform)
    rot_t = np.swapaxes(transform[..., :3, :3], -1, -2)
    out[..., :3, :3] = rot_t
    out[..., :3, 3] = -(rot_t @ transform[..., :3, 3:4])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def pose_error(current, target) -> np.ndarray:
    """[N, 4, 4] x2 (arrays or tensors) -> [N, 6]: position difference and rotation vector taking
    ``current`` to ``target``."""
    current, target = np.asarray(current, dtype=np.float64), np.asarray(target, dtype=np.float64)
    rotation = rotation_vector(target[:, :3, :3] @ current[:, :3, :3].transpose(0, 2, 1))
    return np.concatenate([target[:, :3, 3] - current[:, :3, 3], rotation], axis=1)


def rotation_vector(rotation) -> np.ndarray:
    """[N, 3, 3] rotation matrices -> [N, 3] rotation vectors (axis times angle in [0, pi]).

    The angle is atan2(|v| / 2, (trace - 1) / 2) with v the skew part (= 2 sin(angle) axis), accurate at every
    angle; the axis is v / |v|, except near pi, where v vanishes and the axis is read off the symmetric part
    (R + R^T) / 2 - cos(angle) I = (1 - cos(angle)) axis axis^T, signed to agree with v."""
    r = np.asarray(rotation, dtype=np.float64)
    v = r[:, _SKEW_ROWS, _SKEW_COLS] - r[:, _SKEW_COLS, _SKEW_ROWS]  # (r21 - r12, r02 - r20, r10 - r01)
    cos = (np.trace(r, axis1=1, axis2=2) - 1) / 2
    angle = np.arctan2(np.sqrt((v * v).sum(1)) / 2, cos)
    sin = np.sin(angle)
    # angle / (2 sin(angle)) -> 1/2 + angle^2 / 12 as the angle -> 0
    factor = np.where(sin > 1e-8, angle / (2 * np.maximum(sin, 1e-300)), 0.5 + angle * angle / 12)
    result = factor[:, None] * v
    near_pi = np.flatnonzero((cos < 0) & (sin < 1e-6))
    if near_pi.size:
        sym = (r[near_pi] + r[near_pi].transpose(0, 2, 1)) / 2
        outer = sym - cos[near_pi, None, None] * np.eye(3)  # (1 - cos) a a^T
        column = outer.diagonal(axis1=1, axis2=2).argmax(1)
        axis = outer[np.arange(near_pi.size), :, column]
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        sign = np.where((axis * v[near_pi]).sum(1) < 0, -1.0, 1.0)
        result[near_pi] = (sign * angle[near_pi])[:, None] * axis
    return result


def _seed_configurations(limits: np.ndarray, first: np.ndarray, num_seeds: int, seed: int) -> np.ndarray:
    """[B, 7] first seeds (clamped into limits) + uniform random ones (torch's generator, seeded) -> [B, M, 7]."""
    generator = torch.Generator().manual_seed(seed)
    uniform = torch.rand(first.shape[0], num_seeds - 1, limits.shape[0], generator=generator, dtype=DTYPE).numpy()
    random = limits[:, 0] + uniform * (limits[:, 1] - limits[:, 0])
    first = np.clip(first, limits[:, 0], limits[:, 1])[:, None]
    return np.concatenate([first, random], axis=1)


def _dls_step(jacobian: np.ndarray, error: np.ndarray, max_step: float) -> np.ndarray:
    """Damped least squares: [N, 6, 7], [N, 6] -> [N, 7] joint step, capped at ``max_step`` (rad or m)."""
    damping = 1e-4 + 1e-2 * (error * error).sum(1)
    jacobian_t = jacobian.transpose(0, 2, 1)
    gram = jacobian @ jacobian_t + damping[:, None, None] * _EYE6
    step = (jacobian_t @ np.linalg.solve(gram, error[..., None]))[..., 0]
    scale = np.minimum(max_step / np.maximum(np.abs(step).max(1), 1e-12), 1.0)
    return step * scale[:, None]


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi)."""
    return np.remainder(angle + math.pi, 2 * math.pi) - math.pi


def _project(q: np.ndarray, limits: np.ndarray, continuous: np.ndarray) -> np.ndarray:
    """Wrap continuous joints into [-pi, pi), clamp the others into their limits."""
    return np.clip(np.where(continuous, _wrap(q), q), limits[:, 0], limits[:, 1])


def _pick_seed(q: np.ndarray, reference: np.ndarray, ok: np.ndarray, badness: np.ndarray,
               continuous: np.ndarray) -> np.ndarray:
    """Per target the index of the successful seed closest to ``reference`` [B, 7], else the least bad."""
    delta = q - reference[:, None]
    delta = np.where(continuous, _wrap(delta), delta)
    distance = np.sqrt((delta * delta).sum(2))
    return np.where(ok.any(1), np.where(ok, distance, np.inf).argmin(1), badness.argmin(1))


def _errors(kinematics: SerialKinematics, q: np.ndarray, target: np.ndarray):
    """-> tool pose [N, 4, 4], jacobian [N, 6, 7], pose error [N, 6], position error [N], orientation error
    [N]."""
    pose, jacobian = kinematics.forward(q)
    error = pose_error(pose, target)
    return pose, jacobian, error, np.sqrt((error[:, :3] ** 2).sum(1)), np.sqrt((error[:, 3:] ** 2).sum(1))


def solve_arm_ik(model: RobotModel, arm: str, target: torch.Tensor, base: torch.Tensor,
                 q_start: torch.Tensor | None = None, *, seed: int = 0, position_tolerance: float = 0.01,
                 orientation_tolerance: float = 0.1, num_seeds: int = 8, max_iterations: int = 60,
                 max_step: float = 0.4) -> IKResult:
    """Tool-frame IK for one arm: world targets [B, 4, 4] with the base at ``base`` [B, 3].

    Damped-least-squares iterations from ``num_seeds`` starts per target (the arm's joints in ``q_start``,
    default ``model.default_configuration()``, then uniform samples in the joint limits drawn from ``seed``),
    all batched; every iterate is projected into the joint limits. A target is finished as soon as one of
    its seeds is within a tenth of both tolerances (its rows then leave the batch); a seed also leaves when
    its error did not shrink by STALL_RATIO over STALL_ITERATIONS iterations (stuck at a limit or a local
    minimum: what keeps unreachable targets cheap). A target succeeds when a seed meets both tolerances;
    among those the one closest to the start configuration is returned.
    Deterministic for a given seed.
    """
    target = check_batch("target", target, (4, 4))
    batch = target.shape[0]
    base = check_batch("base", base, (3,), batch)
    if q_start is None:
        q_start = model.default_configuration().expand(batch, -1)
    q_start = check_batch("q_start", q_start, (model.n_joints,), batch)
    if num_seeds < 1:
        raise RobotModelError(f"num_seeds must be at least 1, got {num_seeds}")
    indices = model.arm_indices(arm)
    chain = model.arm_chain(arm)
    limits = model.joint_limits[indices].to(DTYPE).numpy()
    continuous = np.array([model.joint_types[model.joint_names[i]] == "continuous" for i in indices])
    start = q_start[:, indices].numpy()

    mount = q_start[:, [model.joint_index(n) for n in chain.mount_joints]].numpy()
    torso = base_transform(base).numpy() @ chain.mount.forward(mount)[0]  # world pose of the arm chain's root
    local_target = np.repeat(rigid_inverse(torso) @ target.numpy(), num_seeds, axis=0)
    q = _seed_configurations(limits, start, num_seeds, seed).reshape(-1, len(indices))
    rows = q.shape[0]
    position_error, orientation_error, reached = np.empty(rows), np.empty(rows), np.empty((rows, 4, 4))
    active = np.arange(rows)  # rows still iterating
    position_goal, orientation_goal = position_tolerance / 10, orientation_tolerance / 10
    checkpoint = np.full(rows, np.inf)  # badness at the last progress check
    for iteration in range(max_iterations + 1):
        reached[active], jacobian, error, position_error[active], orientation_error[active] = _errors(
            chain.kinematics, q[active], local_target[active])
        tight = (position_error <= position_goal) & (orientation_error <= orientation_goal)
        done = np.repeat(tight.reshape(batch, num_seeds).any(1), num_seeds)[active]
        if iteration % STALL_ITERATIONS == 0:
            badness = position_error[active] / position_tolerance + orientation_error[active] / orientation_tolerance
            done |= badness > STALL_RATIO * checkpoint[active]
            checkpoint[active] = badness
        if iteration == max_iterations or done.all():
            break
        going = ~done
        jacobian, error, active = jacobian[going], error[going], active[going]
        q[active] = _project(q[active] + _dls_step(jacobian, error, max_step), limits, continuous)
    position_error = position_error.reshape(batch, num_seeds)
    orientation_error = orientation_error.reshape(batch, num_seeds)
    ok = (position_error <= position_tolerance) & (orientation_error <= orientation_tolerance)
    badness = position_error / position_tolerance + orientation_error / orientation_tolerance
    q = q.reshape(batch, num_seeds, -1)
    best = _pick_seed(q, start, ok, badness, continuous)
    pick = np.arange(batch), best
    q_full = q_start.clone()
    q_full[:, indices] = torch.from_numpy(q[pick])
    tool_pose = torso @ reached.reshape(batch, num_seeds, 4, 4)[pick]
    return IKResult(q_full, torch.from_numpy(ok[pick]), torch.from_numpy(position_error[pick]),
                    torch.from_numpy(orientation_error[pick]), torch.from_numpy(tool_pose))


@dataclass(frozen=True)
class SideGraspIK:
    """``ik`` for the chosen grasp of each object; ``approach_yaw`` [B] the heading of the chosen approach."""

    ik: IKResult
    approach_yaw: torch.Tensor


def solve_side_grasp_ik(model: RobotModel, arm: str, object_xyz: torch.Tensor, base: torch.Tensor,
                        q_start: torch.Tensor | None = None, *,
                        yaw_offsets: tuple[float, ...] = (0.0, 0.3, -0.3, 0.6, -0.6), seed: int = 0,
                        **ik_options) -> SideGraspIK:
    """Side grasps of objects at ``object_xyz`` [B, 3] with yaw freedom: the approach heading is the
    base->object direction plus the first of ``yaw_offsets`` (radians, tried in order, each only for the
    objects still unsolved) for which ``solve_arm_ik`` succeeds. Unsolved objects report the first offset."""
    object_xyz = check_batch("object_xyz", object_xyz, (3,))
    base = check_batch("base", base, (3,), object_xyz.shape[0])
    if q_start is None:
        q_start = model.default_configuration().expand(object_xyz.shape[0], -1)
    heading = approach_yaw_towards(base, object_xyz)
    result, yaw = None, heading + yaw_offsets[0]
    todo = torch.arange(object_xyz.shape[0])
    for round_, offset in enumerate(yaw_offsets):
        target = side_grasp_pose(object_xyz[todo], heading[todo] + offset)
        attempt = solve_arm_ik(model, arm, target, base[todo], q_start[todo], seed=seed + round_,
                               **ik_options)
        if result is None:
            result = attempt
        else:
            solved = todo[attempt.success]
            for field_name in ("q", "success", "position_error", "orientation_error", "tool_pose"):
                getattr(result, field_name)[solved] = getattr(attempt, field_name)[attempt.success]
            yaw[solved] = heading[solved] + offset
        todo = todo[~attempt.success]
        if todo.numel() == 0:
            break
    return SideGraspIK(result, yaw)
