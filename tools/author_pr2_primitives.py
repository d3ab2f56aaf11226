"""Author the bundled PR2 model ``robot/model/assets/pr2.urdf`` from the real PR2 description.

Run once by hand (it needs the real URDF and its meshes, which the project does not ship):

    PYTHONPATH=. python tools/author_pr2_primitives.py [--real ../shared/pr2_description/pr2.urdf]

What it does:
- reads the joint facts (type, origin, axis, limits) of the kept joints from the real URDF;
- turns joints the tester does not drive into fixed joints at documented values (laser tilt at 0, the
  four finger joints at ``FINGER_OPENING_RAD``), drops sensors, cameras, the gripper motor links and the
  casters (whose swept volume becomes part of ``base_link``);
- replaces every collision mesh by the smallest (by volume) of a few primitives that encloses all of the
  mesh's vertices exactly (axis-aligned box, oriented box, cylinders along the link axes), inflated by
  ``MARGIN_M``; the casters are enclosed, for every caster rotation, by a vertical cylinder around the
  caster axis;
- where one primitive is a loose fit, cuts the link's collision surface in two by a plane across one of
  the link's axes and encloses each part by its link-aligned box (again for each part, up to
  ``SPLIT_DEPTH`` times): a cut is kept where it shrinks the enclosed volume by at least ``SPLIT_GAIN`` of
  it and by ``SPLIT_SAVING_M3`` (the big, concave links: base, torso, shoulder pans). Each part keeps the
  cut's points, so the parts' boxes together still enclose the whole surface, and the solid inside it.

The output has no mesh references. Its numbers are reproducible: rerunning this script rewrites the same file.
"""

from __future__ import annotations

import argparse
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from robot.model.urdf_cleanup import origin_matrix

REPO = Path(__file__).resolve().parents[1]
DEFAULT_REAL = REPO.parent / "shared" / "pr2_description" / "pr2.urdf"
OUTPUT = REPO / "robot" / "model" / "assets" / "pr2.urdf"

MARGIN_M = 1e-4  # inflation of every fitted primitive: covers rounding of the printed numbers
SPLIT_GAIN, SPLIT_SAVING_M3, SPLIT_DEPTH = 0.1, 0.005, 2  # when a link's envelope is cut in two (see above)
SPLIT_PLANES = np.linspace(0.1, 0.9, 17)  # candidate cuts, as fractions of the part's extent along an axis
FINGER_OPENING_RAD = 0.548  # all four finger joints at their upper limit: the gripper fully open
CASTERS = ("fl", "fr", "bl", "br")

ARM_LINKS = (
    "shoulder_pan_link", "shoulder_lift_link", "upper_arm_roll_link", "upper_arm_link", "elbow_flex_link",
    "forearm_roll_link", "forearm_link", "wrist_flex_link", "wrist_roll_link", "gripper_palm_link",
    "gripper_l_finger_link", "gripper_r_finger_link", "gripper_l_finger_tip_link",
    "gripper_r_finger_tip_link", "gripper_tool_frame",
)
KEPT_LINKS = (
    "base_footprint", "base_link", "base_bellow_link", "torso_lift_link", "laser_tilt_mount_link",
    "head_pan_link", "head_tilt_link",
    *(f"r_{n}" for n in ARM_LINKS), *(f"l_{n}" for n in ARM_LINKS),
)
# joints kept but frozen: name -> joint value at which the fixed transform is taken
FROZEN_JOINTS = {
    "laser_tilt_mount_joint": 0.0,
    **{f"{s}_gripper_{f}_joint": FINGER_OPENING_RAD
       for s in "lr" for f in ("l_finger", "r_finger", "l_finger_tip", "r_finger_tip")},
}


# ----------------------------------------------------------------------------------------------- geometry
def matrix_to_rpy(rot: np.ndarray) -> np.ndarray:
    pitch = math.atan2(-rot[2, 0], math.hypot(rot[0, 0], rot[1, 0]))
    if abs(math.cos(pitch)) < 1e-9:  # gimbal lock: put everything into yaw
        return np.array([0.0, pitch, math.atan2(-rot[0, 1], rot[1, 1])])
    return np.array([math.atan2(rot[2, 1], rot[2, 2]), pitch, math.atan2(rot[1, 0], rot[0, 0])])


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = trimesh.transformations.rotation_matrix(angle, axis)[:3, :3]
    return out


@dataclass(frozen=True)
class Primitive:
    kind: str  # "box" | "cylinder"
    size: tuple[float, ...]  # box: full extents; cylinder: (radius, length)
    pose: np.ndarray  # [4, 4] in the link frame; cylinder axis = local z

    @property
    def volume(self) -> float:
        if self.kind == "box":
            return float(np.prod(self.size))
        return math.pi * self.size[0] ** 2 * self.size[1]


def _box_in_frame(points: np.ndarray, frame: np.ndarray) -> Primitive:
    local = (points - frame[:3, 3]) @ frame[:3, :3]
    lo, hi = local.min(0) - MARGIN_M, local.max(0) + MARGIN_M
    pose = frame.copy()
    pose[:3, 3] = frame[:3, 3] + frame[:3, :3] @ ((lo + hi) / 2)
    return Primitive("box", tuple(hi - lo), pose)


def _cylinder_along(points: np.ndarray, frame: np.ndarray) -> Primitive:
    """Cylinder along ``frame``'s z axis, centred on the minimum enclosing circle of the projected points."""
    local = (points - frame[:3, 3]) @ frame[:3, :3]
    centre, _ = trimesh.nsphere.minimum_nsphere(local[:, :2])
    radius = float(np.linalg.norm(local[:, :2] - centre, axis=1).max()) + MARGIN_M
    z_lo, z_hi = local[:, 2].min() - MARGIN_M, local[:, 2].max() + MARGIN_M
    pose = frame.copy()
    pose[:3, 3] = frame[:3, 3] + frame[:3, :3] @ np.array([centre[0], centre[1], (z_lo + z_hi) / 2])
    return Primitive("cylinder", (radius, z_hi - z_lo), pose)


def _frame_with_z(axis: int) -> np.ndarray:
    """A frame whose z axis is the link's x (0), y (1) or z (2) axis."""
    frame = np.eye(4)
    frame[:3, :3] = np.roll(np.eye(3), 2 - axis, axis=1)
    return frame


def enclosing_primitive(points: np.ndarray) -> Primitive:
    """Smallest-volume primitive among link-aligned boxes/cylinders and the oriented bounding box."""
    obb_frame, _ = trimesh.bounds.oriented_bounds(points)
    candidates = [_box_in_frame(points, np.eye(4)), _box_in_frame(points, np.linalg.inv(obb_frame))]
    candidates += [_cylinder_along(points, _frame_with_z(a)) for a in range(3)]
    return min(candidates, key=lambda p: p.volume)


def enclosing_primitives(mesh: trimesh.Trimesh) -> list[Primitive]:
    """The primitives enclosing ``mesh`` (link frame): :func:`enclosing_primitive` of its vertices, or the
    link-aligned boxes of its parts (:func:`aligned_parts`) where they enclose ``SPLIT_GAIN`` and
    ``SPLIT_SAVING_M3`` less volume. Parts get link-aligned boxes only, so the cut envelope lies inside the
    link-aligned box of the whole and sticks out nowhere."""
    single = enclosing_primitive(mesh.vertices)
    parts = aligned_parts(mesh, SPLIT_DEPTH)
    saving = single.volume - sum(p.volume for p in parts)
    return parts if saving >= SPLIT_GAIN * single.volume and saving >= SPLIT_SAVING_M3 else [single]


def aligned_parts(mesh: trimesh.Trimesh, depth: int) -> list[Primitive]:
    """Link-aligned boxes enclosing ``mesh``: its bounding box, or, where cutting it across a link axis (at
    ``SPLIT_PLANES``) shrinks the enclosed volume by ``SPLIT_GAIN`` and ``SPLIT_SAVING_M3``, those of its two
    parts (each keeps the points of the cut, so together they enclose the surface and the solid inside it),
    at most ``depth`` cuts deep."""
    whole = _box_in_frame(mesh.vertices, np.eye(4))
    best_volume, best_parts = whole.volume, None
    low, high = mesh.vertices.min(0), mesh.vertices.max(0)
    for axis in range(3 if depth > 0 else 0):
        normal = np.eye(3)[axis]
        for fraction in SPLIT_PLANES:
            point = normal * (low[axis] + fraction * (high[axis] - low[axis]))
            parts = [mesh.slice_plane(point, normal), mesh.slice_plane(point, -normal)]
            if any(part is None or len(part.vertices) < 4 for part in parts):
                continue
            volume = sum(_box_in_frame(part.vertices, np.eye(4)).volume for part in parts)
            if volume < best_volume:
                best_volume, best_parts = volume, parts
    saving = whole.volume - best_volume
    if best_parts is None or saving < SPLIT_GAIN * whole.volume or saving < SPLIT_SAVING_M3:
        return [whole]
    return [box for part in best_parts for box in aligned_parts(part, depth - 1)]


def caster_sweep(points_in_caster: np.ndarray, caster_origin: np.ndarray) -> Primitive:
    """Vertical cylinder around the caster's rotation axis enclosing the caster at every rotation."""
    radius = float(np.linalg.norm(points_in_caster[:, :2], axis=1).max()) + MARGIN_M
    z_lo, z_hi = points_in_caster[:, 2].min() - MARGIN_M, points_in_caster[:, 2].max() + MARGIN_M
    pose = caster_origin.copy()
    pose[:3, 3] = caster_origin[:3, 3] + caster_origin[:3, :3] @ np.array([0.0, 0.0, (z_lo + z_hi) / 2])
    return Primitive("cylinder", (radius, z_hi - z_lo), pose)


# ------------------------------------------------------------------------------------------- real URDF
class RealPR2:
    def __init__(self, urdf: Path):
        self.urdf = urdf
        self.root = ET.parse(urdf).getroot()
        self.links = {e.get("name"): e for e in self.root.findall("link")}
        self.joint_to_child = {e.find("child").get("link"): e for e in self.root.findall("joint")}

    def collision_mesh(self, link: str) -> trimesh.Trimesh | None:
        """The collision geometry of ``link`` (meshes and the real URDF's own primitives) as one mesh in its
        frame; None for a link without any."""
        parts = []
        for collision in self.links[link].findall("collision"):
            geometry = collision.find("geometry")[0]
            if geometry.tag == "mesh":
                mesh = trimesh.load(self.urdf.parent / geometry.get("filename"), force="mesh")
            elif geometry.tag == "box":
                mesh = trimesh.creation.box([float(v) for v in geometry.get("size").split()])
            elif geometry.tag == "cylinder":
                mesh = _circumscribed_cylinder(float(geometry.get("radius")), float(geometry.get("length")))
            else:
                raise ValueError(f"unsupported collision geometry {geometry.tag} in link {link}")
            parts.append(mesh.copy().apply_transform(origin_matrix(collision.find("origin"))))
        return trimesh.util.concatenate(parts) if parts else None

    def collision_points(self, link: str) -> np.ndarray:
        """All collision vertices of ``link``, in its frame."""
        mesh = self.collision_mesh(link)
        return np.zeros((0, 3)) if mesh is None else np.asarray(mesh.vertices)

    def caster_points(self, caster: str) -> np.ndarray:
        """The caster hub and both wheels, in the caster rotation link's frame."""
        chunks = [self.collision_points(f"{caster}_caster_rotation_link")]
        for wheel in ("l", "r"):
            joint = self.joint_to_child[f"{caster}_caster_{wheel}_wheel_link"]
            wheel_points = self.collision_points(f"{caster}_caster_{wheel}_wheel_link")
            chunks.append(trimesh.transform_points(wheel_points, origin_matrix(joint.find("origin"))))
        return np.concatenate(chunks)


def _circumscribed_cylinder(radius: float, length: float, sections: int = 64) -> trimesh.Trimesh:
    """A polygonal prism whose faces lie outside the true cylinder (vertices at radius / cos(pi / n))."""
    return trimesh.creation.cylinder(radius / math.cos(math.pi / sections), length, sections=sections)


# ------------------------------------------------------------------------------------------ URDF writer
def _fmt(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def _origin_xml(pose: np.ndarray) -> str:
    return f'<origin xyz="{_fmt(pose[:3, 3])}" rpy="{_fmt(matrix_to_rpy(pose[:3, :3]))}"/>'


def _geometry_xml(p: Primitive) -> str:
    if p.kind == "box":
        return f'<box size="{_fmt(p.size)}"/>'
    return f'<cylinder radius="{p.size[0]:.9g}" length="{p.size[1]:.9g}"/>'


def link_primitives(real: RealPR2, link: str) -> list[Primitive]:
    if link == "base_bellow_link":  # the real URDF already models it as a box: keep that box exactly
        box = real.links[link].find("collision")
        size = tuple(float(v) for v in box.find("geometry/box").get("size").split())
        return [Primitive("box", size, origin_matrix(box.find("origin")))]
    if link in ("base_footprint",) or link.endswith("tool_frame"):
        return []  # base_footprint's real collision is a 1 mm marker box; tool frames are frames
    primitives = enclosing_primitives(real.collision_mesh(link))
    if link == "base_link":
        for caster in CASTERS:
            joint = real.joint_to_child[f"{caster}_caster_rotation_link"]
            primitives.append(caster_sweep(real.caster_points(caster), origin_matrix(joint.find("origin"))))
    return primitives


def joint_xml(real: RealPR2, child: str) -> str:
    joint = real.joint_to_child[child]
    name, kind = joint.get("name"), joint.get("type")
    parent = joint.find("parent").get("link")
    pose = origin_matrix(joint.find("origin"))
    axis_element = joint.find("axis")
    axis_text = axis_element.get("xyz") if axis_element is not None else "1 0 0"
    axis = np.array([float(v) for v in axis_text.split()])
    if name in FROZEN_JOINTS:
        pose = pose @ axis_rotation(axis, FROZEN_JOINTS[name])
        kind = "fixed"
    lines = [f'  <joint name="{name}" type="{kind}">', f'    <parent link="{parent}"/>',
             f'    <child link="{child}"/>', f"    {_origin_xml(pose)}"]
    if kind != "fixed":
        lines.append(f'    <axis xyz="{_fmt(axis)}"/>')
        limit = joint.find("limit")
        bounds = "" if kind == "continuous" else f' lower="{limit.get("lower")}" upper="{limit.get("upper")}"'
        rates = f'effort="{limit.get("effort")}" velocity="{limit.get("velocity")}"'
        lines.append(f"    <limit{bounds} {rates}/>")
    lines.append("  </joint>")
    return "\n".join(lines)


def link_xml(name: str, primitives: list[Primitive]) -> str:
    if not primitives:
        return f'  <link name="{name}"/>'
    body = [f'  <link name="{name}">']
    for p in primitives:
        body += ["    <collision>", f"      {_origin_xml(p.pose)}",
                 f"      <geometry>{_geometry_xml(p)}</geometry>", "    </collision>"]
    body.append("  </link>")
    return "\n".join(body)


HEADER = """<?xml version="1.0"?>
<!-- Bundled PR2 model of torch-causal-pc, written by tools/author_pr2_primitives.py (do not edit by hand).
     Joint origins, axes and limits: those of the real PR2 description (pr2_description, pr2.urdf).
     Frozen joints (fixed here): laser_tilt_mount_joint at 0 rad; every finger joint at {finger} rad (open).
     Collision geometry: per link the smallest enclosing box/cylinder of the real collision mesh, inflated by
     {margin} m, or for the loosely fitted links (base, torso, shoulder pans) of the parts of the mesh cut
     across a link axis; base_link also carries one vertical cylinder per caster enclosing the caster at any
     rotation.
     No visual geometry, no inertia, no meshes: for kinematics and collision checking only. -->
<robot name="pr2_bundled">
"""


def author(real_urdf: Path) -> str:
    real = RealPR2(real_urdf)
    parts = [HEADER.format(finger=FINGER_OPENING_RAD, margin=MARGIN_M)]
    parts += [link_xml(link, link_primitives(real, link)) for link in KEPT_LINKS]
    parts += [joint_xml(real, link) for link in KEPT_LINKS if link != "base_footprint"]
    return "\n".join(parts) + "\n</robot>\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--real", type=Path, default=DEFAULT_REAL, help="path of the real pr2.urdf")
    parser.add_argument("--out", type=Path, default=OUTPUT)
    args = parser.parse_args()
    args.out.write_text(author(args.real))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
