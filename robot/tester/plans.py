"""Pick-and-place plan parameters: the ``Plans`` batch type, the sampling space, and moving plans between
worlds (the remap itself follows from the world files, ``robot.worlds.remap``).

A plan is (counter approach x, y; table approach x, y; arm), metres in the world frame, arm in
{"left", "right"} (codes 0, 1). ``Plans`` holds a batch as float64 tensors and converts to and from a
[B, 5] tensor (``COLUMNS`` order), a dict of columns, and a list of per-plan dicts. It does not judge
values: NaN, out-of-world coordinates and unknown arms (code -1) are kept so that the tester can reject
each such plan with a reason.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from robot.errors import PlanError
from robot.worlds.loader import World, as_world
from robot.worlds.remap import Remap

DTYPE = torch.float64
ARMS = ("left", "right")
UNKNOWN_ARM = -1
COLUMNS = ("counter_x", "counter_y", "table_x", "table_y", "arm")


def arm_code(label: object) -> int:
    """ "left" -> 0, "right" -> 1, anything else -> UNKNOWN_ARM."""
    return ARMS.index(label) if label in ARMS else UNKNOWN_ARM


@dataclass(frozen=True)
class Plans:
    """A batch of B plans: ``counter_xy`` [B, 2], ``table_xy`` [B, 2] (m), ``arm`` [B] int64 codes."""

    counter_xy: torch.Tensor
    table_xy: torch.Tensor
    arm: torch.Tensor

    def __post_init__(self):
        shapes = (tuple(self.counter_xy.shape), tuple(self.table_xy.shape), tuple(self.arm.shape))
        if len(shapes[2]) != 1 or shapes[0] != (shapes[2][0], 2) or shapes[1] != shapes[0]:
            raise PlanError(f"counter_xy and table_xy must be [B, 2] and arm [B], got shapes {shapes}")

    def __len__(self) -> int:
        return self.arm.shape[0]

    def __getitem__(self, index) -> Plans:
        index = torch.as_tensor(index) if not isinstance(index, slice) else index
        if isinstance(index, torch.Tensor) and index.dim() == 0:
            index = index.reshape(1)
        return Plans(self.counter_xy[index], self.table_xy[index], self.arm[index])

    @classmethod
    def from_tensor(cls, values: torch.Tensor) -> Plans:
        """Plans from ``values`` [B, 5] in COLUMNS order (arm as its code; codes other than 0 and 1 count as
        unknown). Raises PlanError for another shape."""
        values = torch.as_tensor(values)
        if values.dim() != 2 or values.shape[1] != len(COLUMNS):
            raise PlanError(f"plan tensor must be [B, {len(COLUMNS)}] ({', '.join(COLUMNS)}), got {list(values.shape)}")
        values = values.to(DTYPE)
        code = values[:, 4]
        known = (code == 0) | (code == 1)
        arm = torch.where(known, code, torch.full_like(code, UNKNOWN_ARM)).to(torch.int64)
        return cls(values[:, 0:2].clone(), values[:, 2:4].clone(), arm)

    def to_tensor(self) -> torch.Tensor:
        """[B, 5] float64 in COLUMNS order."""
        return torch.cat([self.counter_xy, self.table_xy, self.arm[:, None].to(DTYPE)], dim=1)

    @classmethod
    def from_columns(cls, columns: Mapping[str, Sequence]) -> Plans:
        """{"counter_x": [...], ..., "arm": ["left" | "right" | code, ...]} -> Plans. Raises PlanError for a
        missing column, columns of different lengths or a coordinate that is not a number."""
        missing = [c for c in COLUMNS if c not in columns]
        if missing:
            raise PlanError(f"plan columns missing: {missing} (expected {list(COLUMNS)})")
        lengths = {c: len(columns[c]) for c in COLUMNS}
        if len(set(lengths.values())) != 1:
            raise PlanError(f"plan columns differ in length: {lengths}")
        numbers = {}
        for name in COLUMNS[:4]:
            try:
                numbers[name] = torch.as_tensor([float(v) for v in columns[name]], dtype=DTYPE)
            except (TypeError, ValueError) as error:
                raise PlanError(f"plan column '{name}' must hold numbers ({error})") from None
        arms = torch.tensor([_arm_value(v) for v in columns["arm"]], dtype=torch.int64)
        return cls(
            torch.stack([numbers["counter_x"], numbers["counter_y"]], 1),
            torch.stack([numbers["table_x"], numbers["table_y"]], 1),
            arms,
        )

    def to_columns(self) -> dict[str, list]:
        """{"counter_x": [...], ..., "arm": ["left" | "right" | "unknown", ...]}."""
        values = self.to_tensor()[:, :4].T.tolist()
        out = dict(zip(COLUMNS[:4], values, strict=True))
        out["arm"] = [ARMS[c] if c in (0, 1) else "unknown" for c in self.arm.tolist()]
        return out

    @classmethod
    def from_records(cls, records: Sequence[Mapping]) -> Plans:
        """[{"counter_x": .., "counter_y": .., "table_x": .., "table_y": .., "arm": ..}, ...] -> Plans."""
        return cls.from_columns({c: [r.get(c) if isinstance(r, Mapping) else None for r in records] for c in COLUMNS})

    def to_records(self) -> list[dict]:
        columns = self.to_columns()
        return [dict(zip(COLUMNS, row, strict=True)) for row in zip(*(columns[c] for c in COLUMNS), strict=True)]

    def arm_labels(self) -> list[str]:
        return self.to_columns()["arm"]

    def remapped(self, remap: Remap) -> Plans:
        """The plans moved by ``remap`` (self if it is no move)."""
        if remap.is_identity:
            return self
        return Plans(remap.counter(self.counter_xy), remap.table(self.table_xy), self.arm.clone())


def _arm_value(value: object) -> int:
    if isinstance(value, str):
        return arm_code(value)
    if isinstance(value, (int, float)) and not isinstance(value, bool) and value in (0, 1):
        return int(value)
    return UNKNOWN_ARM


@dataclass(frozen=True)
class PlanSpace:
    """Axis-aligned sampling box: counter approach x, y and table approach x, y intervals (m)."""

    counter_x: tuple[float, float]
    counter_y: tuple[float, float]
    table_x: tuple[float, float]
    table_y: tuple[float, float]

    def sample(self, n: int, seed: int = 0) -> Plans:
        """n plans uniform in the box, arm uniform in {left, right}; deterministic for a seed."""
        return self.draw(n, torch.Generator().manual_seed(seed))

    def draw(self, n: int, generator: torch.Generator) -> Plans:
        """n plans uniform in the box, arm uniform in {left, right}, drawn from ``generator``."""
        bounds = torch.tensor([self.counter_x, self.counter_y, self.table_x, self.table_y], dtype=DTYPE)
        unit = torch.rand(n, 4, generator=generator, dtype=DTYPE)
        xy = bounds[:, 0] + unit * (bounds[:, 1] - bounds[:, 0])
        arm = torch.randint(0, 2, (n,), generator=generator)
        return Plans(xy[:, 0:2], xy[:, 2:4], arm)


# Where the experiment samples plans, in the frame of PLAN_SPACE_WORLD (the default training world); for another
# training world the box is carried there by the remap, so that it keeps its place relative to object and target.
PLAN_SPACE_WORLD = "open"
OPEN_PLAN_SPACE = PlanSpace(counter_x=(1.2, 1.8), counter_y=(-0.4, 0.4), table_x=(3.2, 3.8), table_y=(-0.4, 0.4))


def remap(plans: Plans, source: World | str | Path, target: World | str | Path) -> Plans:
    """Plans given in world ``source`` expressed in world ``target``.

    Args:
        plans: B plans in ``source``'s coordinates.
        source, target: worlds (a :class:`World`, a bundled world's name or a world file's path).

    Returns:
        The plans moved by ``Remap.between(source, target)`` (``plans`` itself when that is no move).

    Raises:
        WorldFileError: a world cannot be loaded.
    """
    return plans.remapped(Remap.between(as_world(source), as_world(target)))


def transfer(source: World | str | Path, target: World | str | Path) -> Callable[[torch.Tensor], torch.Tensor]:
    """The map of plan tensors ``[B, 5]`` (``COLUMNS`` order) from ``source``'s coordinates into ``target``'s,
    with the remap computed once (same arguments and errors as :func:`remap`)."""
    motion = Remap.between(as_world(source), as_world(target))

    def moved(plans: torch.Tensor) -> torch.Tensor:
        return Plans.from_tensor(plans).remapped(motion).to_tensor()

    return moved
