"""The base's motion in a world: planned, not prescribed. Two legs, each the shortest collision-free path of
the robot's footprint (``robot.geometry.roadmap``, an exact visibility graph):

1. start -> counter approach, the carry pose without the object, at the start's heading;
2. counter approach -> table approach, the carry pose holding the object in the plan's arm, at the counter
   heading.

A leg translates at its heading and turns in place at its end to the heading of what follows (the counter
heading, then the table heading). The footprint is one oriented box per collision shape of the carry pose
(``robot.geometry.sweep.Footprint``), plus the held object's box on leg 2; its configuration-space
obstacles (``robot.geometry.cspace``) keep ``PATH_CLEARANCE`` from every world box, so a planned path never
touches. What depends only on the world (obstacles, visibility graph, all shortest paths between its nodes:
one map for leg 1, one per arm for leg 2) is built once, by :class:`BasePlanner`.

The end poses are not the path's: an approach that lies in an obstacle (the robot collides there, which the
end-pose stages judge) is replaced by the nearest free point, and the leg is planned to (or from) there. So a
leg fails only when no path exists, and then the plan's **blocking object** is named: of the world boxes
whose removal would let a path exist, the one nearest to the leg's straight line (the smallest clearance of
the straight motion between the leg's end points); where no single removal opens a path, the box the
straight motion penetrates deepest. Every planned path is checked once more by the exact sweep of the
footprint along it (``PathSweeper``), which also gives the clearance reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from robot.geometry.cspace import footprint_obstacles
from robot.geometry.roadmap import Roadmap, Routes
from robot.geometry.sweep import Footprint, PathSweeper, SweepReport
from robot.tester.plans import ARMS, Plans
from robot.worlds.loader import World

DTYPE = torch.float64
PATH_CLEARANCE = 0.01  # m: planned paths keep at least this from every world box


class Leg:
    """One leg's map: the roadmap of ``footprint`` turned to ``heading`` (rad) in ``world`` (anchored at
    ``anchor`` (x, y) if given), and the sweeper that checks its paths, which end with a turn in place to
    ``end_heading``."""

    def __init__(self, world: World, footprint: Footprint, heading: float, end_heading: float,
                 anchor: tuple[float, float] | None = None):
        obstacles = footprint_obstacles(footprint, world.boxes, heading, world.bounds, PATH_CLEARANCE)
        self.roadmap = Roadmap(obstacles, anchor)
        self.sweeper = PathSweeper(footprint, world.boxes)
        self.heading, self.end_heading = heading, end_heading

    def sweep(self, waypoints: torch.Tensor) -> SweepReport:
        """The sweep of B paths [B, P, 2] at this leg's heading, turning to its end heading at the end."""
        n = len(waypoints)
        return self.sweeper.check(waypoints, torch.full((n,), self.heading, dtype=DTYPE),
                                  torch.full((n,), self.end_heading, dtype=DTYPE))

    def blocking(self, routes: Routes, goals: torch.Tensor, starts: torch.Tensor | None) -> tuple[
            torch.Tensor, torch.Tensor, list[str]]:
        """For R legs without a path (their ``routes``, asked for ``goals`` [R, 2] from ``starts`` [R, 2] or the
        anchor): the blocking box [R] (index), the straight motion's clearance to it [R] (m) and
        "link/box" [R] (see the module docstring)."""
        straight = self.sweep(torch.stack([routes.start, routes.goal], 1))
        opens = torch.stack([self.roadmap.without_box(w).routes(goals, starts).found
                             for w in range(len(self.sweeper.boxes))], 1)  # [R, W]
        ranked = torch.where(opens, straight.box_clearance, torch.inf)
        box = torch.where(opens.any(1), ranked.argmin(1), straight.box_clearance.argmin(1))
        rows = torch.arange(len(box))
        clearance, link = straight.box_clearance[rows, box], straight.box_link[rows, box]
        names = [f"{self.sweeper.footprint.links[k]}/{self.sweeper.boxes[w].name}"
                 for k, w in zip(link.tolist(), box.tolist(), strict=True)]
        return box, clearance, names


@dataclass(frozen=True)
class LegPaths:
    """One leg of B plans: its ``routes``; ``clearance`` [B] (m) and ``closest`` [B] ("link/box"): where a
    path was found its swept clearance and closest pair, where not the straight motion between the leg's end
    points against the blocking object (negative: it would penetrate that deep); ``blocking`` [B] that
    object's name (None where a path was found)."""

    routes: Routes
    clearance: torch.Tensor
    closest: list[str]
    blocking: list[str | None]


@dataclass(frozen=True)
class BasePaths:
    """The base paths of B plans: ``legs`` (start -> counter, counter -> table), and per plan ``found`` [B]
    (both legs have a collision-free path), ``leg`` [B] the first leg without one (1 or 2; 0 where found),
    ``clearance`` [B] / ``closest`` [B] (where found the smaller of the two legs' and its pair, else the
    failing leg's) and ``blocking`` [B] (the failing leg's blocking object; None where found)."""

    legs: tuple[LegPaths, LegPaths]
    found: torch.Tensor
    leg: torch.Tensor
    clearance: torch.Tensor
    closest: list[str]
    blocking: list[str | None]


class BasePlanner:
    """The two legs' maps of ``world`` for the carry pose's ``footprint`` and the object ``held`` in each arm
    (footprints in the base frame; see the module docstring); ``plan(plans) -> BasePaths``."""

    def __init__(self, world: World, footprint: Footprint, held: dict[str, Footprint]):
        self.to_counter = Leg(world, footprint, world.robot_start[2], world.counter_yaw, world.robot_start[:2])
        self.to_table = {arm: Leg(world, footprint.joined(held[arm]), world.counter_yaw, world.table_yaw)
                         for arm in ARMS}

    def plan(self, plans: Plans) -> BasePaths:
        """The base paths of B valid plans (each plan planned on its own)."""
        first = _leg_paths(self.to_counter, plans.counter_xy, None)
        by_arm = []
        for code, arm in enumerate(ARMS):
            rows = (plans.arm == code).nonzero().squeeze(1)
            if rows.numel():
                by_arm.append((rows, _leg_paths(self.to_table[arm], plans.table_xy[rows], plans.counter_xy[rows])))
        second = by_arm[0][1] if len(by_arm) == 1 else _scatter(by_arm, len(plans))
        found_first, found_second = first.routes.found, second.routes.found
        use_first = ~found_first | (found_second & (first.clearance <= second.clearance))
        pick = use_first.tolist()
        return BasePaths(
            (first, second),
            found_first & found_second,
            torch.where(~found_first, 1, torch.where(~found_second, 2, 0)),
            torch.where(use_first, first.clearance, second.clearance),
            [a if p else b for a, b, p in zip(first.closest, second.closest, pick, strict=True)],
            [a if p else b for a, b, p in zip(first.blocking, second.blocking, pick, strict=True)],
        )


def _leg_paths(leg: Leg, goals: torch.Tensor, starts: torch.Tensor | None) -> LegPaths:
    """The leg's paths to ``goals`` [B, 2] from ``starts`` [B, 2] (None: from its anchor), swept, and the
    blocking object of those without a path."""
    routes = leg.roadmap.routes(goals, starts)
    sweep = leg.sweep(routes.waypoints)
    clearance, closest, blocking = sweep.clearance.clone(), list(sweep.closest), [None] * len(routes)
    failing = (~routes.found).nonzero().squeeze(1)
    if failing.numel():
        box, clearance[failing], pairs = leg.blocking(routes[failing], goals[failing],
                                                      None if starts is None else starts[failing])
        for row, w, pair in zip(failing.tolist(), box.tolist(), pairs, strict=True):
            blocking[row], closest[row] = leg.sweeper.boxes[w].name, pair
    return LegPaths(routes, clearance, closest, blocking)


def _scatter(parts: list[tuple[torch.Tensor, LegPaths]], n: int) -> LegPaths:
    """One :class:`LegPaths` of n rows from those of disjoint rows (``rows`` [R], R rows each); waypoints are
    padded to the longest by repeating each goal."""
    length = max(part.routes.waypoints.shape[1] for _, part in parts)
    found, count = torch.zeros(n, dtype=torch.bool), torch.zeros(n, dtype=torch.long)
    start, goal = torch.zeros(n, 2, dtype=DTYPE), torch.zeros(n, 2, dtype=DTYPE)
    distance, clearance = torch.zeros(n, dtype=DTYPE), torch.zeros(n, dtype=DTYPE)
    waypoints = torch.zeros(n, length, 2, dtype=DTYPE)
    closest, blocking = [""] * n, [None] * n
    for rows, part in parts:
        routes = part.routes
        found[rows], count[rows], start[rows], goal[rows] = routes.found, routes.count, routes.start, routes.goal
        distance[rows], clearance[rows] = routes.length, part.clearance
        pad = routes.goal[:, None].expand(-1, length - routes.waypoints.shape[1], -1)
        waypoints[rows] = torch.cat([routes.waypoints, pad], 1)
        for i, row in enumerate(rows.tolist()):
            closest[row], blocking[row] = part.closest[i], part.blocking[i]
    return LegPaths(Routes(found, start, goal, distance, waypoints, count), clearance, closest, blocking)
