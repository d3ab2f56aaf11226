"""Carrying plans from one world into another: the remap follows from the two world files.

A plan's counter approach is where the base stands in front of the object, its table approach where it
stands in front of the target, each at its world's base heading for that approach. What a plan means is
where the base stands relative to what it faces, so another world offers the same plan when the furniture
around its object and its target is the same up to a rigid motion in the plane: the counter approach then
moves with the object and turns with the counter heading, the table approach with the target and the table
heading. ``Remap.between`` reads both motions off the files (the object's and the target's positions, the
two approach headings).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from decimal import Decimal

import torch

from robot.worlds.loader import World

_QUARTER_TOLERANCE_DEG = 1e-9  # a turn this close to a multiple of 90 degrees is that multiple, exactly


@dataclass(frozen=True)
class Remap:
    """Rigid motion of plan coordinates into another world, one per approach: a point p moves to
    ``R(turn) @ p + offset`` (m; turn in rad, counter-clockwise). Without a turn it is a translation."""

    counter_offset: tuple[float, float]
    table_offset: tuple[float, float]
    counter_turn: float = 0.0
    table_turn: float = 0.0

    @classmethod
    def between(cls, source: World, target: World) -> Remap:
        """The remap of plans from ``source`` into ``target``.

        Args:
            source: the world the plans are given in.
            target: the world they are to be tested in.

        Returns:
            per approach, the turn = target's heading - source's heading (in (-pi, pi]) about the source's
            anchor (the object for the counter approach, the target for the table approach), and the move of
            that anchor onto the target world's. Without a turn the offset is the exact difference of the
            decimals the files write (so open -> apartment is ``Remap((0.0, 2.5), (0.9, 4.0))``, not
            5.0 - 4.1 = 0.9000000000000004).
        """
        counter = _motion(source.object.position, target.object.position, target.counter_yaw - source.counter_yaw)
        table = _motion(source.target, target.target, target.table_yaw - source.table_yaw)
        return cls(counter[0], table[0], counter[1], table[1])

    @property
    def is_identity(self) -> bool:
        """No approach moves."""
        return not any((*self.counter_offset, *self.table_offset, self.counter_turn, self.table_turn))

    def counter(self, xy: torch.Tensor) -> torch.Tensor:
        """``[B, 2]`` counter approaches moved into the other world."""
        return _apply(xy, self.counter_turn, self.counter_offset)

    def table(self, xy: torch.Tensor) -> torch.Tensor:
        """``[B, 2]`` table approaches moved into the other world."""
        return _apply(xy, self.table_turn, self.table_offset)


def _motion(start: Sequence[float], to: Sequence[float], turn: float) -> tuple[tuple[float, float], float]:
    """``(offset, turn)`` of the rigid motion that turns by ``turn`` about ``start`` and moves it onto ``to``."""
    turn = math.remainder(turn, 2 * math.pi)
    cos, sin = _rotation(turn)
    if cos == 1.0:
        return _difference(to, start), 0.0
    x, y = start[0], start[1]
    return (to[0] - (cos * x - sin * y), to[1] - (sin * x + cos * y)), turn


def _rotation(turn: float) -> tuple[float, float]:
    """``(cos, sin)`` of ``turn``, exact for multiples of a quarter turn (so that a world turned by 90 degrees
    maps grid values onto grid values)."""
    quarters = math.degrees(turn) / 90.0
    if abs(quarters - round(quarters)) * 90.0 < _QUARTER_TOLERANCE_DEG:
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[round(quarters) % 4]
    return math.cos(turn), math.sin(turn)


def _apply(xy: torch.Tensor, turn: float, offset: tuple[float, float]) -> torch.Tensor:
    shift = torch.tensor(offset, dtype=xy.dtype)
    if turn == 0.0:
        return xy + shift
    cos, sin = _rotation(turn)
    rotation = torch.tensor([[cos, -sin], [sin, cos]], dtype=xy.dtype)
    return xy @ rotation.T + shift


def _difference(to: Sequence[float], start: Sequence[float]) -> tuple[float, float]:
    """``to - start`` in x and y, computed on the shortest decimals of the floats (what a file writes)."""
    x, y = (float(Decimal(repr(a)) - Decimal(repr(b))) for a, b in zip(to[:2], start[:2], strict=True))
    return x, y
