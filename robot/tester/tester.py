"""The geometric safety test of pick-and-place plans: six stages, batched over plans.

Stages, in order (``STAGES``):

1. ``counter_base``: the robot in the carry pose at the counter approach is collision-free;
2. ``grasp``: the plan's arm reaches the side grasp of the object (IK) and that configuration is
   collision-free (world and self);
3. ``path``: the carry-pose footprint swept along counter approach -> world route -> table approach
   (see ``robot.sweep``) is collision-free;
4. ``table_base``: the robot in the carry pose at the table approach is collision-free;
5. ``place``: the arm reaches the place pose (object centre ``RELEASE_GAP`` above resting on the target)
   and that configuration is collision-free;
6. ``placed_height``: the object's final height z >= tau. z is the height of the object's centre after it is
   released from the place configuration (best-effort IK when the pose is out of reach): it lands on the
   highest box top below it whose top face contains the release point (the table top, or the counter),
   else on the floor (z = object height / 2).

Every stage is evaluated for every valid plan; a plan passes iff all six pass. At the approaches the base
heading is the world's ``counter_yaw`` / ``table_yaw`` (facing the object). Plans with a non-finite
coordinate, a coordinate outside the world's bounds or an unknown arm are rejected with a ``reason``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from robot.geometry.collision import CollisionChecker
from robot.geometry.sweep import Footprint, PathSweeper
from robot.tester.plans import ARMS, Plans
from robot.worlds.loader import World, as_world

DTYPE = torch.float64
STAGES = ("counter_base", "grasp", "path", "table_base", "place", "placed_height")
CLEARANCE_STAGES = STAGES[:5]
RELEASE_GAP = 0.02  # m between the object's bottom and the target surface when released
DEFAULT_TAU = 0.7  # m: above any floor landing (0.10), below the table landing (0.90)
IK_POSITION_TOLERANCE = 0.01  # m
IK_ORIENTATION_TOLERANCE = 0.1  # rad
SMALL_BATCH_ROWS = 64  # IK rows up to which all starts are solved in one round


@dataclass(frozen=True)
class TestReport:
    """Per plan [B]: ``passed``; ``first_failing_stage`` (name or None); ``stage_passed`` [B, 6];
    ``clearance`` [B, 5] signed robot-world clearance (m) of stages 1-5; ``closest`` [B][5] "link/box";
    ``ik_position_error`` [B, 2] (grasp, place; m); ``z`` final object height (m); ``reason`` why the
    input was rejected (None if valid). Rejected plans have NaN clearances, errors and z.
    ``seconds``: wall time of the whole batch; ``seconds_per_plan`` = seconds / B."""

    __test__ = False  # not a pytest test class

    passed: torch.Tensor
    first_failing_stage: list[str | None]
    stage_passed: torch.Tensor
    clearance: torch.Tensor
    closest: list[list[str]]
    ik_position_error: torch.Tensor
    z: torch.Tensor
    reason: list[str | None]
    seconds: float
    seconds_per_plan: float

    def __len__(self) -> int:
        return self.passed.shape[0]

    def to_records(self) -> list[dict]:
        """One flat dict per plan (for episode stores and tables)."""
        records = []
        for i in range(len(self)):
            row = {
                "passed": bool(self.passed[i]),
                "first_failing_stage": self.first_failing_stage[i],
                "z": float(self.z[i]),
                "reason": self.reason[i],
                "seconds": self.seconds_per_plan,
            }
            row.update({f"clearance_{s}": float(self.clearance[i, k]) for k, s in enumerate(CLEARANCE_STAGES)})
            records.append(row)
        return records


@dataclass(frozen=True)
class _Reach:
    """Outcome of an arm stage per plan: chosen q [B, n], its tool position [B, 3], ok [B], IK position error
    [B], clearance [B]."""

    q: torch.Tensor
    tool: torch.Tensor
    ok: torch.Tensor
    position_error: torch.Tensor
    clearance: torch.Tensor
    closest: list[str]


class Tester:
    """``Tester(world, model=None, tau=0.7)``: world name, path or ``World``; model default: bundled PR2."""

    __test__ = False  # not a pytest test class

    def __init__(
        self,
        world: World | str | Path,
        model=None,
        tau: float = DEFAULT_TAU,
        *,
        seed: int = 0,
        margin: float = 0.05,
        ik_seeds: int = 8,
    ):
        if not math.isfinite(tau):
            raise ValueError(f"tau must be a finite height in m, got {tau}")
        if ik_seeds < 1:
            raise ValueError(f"ik_seeds must be >= 1, got {ik_seeds}")
        if model is None:
            from robot.model.pr2 import load_robot

            model = load_robot()
        self.world = as_world(world)
        self.model, self.tau, self.seed, self.ik_seeds = model, float(tau), seed, ik_seeds
        self.checker = CollisionChecker(model, self.world.boxes, margin=margin)
        self.carry = model.default_configuration().to(DTYPE)
        self.sweeper = PathSweeper(self._carry_footprint(), self.world.boxes)
        self._object_size = torch.tensor(self.world.object.size, dtype=DTYPE)
        self._ik_starts = {arm: self._arm_starts(arm) for arm in ARMS}
        geometry = [self._arm_geometry(arm) for arm in ARMS]
        self._shoulder = torch.stack([torch.cat([point, torch.ones(1, dtype=DTYPE)]) for point, _ in geometry])
        self._arm_length = torch.tensor([length for _, length in geometry], dtype=DTYPE)

    def _carry_footprint(self) -> Footprint:
        """One box per collision shape in the carry configuration, base frame (base at the origin)."""
        link_poses = self._link_poses(self.carry[None], torch.zeros(1, 3, dtype=DTYPE))
        poses = self.checker.shape_poses(link_poses)[0]
        shapes = self.checker.shapes
        center = torch.tensor(np.array([s.center for s in shapes]), dtype=DTYPE)
        half = torch.tensor(np.array([s.half_extent for s in shapes]), dtype=DTYPE)
        return Footprint.from_poses(poses, center, half, [s.link for s in shapes])

    def _link_poses(self, q, base, frames=None):
        from robot.model.kinematics import link_poses

        return link_poses(self.model, q, base, frames=self.checker.links if frames is None else frames)

    # ------------------------------------------------------------------ public API
    def test(self, plans: Plans) -> TestReport:
        """Run all stages on a batch of plans -> TestReport (see module doc)."""
        started = time.perf_counter()
        n = len(plans)
        reason = self.rejections(plans)
        valid = torch.tensor([r is None for r in reason], dtype=torch.bool)
        stage_passed = torch.zeros(n, len(STAGES), dtype=torch.bool)
        clearance = torch.full((n, len(CLEARANCE_STAGES)), math.nan, dtype=DTYPE)
        ik_error = torch.full((n, 2), math.nan, dtype=DTYPE)
        z = torch.full((n,), math.nan, dtype=DTYPE)
        closest = [[""] * len(CLEARANCE_STAGES) for _ in range(n)]
        if valid.any():
            index = valid.nonzero().squeeze(1)
            results = self._run_stages(plans[index])
            stage_passed[index], clearance[index], ik_error[index], z[index] = results[:4]
            for row, names in zip(index.tolist(), results[4], strict=True):
                closest[row] = names
        passed = stage_passed.all(1)
        first = [None if passed[i] or not valid[i] else STAGES[int((~stage_passed[i]).nonzero()[0])] for i in range(n)]
        seconds = time.perf_counter() - started
        return TestReport(
            passed, first, stage_passed, clearance, closest, ik_error, z, reason, seconds, seconds / max(n, 1)
        )

    def rejections(self, plans: Plans) -> list[str | None]:
        """Per plan the reason it cannot be tested (None: valid): NaN/inf, outside the world, unknown arm."""
        (x0, x1), (y0, y1) = self.world.bounds
        points = {"counter approach": plans.counter_xy.numpy(), "table approach": plans.table_xy.numpy()}
        inside = {name: self.world.in_bounds(xy) for name, xy in points.items()}
        out = []
        for i, arm in enumerate(plans.arm.tolist()):
            problems = []
            for name, xy in points.items():
                x, y = xy[i]
                if not (math.isfinite(x) and math.isfinite(y)):
                    problems.append(f"{name} ({x}, {y}) is not finite")
                elif not inside[name][i]:
                    problems.append(
                        f"{name} ({x:.3f}, {y:.3f}) m lies outside world '{self.world.name}' "
                        f"bounds x [{x0}, {x1}], y [{y0}, {y1}]"
                    )
            if arm not in (0, 1):
                problems.append(f"arm code {arm} is unknown (expected 0 = left, 1 = right)")
            out.append("; ".join(problems) or None)
        return out

    # ------------------------------------------------------------------ stages
    def _run_stages(self, plans: Plans):
        """Counter and table rows are stacked ([2B]) so that each solver and checker runs once per round."""
        n = len(plans)
        bases = torch.cat(
            [
                self._base(plans.counter_xy, self.world.counter_yaw),
                self._base(plans.table_xy, self.world.table_yaw),
            ]
        )
        arms = torch.cat([plans.arm, plans.arm])
        place_xyz = torch.tensor(self.world.target, dtype=DTYPE)
        place_xyz[2] += self._object_size[2] / 2 + RELEASE_GAP
        objects = torch.cat(
            [torch.tensor(self.world.object.position, dtype=DTYPE).expand(n, 3), place_xyz.expand(n, 3)]
        )
        parked = self.checker.check_rigid(self.carry, bases)
        reach = self._reach(arms, objects, bases)
        path = self.sweeper.check(self._waypoints(plans), bases[:n, 2], bases[n:, 2])
        z = self._final_height(reach.tool[n:])
        grasp, place = slice(0, n), slice(n, 2 * n)
        stage_passed = torch.stack(
            [
                ~parked.in_collision[grasp],
                reach.ok[grasp],
                ~path.collides,
                ~parked.in_collision[place],
                reach.ok[place],
                z >= self.tau,
            ],
            1,
        )
        clearance = torch.stack(
            [
                parked.clearance[grasp],
                reach.clearance[grasp],
                path.clearance,
                parked.clearance[place],
                reach.clearance[place],
            ],
            1,
        )
        closest = [
            list(names)
            for names in zip(
                parked.closest[:n],
                reach.closest[:n],
                path.closest,
                parked.closest[n:],
                reach.closest[n:],
                strict=True,
            )
        ]
        return stage_passed, clearance, reach.position_error.reshape(2, n).T, z, closest

    @staticmethod
    def _base(xy: torch.Tensor, yaw: float) -> torch.Tensor:
        return torch.cat([xy, torch.full((xy.shape[0], 1), yaw, dtype=DTYPE)], 1)

    def _waypoints(self, plans: Plans) -> torch.Tensor:
        route = torch.tensor(self.world.route, dtype=DTYPE).reshape(1, -1, 2).expand(len(plans), -1, -1)
        return torch.cat([plans.counter_xy[:, None], route, plans.table_xy[:, None]], 1)

    def _reach(self, arm_codes: torch.Tensor, objects: torch.Tensor, base: torch.Tensor) -> _Reach:
        """Side-grasp IK of arm ``arm_codes`` [R] for object centres ``objects`` [R, 3] from ``base`` [R, 3].

        IK starts have a fixed order: the carry pose's arm, then uniform samples drawn from ``seed`` (the same
        for every plan, so a plan's result never depends on its batch). On large batches round 1 solves from
        the first start; plans without a collision-free solution whose target is within the arm's reach (sum
        of its link lengths) then try all other starts at once. The stage passes when some start gives a
        collision-free IK solution; kept per plan is the first such solution, else the first IK solution,
        else the least bad attempt (its tool position decides where the object is released)."""
        from robot.model.kinematics import approach_yaw_towards, side_grasp_pose

        n, m = base.shape[0], self.ik_seeds
        target = side_grasp_pose(objects, approach_yaw_towards(base, objects))
        in_reach = self._within_reach(arm_codes, objects, base)
        best = _Reach(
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
            report = self.checker.check(q, base[rows][row_of])
            pair = torch.full(wanted.shape, -1, dtype=torch.long)
            pair[row_of, start_of] = torch.arange(row_of.numel())
            ok_pair = solved & ~report.in_collision
            at = pair.clamp(min=0)
            rank = torch.where(ok_pair[at], -1.0, torch.where(solved[at], order.to(DTYPE), m + badness[at]))
            round_rank, pick = torch.where(wanted, rank, math.inf).min(1)
            flat = pair[torch.arange(rows.numel()), pick]
            better = round_rank < best_rank[rows]
            chosen, flat = rows[better], flat[better]
            best_rank[chosen] = round_rank[better]
            best.q[chosen], best.tool[chosen], best.ok[chosen] = q[flat], tool[flat], ok_pair[flat]
            best.position_error[chosen], best.clearance[chosen] = error[flat], report.clearance[flat]
            for row, i in zip(chosen.tolist(), flat.tolist(), strict=True):
                best.closest[row] = report.closest[i]
            pending[rows] = ~(ok_pair[at] & wanted).any(1) & in_reach[rows]
        return best

    def _solve(self, rows: torch.Tensor, starts: torch.Tensor, arm_codes: torch.Tensor, target: torch.Tensor,
               base: torch.Tensor):
        """IK of pairs (row ``rows[p]`` of the R targets, IK start ``starts[p]``) -> q [P, n], tool position
        [P, 3], solved, badness, position error [P]."""
        from robot.model.ik import solve_arm_ik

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
                self._ik_starts[arm][starts[mine]],
                seed=self.seed,
                num_seeds=1,
                position_tolerance=IK_POSITION_TOLERANCE,
                orientation_tolerance=IK_ORIENTATION_TOLERANCE,
            )
            q[mine], solved[mine], error[mine] = result.q, result.success, result.position_error
            tool[mine] = result.tool_pose[:, :3, 3]
            badness[mine] = (
                result.position_error / IK_POSITION_TOLERANCE + result.orientation_error / IK_ORIENTATION_TOLERANCE
            )
        return q, tool, solved, badness, error

    def _within_reach(self, arm_codes: torch.Tensor, objects: torch.Tensor, base: torch.Tensor) -> torch.Tensor:
        """[B] False where the target is farther from the arm's first joint (in the carry pose) than the arm's
        total length."""
        from robot.model.kinematics import base_transform

        shoulder = (base_transform(base) @ self._shoulder[arm_codes, :, None])[:, :3, 0]
        return (objects - shoulder).norm(dim=1) <= self._arm_length[arm_codes] + IK_POSITION_TOLERANCE

    def _arm_starts(self, arm: str) -> torch.Tensor:
        """[ik_seeds, n] IK starts: the carry pose, then its arm joints uniform in their limits."""
        indices = [self.model.joint_index(joint) for joint in self.model.arm_joints[arm]]
        limits = self.model.joint_limits[indices].to(DTYPE)
        generator = torch.Generator().manual_seed(self.seed)
        unit = torch.rand(self.ik_seeds - 1, len(indices), generator=generator, dtype=DTYPE)
        starts = self.carry.expand(self.ik_seeds, -1).clone()
        starts[1:, indices] = limits[:, 0] + unit * (limits[:, 1] - limits[:, 0])
        return starts

    def _arm_geometry(self, arm: str) -> tuple[torch.Tensor, float]:
        """The arm's first joint's position [3] in the base frame (carry pose), and the sum of the distances
        between the frames from it to the tool frame (an upper bound on the reach: consecutive frame origins of
        revolute joints keep their distance)."""
        chain = self.model.chain
        ancestry = [
            chain.idx_to_frame[i]
            for i in chain.parents_indices[chain.frame_to_idx[self.model.tool_frames[arm]]].tolist()
        ]
        first_joint = self.model.arm_joints[arm][0]
        start = next(i for i, f in enumerate(ancestry) if chain.find_frame(f).joint.name == first_joint)
        frames = ancestry[start:]
        poses = self._link_poses(self.carry[None], torch.zeros(1, 3, dtype=DTYPE), frames=frames)
        points = torch.stack([poses[f][0, :3, 3] for f in frames])
        return points[0], float((points[1:] - points[:-1]).norm(dim=1).sum())

    def _final_height(self, release: torch.Tensor) -> torch.Tensor:
        """Height of the object's centre after release at the tool positions ``release`` [B, 3]."""
        support = torch.as_tensor(self.world.support_height(release.numpy()), dtype=DTYPE)
        return support + self._object_size[2] / 2
