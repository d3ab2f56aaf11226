"""The paper's published code's plan fixes (``Protocol.clamp``, ``Protocol.snap``): what it does to a
sampled plan before the simulator sees it.

* clamp: every approach coordinate is clamped into a hand-set feasible box of the deployment world
  (``CLAMP_BOXES``; the published values, in apartment coordinates: counter approach x in [1.2, 1.8],
  y in [2.3, 2.7]; table approach x in [4.1, 4.5], y in [3.95, 4.05], i.e. within 5 cm of the target's y);
* snap: an approach point whose base (the robot in its carry pose) collides is replaced by the nearest free
  point of a radial search: rings of ``SNAP_STEP`` (5 cm) up to ``SNAP_RADIUS`` (0.8 m), ``SNAP_DIRECTIONS``
  (16) directions each, the first free point of the smallest ring in direction order (0 rad first,
  counter-clockwise); a point with no free one within the radius is kept.

Both act in the deployment world's frame on ``[B, 5]`` plans (counter x, y; table x, y; arm).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from pathlib import Path

import torch
from torch import Tensor

from robot.errors import WorldFileError
from robot.worlds.loader import world_digest

CLAMP_BOXES = {  # world name -> approach -> ((x low, x high), (y low, y high))
    "apartment": {"counter": ((1.2, 1.8), (2.3, 2.7)), "table": ((4.1, 4.5), (3.95, 4.05))},
}
SNAP_STEP, SNAP_RADIUS, SNAP_DIRECTIONS = 0.05, 0.8, 16
APPROACH_COLUMNS = {"counter": slice(0, 2), "table": slice(2, 4)}

FreeCheck = Callable[[Tensor, str], Tensor]  # (xy [N, 2], approach) -> [N] bool: the carry pose there is free


def clamp_boxes(world: str | Path) -> dict[str, tuple[tuple[float, float], tuple[float, float]]]:
    """The published clamp boxes of ``world``: the boxes of the bundled world whose content it has (the boxes
    are coordinates of that world, so a file of another content, whatever its name, has none).

    Raises:
        WorldFileError: the published code has none for this world, or its file cannot be read.
    """
    digest = world_digest(world)
    for name, boxes in CLAMP_BOXES.items():
        if _bundled_digest(name) == digest:
            return boxes
    raise WorldFileError(
        f"the paper's code clamps plans only in the bundled {sorted(CLAMP_BOXES)} (its boxes are coordinates of "
        f"that world); world {str(world)!r} is another world, so it has no clamp boxes (run with --no-clamp)"
    )


@functools.cache
def _bundled_digest(name: str) -> str:
    """The content digest of a bundled world (its file ships with the package: read once per process)."""
    return world_digest(name)


def clamp(plans: Tensor, boxes: dict[str, tuple[tuple[float, float], tuple[float, float]]]) -> Tensor:
    """``[B, 5]`` plans with every approach coordinate clamped into ``boxes``."""
    out = plans.clone()
    for approach, ((x_low, x_high), (y_low, y_high)) in boxes.items():
        start = APPROACH_COLUMNS[approach].start
        out[:, start] = out[:, start].clamp(x_low, x_high)
        out[:, start + 1] = out[:, start + 1].clamp(y_low, y_high)
    return out


def snap(plans: Tensor, free: FreeCheck) -> Tensor:
    """``[B, 5]`` plans whose colliding approach points moved to the nearest free point (module docstring)."""
    out = plans.clone()
    angles = torch.arange(SNAP_DIRECTIONS, dtype=torch.float64) * (2 * math.pi / SNAP_DIRECTIONS)
    directions = torch.stack([angles.cos(), angles.sin()], 1)  # [K, 2]
    rings = round(SNAP_RADIUS / SNAP_STEP)
    for approach, columns in APPROACH_COLUMNS.items():
        xy = out[:, columns]  # a view: moving a point moves it in ``out``
        todo = (~free(xy, approach)).nonzero().flatten()
        for ring in range(1, rings + 1):
            if not len(todo):
                break
            candidates = xy[todo, None] + ring * SNAP_STEP * directions  # [T, K, 2]
            ok = free(candidates.reshape(-1, 2), approach).reshape(len(todo), SNAP_DIRECTIONS)
            found = ok.any(1)
            first = ok.to(torch.int8).argmax(1)
            rows = todo[found]
            xy[rows] = candidates[found, first[found]]
            todo = todo[~found]
    return out
