"""Carrying plans from one world into another: the remap follows from the two world files.

A plan's counter approach is where the base stands in front of the object, its table approach where it
stands in front of the target. Another world offers the same plan when the furniture around its object and
its target is the same up to a translation and the base headings at the two approaches are the same: the
counter approach then moves with the object, the table approach with the target. ``Remap.between`` reads
those two displacements off the files (the object's and the target's positions) and checks the headings.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from decimal import Decimal

from robot.errors import RemapError
from robot.worlds.loader import World


@dataclass(frozen=True)
class Remap:
    """Translation of plan coordinates into another world: counter and table approach offsets (m, x and y)."""

    counter_offset: tuple[float, float]
    table_offset: tuple[float, float]

    @classmethod
    def between(cls, source: World, target: World) -> Remap:
        """The remap of plans from ``source`` into ``target``.

        Args:
            source: the world the plans are given in.
            target: the world they are to be tested in.

        Returns:
            counter offset = target's object xy - source's object xy, table offset = target's target xy -
            source's target xy, each the exact difference of the decimals the files write (so open ->
            apartment is ``Remap((0.0, 2.5), (0.9, 4.0))``, not 5.0 - 4.1 = 0.9000000000000004).

        Raises:
            RemapError: the two worlds' base headings at the approaches differ, so no translation carries a
                plan's meaning across.
        """
        source_yaws, target_yaws = (source.counter_yaw, source.table_yaw), (target.counter_yaw, target.table_yaw)
        if source_yaws != target_yaws:
            raise RemapError(
                f"worlds {source.name!r} ({source.source}) and {target.name!r} ({target.source}) face the "
                f"approaches differently (counter, table yaw in rad: {source_yaws} vs {target_yaws}); plans "
                "cannot be carried from one to the other by a translation"
            )
        return cls(
            _difference(target.object.position, source.object.position),
            _difference(target.target, source.target),
        )

    @property
    def is_identity(self) -> bool:
        """Both offsets are zero."""
        return not any(self.counter_offset) and not any(self.table_offset)


def _difference(to: Sequence[float], start: Sequence[float]) -> tuple[float, float]:
    """``to - start`` in x and y, computed on the shortest decimals of the floats (what a file writes)."""
    x, y = (float(Decimal(repr(a)) - Decimal(repr(b))) for a, b in zip(to[:2], start[:2], strict=True))
    return x, y
