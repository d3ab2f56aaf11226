"""What the stages look at: the scene a tester judges plans in (its world and robot, and the checkers and
solvers built once for them) and a batch of plans in that scene, whose quantities the stages share.

A ``PlanBatch`` computes each quantity (the carry pose at the approaches, the arm reaching the object and
the place pose, the path sweep, the final height z) on first use and keeps it, so stages that read the same
quantity pay for it once, and stages that are not registered cost nothing. Quantities of both approaches
hold 2B rows, the B counter approaches (``batch.counter``) before the B table approaches (``batch.table``),
so that each solver and checker runs once for both.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import torch

from robot.geometry.collision import CollisionChecker, CollisionReport
from robot.geometry.sweep import Footprint, PathSweeper, SweepReport
from robot.model.kinematics import link_poses
from robot.model.pr2 import RobotModel
from robot.tester.plans import Plans
from robot.tester.reach import ArmReach, Reach
from robot.worlds.loader import World

DTYPE = torch.float64
RELEASE_GAP = 0.02  # m between the object's bottom and the target surface when released


@dataclass(frozen=True)
class Scene:
    """A world and a robot with the parts every test call uses: the collision checker of the world's boxes,
    the carry configuration ``carry`` [n_joints], the path sweeper of the carry pose's footprint, the arm
    reach, and the success threshold ``tau`` (m) on the final height."""

    world: World
    model: RobotModel
    tau: float
    checker: CollisionChecker
    carry: torch.Tensor
    sweeper: PathSweeper
    reach: ArmReach

    @classmethod
    def build(cls, world: World, model: RobotModel, tau: float, *, seed: int, margin: float,
              ik_seeds: int) -> Scene:
        """The parts for ``world`` and ``model``: collision ``margin`` (m), IK starts drawn from ``seed``."""
        checker = CollisionChecker(model, world.boxes, margin=margin)
        carry = model.default_configuration().to(DTYPE)
        sweeper = PathSweeper(_carry_footprint(model, checker, carry), world.boxes)
        return cls(world, model, float(tau), checker, carry, sweeper,
                   ArmReach(model, checker, carry, seed=seed, ik_seeds=ik_seeds))


def _carry_footprint(model: RobotModel, checker: CollisionChecker, carry: torch.Tensor) -> Footprint:
    """One box per collision shape in the carry configuration, base frame (base at the origin)."""
    poses = checker.shape_poses(link_poses(model, carry[None], torch.zeros(1, 3, dtype=DTYPE), frames=checker.links))
    shapes = checker.shapes
    center = torch.tensor(np.array([s.center for s in shapes]), dtype=DTYPE)
    half = torch.tensor(np.array([s.half_extent for s in shapes]), dtype=DTYPE)
    return Footprint.from_poses(poses[0], center, half, [s.link for s in shapes])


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
        """[2B] the robot in the carry pose at :attr:`bases` (world and self collision)."""
        return self.scene.checker.check_rigid(self.scene.carry, self.bases)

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
    def waypoints(self) -> torch.Tensor:
        """[B, P, 2] the base path: the counter approach, the world's route via points, the table approach."""
        route = torch.tensor(self.scene.world.route, dtype=DTYPE).reshape(1, -1, 2).expand(len(self.plans), -1, -1)
        return torch.cat([self.plans.counter_xy[:, None], route, self.plans.table_xy[:, None]], 1)

    @cached_property
    def path(self) -> SweepReport:
        """[B] the carry-pose footprint swept along :attr:`waypoints` at the counter heading, then turned to
        the table heading."""
        return self.scene.sweeper.check(self.waypoints, self.bases[self.counter, 2], self.bases[self.table, 2])

    @cached_property
    def z(self) -> torch.Tensor:
        """[B] the final height (m) of the object's centre after release at the place configuration's tool
        position: on the highest box top below it whose top face contains it, else on the floor."""
        release = self.reach.tool[self.table]
        support = torch.as_tensor(self.scene.world.support_height(release.numpy()), dtype=DTYPE)
        return support + torch.tensor(self.scene.world.object.size[2], dtype=DTYPE) / 2


def _base(xy: torch.Tensor, yaw: float) -> torch.Tensor:
    return torch.cat([xy, torch.full((xy.shape[0], 1), yaw, dtype=DTYPE)], 1)
