"""Batched PR2 kinematics (float64): world-frame link poses, side-grasp poses and arm inverse kinematics.

The base pose is ``(x, y, yaw)`` of ``base_footprint`` on the floor (z = 0). All functions take batches:
``q`` is ``[B, n_joints]`` ordered as ``model.joint_names``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from robot.errors import RobotModelError
from robot.model import RobotModel

DTYPE = torch.float64
STALL_ITERATIONS, STALL_RATIO = 5, 0.9  # an IK seed stops when 5 iterations shrink its error by < 10%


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
    """World poses [B, 4, 4] of ``frames`` (default: ``pose_frames(model)``); q [B, n_joints], base [B, 3]."""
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


# ------------------------------------------------------------------------------------------- arm IK
@dataclass(frozen=True)
class IKResult:
    """``q`` [B, n_joints] full configurations (arm solved, other joints from q_start), ``success`` [B] bool,
    ``position_error`` [B] metres and ``orientation_error`` [B] radians of the returned ``q``."""

    q: torch.Tensor
    success: torch.Tensor
    position_error: torch.Tensor
    orientation_error: torch.Tensor


def rigid_inverse(transform: torch.Tensor) -> torch.Tensor:
    """[..., 4, 4] rigid transforms -> their inverses."""
    out = torch.zeros_like(transform)
    rot_t = transform[..., :3, :3].transpose(-1, -2)
    out[..., :3, :3] = rot_t
    out[..., :3, 3] = -(rot_t @ transform[..., :3, 3:4]).squeeze(-1)
    out[..., 3, 3] = 1.0
    return out


def pose_error(current: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """[N, 4, 4] x2 -> [N, 6]: position difference and rotation vector taking ``current`` to ``target``."""
    rotation = rotation_vector(target[:, :3, :3] @ current[:, :3, :3].transpose(1, 2))
    return torch.cat([target[:, :3, 3] - current[:, :3, 3], rotation], dim=1)


def rotation_vector(rotation: torch.Tensor) -> torch.Tensor:
    """[N, 3, 3] rotation matrices -> [N, 3] rotation vectors (axis times angle in [0, pi]).

    The angle is atan2(|v| / 2, (trace - 1) / 2) with v the skew part (= 2 sin(angle) axis), accurate at every
    angle; the axis is v / |v|, except near pi, where v vanishes and the axis is read off the symmetric part
    (R + R^T) / 2 - cos(angle) I = (1 - cos(angle)) axis axis^T, signed to agree with v."""
    v = torch.stack([rotation[:, 2, 1] - rotation[:, 1, 2], rotation[:, 0, 2] - rotation[:, 2, 0],
                     rotation[:, 1, 0] - rotation[:, 0, 1]], 1)
    cos = (rotation.diagonal(dim1=1, dim2=2).sum(1) - 1) / 2
    norm = v.norm(dim=1)
    angle = torch.atan2(norm / 2, cos)
    sin = torch.sin(angle)
    # angle / (2 sin(angle)) -> 1/2 + angle^2 / 12 as the angle -> 0
    factor = torch.where(sin > 1e-8, angle / (2 * sin.clamp_min(1e-300)), 0.5 + angle * angle / 12)
    result = factor.unsqueeze(1) * v
    near_pi = (cos < 0) & (sin < 1e-6)
    if bool(near_pi.any()):
        rows = near_pi.nonzero().squeeze(1)
        sym = (rotation[rows] + rotation[rows].transpose(1, 2)) / 2
        outer = sym - cos[rows, None, None] * torch.eye(3, dtype=rotation.dtype)  # (1 - cos) a a^T
        column = outer.diagonal(dim1=1, dim2=2).argmax(1)
        axis = outer[torch.arange(len(rows)), :, column]
        axis = axis / axis.norm(dim=1, keepdim=True)
        sign = torch.where((axis * v[rows]).sum(1) < 0, -1.0, 1.0).to(rotation.dtype)
        result[rows] = (sign * angle[rows]).unsqueeze(1) * axis
    return result


def _seed_configurations(limits: torch.Tensor, first: torch.Tensor, num_seeds: int,
                         seed: int) -> torch.Tensor:
    """[B, 7] first seeds (clamped into limits) + uniform random ones -> [B, M, 7]."""
    generator = torch.Generator().manual_seed(seed)
    uniform = torch.rand(first.shape[0], num_seeds - 1, limits.shape[0], generator=generator, dtype=DTYPE)
    random = limits[:, 0] + uniform * (limits[:, 1] - limits[:, 0])
    first = torch.clamp(first, limits[:, 0], limits[:, 1]).unsqueeze(1)
    return torch.cat([first, random], dim=1)


def _dls_step(jacobian: torch.Tensor, error: torch.Tensor, max_step: float) -> torch.Tensor:
    """Damped least squares: [N, 6, 7], [N, 6] -> [N, 7] joint step, capped at ``max_step`` (rad or m)."""
    damping = 1e-4 + 1e-2 * (error * error).sum(1)
    gram = jacobian @ jacobian.transpose(1, 2) + damping[:, None, None] * torch.eye(6, dtype=DTYPE)
    step = (jacobian.transpose(1, 2) @ torch.linalg.solve(gram, error.unsqueeze(-1))).squeeze(-1)
    scale = torch.clamp(max_step / step.abs().amax(1).clamp_min(1e-12), max=1.0)
    return step * scale.unsqueeze(1)


def _project(q: torch.Tensor, limits: torch.Tensor, continuous: torch.Tensor) -> torch.Tensor:
    """Wrap continuous joints into [-pi, pi), clamp the others into their limits."""
    wrapped = torch.remainder(q + math.pi, 2 * math.pi) - math.pi
    return torch.clamp(torch.where(continuous, wrapped, q), limits[:, 0], limits[:, 1])


def _pick_seed(q: torch.Tensor, reference: torch.Tensor, ok: torch.Tensor, badness: torch.Tensor,
               continuous: torch.Tensor) -> torch.Tensor:
    """Per target the index of the successful seed closest to ``reference`` [B, 7], else the least bad."""
    delta = q - reference.unsqueeze(1)
    delta = torch.where(continuous, torch.remainder(delta + math.pi, 2 * math.pi) - math.pi, delta)
    distance = delta.norm(dim=2)
    return torch.where(ok.any(1), torch.where(ok, distance, math.inf).argmin(1), badness.argmin(1))


def _errors(kinematics, q: torch.Tensor, target: torch.Tensor):
    """-> jacobian [N, 6, 7], pose error [N, 6], position error [N], orientation error [N]."""
    pose, jacobian = kinematics.forward(q)
    error = pose_error(pose, target)
    return jacobian, error, error[:, :3].norm(dim=1), error[:, 3:].norm(dim=1)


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
    limits = model.joint_limits[indices]
    continuous = torch.tensor([model.joint_types[model.joint_names[i]] == "continuous" for i in indices])

    mount = q_start[:, [model.joint_index(n) for n in chain.mount_joints]]
    torso = base_transform(base) @ chain.mount.forward(mount)[0]  # world pose of the arm chain's root
    local_target = (rigid_inverse(torso) @ target).repeat_interleave(num_seeds, dim=0)
    q = _seed_configurations(limits, q_start[:, indices], num_seeds, seed).reshape(-1, len(indices))
    position_error = torch.empty(q.shape[0], dtype=DTYPE)
    orientation_error = torch.empty(q.shape[0], dtype=DTYPE)
    active = torch.arange(q.shape[0])  # rows still iterating
    position_goal, orientation_goal = position_tolerance / 10, orientation_tolerance / 10
    checkpoint = torch.full((q.shape[0],), math.inf, dtype=DTYPE)  # badness at the last progress check
    for iteration in range(max_iterations + 1):
        jacobian, error, position_error[active], orientation_error[active] = _errors(
            chain.kinematics, q[active], local_target[active])
        tight = (position_error <= position_goal) & (orientation_error <= orientation_goal)
        done = tight.reshape(batch, num_seeds).any(1).repeat_interleave(num_seeds)[active]
        if iteration % STALL_ITERATIONS == 0:
            badness = (position_error[active] / position_tolerance
                       + orientation_error[active] / orientation_tolerance)
            done |= badness > STALL_RATIO * checkpoint[active]
            checkpoint[active] = badness
        if iteration == max_iterations or done.all():
            break
        jacobian, error, active = jacobian[~done], error[~done], active[~done]
        q[active] = _project(q[active] + _dls_step(jacobian, error, max_step), limits, continuous)
    position_error = position_error.reshape(batch, num_seeds)
    orientation_error = orientation_error.reshape(batch, num_seeds)
    ok = (position_error <= position_tolerance) & (orientation_error <= orientation_tolerance)
    badness = position_error / position_tolerance + orientation_error / orientation_tolerance
    q = q.reshape(batch, num_seeds, -1)
    best = _pick_seed(q, q_start[:, indices], ok, badness, continuous)
    rows = torch.arange(batch)
    q_full = q_start.clone()
    q_full[:, indices] = q[rows, best]
    return IKResult(q_full, ok[rows, best], position_error[rows, best], orientation_error[rows, best])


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
            for field_name in ("q", "success", "position_error", "orientation_error"):
                getattr(result, field_name)[solved] = getattr(attempt, field_name)[attempt.success]
            yaw[solved] = heading[solved] + offset
        todo = todo[~attempt.success]
        if todo.numel() == 0:
            break
    return SideGraspIK(result, yaw)
