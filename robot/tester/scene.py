"""What the stages look at: the scene a tester judges plans in (its world and robot, and the checkers and
solvers built once for them) and a batch of plans in that scene, whose quantities the stages share.

A ``PlanBatch`` computes each quantity (the carry pose and the held object at the approaches, the arm reaching
the object and the place pose, the base paths, the final height z) on first use and keeps it, so stages that
read the same quantity pay for it once, and stages that are not registered cost nothing. Quantities of both approaches
hold 2B rows, the B counter approaches (``batch.counter``) before the B table approaches (``batch.table``),
so that each solver and checker runs once for both.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import torch

from robot.errors import WorldGeometryError
from robot.geometry.collision import CollisionChecker, CollisionReport
from robot.geometry.sweep import Footprint, PathSweeper
from robot.model.kinematics import link_poses
from robot.model.pr2 import RobotModel
from robot.tester.base_planner import BasePaths, BasePlanner
from robot.tester.plans import ARMS, Plans
from robot.tester.reach import ArmReach, Reach
from robot.worlds.loader import World

DTYPE = torch.float64
RELEASE_GAP = 0.02  # m between the object's bottom and the target surface when released


@dataclass(frozen=True)
class Scene:
    """A world and a robot with the parts every test call uses: the collision checker of the world's boxes,
    the carry configuration ``carry`` [n_joints], the checkers of the object held in each arm of the carry
    pose (``held``, arm -> sweeper of its box), the base planner, the arm reach, and the success threshold
    ``tau`` (m) on the final height."""

    world: World
    model: RobotModel
    tau: float
    checker: CollisionChecker
    carry: torch.Tensor
    held: dict[str, PathSweeper]
    base: BasePlanner
    reach: ArmReach

    @classmethod
    def build(cls, world: World, model: RobotModel, tau: float, *, seed: int, margin: float,
              ik_seeds: int, torso_ik: bool = False) -> Scene:
        """The parts for ``world`` and ``model``: collision ``margin`` (m), IK starts drawn from ``seed``, the
        torso lift solved with the arm where ``torso_ik``.

        Raises:
            WorldGeometryError: the robot in its carry pose at the world's start touches a world box.
        """
        checker = CollisionChecker(model, world.boxes, margin=margin)
        carry = model.default_configuration().to(DTYPE)
        _check_start(world, checker, carry)
        held = {arm: _held_footprint(model, carry, arm, world) for arm in ARMS}
        base = BasePlanner(world, _carry_footprint(model, checker, carry), held)
        return cls(world, model, float(tau), checker, carry,
                   {arm: PathSweeper(footprint, world.boxes) for arm, footprint in held.items()}, base,
                   ArmReach(model, checker, carry, seed=seed, ik_seeds=ik_seeds, torso=torso_ik))


def _check_start(world: World, checker: CollisionChecker, carry: torch.Tensor) -> None:
    """WorldGeometryError where the carry pose at the world's start touches a world box."""
    report = checker.check_rigid(carry, torch.tensor([world.robot_start], dtype=DTYPE))
    if bool(report.world_collision[0]):
        link, box = report.closest[0].split("/", 1)
        raise WorldGeometryError(
            f"{world.source}: field 'robot_start': the robot in its carry pose at {world.robot_start[:2]} "
            f"overlaps box '{box}' (its {link}, by {-float(report.clearance[0]):.3f} m)"
        )


def _carry_footprint(model: RobotModel, checker: CollisionChecker, carry: torch.Tensor) -> Footprint:
    """One box per collision shape in the carry configuration, base frame (base at the origin)."""
    poses = checker.shape_poses(link_poses(model, carry[None], torch.zeros(1, 3, dtype=DTYPE), frames=checker.links))
    shapes = checker.shapes
    center = torch.tensor(np.array([s.center for s in shapes]), dtype=DTYPE)
    half = torch.tensor(np.array([s.half_extent for s in shapes]), dtype=DTYPE)
    return Footprint.from_poses(poses[0], center, half, [s.link for s in shapes])


def _held_footprint(model: RobotModel, carry: torch.Tensor, arm: str, world: World) -> Footprint:
    """The world's object held in ``arm``'s gripper in the carry configuration, base frame: the side grasp
    holds it with the tool frame at its centre and the tool's axes along its own, so its box sits at the tool
    frame."""
    frame = model.tool_frames[arm]
    pose = link_poses(model, carry[None], torch.zeros(1, 3, dtype=DTYPE), frames=[frame])[frame]
    half = torch.tensor([world.object.size], dtype=DTYPE) / 2
    return Footprint.from_poses(pose, torch.zeros(1, 3, dtype=DTYPE), half, [world.object.name])


class PlanBatch:
    """B valid plans in ``scene``; ``counter`` / ``table`` slice the 2B-row quantities."""

    def __init__(self, plans: Plans, scene: Scene):
        self.plans, self.scene = plans, scene
        n = len(plans)
        self.counter, self.table = slice(0, n), slice(n, 2 * n)

    def rows(self, approach: str) -> slice:
        """The 2B-row quantities' rows of ``approach`` ("counter" or "table")."""
        return {"counter": self.counter, "table": self.table}[approach]

    @cached_property
    def bases(self) -> torch.Tensor:
        """[2B, 3] base poses (x, y, yaw): the counter approaches at the world's counter heading, then the
        table approaches at its table heading."""
        world = self.scene.world
        return torch.cat([_base(self.plans.counter_xy, world.counter_yaw), _base(self.plans.table_xy, world.table_yaw)])

    @cached_property
    def parked(self) -> CollisionReport:
        """[2B] the robot in the carry pose at :attr:`bases`, holding the object in the plan's arm (at the counter:
        the pose it leaves in, which it arrives in without the object): world and self collision of the robot,
        the held object against the world (self collision of a held object is not checked)."""
        robot = self.scene.checker.check_rigid(self.scene.carry, self.bases)
        clearance, closest = robot.clearance.clone(), list(robot.closest)
        held = torch.zeros(len(clearance), dtype=torch.bool)
        arms = torch.cat([self.plans.arm, self.plans.arm])
        for code, arm in enumerate(ARMS):
            rows = (arms == code).nonzero().squeeze(1)
            if rows.numel() == 0:
                continue
            pose = self.bases[rows]
            report = self.scene.held[arm].check(pose[:, None, :2], pose[:, 2], pose[:, 2])
            held[rows] = report.collides
            nearer = (report.clearance < clearance[rows]).tolist()
            clearance[rows] = torch.minimum(clearance[rows], report.clearance)
            for row, name, use in zip(rows.tolist(), report.closest, nearer, strict=True):
                if use:
                    closest[row] = name
        world = robot.world_collision | held
        return CollisionReport(world | robot.self_collision, world, robot.self_collision, clearance, closest)

    @cached_property
    def reach(self) -> Reach:
        """[2B] the plan's arm reaching the object's centre (counter rows) and the place pose (table rows):
        the object's centre ``RELEASE_GAP`` above resting on the target."""
        world, n = self.scene.world, len(self.plans)
        height = world.object.size[2]
        place = torch.tensor(world.target, dtype=DTYPE)
        place[2] += torch.tensor(height, dtype=DTYPE) / 2 + RELEASE_GAP
        objects = torch.cat([torch.tensor(world.object.position, dtype=DTYPE).expand(n, 3), place.expand(n, 3)])
        return self.scene.reach.solve(torch.cat([self.plans.arm, self.plans.arm]), objects, self.bases)

    @cached_property
    def path(self) -> BasePaths:
        """[B] the base paths: start -> counter approach -> table approach (``robot.tester.base_planner``)."""
        return self.scene.base.plan(self.plans)

    @cached_property
    def z(self) -> torch.Tensor:
        """[B] the final height (m) of the object's centre after release at the place configuration's tool
        position: on the highest box top below it whose top face contains it, else on the floor."""
        release = self.reach.tool[self.table]
        support = torch.as_tensor(self.scene.world.support_height(release.numpy()), dtype=DTYPE)
        return support + torch.tensor(self.scene.world.object.size[2], dtype=DTYPE) / 2


def _base(xy: torch.Tensor, yaw: float) -> torch.Tensor:
    return torch.cat([xy, torch.full((xy.shape[0], 1), yaw, dtype=DTYPE)], 1)
