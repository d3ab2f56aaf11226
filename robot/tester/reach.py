"""The arm stages' IK: side grasps of either arm from fixed IK starts, each candidate checked for collision.

The solver moves the arm's 7 joints, and with ``torso`` also the torso lift (by default the torso stays at the
carry height). IK starts have a fixed order: the carry pose, then uniform samples of the joint limits drawn from
``seed``, the same for every plan, so that a plan's result never depends on its batch. The right arm's
starts are the mirror images of the left arm's (``ARM_MIRROR``, the torso height unchanged), so that a plan
and its mirror image (y -> -y, the other arm) start the same search. Targets farther from every position of
the arm's first joint (over the torso's travel) than the sum of its link lengths (a strict bound on its
reach) get only the first start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from robot.geometry.collision import CollisionChecker
from robot.model.ik import solve_arm_ik
from robot.model.kinematics import approach_yaw_towards, base_transform, link_poses, side_grasp_pose
from robot.model.pr2 import ARM_MIRROR, TORSO_JOINT, RobotModel
from robot.tester.plans import ARMS

DTYPE = torch.float64
IK_POSITION_TOLERANCE = 0.01  # m
IK_ORIENTATION_TOLERANCE = 0.1  # rad
SMALL_BATCH_ROWS = 64  # IK rows up to which all starts are solved in one round


@dataclass(frozen=True)
class Reach:
    """Outcome of reaching R targets: chosen q [R, n], its tool position [R, 3], ok [R] (a collision-free IK
    solution), IK position error [R] (m), robot-world clearance [R] (m) and closest pair [R] ("link/box") of
    the chosen configuration."""

    q: torch.Tensor
    tool: torch.Tensor
    ok: torch.Tensor
    position_error: torch.Tensor
    clearance: torch.Tensor
    closest: list[str]


class ArmReach:
    """``solve(arm codes [R], object centres [R, 3], bases [R, 3]) -> Reach`` for ``model``, checked by
    ``checker``, from ``ik_seeds`` IK starts (the carry pose ``carry`` [n] first, then samples drawn from
    ``seed``), moving the torso lift too where ``torso``."""

    def __init__(self, model: RobotModel, checker: CollisionChecker, carry: torch.Tensor, *, seed: int,
                 ik_seeds: int, torso: bool = False):
        self.model, self.checker, self.carry, self.seed, self.ik_seeds = model, checker, carry, seed, ik_seeds
        self.torso = torso
        self._starts = self._arm_starts()
        geometry = [self._arm_geometry(arm) for arm in ARMS]
        self._shoulder = torch.stack([ends for ends, _ in geometry])  # [arm, 2, 3]: lowest and highest
        self._arm_length = torch.tensor([length for _, length in geometry], dtype=DTYPE)

    def solve(self, arm_codes: torch.Tensor, objects: torch.Tensor, base: torch.Tensor) -> Reach:
        """Side-grasp IK of arm ``arm_codes`` [R] for object centres ``objects`` [R, 3] from ``base`` [R, 3].

        IK starts have a fixed order: the carry pose's arm, then uniform samples drawn from ``seed`` (the same
        for every plan, so a plan's result never depends on its batch). On large batches round 1 solves from
        the first start; plans without a collision-free solution whose target is within the arm's reach (sum
        of its link lengths) then try all other starts at once. The stage passes when some start gives a
        collision-free IK solution; kept per plan is the first such solution, else the first IK solution,
        else the least bad attempt (its tool position decides where the object is released). Only solved
        attempts and the kept ones are checked for collision: an unsolved attempt can never pass."""
        n, m = base.shape[0], self.ik_seeds
        target = side_grasp_pose(objects, approach_yaw_towards(base, objects))
        in_reach = self._within_reach(arm_codes, objects, base)
        best = Reach(
            self.carry.expand(n, -1).clone(),
            torch.full((n, 3), math.nan, dtype=DTYPE),
            torch.zeros(n, dtype=torch.bool),
            torch.full((n,), math.nan, dtype=DTYPE),
            torch.full((n,), math.nan, dtype=DTYPE),
            [""] * n,
        )
        best_rank = torch.full((n,), math.inf, dtype=DTYPE)  # -1: ok, k: solved from start k, m + badness
        pending = torch.ones(n, dtype=torch.bool)
        # the same results either way; two rounds save work on large batches, one saves calls on small ones
        rounds = [list(range(m))] if n * m <= SMALL_BATCH_ROWS else [[0], list(range(1, m))]
        for starts in rounds:
            rows = pending.nonzero().squeeze(1)
            if rows.numel() == 0 or not starts:
                break
            order = torch.tensor(starts)
            # an out-of-reach target only ever keeps its first start's attempt: the others are not solved
            wanted = in_reach[rows, None] | (order == 0)  # [R, S]
            row_of, start_of = wanted.nonzero(as_tuple=True)  # the (row, start) pairs solved, row-major
            q, tool, solved, badness, error = self._solve(row_of, order[start_of], arm_codes[rows], target[rows],
                                                          base[rows])
            # only a solved attempt can pass, so only those are checked here; a plan that keeps an unsolved
            # attempt (its least bad) has that one checked at the end, once
            clearance, closest, colliding = self._check(q, base[rows][row_of], solved)
            pair = torch.full(wanted.shape, -1, dtype=torch.long)
            pair[row_of, start_of] = torch.arange(row_of.numel())
            ok_pair = solved & ~colliding
            at = pair.clamp(min=0)
            rank = torch.where(ok_pair[at], -1.0, torch.where(solved[at], order.to(DTYPE), m + badness[at]))
            round_rank, pick = torch.where(wanted, rank, math.inf).min(1)
            flat = pair[torch.arange(rows.numel()), pick]
            better = round_rank < best_rank[rows]
            chosen, flat = rows[better], flat[better]
            best_rank[chosen] = round_rank[better]
            best.q[chosen], best.tool[chosen], best.ok[chosen] = q[flat], tool[flat], ok_pair[flat]
            best.position_error[chosen], best.clearance[chosen] = error[flat], clearance[flat]
            for row, i in zip(chosen.tolist(), flat.tolist(), strict=True):
                best.closest[row] = closest[i]
            pending[rows] = ~(ok_pair[at] & wanted).any(1) & in_reach[rows]
        unsolved = best_rank >= m
        clearance, names, _ = self._check(best.q, base, unsolved)
        best.clearance[unsolved] = clearance[unsolved]
        for row in unsolved.nonzero().squeeze(1).tolist():
            best.closest[row] = names[row]
        return best

    def _check(self, q: torch.Tensor, base: torch.Tensor, which: torch.Tensor) -> tuple[
            torch.Tensor, list[str], torch.Tensor]:
        """The collision check of the configurations ``q`` [P, n] at ``base`` [P, 3] where ``which`` [P]:
        clearance [P] (NaN elsewhere), closest pair [P] ("" elsewhere), in collision [P] (False elsewhere)."""
        rows = which.nonzero().squeeze(1)
        clearance = torch.full((len(which),), math.nan, dtype=DTYPE)
        closest, colliding = [""] * len(which), torch.zeros(len(which), dtype=torch.bool)
        if rows.numel():
            report = self.checker.check(q[rows], base[rows])
            clearance[rows], colliding[rows] = report.clearance, report.in_collision
            for row, name in zip(rows.tolist(), report.closest, strict=True):
                closest[row] = name
        return clearance, closest, colliding

    def _solve(self, rows: torch.Tensor, starts: torch.Tensor, arm_codes: torch.Tensor, target: torch.Tensor,
               base: torch.Tensor):
        """IK of pairs (row ``rows[p]`` of the R targets, IK start ``starts[p]``) -> q [P, n], tool position
        [P, 3], solved, badness, position error [P]."""
        target, base, codes = target[rows], base[rows], arm_codes[rows]
        r = target.shape[0]
        q = self.carry.expand(r, -1).clone()
        tool = torch.zeros(r, 3, dtype=DTYPE)
        solved = torch.zeros(r, dtype=torch.bool)
        badness = torch.zeros(r, dtype=DTYPE)
        error = torch.zeros(r, dtype=DTYPE)
        for code, arm in enumerate(ARMS):
            mine = (codes == code).nonzero().squeeze(1)
            if mine.numel() == 0:
                continue
            # one seed per pair: each pair iterates on its own, so results do not depend on the batch
            result = solve_arm_ik(
                self.model,
                arm,
                target[mine],
                base[mine],
                self._starts[arm][starts[mine]],
                seed=self.seed,
                num_seeds=1,
                position_tolerance=IK_POSITION_TOLERANCE,
                orientation_tolerance=IK_ORIENTATION_TOLERANCE,
                torso=self.torso,
            )
            q[mine], solved[mine], error[mine] = result.q, result.success, result.position_error
            tool[mine] = result.tool_pose[:, :3, 3]
            badness[mine] = (
                result.position_error / IK_POSITION_TOLERANCE + result.orientation_error / IK_ORIENTATION_TOLERANCE
            )
        return q, tool, solved, badness, error

    def _within_reach(self, arm_codes: torch.Tensor, objects: torch.Tensor, base: torch.Tensor) -> torch.Tensor:
        """[B] False where the target is farther from every position of the arm's first joint (the segment it
        moves along with the torso) than the arm's total length."""
        world = base_transform(base)
        ends = self._shoulder[arm_codes] @ world[:, :3, :3].transpose(1, 2) + world[:, None, :3, 3]  # [B, 2, 3]
        low, along = ends[:, 0], ends[:, 1] - ends[:, 0]
        t = ((objects - low) * along).sum(1) / (along * along).sum(1).clamp_min(1e-300)
        nearest = low + t.clamp(0.0, 1.0)[:, None] * along
        return (objects - nearest).norm(dim=1) <= self._arm_length[arm_codes] + IK_POSITION_TOLERANCE

    def _arm_starts(self) -> dict[str, torch.Tensor]:
        """Per arm [ik_seeds, n] IK starts: the carry pose, then the solved joints uniform in their limits
        (the left arm's drawn from ``seed``, the right arm's their mirror images, clamped into its limits)."""
        left = self.model.arm_indices("left", self.torso)
        limits = self.model.joint_limits[left].to(DTYPE)
        generator = torch.Generator().manual_seed(self.seed)
        unit = torch.rand(self.ik_seeds - 1, len(left), generator=generator, dtype=DTYPE)
        drawn = limits[:, 0] + unit * (limits[:, 1] - limits[:, 0])
        sign = torch.tensor(([1.0] if self.torso else []) + list(ARM_MIRROR), dtype=DTYPE)
        out = {}
        for arm, values in (("left", drawn), ("right", drawn * sign)):
            indices = self.model.arm_indices(arm, self.torso)
            bounds = self.model.joint_limits[indices].to(DTYPE)
            starts = self.carry.expand(self.ik_seeds, -1).clone()
            starts[1:, indices] = torch.clamp(values, bounds[:, 0], bounds[:, 1])
            out[arm] = starts
        return out

    def _arm_geometry(self, arm: str) -> tuple[torch.Tensor, float]:
        """[2, 3] the arm's first joint's position in the base frame at the lowest and the highest torso (the
        same point twice when the torso does not move), and the sum of the distances between the frames from
        it to the tool frame (an upper bound on the reach: consecutive frame origins of revolute joints keep
        their distance)."""
        chain = self.model.chain
        ancestry = [
            chain.idx_to_frame[i]
            for i in chain.parents_indices[chain.frame_to_idx[self.model.tool_frames[arm]]].tolist()
        ]
        first_joint = self.model.arm_joints[arm][0]
        start = next(i for i, f in enumerate(ancestry) if chain.find_frame(f).joint.name == first_joint)
        frames = ancestry[start:]
        torso = self.model.joint_index(TORSO_JOINT)
        heights = self.model.joint_limits[torso].to(DTYPE) if self.torso else self.carry[torso].repeat(2)
        q = self.carry.expand(2, -1).clone()
        q[:, torso] = heights
        poses = link_poses(self.model, q, torch.zeros(2, 3, dtype=DTYPE), frames=frames)
        points = torch.stack([poses[f][0, :3, 3] for f in frames])
        ends = torch.stack([poses[frames[0]][i, :3, 3] for i in (0, 1)])
        return ends, float((points[1:] - points[:-1]).norm(dim=1).sum())
