"""Arm inverse kinematics of the PR2 (float64, batched): damped least squares from several starts.

The public functions take and return torch tensors like the rest of ``robot``; the iterations run in a
compiled kernel (numba, ``_iterate``), target by target: an iteration of one seed is ~1,000 flops (pose,
Jacobian, a 6x6 Cholesky solve), far below what dispatching a batched array operation costs, and a single
plan test has only a handful of rows per iteration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import torch

from robot.errors import RobotModelError
from robot.model.kinematics import DTYPE, approach_yaw_towards, base_transform, check_batch, side_grasp_pose
from robot.model.pr2 import RobotModel
from robot.model.serial_kinematics import chain_row

STALL_ITERATIONS, STALL_RATIO = 5, 0.9  # an IK seed stops when 5 iterations shrink its error by < 10%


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


def _seed_configurations(limits: np.ndarray, first: np.ndarray, num_seeds: int, seed: int) -> np.ndarray:
    """[B, 7] first seeds (clamped into limits) + uniform random ones (torch's generator, seeded) -> [B, M, 7]."""
    generator = torch.Generator().manual_seed(seed)
    uniform = torch.rand(first.shape[0], num_seeds - 1, limits.shape[0], generator=generator, dtype=DTYPE).numpy()
    random = limits[:, 0] + uniform * (limits[:, 1] - limits[:, 0])
    first = np.clip(first, limits[:, 0], limits[:, 1])[:, None]
    return np.concatenate([first, random], axis=1)


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi)."""
    return np.remainder(angle + math.pi, 2 * math.pi) - math.pi


def _pick_seed(q: np.ndarray, reference: np.ndarray, ok: np.ndarray, badness: np.ndarray,
               continuous: np.ndarray) -> np.ndarray:
    """Per target the index of the successful seed closest to ``reference`` [B, 7], else the least bad."""
    delta = q - reference[:, None]
    delta = np.where(continuous, _wrap(delta), delta)
    distance = np.sqrt((delta * delta).sum(2))
    return np.where(ok.any(1), np.where(ok, distance, np.inf).argmin(1), badness.argmin(1))


@numba.njit(cache=True)
def _rotation_vector(r, out):
    """One rotation matrix ``r`` [3, 3] -> its rotation vector (axis times angle in [0, pi]) into ``out`` [3].

    The angle is atan2(|v| / 2, (trace - 1) / 2) with v the skew part (= 2 sin(angle) axis), accurate at every
    angle; the axis is v / |v|, except near pi, where v vanishes and the axis is read off the symmetric part
    (R + R^T) / 2 - cos(angle) I = (1 - cos(angle)) axis axis^T, signed to agree with v."""
    v0, v1, v2 = r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]
    cos = (r[0, 0] + r[1, 1] + r[2, 2] - 1.0) / 2.0
    angle = np.arctan2(np.sqrt(v0 * v0 + v1 * v1 + v2 * v2) / 2.0, cos)
    sin = np.sin(angle)
    if cos < 0.0 and sin < 1e-6:
        column = 0
        for k in range(1, 3):
            if r[k, k] > r[column, column]:
                column = k
        axis = np.empty(3)
        for k in range(3):
            axis[k] = (r[k, column] + r[column, k]) / 2.0 - (cos if k == column else 0.0)
        norm = np.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
        sign = -1.0 if axis[0] * v0 + axis[1] * v1 + axis[2] * v2 < 0.0 else 1.0
        for k in range(3):
            out[k] = sign * angle * axis[k] / norm
        return
    # angle / (2 sin(angle)) -> 1/2 + angle^2 / 12 as the angle -> 0
    factor = angle / (2.0 * sin) if sin > 1e-8 else 0.5 + angle * angle / 12.0
    out[0], out[1], out[2] = factor * v0, factor * v1, factor * v2


@numba.njit(cache=True)
def _pose_error(current, target, out):
    """[4, 4] x2 -> ``out`` [6]: position difference and rotation vector taking ``current`` to ``target``."""
    relative = np.empty((3, 3))
    for i in range(3):
        out[i] = target[i, 3] - current[i, 3]
        for j in range(3):
            relative[i, j] = target[i, 0] * current[j, 0] + target[i, 1] * current[j, 1] + target[i, 2] * current[j, 2]
    _rotation_vector(relative, out[3:])


@numba.njit(cache=True)
def _pose_errors(current, target, out):
    for row in range(current.shape[0]):
        _pose_error(current[row], target[row], out[row])


def pose_error(current, target) -> np.ndarray:
    """[N, 4, 4] x2 (arrays or tensors) -> [N, 6]: position difference and rotation vector taking
    ``current`` to ``target``."""
    current = np.ascontiguousarray(current, dtype=np.float64)
    target = np.ascontiguousarray(target, dtype=np.float64)
    out = np.empty((current.shape[0], 6))
    _pose_errors(current, target, out)
    return out


@numba.njit(cache=True)
def _dls_step(jacobian, error, max_step, step):
    """Damped least squares: ``jacobian`` [6, n], ``error`` [6] -> joint ``step`` [n] (in place), capped at
    ``max_step`` (rad or m): step = J^T (J J^T + d I)^-1 e, d = 1e-4 + 1e-2 |e|^2, solved by Cholesky."""
    n = jacobian.shape[1]
    damping = 1e-4 + 1e-2 * (error ** 2).sum()
    factor = np.zeros((6, 6))  # lower Cholesky factor of J J^T + d I
    for i in range(6):
        for j in range(i + 1):
            total = damping if i == j else 0.0
            for k in range(n):
                total += jacobian[i, k] * jacobian[j, k]
            for k in range(j):
                total -= factor[i, k] * factor[j, k]
            factor[i, j] = np.sqrt(total) if i == j else total / factor[j, j]
    y = np.empty(6)
    for i in range(6):  # forward then backward substitution
        total = error[i]
        for k in range(i):
            total -= factor[i, k] * y[k]
        y[i] = total / factor[i, i]
    for i in range(5, -1, -1):
        total = y[i]
        for k in range(i + 1, 6):
            total -= factor[k, i] * y[k]
        y[i] = total / factor[i, i]
    largest = 0.0
    for k in range(n):
        step[k] = 0.0
        for i in range(6):
            step[k] += jacobian[i, k] * y[i]
        largest = max(largest, abs(step[k]))
    scale = min(max_step / max(largest, 1e-12), 1.0)
    for k in range(n):
        step[k] *= scale


@numba.njit(cache=True)
def _project(q, limits, continuous):
    """In place: wrap continuous joints into [-pi, pi), clamp the others into their limits."""
    for k in range(q.shape[0]):
        value = (q[k] + np.pi) % (2.0 * np.pi) - np.pi if continuous[k] else q[k]
        q[k] = min(max(value, limits[k, 0]), limits[k, 1])


@numba.njit(cache=True)
def _iterate(generators, end, axes, prismatic, targets, q, limits, continuous, goals, tolerances,
             max_iterations, max_step, reached, position_error, orientation_error):
    """Damped-least-squares iterations, target by target, in place: ``q`` [T, S, n] starts -> final
    iterates; ``reached`` [T, S, 4, 4] their poses, ``position_error`` / ``orientation_error`` [T, S].
    ``targets`` [T, 4, 4] in the chain's root frame; ``goals`` / ``tolerances`` (m, rad): a target stops
    when a seed is within the goals; a seed stops when its badness (errors over tolerances) shrank by less
    than STALL_RATIO over the last STALL_ITERATIONS iterations (checked every STALL_ITERATIONS)."""
    n_targets, n_seeds, n = q.shape
    jacobian, error = np.empty((n_seeds, 6, n)), np.empty((n_seeds, 6))
    active, checkpoint, step = np.empty(n_seeds, np.bool_), np.empty(n_seeds), np.empty(n)
    for t in range(n_targets):
        active[:], checkpoint[:] = True, np.inf
        for iteration in range(max_iterations + 1):
            tight = False
            for s in range(n_seeds):
                if active[s]:
                    chain_row(generators, end, axes, prismatic, q[t, s], reached[t, s], jacobian[s])
                    _pose_error(reached[t, s], targets[t], error[s])
                    position_error[t, s] = np.sqrt((error[s, :3] ** 2).sum())
                    orientation_error[t, s] = np.sqrt((error[s, 3:] ** 2).sum())
                tight |= position_error[t, s] <= goals[0] and orientation_error[t, s] <= goals[1]
            checking = iteration % STALL_ITERATIONS == 0
            for s in range(n_seeds):
                if active[s] and checking:
                    badness = position_error[t, s] / tolerances[0] + orientation_error[t, s] / tolerances[1]
                    active[s] = not badness > STALL_RATIO * checkpoint[s]
                    checkpoint[s] = badness
                active[s] &= not tight
            if iteration == max_iterations or not active.any():
                break
            for s in range(n_seeds):
                if active[s]:
                    _dls_step(jacobian[s], error[s], max_step, step)
                    q[t, s] += step
                    _project(q[t, s], limits, continuous)


def solve_arm_ik(model: RobotModel, arm: str, target: torch.Tensor, base: torch.Tensor,
                 q_start: torch.Tensor | None = None, *, seed: int = 0, position_tolerance: float = 0.01,
                 orientation_tolerance: float = 0.1, num_seeds: int = 8, max_iterations: int = 60,
                 max_step: float = 0.4, torso: bool = False) -> IKResult:
    """Tool-frame IK for one arm: world targets ``target`` [B, 4, 4] with the base at ``base`` [B, 3] (x, y,
    yaw), from ``q_start`` [B, n_joints]; returns an :class:`IKResult` of B rows.

    The solved joints are the arm's 7, and with ``torso`` also the torso lift (prismatic, in its limits
    from the URDF) below them; the other joints keep their ``q_start`` values.
    Damped-least-squares iterations from ``num_seeds`` starts per target (the solved joints in ``q_start``,
    default ``model.default_configuration()``, then uniform samples in the joint limits drawn from ``seed``),
    all batched; every iterate is projected into the joint limits. A target is finished as soon as one of
    its seeds is within a tenth of both tolerances (its other seeds stop there); a seed also stops when
    its error did not shrink by STALL_RATIO over STALL_ITERATIONS iterations (stuck at a limit or a local
    minimum: what keeps unreachable targets cheap). A target succeeds when a seed meets both tolerances;
    among those the one closest to the start configuration is returned.
    Deterministic for a given seed.

    Raises:
        RobotModelError: ``arm`` is not "left" or "right", a shape is wrong, a value is not finite, or
            ``num_seeds`` < 1.
    """
    target = check_batch("target", target, (4, 4))
    batch = target.shape[0]
    base = check_batch("base", base, (3,), batch)
    if q_start is None:
        q_start = model.default_configuration().expand(batch, -1)
    q_start = check_batch("q_start", q_start, (model.n_joints,), batch)
    if num_seeds < 1:
        raise RobotModelError(f"num_seeds must be at least 1, got {num_seeds}")
    indices = model.arm_indices(arm, torso)
    chain = model.arm_chain(arm, torso)
    limits = model.joint_limits[indices].to(DTYPE).numpy()
    continuous = np.array([model.joint_types[model.joint_names[i]] == "continuous" for i in indices])
    start = q_start[:, indices].numpy()

    mount = q_start[:, [model.joint_index(n) for n in chain.mount_joints]].numpy()
    root = base_transform(base).numpy() @ chain.mount.forward(mount)[0]  # world pose of the arm chain's root
    local_target = np.ascontiguousarray(rigid_inverse(root) @ target.numpy())
    q = np.ascontiguousarray(_seed_configurations(limits, start, num_seeds, seed))
    position_error, orientation_error = np.empty((batch, num_seeds)), np.empty((batch, num_seeds))
    reached = np.empty((batch, num_seeds, 4, 4))
    kinematics = chain.kinematics
    goals = np.array([position_tolerance, orientation_tolerance]) / 10
    tolerances = np.array([position_tolerance, orientation_tolerance])
    _iterate(kinematics.generators, kinematics.end, kinematics.axes, kinematics.prismatic, local_target, q,
             limits, continuous, goals, tolerances, max_iterations, max_step, reached, position_error,
             orientation_error)
    ok = (position_error <= position_tolerance) & (orientation_error <= orientation_tolerance)
    badness = position_error / position_tolerance + orientation_error / orientation_tolerance
    best = _pick_seed(q, start, ok, badness, continuous)
    pick = np.arange(batch), best
    q_full = q_start.clone()
    q_full[:, indices] = torch.from_numpy(q[pick])
    tool_pose = root @ reached[pick]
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
    objects still unsolved) for which ``solve_arm_ik`` succeeds. Unsolved objects report the first offset.
    Returns a :class:`SideGraspIK` of B rows; raises RobotModelError as :func:`solve_arm_ik`."""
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
