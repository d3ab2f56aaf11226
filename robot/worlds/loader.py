"""Worlds as data: JSON files of named upright boxes plus robot start, object and target.

Every JSON file in ``robot/worlds/`` is a bundled world, named by its file stem (:func:`available_worlds`);
the path of a world file anywhere is a world too. A world file holds::

    name, description
    bounds:        {"x": [lo, hi], "y": [lo, hi]}   region where plan coordinates are valid (m)
    robot_start:   {"x", "y", "yaw_deg"}
    object:        {"name", "position": [x, y, z] (centre, m), "size": [sx, sy, sz] (m)}
    target:        {"name", "position": [x, y, z]}  point on the support surface where the object goes
    approach_yaw_deg: {"counter": a, "table": b}    base heading at the two approaches (facing the object)
    boxes:         [{"name", "center": [x, y, z], "size": [sx, sy, sz], "yaw_deg"}, ...]
    plan_space:    optional {"counter_x", "counter_y", "table_x", "table_y": [lo, hi]}: where a data
                   collection in this world draws its approaches (m, inside the bounds); without it the
                   open world's box is carried in by the remap

Boxes are upright (rotation about z only); sizes are full extents. Every problem is reported as a
``WorldFileError`` naming the file and the field. World files hold no base route: the base path is planned
on the world's free space (``robot.tester.base_planner``), and a file that still has the old ``route`` field
is refused with a message saying so, rather than having its route silently ignored.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robot.errors import WorldFileError, WorldPlausibilityWarning
from robot.geometry.boxes import Box

WORLDS_DIR = Path(__file__).resolve().parent
SURFACE_TOLERANCE = 1e-9  # m: a point at most this far below a box top still stands on it


@dataclass(frozen=True)
class PlacedObject:
    """The object to move: centre position and full extents (m)."""

    name: str
    position: tuple[float, float, float]
    size: tuple[float, float, float]


@dataclass(frozen=True)
class World:
    """A validated world. ``counter_yaw``/``table_yaw``: base heading at the approaches (rad)."""

    name: str
    description: str
    bounds: tuple[tuple[float, float], tuple[float, float]]
    robot_start: tuple[float, float, float]
    object: PlacedObject
    target_name: str
    target: tuple[float, float, float]
    counter_yaw: float
    table_yaw: float
    boxes: tuple[Box, ...]
    source: str
    plan_space: tuple[tuple[float, float], ...] | None = None  # counter x, y, table x, y intervals (m)

    def box(self, name: str) -> Box:
        """The box called ``name`` (KeyError naming the world if absent)."""
        for box in self.boxes:
            if box.name == name:
                return box
        raise KeyError(f"world {self.name!r} has no box {name!r}")

    def in_bounds(self, xy: np.ndarray) -> np.ndarray:
        """[N] bool: points xy [N, 2] inside the world's bounds (NaN is outside)."""
        (x0, x1), (y0, y1) = self.bounds
        xy = np.asarray(xy, dtype=float)
        return (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)

    def landing_height(self) -> float:
        """The final height (m) of the object's centre placed on the target: the support under the target plus
        half the object's height (what the tester's ``z`` is for a plan that places it there)."""
        return float(self.support_height(np.array([self.target], dtype=float))[0]) + self.object.size[2] / 2

    def support_height(self, xyz: np.ndarray) -> np.ndarray:
        """[N] height of the highest box top at or below each point xyz [N, 3] under its xy; 0 = floor. "At"
        allows ``SURFACE_TOLERANCE`` (a top written as centre + half size may round a hair above the point)."""
        xyz = np.asarray(xyz, dtype=float)
        height = np.zeros(len(xyz))
        for box in self.boxes:
            under = box.contains_xy(xyz[:, :2]) & (box.top <= xyz[:, 2] + SURFACE_TOLERANCE)
            height = np.where(under, np.maximum(height, box.top), height)
        return height


def available_worlds() -> list[str]:
    """The bundled worlds: the names (file stems) of the JSON files in this folder, sorted.

    Adding a world is adding a file here; a world file anywhere else is used by its path instead."""
    return sorted(p.stem for p in WORLDS_DIR.glob("*.json"))


def world_path(name_or_path: str | Path) -> Path:
    """The file of a world: ``robot/worlds/<name>.json`` for a bundled world's name, else the path itself
    (anything ending in ``.json``, in any case). The file need not exist (:func:`load_world` says so)."""
    path = Path(name_or_path)
    return path if path.suffix.lower() == ".json" else WORLDS_DIR / f"{name_or_path}.json"


def load_world(name_or_path: str | Path) -> World:
    """Load and validate a world.

    Args:
        name_or_path: a bundled world's name (one of :func:`available_worlds`, e.g. ``"open"``) or the path
            of a world file (``*.json``, format in the module docstring).

    Returns:
        The validated :class:`World`.

    Raises:
        WorldFileError: the file does not exist, is not JSON, or a field is missing or implausible (the
            message names the file and the field).
    """
    path = _world_file(name_or_path)
    return _parse_world(_read_json(path), str(path))


def world_digest(name_or_path: str | Path) -> str:
    """SHA-256 of a world file's content, independent of its layout (key order, spacing) and its path: two
    files describe the same world exactly when their digests agree. Raises as :func:`load_world`."""
    canonical = json.dumps(_read_json(_world_file(name_or_path)), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


def _world_file(name_or_path: str | Path) -> Path:
    """:func:`world_path`, which must exist (WorldFileError naming it and the bundled worlds)."""
    path = world_path(name_or_path)
    if not path.is_file():
        raise WorldFileError(f"{path}: no such world file (bundled worlds: {available_worlds()})")
    return path


def _read_json(path: Path) -> object:
    try:
        return json.loads(path.read_text(encoding="utf-8-sig"))  # a byte-order mark is no content
    except UnicodeDecodeError as exc:
        raise WorldFileError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start}); save it as UTF-8") from exc
    except json.JSONDecodeError as exc:
        raise WorldFileError(f"{path}: not valid JSON ({exc})") from exc
    except OSError as exc:
        raise WorldFileError(f"{path}: cannot be read ({exc})") from exc


def as_world(world: World | str | Path) -> World:
    """``world`` itself if it is a :class:`World`, else :func:`load_world` of it (same errors)."""
    return world if isinstance(world, World) else load_world(world)


class _Fields:
    """Typed access to one JSON object, raising WorldFileError with ``file: field`` on any problem."""

    def __init__(self, data: object, source: str, prefix: str):
        self.source, self.prefix = source, prefix
        if not isinstance(data, dict):
            self.fail("", f"expected an object, got {type(data).__name__}")
        self.data = data

    def fail(self, key: str, problem: str):
        field = f"{self.prefix}.{key}" if self.prefix and key else (self.prefix or key)
        raise WorldFileError(f"{self.source}: field '{field}': {problem}")

    def only(self, *keys: str) -> _Fields:
        """Refuses a field that is none of ``keys`` (a misspelt optional field would otherwise be ignored)."""
        unknown = sorted(set(self.data) - set(keys))
        if unknown:
            self.fail(unknown[0], f"unknown field; this object holds {list(keys)}")
        return self

    def get(self, key: str, default: object = ...) -> object:
        if key not in self.data:
            if default is ...:
                self.fail(key, "missing")
            return default
        return self.data[key]

    def text(self, key: str, default: object = ...) -> str:
        value = self.get(key, default)
        if not isinstance(value, str) or not value:
            self.fail(key, f"expected a non-empty string, got {value!r}")
        return value

    def number(self, key: str, default: object = ...) -> float:
        value = self.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not _finite(value):
            self.fail(key, f"expected a finite number, got {_shown(value)}")
        return float(value)

    def vector(self, key: str, length: int, positive: bool = False) -> tuple[float, ...]:
        return self._as_vector(self.get(key), key, length, positive)

    def _as_vector(self, value: object, key: str, length: int, positive: bool = False) -> tuple[float, ...]:
        ok = isinstance(value, list) and len(value) == length
        ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        if not ok or not all(_finite(v) for v in value):
            self.fail(key, f"expected {length} finite numbers, got {_shown(value)}")
        if positive and min(value) <= 0:
            self.fail(key, f"sizes must be > 0 m, got {value!r}")
        return tuple(float(v) for v in value)

    def interval(self, key: str) -> tuple[float, float]:
        lo, hi = self.vector(key, 2)
        if lo >= hi:
            self.fail(key, f"expected [low, high] with low < high, got {[lo, hi]!r}")
        return lo, hi

    def child(self, key: str) -> _Fields:
        return _Fields(self.get(key), self.source, f"{self.prefix}.{key}" if self.prefix else key)

    def items(self, key: str) -> list[_Fields]:
        value = self.get(key)
        if not isinstance(value, list):
            self.fail(key, f"expected a list, got {type(value).__name__}")
        return [_Fields(item, self.source, f"{key}[{i}]") for i, item in enumerate(value)]


def _finite(value: float) -> bool:
    """A finite float (an integer too large for a float, e.g. 1e400 written out, is not)."""
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def _shown(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 80 else f"{text[:77]}..."


def _parse_box(fields: _Fields) -> Box:
    fields.only("name", "center", "size", "yaw_deg")
    return Box(
        name=fields.text("name"),
        center=fields.vector("center", 3),
        size=fields.vector("size", 3, positive=True),
        yaw=math.radians(fields.number("yaw_deg", 0.0)),
    )


def _parse_world(data: object, source: str) -> World:
    top = _Fields(data, source, "")
    if "route" in top.data:
        top.fail("route", "world files hold no route any more: the base path is planned on the world's free "
                          "space; remove the field")
    top.only("name", "description", "bounds", "robot_start", "object", "target", "approach_yaw_deg", "boxes",
             "plan_space")
    bounds = top.child("bounds").only("x", "y")
    xy_bounds = (bounds.interval("x"), bounds.interval("y"))
    for axis, interval in zip("xy", xy_bounds, strict=True):
        if max(abs(v) for v in interval) > MAX_EXTENT:
            bounds.fail(axis, f"{list(interval)} reaches beyond {MAX_EXTENT:g} m (a world's floor, in metres)")
    start = top.child("robot_start").only("x", "y", "yaw_deg")
    obj = top.child("object").only("name", "position", "size")
    target = top.child("target").only("name", "position")
    yaws = top.child("approach_yaw_deg").only("counter", "table")
    boxes = tuple(_parse_box(item) for item in top.items("boxes"))
    names = [box.name for box in boxes]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        top.fail("boxes", f"box names must be unique, repeated: {duplicates}")
    world = World(
        name=top.text("name"),
        description=top.text("description", "-"),
        bounds=xy_bounds,
        robot_start=(start.number("x"), start.number("y"), math.radians(start.number("yaw_deg", 0.0))),
        object=PlacedObject(obj.text("name"), obj.vector("position", 3), obj.vector("size", 3, positive=True)),
        target_name=target.text("name"),
        target=target.vector("position", 3),
        counter_yaw=math.radians(yaws.number("counter")),
        table_yaw=math.radians(yaws.number("table")),
        boxes=boxes,
        source=source,
        plan_space=_parse_plan_space(top, xy_bounds) if "plan_space" in top.data else None,
    )
    _check_inside(top, world)
    _warn_unless_resting(world)
    return world


RESTING_TOLERANCE = 0.01  # m: how far the object's bottom or the target may lie from the surface under it


def _warn_unless_resting(world: World) -> None:
    """WorldPlausibilityWarning where the object's bottom or the target does not rest on the surface under it
    (the highest box top at or below it, else the floor): more than ``RESTING_TOLERANCE`` above it, or inside
    a box. Such a world is valid (the tester runs in it) but most likely a typo in a height."""
    x, y, z = world.object.position
    points = {"object.position": (x, y, z - world.object.size[2] / 2), "target.position": world.target}
    for field, (px, py, pz) in points.items():
        what = "the object's bottom" if field == "object.position" else "the target"
        inside = [box.name for box in world.boxes if bool(box.contains_xy(np.array([[px, py]]))[0])
                  and box.center[2] - box.size[2] / 2 < pz < box.top - RESTING_TOLERANCE]
        surface = float(world.support_height(np.array([[px, py, pz + RESTING_TOLERANCE]]))[0])
        if inside:
            problem = f"{what} (z = {pz:.3f} m) lies inside box '{inside[0]}'"
        elif pz - surface > RESTING_TOLERANCE:
            problem = (f"{what} (z = {pz:.3f} m) floats {pz - surface:.3f} m above the surface under it "
                       f"(z = {surface:.3f} m)")
        else:
            continue
        warnings.warn(f"{world.source}: field '{field}': {problem}", WorldPlausibilityWarning, stacklevel=4)


PLAN_SPACE_FIELDS = ("counter_x", "counter_y", "table_x", "table_y")
MAX_EXTENT = 1e4  # m: the largest |coordinate| of a world's bounds (the geometry squares them)


def _parse_plan_space(top: _Fields, bounds: tuple[tuple[float, float], tuple[float, float]]
                      ) -> tuple[tuple[float, float], ...]:
    space = top.child("plan_space").only(*PLAN_SPACE_FIELDS)  # an object of those fields, or WorldFileError
    intervals = tuple(space.interval(name) for name in PLAN_SPACE_FIELDS)
    for name, interval in zip(PLAN_SPACE_FIELDS, intervals, strict=True):
        low, high = bounds["xy".index(name[-1])]
        if interval[0] < low or interval[1] > high:
            space.fail(name, f"{list(interval)} reaches outside the world's bounds {name[-1]} {[low, high]}")
    return intervals


def _check_inside(top: _Fields, world: World) -> None:
    """Start, object and target must lie inside the bounds."""
    named = {
        "robot_start": world.robot_start[:2],
        "object.position": world.object.position[:2],
        "target.position": world.target[:2],
    }
    for field, xy in named.items():
        if not world.in_bounds(np.array([xy]))[0]:
            top.fail(field, f"point {tuple(xy)} lies outside bounds {world.bounds}")
