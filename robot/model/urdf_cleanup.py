"""Validate a URDF and reduce it to what pytorch-kinematics parses and the tester needs.

Kept: ``<link>`` (name and ``<collision>`` elements) and ``<joint>`` (parent, child, origin, axis, limit).
Dropped: everything else (``<gazebo>``, ``<transmission>``, ``<material>``, visuals, inertia, dynamics,
calibration, safety controllers, mimic tags, non-standard attributes such as ``link/@type``).
Visual meshes are dropped unread (the tester never draws); collision mesh filenames (``package://PKG/...``,
``file://...``, absolute or relative to the URDF's folder) are resolved to absolute paths that must exist.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robot.errors import MalformedURDFError, MissingMeshError

SUPPORTED_JOINT_TYPES = ("fixed", "revolute", "continuous", "prismatic")
GEOMETRY_TAGS = ("box", "cylinder", "sphere", "mesh")


@dataclass(frozen=True)
class CleanURDF:
    """A validated, reduced URDF: ``xml`` for pytorch-kinematics, ``root`` for reading collision shapes."""

    path: Path
    xml: str
    root: ET.Element
    joint_types: dict[str, str]


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """[3] roll, pitch, yaw -> [3, 3] rotation, URDF convention R = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _numbers(element: ET.Element, attribute: str, count: int, where: str, default: str | None = None):
    text = element.get(attribute, default)
    if text is None:
        raise MalformedURDFError("", where, f"<{element.tag}> lacks attribute '{attribute}'")
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        problem = f"<{element.tag} {attribute}='{text}'> must be {count} finite numbers"
        raise MalformedURDFError("", where, problem)
    return values


def origin_matrix(origin: ET.Element | None, where: str = "origin") -> np.ndarray:
    """``<origin xyz rpy>`` (absent = identity) -> [4, 4] homogeneous transform."""
    out = np.eye(4)
    if origin is not None:
        out[:3, :3] = rpy_to_matrix(np.array(_numbers(origin, "rpy", 3, where, "0 0 0")))
        out[:3, 3] = _numbers(origin, "xyz", 3, where, "0 0 0")
    return out


def resolve_mesh_path(filename: str, urdf: Path) -> Path:
    """``package://PKG/rest`` -> the nearest folder named PKG at or above the URDF's folder (else that one);
    relative paths -> relative to the URDF's folder."""
    base = urdf.resolve().parent
    if filename.startswith("package://"):
        package, _, rest = filename[len("package://"):].partition("/")
        roots = [d for d in (base, *base.parents) if d.name == package]
        return (roots[0] if roots else base) / rest
    if filename.startswith("file://"):
        filename = filename[len("file://"):]
    path = Path(filename)
    return path if path.is_absolute() else base / path


def _check_geometry(collision: ET.Element, urdf: Path, link: str, index: int) -> None:
    where = f"link '{link}' collision {index}"
    geometry = collision.find("geometry")
    shapes = [] if geometry is None else [g for g in geometry if g.tag in GEOMETRY_TAGS]
    if len(shapes) != 1:
        raise MalformedURDFError(urdf, where, "<collision> needs one <geometry> box/cylinder/sphere/mesh")
    shape = shapes[0]
    sizes = {"box": [("size", 3)], "cylinder": [("radius", 1), ("length", 1)], "sphere": [("radius", 1)],
             "mesh": []}[shape.tag]
    for attribute, count in sizes:
        if any(v <= 0 for v in _numbers(shape, attribute, count, where)):
            raise MalformedURDFError(urdf, where, f"<{shape.tag} {attribute}> must be positive")
    if shape.tag == "mesh":
        filename = shape.get("filename")
        if not filename:
            raise MalformedURDFError(urdf, where, "<mesh> lacks attribute 'filename'")
        if any(v <= 0 for v in _numbers(shape, "scale", 3, where, "1 1 1")):
            raise MalformedURDFError(urdf, where, "<mesh scale> must be positive")
        resolved = resolve_mesh_path(filename, urdf)
        if not resolved.is_file():
            raise MissingMeshError(urdf, link, filename, resolved)
        shape.set("filename", str(resolved))
    origin_matrix(collision.find("origin"), where)


def _clean_link(link: ET.Element, urdf: Path) -> ET.Element:
    name = link.get("name")
    if not name:
        raise MalformedURDFError(urdf, "<link>", "lacks attribute 'name'")
    clean = ET.Element("link", name=name)
    for i, collision in enumerate(link.findall("collision")):
        _check_geometry(collision, urdf, name, i)
        kept = ET.SubElement(clean, "collision")
        kept.extend(child for child in collision if child.tag in ("origin", "geometry"))
    return clean


def _clean_joint(joint: ET.Element, links: set[str], urdf: Path) -> ET.Element:
    name, kind = joint.get("name"), joint.get("type")
    where = f"joint '{name}'"
    if not name:
        raise MalformedURDFError(urdf, "<joint>", "lacks attribute 'name'")
    if kind not in SUPPORTED_JOINT_TYPES:
        raise MalformedURDFError(urdf, where, f"type '{kind}' is not one of {SUPPORTED_JOINT_TYPES}")
    clean = ET.Element("joint", name=name, type=kind)
    for tag in ("parent", "child"):
        element = joint.find(tag)
        link = None if element is None else element.get("link")
        if link not in links:
            raise MalformedURDFError(urdf, where, f"<{tag} link='{link}'> names no link of this URDF")
        clean.append(element)
    origin = joint.find("origin")
    if origin is not None:
        origin_matrix(origin, where)
        clean.append(origin)
    if kind != "fixed":
        axis = joint.find("axis")
        if axis is not None:
            if np.linalg.norm(_numbers(axis, "xyz", 3, where)) == 0:
                raise MalformedURDFError(urdf, where, "<axis xyz> must not be zero")
            clean.append(axis)
    if kind in ("revolute", "prismatic"):
        limit = joint.find("limit")
        if limit is None:
            raise MalformedURDFError(urdf, where, f"a {kind} joint needs a <limit>")
        lower, upper = (_numbers(limit, a, 1, where, "0")[0] for a in ("lower", "upper"))
        if lower > upper:
            raise MalformedURDFError(urdf, where, f"<limit lower={lower} upper={upper}>: lower exceeds upper")
        clean.append(ET.Element("limit", lower=repr(lower), upper=repr(upper),
                                effort=limit.get("effort", "0"), velocity=limit.get("velocity", "0")))
    return clean


def _check_tree(joints: list[ET.Element], links: set[str], urdf: Path) -> None:
    children: dict[str, str] = {}
    for joint in joints:
        child = joint.find("child").get("link")
        if child in children:
            raise MalformedURDFError(urdf, f"joint '{joint.get('name')}'",
                                     f"link '{child}' already has parent joint '{children[child]}'")
        children[child] = joint.get("name")
    roots = links - set(children)
    if len(roots) != 1:
        raise MalformedURDFError(urdf, "<robot>", f"needs exactly one root link, found {sorted(roots)}")


def clean_urdf(urdf: Path) -> CleanURDF:
    """Parse, validate and reduce ``urdf``; MalformedURDFError / MissingMeshError name the culprit."""
    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError as error:
        raise MalformedURDFError(urdf, "XML", str(error)) from error
    except OSError as error:
        raise MalformedURDFError(urdf, "file", str(error)) from error
    if root.tag != "robot":
        raise MalformedURDFError(urdf, f"<{root.tag}>", "the root element must be <robot>")
    try:
        links = [_clean_link(link, urdf) for link in root.findall("link")]
        names = [link.get("name") for link in links]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise MalformedURDFError(urdf, f"link '{duplicates[0]}'", "is defined more than once")
        joints = [_clean_joint(joint, set(names), urdf) for joint in root.findall("joint")]
        joint_names = [joint.get("name") for joint in joints]
        duplicates = sorted({n for n in joint_names if joint_names.count(n) > 1})
        if duplicates:
            raise MalformedURDFError(urdf, f"joint '{duplicates[0]}'", "is defined more than once")
    except MalformedURDFError as error:
        if error.urdf:
            raise
        raise MalformedURDFError(urdf, error.element, error.problem) from error
    _check_tree(joints, set(names), urdf)
    clean = ET.Element("robot", name=root.get("name", "robot"))
    clean.extend(links + joints)
    return CleanURDF(Path(urdf), ET.tostring(clean, encoding="unicode"), clean,
                     {j.get("name"): j.get("type") for j in joints})
